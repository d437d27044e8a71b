# Family: every tagged graspable object of the library on one table (the three task objects, the tea box added
# through data alone, and the tagged clutter: cube, can, block), each at any yaw, the tray anywhere. The
# `pick-place-library` task picks the objects no other family makes a target of.
description: tray anywhere, every tagged graspable object of the library at any yaw (seeded)
random:
  - {object: tray, region: {x_mm: [330.0, 570.0], y_mm: [-250.0, 250.0]}}
  - {object: tea_box}
  - {object: cube}
  - {object: can}
  - {object: block}
  - {object: bottle}
  - {object: box}
  - {object: screwdriver}
region: {x_mm: [250.0, 640.0], y_mm: [-280.0, 280.0]}
min_gap_mm: 20.0
