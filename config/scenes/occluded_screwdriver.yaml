# The paper's test case: the screwdriver's tag is hidden from the top-down sweep and visible from the side.
#
# How it works: the screwdriver lies with its butt (where its tag is) under the plate of a low bracket shelf
# (config/objects.yaml `shelf`: plate underside 95 mm above the table, open on its +y side). The shelf is
# turned (yaw 35 deg) so its open side faces the LEFT arc view of config/robot.yaml (that camera looks at
# the table from azimuth 125 deg, 40 deg above the table). The tag centre sits 37 mm behind the plate edge:
#   - every top-down sweep view (camera ~520 mm above the table, at most ~170 mm off to the open side) looks
#     at the tag through the plate -> the tag is hidden (or cut by the plate edge, which does not decode);
#   - the LEFT view looks under the plate at ~54 deg from the vertical -> the whole tag is visible.
# Measured margin: sliding the screwdriver along its axis, the result holds from 30 mm deeper under the
# shelf to 30 mm further out (sweep poses every 45 mm along the path, EGL renderer).
# The rest of the handle sticks out of the shelf; the grasp point (handle front) is 43 mm outside the plate
# edge, and the plate top (101 mm) is below the gripper body when grasping, so it can still be picked.
description: screwdriver tag under a shelf plate; the horizontal sweep cannot read it, the LEFT arc view can
fixed:
  - {object: shelf, xy_mm: [477.5, 29.4], yaw_deg: 35.0}
  - {object: screwdriver, xy_mm: [418.4, 113.7], yaw_deg: 125.0}
  - {object: box, xy_mm: [360.0, -90.0], yaw_deg: 10.0}
  - {object: bottle, xy_mm: [600.0, -60.0], yaw_deg: 0.0}
  - {object: tray, xy_mm: [450.0, -215.0], yaw_deg: 0.0}
