"""MOVE_TO_POSE: a straight line to an absolute TCP pose in the robot base frame."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import SPEED
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.config import Config
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def move_to_pose(ex: CellExecutor, step: Step) -> Script:
    """One safety-gated straight line: the gate refuses a pose outside the workspace or out of reach."""
    goal = kin.pose(step.params["xyz_mm"], step.params["rpy_deg"])
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), "move to pose")


def _absolute_target(step: Step, cfg: Config) -> list[str]:
    """Always flagged: the planner chose the target itself (and its distance to a near workspace boundary)."""
    margin = cfg.limits.workspace_mm.margin(step.params["xyz_mm"])
    near = cfg.robot.review.workspace_margin_mm
    return ["absolute target chosen by the planner" + (f", {margin:.0f} mm from the workspace boundary"
                                                        if margin < near else "")]


def _tcp_at(step: Step, held: str | None) -> dict[str, Any]:
    """The measured TCP at xyz_mm (tcp_at)."""
    return {"tcp_at": {"xyz_mm": [float(v) for v in step.params["xyz_mm"]]}}


ACTION = ActionDef(
    "MOVE_TO_POSE", "Move the TCP in a straight line to an absolute pose in the base frame.",
    common(xyz_mm=Param("xyz", "TCP position in the robot base frame", "mm",
                        ("limits.workspace_mm.x", "limits.workspace_mm.y", "limits.workspace_mm.z"), required=True),
           rpy_deg=Param("rpy", "TCP roll, pitch, yaw; default pointing straight down", "deg",
                         ("plan_bounds.rpy_deg",) * 3, default=(180.0, 0.0, 0.0)),
           speed_mm_s=SPEED),
    move_to_pose, risk=_absolute_target, success=_tcp_at)
