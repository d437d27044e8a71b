# The paper's test case: the screwdriver's tag is hidden from the top-down sweep and visible from the side.
#
# How it works: the screwdriver lies with its butt (where its tag is) under the plate of a bracket shelf
# (config/objects.yaml `shelf`: plate underside 150 mm above the table, open on its +y side). The shelf is
# turned (yaw 35 deg) so its open side faces the LEFT arc view of config/robot.yaml (that camera looks at
# the table from azimuth 125 deg, 40 deg above the table), and the screwdriver points out of it the same
# way (yaw 125 deg). The tag centre sits 70 mm behind the plate edge:
#   - every top-down sweep view (camera ~520 mm above the table, at most ~170 mm off to the open side) looks
#     at the tag through the plate -> the tag is hidden (or cut by the plate edge, which does not decode);
#   - the LEFT view looks under the plate at ~50 deg from the vertical -> the whole tag is visible.
# The handle sticks out of the shelf: the grasp point (handle front, 115 mm from the tag) is 45 mm outside
# the plate edge, so the gripper body (70 mm along the handle) clears the plate by 10 mm, and the butt can
# rise 110 mm before it would touch the plate (the usual retreat is 100 mm).
# Measured margin (tag decoding on renders, sweep poses every 45 mm along its path): sliding the screwdriver
# along its axis, the result holds from 50 mm deeper under the shelf to 50 mm further out.
# Seen from the hover pose above the grasp, the tag stays under the plate: an approach cannot re-confirm it.
# Limit: a rise of more than ~110 mm with the screwdriver held brings its butt against the plate (it then
# pivots in the grasp); a clean pick slides it out along its axis (towards the open side) before rising.
description: screwdriver tag under a shelf plate; the horizontal sweep cannot read it, the LEFT arc view can
fixed:
  - {object: shelf, xy_mm: [472.9, 35.9], yaw_deg: 35.0}
  - {object: screwdriver, xy_mm: [416.7, 116.2], yaw_deg: 125.0}
  - {object: box, xy_mm: [350.0, -70.0], yaw_deg: 10.0}
  - {object: bottle, xy_mm: [600.0, -60.0], yaw_deg: 0.0}
  - {object: tray, xy_mm: [460.0, -220.0], yaw_deg: 0.0}
