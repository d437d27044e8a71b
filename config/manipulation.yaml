# How the executor searches the table, grasps from an object's shape and places: working values, not limits
# (those are config/robot.yaml `limits`; nothing here can raise them). Units are in the key names.

# The search (SCAN_AREA): a view "covers" a cell of the reachable table when the cell's centre projects into
# the image at least border_px inside its edges, no farther than max_range_mm from the camera and seen no more
# obliquely than max_tilt_deg from the table's normal (a tag farther or more oblique does not decode reliably).
coverage:
  cell_mm: 20.0                       # grid of the reachable table (table top inside the workspace x/y)
  border_px: 50.0
  max_range_mm: 700.0
  max_tilt_deg: 55.0
  enough_fraction: 0.97               # this much of the reachable table seen counts as "the whole table"
  extra_views: 6                      # top-down views added at the sweep height until the table is covered
  edge_pad_mm: 30.0                   # extra views keep their camera centre this far inside the workspace x/y

# The fingers and the gripper body, as the gripper model has them (TCP frame: jaws close along y, x across
# the finger's width, z along the tool towards the object).
fingers:
  pad_width_mm: 24.0                  # a pad's (and finger plate's) width along the TCP x
  plate_thickness_mm: 8.0             # finger plate behind the pad, along y
  pad_thickness_mm: 4.0               # the pad, between the plate and the jaw face
  body_size_mm: [70.0, 130.0, 85.0]   # the gripper body under the flange: TCP x, y, and its height along z
  camera_size_mm: [30.0, 95.0, 30.0]  # the camera housing on the flange, TCP x, y, z (mount from camera.yaml)

# Grasps from geometry: how a top-down grasp is chosen from an object's parts and its observed pose.
grasping:
  descent_clearance_mm: 4.0           # each open finger passes at least this far outside the object
  yaw_uncertainty_deg: 4.0            # the observed yaw may be off by this much (widens what the fingers meet)
  position_uncertainty_mm: 3.0        # the observed position may be off by this much
  min_pad_overlap_mm: 10.0            # the pads must overlap the grasped part by this much vertically
  max_squeeze_fraction: 0.25          # candidate slices whose width varies more than this under the pad are skipped
  grasp_depth_mm: 24.0                # pads centred this far below a part's top when the part is taller than a pad
  yaw_step_deg: 15.0                  # candidate jaw directions on round parts
  regrasp_yaw_deg: 90.0               # after a doubtful grasp, the next candidate turned at least this much, ...
  regrasp_offset_mm: 10.0             # ... or shifted this much along the part
  regrasp_attempts: 1                 # regrasps of a failed or doubtful close before the planner is asked
  doubt_width_mm: 8.0                 # held, but the jaws this far from the object's width: a doubtful grasp
  regrasp_speed_mm_s: 30.0            # the regrasp's descent speed

# Placement that knows what is there: free space in a container or on a surface.
placement:
  cell_mm: 5.0                        # grid over the destination's free area
  gap_mm: 15.0                        # a placed object keeps this far from what is already there (walls too)
  stack_support_fraction: 0.6         # stacking: at least this much of the footprint must rest on the surface
