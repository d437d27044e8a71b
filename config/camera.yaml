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
# The RealSense on the real cell (the twin's camera ignores these).
device:
  serial: null                        # the camera to open when --camera names none, quoted ("123456789012"); null: named
  fps: 30                             # colour and depth rate asked of it: 6, 15, 30 or 60
  timeout_s: 2.0                      # a capture waits this long for a frame pair, then reports a dropout
  warmup_s: 5.0                       # opening waits this long for the first complete pair
# Hand-eye: the camera's optical frame (x right, y down, z forward) in the flange frame.
hand_eye:
  xyz_mm: [70.0, 0.0, 30.0]
  rpy_deg: [0.0, 0.0, -90.0]
