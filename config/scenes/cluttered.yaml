# Randomised: the tray at its usual place, the three task objects and 3-5 clutter objects drawn from a
# seed (`arrc scene show cluttered --seed N`). Same seed, same layout. Regions are object origins (robot
# base frame, mm); every draw is kept on the table, off the tray, >= min_gap_mm from its neighbours, with
# its grasp point inside the workspace.
description: tray, bottle, box, screwdriver and 3-5 random clutter objects (seeded)
fixed:
  - {object: tray, xy_mm: [460.0, -215.0], yaw_deg: 0.0}
random:
  - {object: bottle}
  - {object: box}
  - {object: screwdriver}
clutter:
  pool: [cube, can, block, cup, tape, sponge, marker]
  count: [3, 5]
region: {x_mm: [300.0, 620.0], y_mm: [-110.0, 260.0]}
min_gap_mm: 20.0
