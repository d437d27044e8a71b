"""EMERGENCY_RETREAT (a compiler kind, not a plan action): stop, and rise to the safe height with a capped move.

The gripper is opened only on a gripper anomaly; an arm fault is cleared first (or the retreat fails,
saying so). A slip during the retreat must not abort it, so the grasp is no longer watched.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from arrc_bt.actions.registry import ActionDef
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import EMERGENCY_RETREAT, ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def emergency_retreat(ex: CellExecutor, step: Step | None) -> Script:
    """Hold one tick, clear an arm fault, then plan the retreat the violation calls for and run it."""
    from arrc_bt.motion import HoldTrajectory, MotionError
    from arrc_bt.safety import emergency_response, plan_retreat

    ex.hold()
    violation = ex.context.violation
    yield                                            # one tick at rest before moving again
    fault = ex.cell.arm.fault()
    if fault:
        ex.cell.arm.clear_fault()
        ex.context.events.emit("arm_fault_cleared", fault=fault, cleared=ex.cell.arm.fault() is None)
        if ex.cell.arm.fault():
            raise ActionFailed(f"cannot retreat: the arm fault does not clear: {fault}", FailureKind.FAILED)
        yield
    try:
        if violation is not None:
            response = emergency_response(violation, ex.q(), ex.config, ex.offset, ex.mode)
            if response.open_gripper:
                ex.cell.gripper.emergency_open()
            traj = response.trajectory
        else:
            traj = plan_retreat(ex.q(), ex.config, ex.offset, mode=ex.mode)
    except MotionError as err:
        raise ActionFailed(f"cannot retreat: {err}", FailureKind.FAILED) from None
    if isinstance(traj, HoldTrajectory):
        return
    ex.grasp_monitor = None
    yield from ex.move(lambda q: traj, "emergency retreat to safe height")


ACTION = ActionDef(EMERGENCY_RETREAT, "Stop and rise to the safe height (compiler kind: the plan's last resort).",
                   {}, emergency_retreat, in_plan=False)
