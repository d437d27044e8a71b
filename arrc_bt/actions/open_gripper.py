"""OPEN_GRIPPER: open the jaws (releasing whatever is held, only where it would rest on something).

A release opens to the plan's ``width_mm`` (the offline planner writes just wide enough: the held width plus
``placement.release_margin_mm`` a side; left out, the full stroke), never narrower than just wide enough.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from arrc_bt.actions._params import GRIP_SPEED
from arrc_bt.actions.registry import ActionDef, Param, common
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

    speed, force = step.params["speed_sdk"], ex.config.robot.defaults.grip_force_sdk
    given = step.params.get("width_mm")
    width = release_width(ex, given) if ex.state.held is not None else \
        float(given if given is not None else ex.config.gripper.max_width_mm)
    if ex.state.held is not None and given is not None and width > given:
        ex.context.events.emit("release_widened", held=ex.state.held.label, planned_mm=round(float(given), 1),
                               width_mm=round(width, 1))
    try:
        check_gripper_command(width, speed, force, ex.config, ex.mode)
        if ex.state.held is not None:
            check_release(ex)
    except Refusal as err:
        raise ActionFailed(f"refused: {err}", FailureKind.REFUSED) from None
    held = ex.state.held
    ex.cell.gripper.command(width, speed, force)
    ex.state.release()
    ex.grasp_monitor = None
    yield
    while ex.cell.gripper.state().moving:
        yield
    if held is not None:
        yield from _settle(ex, width)
    if held is not None and _short(ex, width):
        # The jaws stopped short of the opening while letting go: something holds them (a finger wedged against
        # the object). Once at the full stroke; still short, the object is still in the hand, and the retreat
        # would carry it off and drop it on the way.
        stroke = float(ex.config.gripper.max_width_mm)
        ex.context.events.emit("release_stuck", held=held.label, width_mm=round(ex.cell.gripper.state().width_mm, 1),
                               commanded_mm=round(width, 1), retry_mm=stroke)
        ex.cell.gripper.command(stroke, speed, force)
        yield
        while ex.cell.gripper.state().moving:
            yield
        yield from _settle(ex, stroke)
        if _short(ex, stroke):
            ex.state.held = held
            now = ex.cell.gripper.state()
            raise ActionFailed(f"'{held.label}' not released: the jaws stopped at {now.width_mm:.1f} mm of the "
                               f"{stroke:g} mm commanded (load {now.load:g}); it is still in the hand",
                               FailureKind.FAILED)


def _settle(ex: CellExecutor, commanded_mm: float) -> Script:
    """Wait, at most ``placement.release_settle_s``, for jaws still short of ``commanded_mm``: a servo under load
    may report no motion for a few ticks before it moves."""
    from arrc_bt.manipulation import manipulation

    until = ex.now() + manipulation(ex.config).placement.release_settle_s
    while _short(ex, commanded_mm) and ex.now() < until:
        yield


def _short(ex: CellExecutor, commanded_mm: float) -> bool:
    """Whether the jaws came to rest clearly short of ``commanded_mm`` (more than the grasp monitor's width
    deadband times ten: a few millimetres, well past the reading's noise and the pads' give)."""
    noise = ex.config.gripper.grasp_monitor.width_deadband_mm
    return float(ex.cell.gripper.state().width_mm) < commanded_mm - 10.0 * noise


def release_width(ex: CellExecutor, given: float | None) -> float:
    """The jaw opening that lets go of what is held: the plan's ``width_mm`` when it gives one at least that
    wide, else just wide enough (:func:`arrc_bt.placement.release_opening_mm`: the held width plus
    ``placement.release_margin_mm`` a side). An "opening" narrower than the held object would squeeze it, not
    release it, so a plan's narrower width is widened (event ``release_widened``). ``PLACE_ON`` asks the same
    of the coming release, so the free space it finds has room for the fingers at this opening."""
    from arrc_bt.placement import release_opening_mm

    held = ex.state.held
    assert held is not None
    spec = ex.spec(held.label)
    try:
        in_object = np.linalg.inv(held.in_tcp) if held.in_tcp is not None else ex.grasp_in_object(held.label)
    except (ActionFailed, ValueError):       # no grasp to say how it is held: the full stroke, as before
        return float(ex.config.gripper.max_width_mm)
    need = release_opening_mm(spec, in_object, ex.config, float(ex.cell.gripper.state().width_mm))
    if given is None:
        return need
    noise = ex.config.gripper.grasp_monitor.width_deadband_mm     # the jaws' reading is no finer than this
    return float(given) if given + noise >= need else need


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


#: The release's width a plan gives: never narrower than what lets go of the held object (:func:`release_width`).
OPEN_WIDTH = Param("number", "jaw opening; while holding, never less than the held width plus "
                   "placement.release_margin_mm a side (a narrower one is widened to that)", "mm",
                   "gripper.stroke_mm", default_key="gripper.max_width_mm")


def _releases(step: Step, held: str | None) -> str | None:
    """Nothing is held afterwards."""
    return None


ACTION = ActionDef("OPEN_GRIPPER", "Open the jaws; while holding, only where the object would rest on the table, a "
                   "container or a surface (released from at most the highest placement clearance).",
                   common(width_mm=OPEN_WIDTH, speed_sdk=GRIP_SPEED), open_gripper, moves_arm=False,
                   holds=_releases)
