# Stacking: the cube and the box side by side with room around them, the bottle and the tray as usual, every
# tag visible from home. "put the cube on the box" (the cube stands on the 70 x 50 mm lid) and "put the bottle
# on the box" (refused with the numbers if it would not stand: knowledge/affordance-box-as-surface.md).
description: cube and box with room around them, bottle, tray; for stacking onto the box
fixed:
  - {object: tray, xy_mm: [460.0, -215.0], yaw_deg: 0.0}
  - {object: box, xy_mm: [430.0, 70.0], yaw_deg: 15.0}
  - {object: cube, xy_mm: [330.0, -40.0], yaw_deg: -20.0}
  - {object: bottle, xy_mm: [560.0, 150.0], yaw_deg: 0.0}
