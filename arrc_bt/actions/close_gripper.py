"""CLOSE_GRIPPER: close the jaws with a capped force and check, by the grasp monitor, that something is held."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions._params import GRIP_FORCE, GRIP_SPEED
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script
from arrc_bt.state import Held

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def close_gripper(ex: CellExecutor, step: Step) -> Script:
    """Close, wait for the monitor's verdict, and record what is now held and how it hangs in the hand."""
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
        raise ActionFailed(f"gripper {outcome}: opened (width {state.width_mm:.1f} mm, load {state.load:.1f})")
    label = ex.state.grasping
    if outcome == GraspOutcome.HOLDING:
        if label:
            _hold(ex, label)
        ex.grasp_monitor = monitor
        ex.context.events.emit("grasp", target=label, width_mm=round(state.width_mm, 1), load=round(state.load, 1))
        return
    if step.params["expect_object"] == "yes":
        raise ActionFailed(f"grasp failed: nothing held (jaws at {state.width_mm:.1f} mm, load {state.load:.1f})")


def _hold(ex: CellExecutor, label: str) -> None:
    """It rested on the table when grasped: its lowest point hangs this far below the TCP (less a little
    slack, so the pose it was picked from passes the floor check it defines)."""
    below = max(0.0, ex.tcp()[2, 3] - ex.floor_z_mm - ex.settings.held_floor_slack_mm)
    seen_at = ex.state.target(label).pose
    in_tcp = np.linalg.inv(ex.tcp()) @ seen_at if seen_at is not None else None   # which of the two yaws
    ex.state.held = Held(label=label, below_mm=below, in_tcp=in_tcp)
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
