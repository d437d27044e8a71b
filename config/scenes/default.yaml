# The default cell: bottle, box and screwdriver on the table, and the tray to put things in.
# Robot base frame, mm; the table top is at z = 40 (config/objects.yaml). Every tag is in the eye-in-hand
# camera's view from the home pose (TCP at (300, 0, 350) looking down; the camera sits 70 mm further +x).
description: bottle, box, screwdriver and tray; every tag visible from home
fixed:
  - {object: bottle, xy_mm: [350.0, 80.0], yaw_deg: 0.0}
  - {object: box, xy_mm: [410.0, -60.0], yaw_deg: 20.0}
  - {object: screwdriver, xy_mm: [500.0, 120.0], yaw_deg: -25.0}
  - {object: tray, xy_mm: [460.0, -200.0], yaw_deg: 0.0}
