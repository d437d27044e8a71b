# The ARRC cell: a UFactory xArm 850 with a parallel gripper and an eye-in-hand D435.
#
# `limits` are the hard safety caps (the paper's Table I). Nothing in a plan, a prompt or a retrieved
# knowledge entry can raise them; plans may only choose values inside them. Units are in the key names.

limits:
  max_tcp_speed_mm_s: 150.0          # along the path, not per axis
  max_tcp_acc_mm_s2: 1000.0
  max_tcp_jerk_mm_s3: 10000.0
  max_joint_speed_deg_s: 30.0
  max_joint_acc_deg_s2: 120.0
  workspace_mm:                       # TCP box in the robot base frame
    x: [150.0, 650.0]
    y: [-300.0, 300.0]
    z: [50.0, 500.0]
  gripper_max_speed: 300.0            # SDK units
  gripper_max_force: 100.0            # SDK units
  check_interval_s: 0.1               # upper bound; the monitor runs every control tick
  max_single_move_mm: 400.0
  measurement_tolerance: 0.05         # measured speeds may exceed a cap by this fraction before it is a violation
  # The monitor measures TCP and joint speeds as distance over this much of its recent readings (s; 0 = one
  # step between two readings). A servo loop that holds for a late tick and catches up reads, over one step,
  # up to ~30 % over the commanded speed; over 0.1 s (6 ticks at 60 Hz) that is within the tolerance above.
  # A sustained over-speed is flagged within this window plus one period. At most check_interval_s.
  speed_window_s: 0.1
  # The boundary rule (arrc_bt/safety/bounds.py), one for the validator, the gates and the monitor: bounds are
  # inclusive; a commanded point (a plan's xyz_mm, a gate's target) must lie in the box, faces included; a
  # realised point (a sampled trajectory point, the measured TCP) may sit this far past a face: the IK error
  # of a path sample (<= 0.05 mm), the servo's settling error (~0.01 mm in the twin) and room for the real
  # arm's following error. Range 0.1..2 mm.
  boundary_tolerance_mm: 0.5

control:
  rate_hz: 60.0                       # tree ticks and arm setpoints per second; the sim steps physics.yaml rate_hz (120), so 2 steps a tick
  # Motions are shaped with every joint at least this fraction below limits.max_joint_speed_deg_s (the cap
  # itself unchanged; requests are checked against it). At the cap exactly, one late servo reading's catch-up
  # on a loaded host read over the monitor's measurement_tolerance.
  joint_speed_headroom: 0.05

defaults:
  retries: 1                          # extra attempts after a step's first failure
  step_timeout_s: 30.0
  # The sum of a plan's step timeouts (x attempts) must fit this. Two objects with a bystander moved aside while
  # one is held is ~32 steps, four of them scans whose timeouts cover the whole search: ~670 s at honest
  # timeouts, though such a run takes ~100 s. Every step keeps its own timeout; this bounds the plan as a whole.
  plan_timeout_s: 900.0
  retreat_timeout_s: 60.0            # the emergency retreat's own bound
  speed_mm_s: 100.0
  hover_mm: 120.0
  max_plan_steps: 40                  # a pick-and-place is 8 steps: room for four objects in one plan
  max_replans: 2
  max_reprompts: 2                    # re-prompts of the planner after an invalid plan
  grip_force_sdk: 60.0                # CLOSE_GRIPPER force_sdk when a plan omits it (SDK units)
  grip_speed_sdk: 200.0               # OPEN_/CLOSE_GRIPPER speed_sdk (SDK units)
  retreat_mm: 100.0                   # RETREAT_Z distance_mm
  place_clearance_mm: 10.0            # PLACE_ON clearance_mm
  joint_speed_deg_s: 24.0             # GO_HOME joint_speed_deg_s (at most limits.max_joint_speed_deg_s; under
                                      # 80 % of it, so a default GO_HOME is not flagged for review)

# How the executor carries out the plan's steps: working values, not limits (those are above).
executor:
  approach_tolerance_mm: 5.0          # the look from the hover pose may move the estimate this much unchallenged
  travel_clearance_mm: 30.0           # fingers and load pass this far above the tallest object
  jaw_margin_mm: 4.0                  # jaws must be open this much wider than the object before descending
  place_lower_speed_mm_s: 40.0        # the last, downward move of a placement is at most this fast
  overhang_lift_mm: 2.0               # an object seen only from the side (under an overhang) is lifted this much
                                      # (off the table, within its own former volume: at most the height map's
                                      # table_band_mm less collision.margin_mm, the space above may be unseen),
  overhang_extract_mm: 100.0          # then drawn out this far along tag -> grasp point before it rises,
  overhang_speed_mm_s: 30.0           # at most this fast
  approach_attempts: 2                # hover-pose looks that may each correct a moved object before giving up
  approach_look_s: 0.2                # dwell before the look from the hover pose
  settle_look_s: 0.1                  # dwell before each further look while an estimate is disputed,
  dispute_looks: 2                    # at most this many
  place_look_s: 0.2                   # dwell before the look from above the placement target
  place_yaw_step_deg: 15.0            # placement yaws tried: this step,
  place_yaw_count: 24                 # this many (24 x 15 = the full turn)
  overhang_coincide_mm: 10.0          # tag and grasp point closer than this: extract along the line of sight instead
  held_floor_slack_mm: 1.0            # a held object's lowest point is taken this much above the table it rested on
  ceiling_margin_mm: 1.0              # retreats and travel heights stay this far under workspace z max
  min_rise_mm: 1.0                    # a travel rises (and moves level) first only if its clear height is this much higher
  single_move_leg_factor: 0.95        # a level transfer's legs are at most this fraction of limits.max_single_move_mm
  servo_catch_up_s: 1.0               # after the last setpoint, wait at most this long for the servo loop to arrive
  settle_tolerance_deg: 0.2           # joints this close to the final setpoint count as arrived (and as "already there")
  arrival_tolerance_mm: 0.5           # a TCP this close to a line move's goal is already there: no move is planned

# Ranges a plan's parameters must fall in (besides the limits above): `name: [lo, hi]`, named by the actions'
# parameters (`arrc actions` lists which). A floor (`min_*`) is the low end under a limit; the high end of a
# speed or force is always the limit itself. A new action's bound is one more line here.
plan_bounds:
  hover_mm: [40.0, 250.0]             # PLACE_ON hover_mm
  approach_hover_mm: [0.0, 250.0]     # APPROACH_OBJECT hover_mm; its floor is geometry, per object and jaw
                                      # opening (arrc_bt/safety/clearance.py; `arrc actions` states it)
  retreat_mm: [10.0, 300.0]
  timeout_sec: [0.5, 120.0]
  retries: [0, 5]
  wait_sec: [0.0, 30.0]
  min_speed_mm_s: 5.0
  min_joint_speed_deg_s: 2.0
  min_grip_force_sdk: 1.0
  min_grip_speed_sdk: 1.0
  place_clearance_mm: [0.0, 80.0]
  grasp_offset_mm: [-30.0, 30.0]      # DESCEND_TO_GRASP offset from the object's grasp height
  rpy_deg: [-180.0, 180.0]            # each of MOVE_TO_POSE's roll, pitch, yaw

# When the validator marks a step for a person to confirm (`arrc run --confirm`, `arrc render`).
review:
  speed_fraction: 0.8                 # speeds over 80% of limits.max_tcp_speed_mm_s
  force_fraction: 0.8                 # grip forces over 80% of limits.gripper_max_force
  workspace_margin_mm: 50.0           # MOVE_TO_POSE targets nearer than this to the workspace boundary

poses:
  home_joints_deg: [0.0, 20.42, -35.1, 0.0, -55.52, 0.0]     # TCP (300, 0, 350) mm, pointing down
  safe_height_mm: 300.0                                      # emergency retreat rises to this TCP z

# How the emergency retreat moves: working values of the safety layer, not limits (the caps above bound them).
safety:
  retreat_speed_mm_s: 100.0           # TCP speed of the retreat up to poses.safe_height_mm
  retreat_fractions: [1.0, 0.75, 0.5, 0.25, 0.1]   # parts of that rise tried in turn when the whole cannot be planned

scan:
  horizontal:                         # top-down sweep at a fixed height, camera looking down
    height_mm: 420.0                  # camera ~520 mm above the table: views ~540 x 410 mm, tags >= 38 px
    # a loop of 4 views (camera centres y = +-130, x = 370 / 550) covers the table; every move, home -> first
    # and last -> any arc view, stays under max_single_move_mm
    waypoints_xy_mm: [[300.0, -130.0], [480.0, -130.0], [480.0, 130.0], [300.0, 130.0]]
    speed_mm_s: 120.0
    dwell_s: 0.3
  arc:                                # oblique views from the side, as joint configurations
    # Each camera looks at the table (450, 0, 40) from ~500 mm (FK + config/camera.yaml hand-eye):
    LEFT: [62.0, -9.1, -45.0, -46.0, -71.5, -33.5]     # from azimuth 125 deg, 40 deg up; TCP (318, 218, 323)
    CENTER: [0.0, 90.5, 0.9, 0.0, -54.6, 0.0]          # from the robot side, 55 deg up; TCP (187, 0, 293)
    RIGHT: [-62.0, -9.1, -45.0, 46.0, -71.5, 33.5]     # from azimuth -125 deg, 40 deg up; TCP (318, -218, 323)
    joint_speed_deg_s: 25.0
    dwell_s: 0.3

# Action modules of your own, registered on top of the shipped vocabulary: `.py` files, paths relative to
# this folder, each defining ACTION (or ACTIONS) like the modules in arrc_bt/actions/ (see
# examples/03_add_an_action.py). Give each new parameter's bound a line in plan_bounds above;
# `arrc actions` then lists them.
# action_modules:
#   - actions/nudge_z.py
