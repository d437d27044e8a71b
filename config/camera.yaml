# Eye-in-hand Intel RealSense D435, colour stream (depth is aligned to it).
# On hardware the intrinsics are read from the device; these are the simulator's and the fallback.
intrinsics:
  width: 640
  height: 480
  fx: 613.8
  fy: 613.9
  cx: 317.1
  cy: 248.8
depth:
  min_m: 0.1
  max_m: 3.0
  scale_m: 0.001                      # metres per depth unit on the device
# Hand-eye: the camera's optical frame (x right, y down, z forward) in the flange frame.
hand_eye:
  xyz_mm: [70.0, 0.0, 30.0]
  rpy_deg: [0.0, 0.0, -90.0]
