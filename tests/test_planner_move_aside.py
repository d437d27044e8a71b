"""The offline planner's answer to a collision refusal: a tagged, graspable bystander named by the swept-volume
check is moved onto the table out of the way and the blocked part of the plan is tried again; anything else
the refusal names (a target, the destination, an untagged obstacle) is still no recovery, saying why."""

from __future__ import annotations

import dataclasses

import pytest

from arrc_bt.config import load_config
from arrc_bt.failures import FailureKind
from arrc_bt.planners.base import PlannerError, PlanRequest, ReplanContext
from arrc_bt.planners.offline import OfflinePlanner

CFG = load_config()


def _row(label, x, y, z, **kw):
    return {"label": label, "position_mm": [x, y, z], "yaw_deg": 0.0, "confidence": 1.0, "age_s": 0.5,
            "stale": False, "reachable": True, **kw}


WORLD = (_row("screwdriver", 420.0, 180.0, 80.0), _row("tray", 520.0, -60.0, 46.0), _row("can", 610.0, 20.0, 156.0),
         _row("bottle", 300.0, -220.0, 252.0))
#: The swept-volume check's words (arrc_bt.safety.collision.Contact.text), as a refused lowering reports them.
INTO_CAN = ("lower screwdriver onto tray refused: the move to (514, -67, 85) mm would put the held screwdriver "
            "31 mm into the can at (609, 22, 97) mm (at 63 % of the move, TCP at (510, -55, 121) mm)")


def _plan(instruction="put the screwdriver on the tray", cfg=CFG):
    planner = OfflinePlanner()
    req = PlanRequest(instruction=instruction, config=cfg, world=WORLD)
    return planner, req, planner.plan(req)


def _refused(plan, action, reason, target=None):
    idx = next(s.index for s in plan.steps if s.action == action and (target is None or s.target == target))
    return ReplanContext(reason, idx, action, plan.steps[idx].target, world=WORLD, plan=plan,
                         kind=FailureKind.REFUSED)


def _calls(plan):
    return [(s.action, s.params.get("target"), s.params.get("away_from")) for s in plan.steps]


def test_a_refused_lowering_puts_the_held_object_down_moves_the_can_aside_and_places_again():
    planner, req, plan = _plan()
    new = planner.replan(req, _refused(plan, "PLACE_ON", INTO_CAN))
    calls = _calls(new)
    assert calls[0] == ("PLACE_ON", "table", "tray")            # the screwdriver down first, clear of the tray
    grasped = [t for a, t, _ in calls if a == "DESCEND_TO_GRASP"]
    assert grasped == ["can", "screwdriver"]                                # the can, then the screwdriver again
    can_down = calls.index(("PLACE_ON", "table", "tray"), 1)
    assert calls.index(("DESCEND_TO_GRASP", "can", None)) < can_down < calls.index(("PLACE_ON", "tray", None))
    assert ("SCAN_AREA", "screwdriver", None) in calls[can_down:]           # looked for where it was put down
    assert calls.index(("SCAN_AREA", "can", None)) < calls.index(("APPROACH_OBJECT", "can", None))  # fresh look
    assert calls[-1][0] == "GO_HOME"
    # the task has not changed: the failed plan's own conditions, none about the can or the put-downs
    assert {"placed": {"object": "screwdriver", "on": "tray"}} in new.success
    assert "can" not in str(new.success) and "table" not in str(new.success)
    assert "move the can aside" in new.reasoning and "offline.move_aside" in new.reasoning
    # the releases open just wide enough for what each one lets go of
    releases = [new.steps[s.index + 1] for s in new.steps if s.action == "PLACE_ON"]
    widths = [s.params["width_mm"] for s in releases]
    assert all(s.action == "OPEN_GRIPPER" for s in releases)
    assert widths[0] == widths[2] < widths[1] < CFG.gripper.stroke_mm[1]    # screwdriver, can, screwdriver


def test_a_refused_descent_moves_the_bystander_then_approaches_the_target_again():
    planner, req, plan = _plan()
    reason = ("descend onto screwdriver refused: the move to (420, 180, 60) mm would put the left finger 4 mm into "
              "the can at (430, 215, 90) mm (at 80 % of the move, TCP at (420, 180, 70) mm)")
    new = planner.replan(req, _refused(plan, "DESCEND_TO_GRASP", reason))
    calls = _calls(new)
    assert calls[0][0] == "OPEN_GRIPPER" and calls[1] == ("APPROACH_OBJECT", "can", None)  # nothing held: no put-down
    assert ("PLACE_ON", "table", "screwdriver") in calls
    after = calls[calls.index(("PLACE_ON", "table", "screwdriver")):]
    assert ("APPROACH_OBJECT", "screwdriver", None) in after and ("PLACE_ON", "tray", None) in after
    # a fresh search before the approach: the height map still shows the can where it stood
    assert after.index(("SCAN_AREA", "screwdriver", None)) < after.index(("APPROACH_OBJECT", "screwdriver", None))


def test_what_the_plan_is_about_or_cannot_be_grasped_is_not_moved_and_the_message_says_why():
    planner, req, plan = _plan("put the screwdriver and the bottle on the tray")
    for obstacle, why in [("bottle", "the plan itself moves it"), ("tray", "it is the destination"),
                          ("shelf", "not movable"), ("cube", "has not seen its tag")]:
        reason = INTO_CAN.replace("the can at", f"the {obstacle} at")
        with pytest.raises(PlannerError, match=rf"the {obstacle} is in the way.*{why}"):
            planner.replan(req, _refused(plan, "PLACE_ON", reason, "tray"))
    with pytest.raises(PlannerError, match="no recovery for this failure"):       # no object named
        planner.replan(req, _refused(plan, "PLACE_ON", "lower screwdriver onto tray refused: the move to (514, -67, "
                                     "85) mm would put the held screwdriver 5 mm into something seen in depth at "
                                     "(600, 0, 90) mm", "tray"))


def test_the_switch_and_the_count_bound_it():
    off = dataclasses.replace(CFG.planning.offline, move_aside=False)
    cfg = dataclasses.replace(CFG, planning=dataclasses.replace(CFG.planning, offline=off))
    planner, req, plan = _plan(cfg=cfg)
    with pytest.raises(PlannerError, match=r"moving it aside is off \(config/planning.yaml offline.move_aside\)"):
        planner.replan(req, _refused(plan, "PLACE_ON", INTO_CAN))
    planner, req, plan = _plan()
    once = planner.replan(req, _refused(plan, "PLACE_ON", INTO_CAN))
    again = dataclasses.replace(_refused(once, "PLACE_ON", INTO_CAN, "tray"), attempt=2)
    with pytest.raises(PlannerError, match=r"the can is in the way.*moved aside already"):
        planner.replan(req, again)


def test_a_move_aside_does_not_use_up_the_next_recoverys_allowance():
    """After the can was moved aside (replan 1), the screwdriver's approach finds it stale (replan 2): that is
    the first search for it, not a second, so it is searched for instead of given up on."""
    planner, req, plan = _plan()
    moved = planner.replan(req, _refused(plan, "PLACE_ON", INTO_CAN))
    approach = next(s.index for s in moved.steps if s.action == "APPROACH_OBJECT" and s.target == "screwdriver")
    stale = ReplanContext("'screwdriver' is stale: last seen 20.0 s ago (max 10 s)", approach, "APPROACH_OBJECT",
                          "screwdriver", world=WORLD, plan=moved, kind=FailureKind.NOT_FOUND, attempt=2)
    again = planner.replan(req, stale)
    assert (again.steps[0].action, again.steps[0].target) == ("SCAN_AREA", "screwdriver")


def test_of_several_obstacles_named_the_first_that_can_be_moved_is_moved():
    """The descent's other grasps name more obstacles ("… would meet the block"): the bottle, a target of this
    plan, stays; the block beside it is moved."""
    planner, req, plan = _plan("put the screwdriver and the bottle on the tray")
    world = (*WORLD, _row("block", 470.0, 210.0, 180.0))
    reason = ("descend to grasp screwdriver refused: the move to (420, 180, 60) mm would put the gripper body 4 mm "
              "into the bottle at (430, 215, 90) mm (at 80 % of the move, TCP at (420, 180, 70) mm); the 3 grasps "
              "tried instead do not clear either: the left finger would meet the block")
    ctx = dataclasses.replace(_refused(plan, "DESCEND_TO_GRASP", reason, "screwdriver"), world=world)
    new = planner.replan(req, ctx)
    assert next(s.target for s in new.steps if s.action == "DESCEND_TO_GRASP") == "block"
    assert "move the block aside" in new.reasoning
