"""CLOSE_GRIPPER: close the jaws with a capped force and check, by the grasp monitor, that something is held."""

from __future__ import annotations

from collections.abc import Generator
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions._params import GRIP_FORCE, GRIP_SPEED
from arrc_bt.actions.descend_to_grasp import open_for
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script
from arrc_bt.state import Held

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def close_gripper(ex: CellExecutor, step: Step) -> Script:
    """Close, wait for the monitor's verdict, and record what is now held and how it hangs in the hand.

    A close that holds nothing, stalls, or holds at a width far from the object's (``doubt_width_mm``: the
    pads caught an edge, or a neighbour) is retried before the step fails: the jaws open, the arm rises to
    look again, and the object is grasped another way (another yaw or offset, :func:`arrc_bt.grasping.alternatives`),
    up to ``regrasp_attempts`` times (``config/manipulation.yaml``). Only then does the planner hear of it.
    """
    from arrc_bt.manipulation import manipulation

    label = ex.state.grasping
    attempts = manipulation(ex.config).grasping.regrasp_attempts if label else 0
    for attempt in range(attempts + 1):
        verdict = yield from _close(ex, step)
        if verdict is None:
            return
        if attempt == attempts or step.params["expect_object"] != "yes":
            break
        ex.context.events.emit("regrasp", target=label, reason=verdict, attempt=attempt + 1)
        yield from _regrasp(ex, label)
    if step.params["expect_object"] == "yes" or verdict.startswith("gripper"):
        raise ActionFailed(verdict + (f" ('{label}')" if label else ""))


def _close(ex: CellExecutor, step: Step) -> Generator[None, None, str | None]:
    """One close: None when it holds (or holds nothing and nothing was expected), else why it failed."""
    from arrc_bt.safety import GraspOutcome, Refusal, check_gripper_command

    closed = ex.config.gripper.stroke_mm[0]
    speed, force = step.params["speed_sdk"], step.params["force_sdk"]
    try:
        check_gripper_command(closed, speed, force, ex.config, ex.mode)
    except Refusal as err:
        raise ActionFailed(str(err), FailureKind.REFUSED) from None
    ex.cell.gripper.command(closed, speed, force)
    monitor = ex.new_grasp_monitor()
    monitor.start(ex.now())
    while (outcome := monitor.update(ex.now(), ex.cell.gripper.state())) == GraspOutcome.PENDING:
        yield
    state = ex.cell.gripper.state()
    if outcome in GraspOutcome.EMERGENCY:
        ex.cell.gripper.emergency_open()
        return f"gripper {outcome}: opened (width {state.width_mm:.1f} mm, load {state.load:.1f})"
    label = ex.state.grasping
    if outcome == GraspOutcome.HOLDING:
        doubt = _doubt(ex, label, state.width_mm) if step.params["expect_object"] == "yes" else None
        if doubt:
            return doubt
        if label:
            _hold(ex, label)
        ex.grasp_monitor = monitor
        ex.context.events.emit("grasp", target=label, width_mm=round(state.width_mm, 1), load=round(state.load, 1))
        return None
    if step.params["expect_object"] == "yes":
        return f"grasp failed: nothing held (jaws at {state.width_mm:.1f} mm, load {state.load:.1f})"
    return None


def _doubt(ex: CellExecutor, label: str | None, width_mm: float) -> str | None:
    """Why a hold is doubtful (the jaws far from the object's width at this grasp), or None."""
    from arrc_bt import grasping
    from arrc_bt.manipulation import manipulation

    if not label or label not in ex.objects or ex.held == label:      # already in the hand: it moved with it
        return None
    T_obj, goal = ex.state.target(label).pose, ex.state.target(label).grasp
    if T_obj is None or goal is None:
        return None
    expected = grasping.check(ex.spec(label), np.linalg.inv(T_obj) @ ex.tcp(), ex.config).width_mm
    tolerance = manipulation(ex.config).grasping.doubt_width_mm
    if abs(width_mm - expected) <= tolerance:
        return None
    return (f"doubtful grasp: jaws at {width_mm:.1f} mm, '{label}' is {expected:.1f} mm wide there "
            f"(more than {tolerance:g} mm apart)")


def _regrasp(ex: CellExecutor, label: str) -> Script:
    """Open, rise to look again, and descend on another grasp of ``label`` from its fresh estimate.

    A close that met nothing often means the object is not where the last look put it (nudged by a finger,
    mis-estimated): the world model holds a moved object as disputed until consistent looks confirm it, so the
    look from above repeats as the approach's does (``dispute_looks``)."""
    from arrc_bt import grasping
    from arrc_bt.actions.approach_object import _look
    from arrc_bt.manipulation import manipulation

    s = manipulation(ex.config).grasping
    d = ex.config.robot.defaults
    ex.state.release()
    ex.grasp_monitor = None
    ex.cell.gripper.command(ex.config.gripper.stroke_mm[1], d.grip_speed_sdk, d.grip_force_sdk)
    yield
    while ex.cell.gripper.state().moving:
        yield
    up = ex.tcp()
    up[2, 3] = min(up[2, 3] + d.hover_mm, ex.ceiling_z_mm)
    yield from ex.move(ex.gated_line(up, d.speed_mm_s), f"rise to look at {label} again")
    ex.begin_scan()                             # the close may have pushed it: this look replaces the old map
    yield from _look(ex, label)                 # a moved object stays disputed until enough looks agree
    est = ex.require(label)
    goal = _regrasp_pose(ex, label, est, ex.grasp_in_object(label))
    target = ex.state.target(label)
    target.grasp, target.pose = goal, ex.object_pose(label, est)
    hover = max(d.hover_mm, float(ex.tcp()[2, 3] - goal[2, 3]) / max(0.3, -float(goal[2, 2])))
    yield from ex.travel_above(grasping.backed_off(goal, hover), d.speed_mm_s, f"hover above {label} for a regrasp")
    yield from open_for(ex, label, goal, narrow=True)
    yield from ex.move(ex.gated_line(goal, s.regrasp_speed_mm_s), f"descend to regrasp {label}")


def _regrasp_pose(ex: CellExecutor, label: str, est: Any, tried: np.ndarray) -> np.ndarray:
    """The grasp (base frame) the regrasp descends onto: the first of the object's other grasps
    (:func:`arrc_bt.grasping.alternatives`: turned, shifted, then pitched) whose hover and descent, jaws at its
    pre-grasp opening, clear what is known around it (a regrasp beside an overhang takes another), kept as the
    object's grasp (``ex.grasp_choice``); a refusal before anything moves, naming what blocks each, when none
    does."""
    import functools

    from arrc_bt import grasping
    from arrc_bt.actions.descend_to_grasp import grasp_blocker, pitch_worth_it
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.collision import ToolModel

    T_obj = ex.object_pose(label, est)
    hover = float(ex.config.robot.defaults.hover_mm)
    tool_at = functools.lru_cache(maxsize=8)(functools.partial(ToolModel.build, ex.config))
    limit = manipulation(ex.config).recovery.descent_alternatives
    others = grasping.alternatives(ex.spec(label), ex.config, tried, pitched=pitch_worth_it(ex, label, T_obj))
    if not others:
        return ex.grasp_pose(label, est)
    blocked: list[tuple[np.ndarray, str]] = []
    per_pitch: dict[float, int] = {}
    for g in others:
        per_pitch[g.pitch_deg] = per_pitch.get(g.pitch_deg, 0) + 1
        if per_pitch[g.pitch_deg] > limit:                # at most so many of each tilt
            continue
        ex.grasp_choice[label] = g.in_object
        goal = ex.grasp_pose(label, est)                 # of its two yaws, the one whose descent clears
        why = grasp_blocker(ex, label, goal, T_obj, hover, tool_at)
        if why is None:
            return goal
        blocked.append((goal, why))
    ex.grasp_choice[label] = others[0].in_object
    raise ActionFailed(f"regrasp of '{label}' refused before moving: none of its other grasps (turned, along it, "
                       f"pitched) clears: {grasping.summarise(blocked, T_obj)}", FailureKind.REFUSED)


def _hold(ex: CellExecutor, label: str) -> None:
    """It rested on the table when grasped: its lowest point hangs this far below the TCP (less a little
    slack, so the pose it was picked from passes the floor check it defines)."""
    below = max(0.0, ex.tcp()[2, 3] - ex.floor_z_mm - ex.settings.held_floor_slack_mm)
    seen_at = ex.state.target(label).pose
    in_tcp = np.linalg.inv(ex.tcp()) @ seen_at if seen_at is not None else None   # which of the two yaws
    ex.state.held = Held(label=label, below_mm=below, in_tcp=in_tcp)
    ex.placed.pop(label, None)      # picked up again: no longer where it was set down
    ex.world.forget(label)          # it moves with the gripper now


def _holding(step: Step, held: str | None) -> dict[str, Any] | None:
    """The grasped object held off the table (holding), when the step expects an object."""
    if held and step.params.get("expect_object") == "yes":
        return {"holding": {"object": held}}
    return None


ACTION = ActionDef(
    "CLOSE_GRIPPER", "Close the jaws with a capped force and check that something is held.",
    common(force_sdk=GRIP_FORCE, speed_sdk=GRIP_SPEED,
           expect_object=Param("enum", "whether the grasp check requires a held object", "-", choices=("yes", "no"),
                               default="yes")),
    close_gripper, moves_arm=False, success=_holding)
