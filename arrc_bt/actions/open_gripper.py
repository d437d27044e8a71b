"""OPEN_GRIPPER: open the jaws (releasing whatever is held, only where it would rest on something)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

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
    bounded the plan's values, this refuses anything else before the jaws move. While something is held,
    the release gate (:func:`check_release`) refuses an opening that would let it fall.
    """
    from arrc_bt.safety import Refusal, check_gripper_command

    width, speed, force = step.params["width_mm"], step.params["speed_sdk"], ex.config.robot.defaults.grip_force_sdk
    try:
        check_gripper_command(width, speed, force, ex.config, ex.mode)
        if ex.state.held is not None:
            check_release(ex)
    except Refusal as err:
        raise ActionFailed(f"refused: {err}", FailureKind.REFUSED) from None
    ex.cell.gripper.command(width, speed, force)
    ex.state.release()
    ex.grasp_monitor = None
    yield
    while ex.cell.gripper.state().moving:
        yield


def check_release(ex: CellExecutor) -> None:
    """The release gate: the held object, let go where the TCP is, must come to rest on the table, a container
    or a surface the world model knows, from no higher than a placement may release
    (:func:`arrc_bt.safety.gate_release`); a :class:`~arrc_bt.safety.Refusal` says where it would fall."""
    from arrc_bt.actions.registry import resolve
    from arrc_bt.safety import gate_release
    from arrc_bt.safety.bounds import allowance
    from arrc_bt.safety.support import object_support, table_support

    held = ex.state.held
    assert held is not None
    T_tcp = ex.tcp()
    spec = ex.spec(held.label)
    try:
        T_obj = T_tcp @ (held.in_tcp if held.in_tcp is not None else np.linalg.inv(spec.grasp_in_object()))
    except ValueError:                      # no grasp hint to say how it hangs: its frame at the TCP
        T_obj = T_tcp
    com = (T_obj @ np.append(spec.center_of_mass_mm(), 1.0))[:3]
    supports = [table_support(ex.objects.table)]
    for label in ex.world.labels():
        est = ex.world.estimate(label, ex.now())
        if label != held.label and label in ex.objects and est is not None:
            supports.append(object_support(label, ex.spec(label), ex.object_pose(label, est)))
    gate_release(held.label, com, float(T_tcp[2, 3]) - held.below_mm, supports, ex.config,
                 max_drop_mm=float(resolve(ex.config, "plan_bounds.place_clearance_mm")[1]),
                 floor_z_mm=float(ex.objects.table.floor_z_mm), tcp_xyz_mm=T_tcp[:3, 3],
                 reach_mm=ex.settings.held_floor_slack_mm + allowance(ex.config, realised=True))


def _releases(step: Step, held: str | None) -> str | None:
    """Nothing is held afterwards."""
    return None


ACTION = ActionDef("OPEN_GRIPPER", "Open the jaws; while holding, only where the object would rest on the table, a "
                   "container or a surface (released from at most the highest placement clearance).",
                   common(width_mm=WIDTH, speed_sdk=GRIP_SPEED), open_gripper, moves_arm=False, holds=_releases)
