"""GO_HOME: a joint move to the home configuration (``poses.home_joints_deg``), by default at
``defaults.joint_speed_deg_s``.

From a far corner of the table (a tray near the reach limit, a coverage view at the edge) the TCP would travel
more than the single-move limit in one command, and the safety gate rightly refuses that. The move home is
therefore sent as joint-space legs whose TCP stays within ``single_move_leg_factor × max_single_move_mm`` of
each leg's start, the same split the arc scan's views use (:func:`arrc_bt.actions.scan_area.joint_legs`); each
leg is gated on its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from collections.abc import Callable

    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def go_home(ex: CellExecutor, step: Step) -> Script:
    """Safety-gated joint legs to home (after a straight rise when they would not clear from here); the home
    configuration is config, not a plan parameter. The legs checked from here are the legs run: planned once."""
    home = np.radians(ex.config.robot.poses.home_joints_deg)
    speed = step.params["joint_speed_deg_s"]
    legs = _planned_legs(ex, home, speed)
    if legs is None:
        yield from _rise_for_home(ex, home)
        legs = [(q, None, None) for q in _legs(ex, ex.q(), home)]
    for i, (q, start, traj) in enumerate(legs):
        what = "go home" if len(legs) == 1 else f"go home ({i + 1}/{len(legs)})"
        yield from ex.move(_leg_plan(ex, q, speed, start, traj), what)


def _legs(ex: CellExecutor, q0: np.ndarray, home: np.ndarray) -> list[np.ndarray]:
    from arrc_bt.actions.scan_area import joint_legs

    limit = ex.settings.single_move_leg_factor * ex.config.limits.max_single_move_mm
    return joint_legs(q0, home, ex.offset, limit)


def _planned_legs(ex: CellExecutor, home: np.ndarray, speed: float) -> list[tuple[np.ndarray, np.ndarray, Any]] | None:
    """Every leg home from the arm's joints now, each through its gate from the goal of the one before (nothing
    moved): (goal, the joints it was planned from, its trajectory); None when a gate refuses one."""
    from arrc_bt.motion import MotionError

    q, out = ex.q(), []
    for leg in _legs(ex, q, home):
        try:
            out.append((leg, q, ex.gated_joint(leg, speed)(q)))
        except MotionError:
            return None
        q = leg
    return out


def _leg_plan(ex: CellExecutor, goal: np.ndarray, speed: float, start: np.ndarray | None,
              traj: Any) -> Callable[[np.ndarray], Any]:
    """A leg's planner for :meth:`CellExecutor.move`: the trajectory already checked when the arm stands exactly
    where it was planned from (the first leg), else the gate from where the arm is (a later leg starts where the
    one before settled, within the servo's tolerance of its goal)."""
    gate = ex.gated_joint(goal, speed)
    if traj is None or start is None:
        return gate
    return lambda q: traj if np.array_equal(q, start) else gate(q)


def _rise_for_home(ex: CellExecutor, home: np.ndarray) -> Script:
    """Straight up to the clear height over the way from here to home; a rise that is itself blocked is refused
    by its own gate, naming what is in the way."""
    from arrc_bt import kinematics as kin

    here = ex.tcp()
    path = np.array([here[:2, 3], kin.fk(home, ex.offset)[:2, 3]])
    up = here.copy()
    up[2, 3] = max(here[2, 3], ex.clear_height(path))
    if up[2, 3] > here[2, 3] + ex.settings.min_rise_mm:
        speed = ex.config.robot.defaults.speed_mm_s
        yield from ex.move(ex.gated_line(up, speed), f"go home: rise to {up[2, 3]:.0f} mm")


def _at_home(step: Step, held: str | None) -> dict[str, Any]:
    """The measured TCP at the home pose (at_home)."""
    return {"at_home": {}}


ACTION = ActionDef(
    "GO_HOME", "Joint move to the home configuration, in legs within the single-move limit.",
    common(joint_speed_deg_s=Param("number", "peak joint speed", "deg/s",
                                   ("plan_bounds.min_joint_speed_deg_s", "limits.max_joint_speed_deg_s"),
                                   default_key="defaults.joint_speed_deg_s")),
    go_home, success=_at_home)
