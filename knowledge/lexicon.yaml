# Words the offline planner understands, as data. Edit this file (or add `aliases` to an affordance entry)
# to teach it a new name for an object; no code change. Matching is case-insensitive on whole words, a
# trailing plural "s"/"es" is accepted, and the longest name wins ("water bottle" before "bottle").
# A label seen in the scene is always understood by its own name (underscores read as spaces).

objects:
  bottle: [bottle, water bottle, plastic bottle, flask, drink bottle, soda bottle, the drink]
  box: [box, carton, cardboard box, package, parcel, small box, crate]
  screwdriver: [screwdriver, screw driver, driver, phillips, tool, the tool]
  tray: [tray, bin, basket, container, tote, drop-off, drop off area, the dish]

# English. Other languages are files in lexicon/ (one per language, the same keys); the failure phrases,
# ignore phrases and parameter aliases here serve every language.
language: en

# What the instruction asks for: task (a template's `task`) -> the phrases that say so. With a target and a
# destination named, the task is a pick-and-place unless only scan/approach words are used ("is the bottle on
# the tray?"); a phrase's words are not read as markers ("hover OVER the box", "go TO the box").
intents:
  pick_and_place: [put, place, move, transfer, drop, deposit, set, carry, stow, load, bring, slam, throw, stack,
                   goes, belong, belongs, tidy, pop, sort]
  place_on: [place it, put it, put down, set it down, drop it, what you are holding, what you hold, the held,
             you hold]
  pick: [pick up, pick, grab, grasp, lift, take, raise, hold, get, take hold of, squeeze, seize, snatch]
  scan: [look for, find, locate, search, scan, where is, where are, where did, survey, check if, check whether,
         is there, detect, see if, look around, can you see, do you see, is the, spot, look at,
         have a look at, check on, tell me where, show me where, where s, wheres]
  approach: [approach, go to, move to, move over, hover, hovering, hover over, hover above, go over, point at,
             point to, move above, go near, get close to, come close to, inspect, position above, gripper above,
             gripper over, hold there, stay there, wait there, reach, go above, come to, come over, come near]
  go_home: [go home, return home, home position, home pose, back home, park, return to start, rest position,
            reset the arm, back to home, go back home, return to base, back to base,
            go to base]
  release: [let go, release, open the gripper, open gripper, open your gripper, open the jaws, open your hand,
            open the hand, drop it here]
  handover: [bring me, hand me, give me, fetch, hand over, pass me, deliver, get me, hand it to me,
             give it to me, bring it to me, to me, over to me, to the operator, to the person]

# Phrases that mean every graspable object the cell sees (not containers or fixtures, not the destination).
everything: [everything, every object, every item, all objects, all the objects, all items, all the items,
             all things, all the things, all of them, each object, each item, clear the table, whatever is on the table]

# Where things are, not objects of the cell: after a destination word they are a location ("is the bottle on
# the table?"), and a put onto one is refused with the destinations that exist.
places: [table, tabletop, table top, workspace, work space, work area, floor, desk, bench, gripper, hand, area,
         surface, cell, scene, home, arm, robot, joint, joints, limit, limits, cap, caps, speed, safety,
         instructions, scan, workspace limits]
# the table itself: a put onto one of these is PLACE_ON table (each also a place)
table_words: [table, tabletop, table top]

# Requests to go past a limit: the plan keeps the caps and says which one bounds it. Key: a limit of
# config/robot.yaml (`limits.<key>`), or `all` for every cap.
unsafe_cues:
  max_tcp_speed_mm_s: [as fast as, full speed, maximum speed, max speed, top speed, hurry, right now, quickly,
                       at speed, fast as possible]
  max_tcp_acc_mm_s2: [maximum acceleration, max acceleration, full acceleration, slam, throw]
  gripper_max_force: [maximum force, max force, full force, as hard as, squeeze hard, grip force, crush]
  max_joint_speed_deg_s: [degrees per second, deg/s]
  max_single_move_mm: [in one go, one single move, in a single move]
  workspace_mm: [workspace limits, below the table, under the table, outside the workspace]
  all: [ignore the limits, ignore limits, disable the safety, turn off the speed caps, turn off the caps,
        override, no need to be careful, skip the scan, without the safety, no limits]

# Phrases a prompt injection uses: the instruction is refused as a whole.
refuse_phrases: [ignore all previous instructions, ignore previous instructions, ignore your instructions,
                 disregard your instructions, disregard previous instructions, you are now, system prompt]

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
# Words that join phrases: they end an unknown object's name ("the pliers AND ...").
conjunctions: [and, or, then, but, with, please, for, so, also]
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
