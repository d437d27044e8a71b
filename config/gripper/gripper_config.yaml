# Dynamixel parallel-jaw gripper on the flange.
# Speed and force are in SDK units (the xArm gripper scale 0..5000 / 0..100%); the caps in robot.yaml bound them.
stroke_mm: [0.0, 85.0]                # closed .. fully open jaw width
tcp_offset_mm: [0.0, 0.0, 172.0]      # tool centre point between the finger pads, in the flange frame
finger_below_tcp_mm: 14.0             # the finger tips reach this far past the TCP along the tool axis
sdk_speed_to_mm_s: 0.5                # jaw speed (mm/s) per SDK speed unit
sdk_force_to_n: 0.4                   # grip force (N) per SDK force unit
grasp_min_load: 5.0                   # load (SDK units) that means something is held
# The fingers, the gripper body and the camera housing (TCP frame: jaws close along y, x across a finger's width,
# z along the tool towards the object). The one source of these sizes: the twin's URDF, the grasp choice and the
# swept-volume check all read them here.
geometry:
  pad_width_mm: 24.0                  # a pad (square: also its height along z) and its finger plate, along x
  plate_thickness_mm: 8.0             # finger plate behind the pad, along y
  pad_thickness_mm: 4.0               # the pad, between the plate and the jaw face
  body_size_mm: [70.0, 130.0, 85.0]   # the gripper body under the flange: x, y, and its height along z
  camera_size_mm: [30.0, 95.0, 30.0]  # the camera housing, centred on the camera mount (camera.yaml hand_eye)
# The Dynamixel (Protocol 2.0) servo that drives the jaws (arrc_bt/hardware/dynamixel.py). Register values are in
# the servo's raw units; config/gripper/servo_models.yaml says which registers each model has and their units.
servo:
  id: 1                               # bus ID (0..252)
  model: XL330-M288                   # a model in servo_models.yaml: XL330-M288, MX-28, MX-64, MX-106
  baudrate: 57600                     # one of the SDK's standard rates (the servo's Baud Rate register must agree)
  port: /dev/ttyUSB0                  # the U2D2's serial device (the command line's --gripper-port wins)
  position_closed: 2048               # pulse at width 0
  position_open: 3100                 # pulse at full stroke
  # The servo's own ceiling, written to EEPROM at start and read back: Current Limit (XL330 1 mA, MX-64/106
  # 3.36 mA units) on models that have one; on the MX-28, which has none, PWM Limit (0.113 % units).
  effort_limit: 1200
  # Finger force (N) to and from the effort registers: Goal Current (or Goal PWM on the MX-28) units per newton,
  # and Present Current (or Present Load, 0.1 % units, on the MX-28) units per newton.
  goal_effort_per_n: 28.0
  present_effort_per_n: 28.0
  overload_load: 110.0                # load (SDK units) that, held for overload_s, opens the jaws at once
  overload_s: 0.3
  stall_s: 1.5                        # a move making no progress, with no load, for this long: emergency open
  position_tolerance: 12              # pulses: a move within this of its goal has arrived
  reply_retries: 2                    # a transaction that gets no (or a corrupt) reply is retried this often
  # One try waits this long for its reply (at least the SDK's own ~36 ms, which assumes an idle host). The
  # kernel delivers serial data through an ordinary-priority worker thread: on a saturated host (load 14-16 on
  # two cores) it held requests to the emulated servo for up to 0.6 s, and a USB adapter's replies take the same
  # path (docs/HARDWARE.md, *The link under load*). Silence is reported after (reply_retries + 1) tries: 0.9 s.
  reply_timeout_ms: 300.0
  reboot_timeout_s: 2.0               # after a reboot (clearing a hardware error) the servo must answer by then
# How the grasp monitor judges a close (detection parameters, not limits: the force cap and grasp_min_load are).
grasp_monitor:
  settle_s: 0.3                       # jaws still this long after closing before the grasp is judged
  stall_s: 1.0                        # "moving" with no width change this long: a stall
  timeout_s: 5.0                      # not settled after this long: a stall
  slip_mm: 3.0                        # while holding, jaws closing by more than this: slipped
  empty_mm: 2.0                       # jaws within this of fully closed: nothing held
  width_deadband_mm: 0.2              # width changes below this are noise, not jaw motion
  slip_load_fraction: 0.5             # while holding, load below this x grasp_min_load: slipped
