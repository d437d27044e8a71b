# Family: the container moves. The tray is drawn first, anywhere on the table at any yaw; then the three task
# objects at any yaw over the whole table, then 2-5 clutter objects. Every draw keeps min_gap_mm to its
# neighbours and every grasp point inside the workspace (`arrc scene show family_tray_anywhere --seed N`).
description: tray anywhere at any yaw, bottle, box, screwdriver at any yaw, 2-5 clutter objects (seeded)
random:
  - {object: tray, region: {x_mm: [330.0, 570.0], y_mm: [-250.0, 250.0]}}
  - {object: bottle}
  - {object: box}
  - {object: screwdriver}
clutter:
  pool: [cube, can, block, cup, tape, sponge, marker]
  count: [2, 5]
region: {x_mm: [250.0, 640.0], y_mm: [-280.0, 280.0]}
min_gap_mm: 20.0
