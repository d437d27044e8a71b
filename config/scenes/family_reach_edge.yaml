# Family: objects near the reach limits. The task objects are drawn in bands along the far edge and the two
# side edges of the workspace (config/robot.yaml workspace_mm: x 150..650, y -300..300), at any yaw; the tray
# stays near the middle of the table, at any yaw, so every object has to travel to it. A grasp point outside
# the workspace is never drawn (the scene checks it).
description: bottle, box and screwdriver near the far and side edges of the workspace, tray mid-table (seeded)
random:
  - {object: tray, region: {x_mm: [380.0, 470.0], y_mm: [-60.0, 60.0]}, yaw_deg: [-30.0, 30.0]}
  - {object: bottle, region: {x_mm: [560.0, 630.0], y_mm: [-280.0, 280.0]}}
  - {object: box, region: {x_mm: [220.0, 620.0], y_mm: [200.0, 290.0]}}
  - {object: screwdriver, region: {x_mm: [220.0, 620.0], y_mm: [-300.0, -200.0]}}
clutter:
  pool: [cube, cup, tape, sponge, marker]
  count: [0, 2]
region: {x_mm: [250.0, 640.0], y_mm: [-280.0, 280.0]}
min_gap_mm: 20.0
