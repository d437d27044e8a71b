# Family: an occluder and dense clutter. A bracket shelf stands somewhere on the table at any yaw (it hides
# from a top-down view whatever is under its plate), the tray is drawn anywhere else, then the task objects
# at any yaw and 4-6 clutter objects, tall ones included.
description: a shelf at a random pose, tray anywhere, task objects at any yaw, 4-6 clutter objects (seeded)
random:
  - {object: shelf, region: {x_mm: [380.0, 580.0], y_mm: [-200.0, 200.0]}}
  - {object: tray, region: {x_mm: [330.0, 570.0], y_mm: [-250.0, 250.0]}}
  - {object: bottle}
  - {object: box}
  - {object: screwdriver}
clutter:
  pool: [cube, can, block, cup, tape, sponge, marker]
  count: [4, 6]
region: {x_mm: [250.0, 640.0], y_mm: [-280.0, 280.0]}
min_gap_mm: 20.0
