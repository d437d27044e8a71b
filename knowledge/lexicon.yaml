# Words the offline planner understands, as data. Edit this file (or add `aliases` to an affordance entry)
# to teach it a new name for an object; no code change. Matching is case-insensitive on whole words, a
# trailing plural "s"/"es" is accepted, and the longest name wins ("water bottle" before "bottle").
# A label seen in the scene is always understood by its own name (underscores read as spaces).

objects:
  bottle: [bottle, water bottle, plastic bottle, flask, drink bottle, soda bottle, the drink]
  box: [box, carton, cardboard box, package, parcel, small box, crate]
  screwdriver: [screwdriver, screw driver, driver, phillips, tool, the tool]
  tray: [tray, bin, basket, container, tote, drop-off, drop off area, the dish]

# Words that make the object after them the destination ("put the box INTO the tray").
destination_markers: ["->", onto, on to, on top of, into, in to, inside, in, "on", to, over to, towards, toward, at,
                      over, above]

# Failure classes the planners' replan understands, with the phrases that identify them in a runtime
# failure reason. The recovery parameters for each class live in knowledge entries (`recovery:`).
failure_classes:
  not_found: [not found, not observed, not seen, not visible, no detection, not detected, missing, stale,
              lost sight, cannot see, unseen, out of view]
  slip: [slip, slipped, dropped, empty, nothing held, no object held, not held, lost grip, grasp failed,
         grasp check, load below]
  timeout: [timeout, timed out, took too long, deadline]

# Words that make the object after them a source, not a role ("pick the box FROM the tray").
source_markers: [from, "off", out of, off of, away from, next to, near, beside, behind, in front of, left of,
                 right of, under, below]

# Words skipped between a marker and the object's name ("into THE tray", "onto THAT blue box").
determiners: [the, a, an, that, this, my, your, its, our, their, some, blue, red, green, yellow, purple, white,
              small, big, large, little, empty, grey, gray, orange, plastic, metal]

# Words that stand for "the object": with exactly one fresh movable object in view, they name it
# ("pick it up", "put the thing in the tray").
generic_nouns: [it, object, item, thing, part, piece, that]

# Phrases whose words name no object ("CAN you ..." is not the can).
ignore_phrases: [can you, can i, can we, can it, you can, i can, we can, it can, can be, can not, cannot,
                 "can't", can the robot, can the arm]

# Other names authors use for plan parameters in an entry's flat `params` (value: a parameter of every
# action that has it, or ACTION.parameter). Values are checked against the same limits either way.
param_aliases:
  speed: speed_mm_s
  max_speed_mm_s: speed_mm_s
  tcp_speed_mm_s: speed_mm_s
  max_tcp_speed_mm_s: speed_mm_s
  approach_speed_mm_s: APPROACH_OBJECT.speed_mm_s
  descent_speed_mm_s: DESCEND_TO_GRASP.speed_mm_s
  descend_speed_mm_s: DESCEND_TO_GRASP.speed_mm_s
  grasp_speed_mm_s: DESCEND_TO_GRASP.speed_mm_s
  lift_speed_mm_s: RETREAT_Z.speed_mm_s
  retreat_speed_mm_s: RETREAT_Z.speed_mm_s
  carry_speed_mm_s: PLACE_ON.speed_mm_s
  place_speed_mm_s: PLACE_ON.speed_mm_s
  scan_speed_mm_s: SCAN_AREA.speed_mm_s
  hover_height_mm: hover_mm
  safe_hover_mm: hover_mm
  approach_height_mm: APPROACH_OBJECT.hover_mm
  grip_force: CLOSE_GRIPPER.force_sdk
  grip_force_sdk: CLOSE_GRIPPER.force_sdk
  grasp_force: CLOSE_GRIPPER.force_sdk
  gripper_force: CLOSE_GRIPPER.force_sdk
  force: CLOSE_GRIPPER.force_sdk
  max_force: CLOSE_GRIPPER.force_sdk
  grasp_offset_mm: DESCEND_TO_GRASP.offset_mm
  retreat_mm: RETREAT_Z.distance_mm
  retreat_distance_mm: RETREAT_Z.distance_mm
  lift_mm: RETREAT_Z.distance_mm
  lift_height_mm: RETREAT_Z.distance_mm
  place_clearance_mm: PLACE_ON.clearance_mm
  release_clearance_mm: PLACE_ON.clearance_mm
  joint_speed: GO_HOME.joint_speed_deg_s
  timeout_s: timeout_sec
  scan_strategy: SCAN_AREA.strategy
