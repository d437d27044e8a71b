"""The PyBullet twin of the ARRC cell: UF850, gripper, eye-in-hand camera, tagged objects, scenes, ports."""
