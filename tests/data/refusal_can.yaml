description: >-
  the screwdriver with the can beside its handle (the layout of cluttered seed 29): at the fixed 100 mm hover
  over the hint grasp, a finger of the open jaws is inside the can's top
fixed:
  - {object: screwdriver, xy_mm: [374.1, -10.8], yaw_deg: -42.7}
  - {object: can, xy_mm: [444.6, 38.4], yaw_deg: -10.5}
