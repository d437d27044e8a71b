# Success conditions (arrc_bt/success/): the thresholds a condition is judged with when its declaration does not
# set them (default), and the range a declaration may set them within (min..max). Lengths in mm, angles in
# degrees, times in seconds. Every key is required. A plan can never widen a range: only this file can, and each
# default must lie inside its own range. A plan's declaration can also never loosen what its steps establish
# (arrc_bt.success.for_plan keeps the stricter value of the two).

# Any coordinate a declaration names (at_pose, tcp_at), in the robot base frame: the reach of any arm this
# project drives; the plan's own steps are bounded by the workspace in robot.yaml.
xyz_mm: [-2000.0, 2000.0]
# The most objects one `seen` condition may list.
max_labels: 16

inside:                               # the object rests in the container's open volume
  margin_mm: {default: 0.0, min: 0.0, max: 50.0}       # centre of mass this far inside the inner edges

resting_on:                           # the object rests on top of a surface object (or the table)
  gap_mm: {default: 5.0, min: 0.5, max: 10.0}          # lowest point this close to the top face, above or below
  max_tilt_deg: {default: 10.0, min: 0.0, max: 30.0}   # object and surface this close to upright
  margin_mm: {default: 0.0, min: 0.0, max: 50.0}       # centre of mass this far inside the top face's edges
# `placed` is judged as inside or resting_on and takes their values (a margin within both ranges).

at_pose:                              # the object's frame origin near a position
  tolerance_mm: {default: 10.0, min: 0.5, max: 50.0}

seen:                                 # the world model's estimate near the object's true tag position
  tolerance_mm: {default: 15.0, min: 0.5, max: 30.0}

hovering:                             # the TCP held still above the object's grasp point
  height_mm: {default: null, min: 0.0, max: 500.0}     # null: the height the plan's approach step hovers at
  tolerance_mm: {default: 10.0, min: 0.5, max: 25.0}
  dwell_s: {default: 0.2, min: 0.0, max: 10.0}         # how long within tolerance, judged on the TCP trace

holding:                              # in the gripper and off the table
  min_lift_mm: {default: 5.0, min: 0.0, max: 200.0}    # its lowest point this far above the table

at_home:                              # the measured TCP at the home pose
  tolerance_mm: {default: 10.0, min: 0.5, max: 20.0}

tcp_at:                               # the measured TCP at a position (what MOVE_TO_POSE establishes)
  tolerance_mm: {default: 5.0, min: 0.5, max: 20.0}
