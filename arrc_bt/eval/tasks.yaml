# The evaluation's task set (arrc eval --task NAME): what one trial asks and what it measures.
#
#   instruction: what the planner is asked; {target} and {destination} are filled per trial from the scene
#   scene:       the default scene (or family) when --scene is not given
#   targets:     which objects of the trial's layout may be the target: a role of config/objects.yaml
#                (object, clutter, ...) or a list of labels; one is drawn per trial from the trial seed
#   target2:     (optional) a second target drawn the same way, never the first; {target2} in the instruction
#   everything:  (optional, true) the instruction names no object: every tagged graspable object of the layout
#   destination: the role (or list of labels) the destination is drawn from, when the instruction has one
#   measures:    scan (every requested tag seen), approach (hover error against ground truth),
#                pick_place (the declared success condition)
#   scripted:    the `scripted` baseline's fixed plan: no planner, no scan (it knows the nominal poses);
#                parameters are the configured defaults, not retrieved knowledge
scan:
  description: find one tagged object; success = its tag seen where it truly is
  instruction: "find the {target}"
  scene: cluttered
  targets: object
  measures: [scan]
  scripted: null                      # a baseline that knows every pose has nothing to find
approach:
  description: hover above one object; success = held above the true grasp point; error in mm
  instruction: "hover over the {target}"
  scene: cluttered
  targets: object
  measures: [scan, approach]
  scripted:
    - {action: APPROACH_OBJECT, params: {target: $target, timeout_sec: 30}}
    - {action: WAIT, params: {duration_sec: 2, timeout_sec: 5}}
    - {action: RETREAT_Z, params: {distance_mm: 80, timeout_sec: 20}}
    - {action: GO_HOME, params: {timeout_sec: 40}}
pick-place:
  description: pick one object and place it in the container; success = the declared condition
  instruction: "pick up the {target} and place it on the {destination}"
  scene: cluttered
  targets: object
  destination: container
  measures: [scan, pick_place]
  scripted: &pick_place
    - {action: OPEN_GRIPPER, params: {timeout_sec: 10}}
    - {action: APPROACH_OBJECT, params: {target: $target, timeout_sec: 30}}
    - {action: DESCEND_TO_GRASP, params: {target: $target, timeout_sec: 20}}
    - {action: CLOSE_GRIPPER, params: {expect_object: "yes", timeout_sec: 10}}
    - {action: RETREAT_Z, params: {distance_mm: 120, speed_mm_s: 80, timeout_sec: 20}}
    - {action: PLACE_ON, params: {target: $destination, speed_mm_s: 80, timeout_sec: 40}}
    - {action: OPEN_GRIPPER, params: {timeout_sec: 10}}
    - {action: RETREAT_Z, params: {distance_mm: 100, timeout_sec: 20}}
    - {action: GO_HOME, params: {timeout_sec: 40}}
  success: [{placed: {object: $target, "on": $destination}}]
pick-place-library:
  description: pick an object only the library family makes a target of (the tea box added through data alone, the tagged clutter) and place it in the container
  instruction: "pick up the {target} and place it on the {destination}"
  scene: family_library
  targets: [tea_box, cube, can, block]
  destination: container
  measures: [scan, pick_place]
  scripted: *pick_place
  success: [{placed: {object: $target, "on": $destination}}]
occluded:
  description: >-
    the paper's adaptive case, the target's tag hidden from the top-down sweep; by default the family that
    draws the shelf and the screwdriver as one group at a random pose (--scene occluded_screwdriver: the
    paper's one fixed layout)
  instruction: "pick up the {target} and place it on the {destination}"
  scene: family_occluded
  targets: [screwdriver]
  destination: container
  measures: [scan, pick_place]
  scripted: *pick_place
  success: [{placed: {object: $target, "on": $destination}}]
pick-place-multi:
  description: two objects into one container; success = both placed (each PLACE_ON's own condition)
  instruction: "put the {target} and the {target2} on the {destination}"
  scene: family_tray_anywhere
  targets: object
  target2: object                     # a second target, drawn per trial, never the first
  destination: container
  measures: [scan, pick_place]
  scripted:                           # timeouts trimmed so both fit defaults.plan_timeout_s
    - {action: OPEN_GRIPPER, params: {timeout_sec: 8}}
    - {action: APPROACH_OBJECT, params: {target: $target, timeout_sec: 25}}
    - {action: DESCEND_TO_GRASP, params: {target: $target, timeout_sec: 15}}
    - {action: CLOSE_GRIPPER, params: {expect_object: "yes", timeout_sec: 8}}
    - {action: RETREAT_Z, params: {distance_mm: 120, speed_mm_s: 80, timeout_sec: 15}}
    - {action: PLACE_ON, params: {target: $destination, speed_mm_s: 80, timeout_sec: 35}}
    - {action: OPEN_GRIPPER, params: {timeout_sec: 8}}
    - {action: RETREAT_Z, params: {distance_mm: 100, timeout_sec: 15}}
    - {action: APPROACH_OBJECT, params: {target: $target2, timeout_sec: 25}}
    - {action: DESCEND_TO_GRASP, params: {target: $target2, timeout_sec: 15}}
    - {action: CLOSE_GRIPPER, params: {expect_object: "yes", timeout_sec: 8}}
    - {action: RETREAT_Z, params: {distance_mm: 120, speed_mm_s: 80, timeout_sec: 15}}
    - {action: PLACE_ON, params: {target: $destination, speed_mm_s: 80, timeout_sec: 35}}
    - {action: OPEN_GRIPPER, params: {timeout_sec: 8}}
    - {action: RETREAT_Z, params: {distance_mm: 100, timeout_sec: 15}}
    - {action: GO_HOME, params: {timeout_sec: 40}}
  success: [{placed: {object: $target, "on": $destination}}, {placed: {object: $target2, "on": $destination}}]
everything:
  description: >-
    every graspable object onto the container, found by a survey before planning; success = what the plan
    places is placed (objects left, with the reason, are in the plan's reasoning and the row's record)
  instruction: "put everything on the {destination}"
  scene: default
  everything: true
  destination: container
  measures: [scan, pick_place]
  scripted: null                      # the baseline has no survey and no "everything"
