# The twin's physics engine (PyBullet), applied when a simulated cell is built (sim/physics.py).
# These change how fast the twin runs, not what it is: grasps still hold by friction, nothing is welded or
# teleported. docs/SPEED.md ("The twin's physics") has the measurements behind each value. Delete this file
# to run with PyBullet's own defaults (240 Hz, 50 iterations, no sleeping) and the motor gains tuned at 240 Hz.

# Physics steps per second of sim time (PyBullet's default is 240). The control rate (config/robot.yaml
# control.rate_hz, 60) must divide it: 120 is two steps a tick. Half the steps of 240 Hz for the same
# simulated seconds; grasps still hold by friction (docs/SPEED.md, "The physics rate"). Range 100..1000.
rate_hz: 120

# The motors' gains per second of sim time. PyBullet's position control asks a joint for gain x error / step,
# so a gain per step means a softer motor at a lower rate; these are divided by rate_hz to keep the arm's and
# the fingers' response (the values are the per-step gains tuned at 240 Hz, times 240). Range 1..1000, and at
# most rate_hz.
motors:
  arm_position_per_s: 72.0            # the six arm joints (0.3 per step at 240 Hz)
  finger_position_per_s: 48.0         # the two fingers (0.2 per step at 240 Hz)
  finger_coupling_erp_per_s: 48.0     # the gear that mirrors the fingers (erp 0.2 per step at 240 Hz)

# Most sequential-impulse iterations per step (PyBullet's default is 50; it stops earlier when the residual
# is small). PyBullet's 50: at 10 the sweeps held, but contacts resolve less fully, and the emulated
# gripper's load reading on a lifted box fell below the grasp threshold (tests/test_hardware_gripper.py) and
# the real-time emulated arm's J6 readings overshot its cap more often; docs/SPEED.md. Range 1..200.
solver_iterations: 50

sleeping:
  # Objects (every body with mass: not the robot, the table or fixed obstacles) that stay still for 2 s of
  # sim time (PyBullet's fixed timeout) stop being simulated until something touches them (a finger, a
  # placed object) or their pose is set from outside physics. Their contacts then cost nothing per step.
  enabled: true
  # "Still" is dot(v, v) below this, over the body's linear (m/s) and angular (rad/s) velocity: 1e-4 is
  # under 10 mm/s and 0.6 deg/s. PyBullet's own default (0.05, ~220 mm/s) is too loose for a sliding part.
  # Range 1e-8..0.05.
  velocity_threshold: 1.0e-4
