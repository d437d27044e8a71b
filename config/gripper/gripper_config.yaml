# Dynamixel parallel-jaw gripper on the flange.
# Speed and force are in SDK units (the xArm gripper scale 0..5000 / 0..100%); the caps in robot.yaml bound them.
stroke_mm: [0.0, 85.0]                # closed .. fully open jaw width
tcp_offset_mm: [0.0, 0.0, 172.0]      # tool centre point between the finger pads, in the flange frame
finger_below_tcp_mm: 14.0             # the finger tips reach this far past the TCP along the tool axis
sdk_speed_to_mm_s: 0.5                # jaw speed (mm/s) per SDK speed unit
sdk_force_to_n: 0.4                   # grip force (N) per SDK force unit
grasp_min_load: 5.0                   # load (SDK units) that means something is held
servo:
  id: 1
  model: XL330-M288
  baudrate: 57600
  port: /dev/ttyUSB0
  position_closed: 2048               # pulse at width 0
  position_open: 3100                 # pulse at full stroke
# How the grasp monitor judges a close (detection parameters, not limits: the force cap and grasp_min_load are).
grasp_monitor:
  settle_s: 0.3                       # jaws still this long after closing before the grasp is judged
  stall_s: 1.0                        # "moving" with no width change this long: a stall
  timeout_s: 5.0                      # not settled after this long: a stall
  slip_mm: 3.0                        # while holding, jaws closing by more than this: slipped
  empty_mm: 2.0                       # jaws within this of fully closed: nothing held
  width_deadband_mm: 0.2              # width changes below this are noise, not jaw motion
  slip_load_fraction: 0.5             # while holding, load below this x grasp_min_load: slipped
