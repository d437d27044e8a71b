"""DESCEND_TO_GRASP: straight down from the hover pose to the grasp pose confirmed by the approach."""

from __future__ import annotations

from typing import TYPE_CHECKING

from arrc_bt.actions._params import SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def descend_to_grasp(ex: CellExecutor, step: Step) -> Script:
    """Refuse with jaws too narrow for the object; otherwise descend, and mark the target as being grasped."""
    label = step.target
    spec = ex.spec(label)
    width = ex.cell.gripper.state().width_mm
    if spec.grasp is not None and width < spec.grasp.width_mm + ex.settings.jaw_margin_mm:
        raise ActionFailed(f"jaws open {width:.0f} mm, too narrow for '{label}' ({spec.grasp.width_mm:g} mm): "
                           "open the gripper first", FailureKind.REFUSED)
    goal = ex.state.target(label).grasp
    if goal is None:
        goal = ex.grasp_pose(label, ex.require(label))
    goal = goal.copy()
    goal[2, 3] += step.params["offset_mm"]
    ex.state.grasping = label                       # what the next CLOSE_GRIPPER will be holding
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"descend to grasp {label}")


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
