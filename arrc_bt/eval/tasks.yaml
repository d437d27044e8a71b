# The evaluation's task set (arrc eval --task NAME): what one trial asks and what it measures.
#
#   instruction: what the planner is asked; {target} and {destination} are filled per trial from the scene
#   scene:       the default scene (or family) when --scene is not given
#   targets:     which objects of the trial's layout may be the target: a role of config/objects.yaml
#                (object, clutter, ...) or a list of labels; one is drawn per trial from the trial seed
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
occluded:
  description: the paper's adaptive case, the target's tag hidden from the top-down sweep
  instruction: "pick up the {target} and place it on the {destination}"
  scene: occluded_screwdriver
  targets: [screwdriver]
  destination: container
  measures: [scan, pick_place]
  scripted: *pick_place
  success: [{placed: {object: $target, "on": $destination}}]
