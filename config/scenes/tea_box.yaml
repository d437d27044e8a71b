# A new object added through data alone (objects.yaml `tea_box`, knowledge/affordance-tea-box.md): the 62 mm
# upright carton at a random pose among a little clutter, the tray at its usual place.
description: the tall 62 mm tea box at any yaw, 1-3 clutter objects, tray at its usual place (seeded)
fixed:
  - {object: tray, xy_mm: [460.0, -215.0], yaw_deg: 0.0}
random:
  - {object: tea_box}
clutter:
  pool: [cube, cup, sponge, marker, tape]
  count: [1, 3]
region: {x_mm: [300.0, 620.0], y_mm: [-110.0, 260.0]}
min_gap_mm: 20.0
