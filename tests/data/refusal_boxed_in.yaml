description: >-
  the screwdriver's handle between the block and the bottle, both taller than the gripper body stands above
  the pads: no grasp along the handle, at either height or yaw, comes down without the body meeting one of them
fixed:
  - {object: screwdriver, xy_mm: [450.0, 0.0], yaw_deg: 0.0}
  - {object: block, xy_mm: [400.0, 45.0], yaw_deg: 0.0}
  - {object: bottle, xy_mm: [470.0, 55.0], yaw_deg: 0.0}
