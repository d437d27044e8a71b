description: >-
  the screwdriver with an untagged marker lying along its handle, 45 mm from its axis: a finger of the fully open jaws
  (85 mm) comes down on the marker wherever along the handle it grasps, one opened just wide enough for the
  handle passes 5 mm clear of it
fixed:
  - {object: screwdriver, xy_mm: [450.0, 0.0], yaw_deg: 90.0}
  - {object: marker, xy_mm: [505.0, -35.0], yaw_deg: 90.0}
