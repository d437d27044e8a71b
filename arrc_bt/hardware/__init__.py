"""The real cell: adapters of the ports over the vendor SDKs (xArm, Dynamixel, RealSense)."""
