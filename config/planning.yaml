# Planning: how much knowledge a planner is given, and the offline planner's working values.
# Limits stay in robot.yaml: every value here that ends up in a plan is checked against its plan_bounds.
retrieval:
  k: 8                                # entries per instruction: the template, the objects' affordances, safety
  templates: 3                        # task templates retrieved on top of the k, so one is always offered
  recovery_k: 8                       # entries retrieved for a runtime failure (offline recovery look-up)

offline:
  # The RAG-off skeletons: the plain action sequence per task, with the config's defaults.
  generic:
    pick_and_place: [OPEN_GRIPPER, SCAN_AREA, APPROACH_OBJECT, DESCEND_TO_GRASP, CLOSE_GRIPPER, RETREAT_Z,
                     PLACE_ON, OPEN_GRIPPER, RETREAT_Z, GO_HOME]
    pick: [OPEN_GRIPPER, SCAN_AREA, APPROACH_OBJECT, DESCEND_TO_GRASP, CLOSE_GRIPPER, RETREAT_Z]
    place_on: [SCAN_AREA, PLACE_ON, OPEN_GRIPPER, RETREAT_Z, GO_HOME]
    scan: [SCAN_AREA, GO_HOME]
    # optional skeletons for the other tasks an instruction's words may name (the lexicon's intents)
    approach: [SCAN_AREA, APPROACH_OBJECT, RETREAT_Z, GO_HOME]
    handover: [OPEN_GRIPPER, SCAN_AREA, APPROACH_OBJECT, DESCEND_TO_GRASP, CLOSE_GRIPPER, RETREAT_Z, GO_HOME]
    go_home: [RETREAT_Z, GO_HOME]
    release: [OPEN_GRIPPER, RETREAT_Z, GO_HOME]
  # Gripper steps of the skeletons get short timeouts, so that ten steps at the default step timeout still
  # fit defaults.plan_timeout_s (within plan_bounds.timeout_sec).
  generic_gripper_timeout_s: 10.0
  # Regrasp after a slip: open, back off (within plan_bounds.retreat_mm), re-scan, grasp again.
  slip_release_timeout_s: 10.0
  slip_retreat_mm: 60.0
  # A timeout with no recovery entry lengthens the remaining steps' timeouts by this factor (capped).
  timeout_factor: 1.5
  # A plan whose step timeouts add up past defaults.plan_timeout_s (several objects) first gets honest timeouts on
  # its motion steps: the longest path the step can travel in the workspace over its speed, x factor, + margin.
  honest_timeout_factor: 1.5
  honest_timeout_margin_s: 5.0
  home_joint_travel_deg: 360.0        # the most a joint turns on the way home
  # A move refused by the swept-volume check because a tagged, graspable bystander (not a target, not the
  # destination) is in the way: replan to put it on the table clear of the blocked move, then try again.
  move_aside: true
  move_aside_max: 2                   # at most this many objects moved aside per run (0: never)
  # Several objects in one plan: home between them (each pick starts from the pose the scans are laid out from,
  # the wrist unwound), not only at the end.
  home_between_objects: true

# The model planners' clients. timeout_s is the deadline of one plan (or replan) call, its re-prompts and retries
# included (--timeout overrides it).
anthropic:
  timeout_s: 60.0
  max_retries: 2                      # our retries of 429 / 5xx / 529, within the deadline
  max_tokens: 4096
openai:                               # any OpenAI-compatible endpoint (a local model is slower: longer timeout)
  timeout_s: 120.0
  max_retries: 1
  max_tokens: 4096
  temperature: 0.0                    # repeatable plans
