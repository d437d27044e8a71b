"""Adapters of the ports to the real cell: xArm SDK, Dynamixel gripper, RealSense D435 (optional extras)."""
