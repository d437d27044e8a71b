# Family: the paper's adaptive case (occluded_screwdriver.yaml) at a random pose. The shelf and the screwdriver
# are one rigid group: the geometry that makes the case is kept, the whole arrangement moves and turns, and the
# screwdriver is jittered inside it. `arrc scene show family_occluded --seed N` shows a draw.
#
# The arrangement, in the shelf's frame (config/objects.yaml `shelf`: plate x -90..90, y -75..75, underside
# 150 mm above the table; back wall at y -75..-65; open at +y and at both ends, x = +-90): the screwdriver lies
# along +y, its origin at y 98, so its tag (the tag centre is 93 mm behind its origin) sits at y 5, 70 mm
# behind the open edge, and its grasp point (22 mm ahead of its origin) at y 120, 45 mm outside the plate. This
# is occluded_screwdriver's layout (shelf yaw 35, screwdriver yaw 125) expressed relative to the shelf.
#
# Jitter of the screwdriver (its own frame):
#   along_mm [0, 20]: slid out of the shelf by up to 20 mm, never deeper. The gripper body (70 mm along the
#     handle, from 87 mm above the TCP up: level with the plate) clears the plate edge by 10 mm at the declared
#     grasp, 45 mm outside it; each mm deeper takes one off. Out by 20 mm the tag is still 50 mm behind the edge.
#   yaw_deg [-4, 4]: turned about its origin. The body's near corner (65 mm across the handle) swings 4.5 mm
#     towards the plate at 4 deg: >= 5 mm clearance is kept at every draw.
#
# The yaw range of the group: the open side (shelf +y) faces azimuth yaw + 90. The views that can look under the
# plate are the arc views of config/robot.yaml (LEFT from azimuth ~125 deg, CENTER ~180 deg, RIGHT ~-125 deg,
# 40-55 deg above the table): all on the robot's side of the table. A view into the opening from the far side
# (azimuth ~0) would need the camera beyond the workspace's x max (650 mm), and the handle would then point away
# from the robot, so the opening never faces away: yaw in [15, 165] turns it towards azimuth 105..255 deg, facing
# one of the arc views or between two of them, as in the paper's case. (The shelf's ends, x = +-90, are open too,
# so an arc view often also sees the tag through an end; only an opening facing azimuth ~0 +- 15 leaves none.)
#
# The tag is hidden from the top-down sweep: a top-down camera (~480 mm above the tag) sees under a plate 110 mm
# above the tag only from >= 4.4 x (distance behind the edge) beyond the edge along the opening, i.e. >= 220 mm
# at the 20 mm jitter (through an end, 90 mm away: >= 390 mm). The region keeps the shelf near the middle of the
# sweep loop (camera centres x 370..550, y -130..130, and home at (370, 0)). With y up to 100, a sweep camera
# saw the tag centre in 6 of 1500 draws (shelf at y 80..100, the opening turned towards the robot's right):
# that is why y stops at 60.
# Checked by geometry (rays from the tag to camera centres past the shelf's parts, tag corners in the image):
# tests/test_scene_groups.py asserts over 50 seeds that the plate hides the tag centre from every camera
# position of the sweep loop (every 15 mm) and from home, and that some arc view sees all four tag corners;
# over 300 seeds the same check gives: tag centre hidden from every sweep camera in 300, all four corners
# hidden in 289, an arc view seeing the whole tag in 300 (by one view in 20, two in 150, all three in 130).
# The coverage views the sweep may add (top-down, anywhere over the workspace) can see under the plate from far
# enough away in roughly 70-80 % of draws (geometry, 1500 draws); when they do, the sweep finds the screwdriver without
# the arc scan (the row's stage times say which scan ran).
#
# The tray is drawn anywhere else, then the bottle and the box, then 2-4 clutter objects (all >= min_gap_mm from
# the group's members, part by part in 3D: a low object may stand under the plate beside the screwdriver).
description: the occluded screwdriver under a shelf, the pair at a random pose and jittered; tray, bottle, box, 2-4 clutter (seeded)
groups:
  - name: shelf_nook
    region: {x_mm: [420.0, 520.0], y_mm: [-60.0, 60.0]}
    yaw_deg: [15.0, 165.0]
    members:
      - {object: shelf, xy_mm: [0.0, 0.0]}
      - {object: screwdriver, xy_mm: [0.0, 98.0], yaw_deg: 90.0, jitter: {along_mm: [0.0, 20.0], yaw_deg: [-4.0, 4.0]}}
random:
  - {object: tray, region: {x_mm: [330.0, 570.0], y_mm: [-250.0, 250.0]}}
  - {object: bottle}
  - {object: box}
clutter:
  pool: [cube, can, block, cup, tape, sponge, marker]
  count: [2, 4]
region: {x_mm: [250.0, 640.0], y_mm: [-280.0, 280.0]}
min_gap_mm: 20.0
