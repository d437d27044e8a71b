# Family: stacking. The box and the cube anywhere on the table at any yaw, the bottle too, the tray at its usual
# place and 1-3 clutter objects: "put the cube on the box" lowers the cube onto the box's lid wherever the box
# stands (`arrc scene show family_stacking --seed N`).
description: box, cube and bottle anywhere at any yaw, tray at its usual place, 1-3 clutter objects (seeded)
fixed:
  - {object: tray, xy_mm: [460.0, -215.0], yaw_deg: 0.0}
random:
  - {object: box}
  - {object: cube}
  - {object: bottle}
clutter:
  pool: [can, block, cup, tape, sponge, marker]
  count: [1, 3]
region: {x_mm: [280.0, 620.0], y_mm: [-100.0, 260.0]}
min_gap_mm: 25.0
