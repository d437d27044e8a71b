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
  # after the arc scan's fixed views, while something the plan needs is unseen: views (oblique ones aimed under
  # overhangs at the cells no look has had a clear line to, and top-down ones) each adding the most cells
  max_extra_views: 4
  min_new_cells: 3                    # a view that would add fewer cells than this adds nothing: the search stops
  surface_mm: 40.0                    # choosing views, a surface seen only from above may be this thin (a plate)
  oblique_elevations_deg: [40.0, 55.0]   # oblique views look at hidden cells from this high above the table ...
  oblique_distances_mm: [320.0, 420.0]   # ... from this far away (nearer: under a plate from the robot's side), ...
  oblique_azimuth_step_deg: 30.0      # ... from every this many degrees round them

# Grasps from geometry: how a top-down grasp is chosen from an object's parts and its observed pose.
grasping:
  descent_clearance_mm: 4.0           # each open finger passes at least this far outside the object
  yaw_uncertainty_deg: 4.0            # the observed yaw may be off by this much (widens what the fingers meet)
  position_uncertainty_mm: 3.0        # the observed position may be off by this much
  min_pad_overlap_mm: 10.0            # the pads must overlap the grasped part by this much vertically
  max_squeeze_fraction: 0.25          # candidate slices whose width varies more than this under the pad are skipped
  grasp_depth_mm: 24.0                # pads centred this far below a part's top when the part is taller than a pad
  high_overlap_mm: 16.0               # a higher candidate too, the pads over only this much of the part's top: the
                                      # gripper body then clears a neighbour a little taller than the body's height
  yaw_step_deg: 15.0                  # candidate jaw directions on round parts
  axial_step_mm: 20.0                 # candidates along a part's length (a handle, a lying cylinder) this far apart,
                                      # the pads kept on the part: another place to hold it beside a neighbour
  regrasp_yaw_deg: 90.0               # after a doubtful grasp, the next candidate turned at least this much, ...
  regrasp_offset_mm: 10.0             # ... or shifted this much along the part
  regrasp_attempts: 1                 # regrasps of a failed or doubtful close before the planner is asked
  doubt_width_mm: 8.0                 # held, but the jaws this far from the object's width: a doubtful grasp
  regrasp_speed_mm_s: 30.0            # the regrasp's descent speed
  pitch_deg: [0.0, 20.0, 35.0]        # tool tilts tried in turn, about the jaw axis (0: top-down), each only when
                                      # every grasp at the tilts before it is blocked (beside a shelf's plate)

# Placement that knows what is there: free space in a container or on a surface.
placement:
  cell_mm: 5.0                        # grid over the destination's free area
  gap_mm: 15.0                        # a placed object keeps this far from what is already there (walls too)
  stack_support_fraction: 0.6         # stacking: at least this much of the footprint must rest on the surface
  # The release (OPEN_GRIPPER after PLACE_ON) opens the jaws just wide enough: the held width (or the widest of
  # the object the fingers pass as they rise, if wider) plus this on each side, never past the stroke. The
  # free-space search and the lowering's check place the fingers at that opening, not at the full stroke.
  release_margin_mm: 4.0               # more than collision.margin_mm: the retreat clears the object
  # Onto the table: the free spot nearest where the object was picked, searched within half this first, then
  # within all of it (mm, a square's half size around the pick).
  table_window_mm: 300.0
  lowering_checks: 6                  # at most this many reachable placements get their lowering checked
  # Into a container: beside the best free spot of each yaw, this many more spread over its free space. A spot
  # whose column the tool does not clear (the gripper body under a shelf's plate) is passed over for the next.
  spread_spots: 3
  # An object moved aside (PLACE_ON table with away_from) keeps from the objects of the move it blocked as far as
  # the fingers, body or camera housing reach when they come down to its top there (the gripper's geometry).
  # A release whose jaws stay short of the opening (a finger wedged) waits this long (s) before it is tried once
  # at the full stroke; still short, OPEN_GRIPPER fails: the object is still in the hand.
  release_settle_s: 0.5

# The height map (arrc_bt/height_map.py): the highest thing seen in each cell of the reachable table, from the
# eye-in-hand depth of every look. Points within table_band_mm of the table top are the table; points on the
# gripper (inside its geometry grown by arm_clearance_mm) are dropped. A cell's height in one frame is its
# min_points-th highest point, so one flying pixel cannot raise it; a cell no frame has seen stays unknown.
height_map:
  cell_mm: 5.0
  pixel_stride: 2                     # every 2nd pixel of every 2nd row (0.65 mm apart at 400 mm: ~10 points a cell)
  table_band_mm: 6.0
  min_points: 3
  max_range_mm: 900.0                 # depth beyond this is too coarse to map
  arm_clearance_mm: 10.0

# The swept-volume check before every move (arrc_bt/safety/collision.py): the gripper body, both fingers at the
# jaw opening, the camera housing, the held object and the wrist and forearm, sampled along the planned path,
# against the table, tagged objects at their observed poses and the height map.
collision:
  margin_mm: 3.0                      # a sample this close to an obstacle counts as touching it
  surface_step_mm: 8.0                # the tool's surfaces are sampled this densely
  path_step_mm: 8.0                   # the path is sampled about this far apart (travel of the tool point moving most) ...
  max_samples: 160                    # ... with at most this many samples a move
  link_radius_mm: 48.0                # the wrist and forearm as tubes this thick (the twin's wrist link radius)
  start_contact_slack_mm: 1.0         # a move that starts touching something may leave it, never press deeper than this
  contact_pad_mm: 12.0                # around an object the step means to touch (grasped, placed on), the map is not an obstacle
  # Two tagged estimates that already overlap where the move starts (each pose a few mm off: the held bottle and
  # the screwdriver beside it) may be moved apart: the contact's points may go as deep as it was, never deeper,
  # and no other point may come to touch it. Only for a start depth up to this (mm, about twice a tag pose's
  # error); a deeper overlap keeps the point-by-point rule above.
  separating_depth_mm: 8.0

# Recovering from a refusal (docs/ROBUSTNESS.md): what the approach and the descent try before they refuse. The
# jaws are set to the grasp's pre-grasp opening (what the fingers must pass outside, grasping above, plus
# robot.yaml executor.jaw_margin_mm, within the stroke) before the approach, so the open fingers reach no
# farther than the grasp needs.
recovery:
  hover_clearance_mm: 10.0            # a raised hover keeps the tool's lowest point this far above what is under it
  narrow_slack_mm: 2.0                # jaws wider than the pre-grasp opening by more than this close to it first
  descent_alternatives: 40            # at most this many other grasps (along it, turned) are checked for one that clears
