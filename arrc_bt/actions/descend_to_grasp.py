"""DESCEND_TO_GRASP: straight down from the hover pose to the grasp pose confirmed by the approach."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from arrc_bt.actions._params import SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def descend_to_grasp(ex: CellExecutor, step: Step) -> Script:
    """Open the jaws as wide as the object's shape needs for the fingers to pass outside it (refuse when the
    stroke cannot), descend, and mark the target as being grasped."""
    label = step.target
    ex.spec(label)
    goal = ex.state.target(label).grasp
    if goal is None:
        goal = ex.grasp_pose(label, ex.require(label))
    goal = goal.copy()
    goal[2, 3] += step.params["offset_mm"]
    yield from open_for(ex, label, goal)
    ex.state.grasping = label                       # what the next CLOSE_GRIPPER will be holding
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"descend to grasp {label}")


def open_for(ex: CellExecutor, label: str, goal: np.ndarray) -> Script:
    """Widen the jaws to the opening the grasp at ``goal`` needs (:func:`arrc_bt.grasping.check`), if narrower."""
    from arrc_bt import grasping
    from arrc_bt.safety import Refusal, check_gripper_command

    T_obj = ex.state.target(label).pose
    if T_obj is None:
        T_obj = ex.object_pose(label, ex.require(label))
    grasp = grasping.check(ex.spec(label), np.linalg.inv(T_obj) @ goal, ex.config)
    width = ex.cell.gripper.state().width_mm
    if not grasp.feasible:
        raise ActionFailed(f"cannot grasp '{label}' here: {grasp.why}", FailureKind.REFUSED)
    need = grasp.opening_mm
    if width >= need - ex.settings.arrival_tolerance_mm:
        return
    open_to = min(ex.config.gripper.stroke_mm[1], need + ex.settings.jaw_margin_mm)
    speed, force = ex.config.robot.defaults.grip_speed_sdk, ex.config.robot.defaults.grip_force_sdk
    try:
        check_gripper_command(open_to, speed, force, ex.config, ex.mode)
    except Refusal as err:
        raise ActionFailed(f"cannot open for '{label}': {err}", FailureKind.REFUSED) from None
    ex.context.events.emit("widen", target=label, from_mm=round(width, 1), to_mm=round(open_to, 1),
                           object_width_mm=grasp.width_mm)
    ex.cell.gripper.command(open_to, speed, force)
    yield
    while ex.cell.gripper.state().moving:
        yield
    if ex.cell.gripper.state().width_mm < need - ex.settings.jaw_margin_mm:
        raise ActionFailed(f"jaws open {ex.cell.gripper.state().width_mm:.0f} mm, '{label}' needs {need:.0f} mm to "
                           "pass outside it", FailureKind.FAILED)


def _grasps_target(step: Step, held: str | None) -> str | None:
    """The target, once the CLOSE_GRIPPER that follows holds it."""
    return step.target


ACTION = ActionDef(
    "DESCEND_TO_GRASP", "Descend from the hover pose to the object's grasp pose.",
    common(target=target("object to grasp"),
           offset_mm=Param("number", "grasp height offset from the object's affordance", "mm",
                           "plan_bounds.grasp_offset_mm", default=0.0),
           speed_mm_s=SPEED),
    descend_to_grasp, holds=_grasps_target)
