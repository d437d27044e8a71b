"""OPEN_GRIPPER: open the jaws (releasing whatever is held)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from arrc_bt.actions._params import GRIP_SPEED, WIDTH
from arrc_bt.actions.registry import ActionDef, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def open_gripper(ex: CellExecutor, step: Step) -> Script:
    """Command the opening (at the default grip force), forget the grasp, wait until the jaws stop.

    The command passes the same gripper check as a closing (stroke, speed and force caps): the validator
    bounded the plan's values, this refuses anything else before the jaws move.
    """
    from arrc_bt.safety import Refusal, check_gripper_command

    width, speed, force = step.params["width_mm"], step.params["speed_sdk"], ex.config.robot.defaults.grip_force_sdk
    try:
        check_gripper_command(width, speed, force, ex.config, ex.mode)
    except Refusal as err:
        raise ActionFailed(str(err), FailureKind.REFUSED) from None
    ex.cell.gripper.command(width, speed, force)
    ex.state.release()
    ex.grasp_monitor = None
    yield
    while ex.cell.gripper.state().moving:
        yield


def _releases(step: Step, held: str | None) -> str | None:
    """Nothing is held afterwards."""
    return None


ACTION = ActionDef("OPEN_GRIPPER", "Open the jaws.", common(width_mm=WIDTH, speed_sdk=GRIP_SPEED), open_gripper,
                   moves_arm=False, holds=_releases)
