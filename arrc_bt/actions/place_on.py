"""PLACE_ON: carry the held object above a target object, look again, and lower it onto (or into) it.

The target (a tray) does not have to be graspable or freshly seen to be carried to: its last estimate takes
the arm above it, and the look from there refines where to lower (vision gating for placing). The object
is lowered to ``clearance_mm`` above the target's surface (a container's floor), at the yaw that fits its
footprint best; the release is the OPEN_GRIPPER that follows.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import HOVER, SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.objects import ObjectSpec
    from arrc_bt.plan import Step
    from arrc_bt.world import ObjectEstimate


def place_on(ex: CellExecutor, step: Step) -> Script:
    """Carry above the target, look, lower onto the best-fitting placement."""
    held, dest = ex.held, step.target
    if held is None:                                 # before anything else: an empty hand is a refusal
        raise ActionFailed("nothing is held", FailureKind.REFUSED)
    est = ex.world.estimate(dest, ex.now())
    place = place_pose(ex, step, est)               # refuses an unobserved destination
    above = place.copy()
    above[2, 3] = place[2, 3] + step.params["hover_mm"]
    yield from ex.travel_above(above, step.params["speed_mm_s"], f"carry {held} above {dest}")
    seen = yield from ex.observe(ex.settings.place_look_s)
    if any(o.label == dest for o in seen):
        place = place_pose(ex, step, ex.world.estimate(dest, ex.now()))
    else:
        ex.context.events.emit("place_unconfirmed", target=dest, age_s=round(ex.now() - est.last_seen, 2))
    x, y, z = place[:3, 3]
    ex.context.events.emit("place", target=dest, held=held, tcp_xyz_mm=[round(float(v), 1) for v in (x, y, z)],
                           yaw_deg=round(math.degrees(math.atan2(place[1, 0], place[0, 0])), 1))
    speed = min(step.params["speed_mm_s"], ex.settings.place_lower_speed_mm_s)
    yield from ex.move(ex.gated_line(place, speed), f"lower {held} onto {dest}")


def place_pose(ex: CellExecutor, step: Step, est: ObjectEstimate | None) -> np.ndarray:
    """The best-fitting placement the arm can reach (IK, joint limits) from where it is.

    Raises:
        ActionFailed: the destination has no estimate (``not_found``), or nothing is held (``refused``): the
            world and the gripper can change between the step's start and the look from above.
    """
    if est is None:
        raise ActionFailed(f"'{step.target}' has not been observed", FailureKind.NOT_FOUND)
    if ex.state.held is None:
        raise ActionFailed("nothing is held", FailureKind.REFUSED)
    dest, held_spec = ex.spec(step.target), ex.spec(ex.state.held.label)
    surface = dest.container.floor_mm if dest.container is not None else dest.height_mm()
    T_dest = ex.object_pose(step.target, est)
    d = ex.settings
    candidates = fit_in(ex.tcp(), held_spec, T_dest, dest, ex.state.held.in_tcp, d.place_yaw_step_deg,
                        d.place_yaw_count)
    for T in candidates:
        T[2, 3] = T_dest[2, 3] + surface + ex.held_below_mm() + step.params["clearance_mm"]
        above = T.copy()
        above[2, 3] += step.params["hover_mm"]
        if all(kin.ik(P, ex.q(), ex.offset).ok for P in (above, T)):
            return T
    return candidates[0]                          # the gate will say why it cannot be reached


def fit_in(current: np.ndarray, held: ObjectSpec, T_dest: np.ndarray, dest: ObjectSpec,
           held_in_tcp: np.ndarray | None, yaw_step_deg: float, yaw_count: int) -> list[np.ndarray]:
    """Down-pointing TCP poses over ``dest`` that centre the held object in it, best first.

    Into a container the held object's footprint is centred, so it lies inside the walls; onto a plain surface
    (the top of a box) its centre of mass is, so it balances there even when it is longer than the surface (a
    screwdriver's centre of mass sits far from its footprint centre, towards the handle). A long object fits a
    tray only along its long side: the yaws every ``yaw_step_deg`` are ranked by the margin they leave inside
    the container's inner rectangle (a plain surface: its footprint), the smaller turn from the current yaw
    breaking ties. ``held_in_tcp`` is how the object sits in the hand (recorded at the grasp); without it, as
    its grasp hint says.
    """
    corners = np.c_[held.footprint_corners_mm(), np.zeros(4), np.ones(4)]           # object frame
    T_tcp_obj = held_in_tcp if held_in_tcp is not None else np.linalg.inv(held.grasp_in_object())
    in_tcp = (T_tcp_obj @ corners.T).T[:, :2]
    if dest.container is not None:
        centre = in_tcp.mean(axis=0)
    else:
        centre = (T_tcp_obj @ np.append(held.center_of_mass_mm(), 1.0))[:2]
    inner = dest.container.inner_size_mm if dest.container is not None else None
    half = np.asarray(inner, dtype=float) / 2 if inner is not None else np.abs(dest.footprint_corners_mm()).max(0)
    R_dest = T_dest[:2, :2]
    yaw_now = math.atan2(current[1, 0], current[0, 0])

    def yaw(k: int) -> float:
        return yaw_now + math.radians(yaw_step_deg * k)

    def score(k: int) -> tuple[float, float]:
        in_dest = (in_tcp - centre) @ _tcp_xy(yaw(k)).T @ R_dest      # footprint corners, container frame
        turn = abs(math.remainder(yaw(k) - yaw_now, 2 * math.pi))
        return round(float(np.min(half - np.abs(in_dest))), 0), -turn

    def pose(k: int) -> np.ndarray:
        T = kin.down_pose((0.0, 0.0, current[2, 3]), math.degrees(yaw(k)))
        T[:2, 3] = T_dest[:2, 3] - _tcp_xy(yaw(k)) @ centre
        return T

    return [pose(k) for k in sorted(range(yaw_count), key=score, reverse=True)]


def _tcp_xy(yaw: float) -> np.ndarray:
    """Base-frame xy of a TCP-frame point for a down-pointing TCP at ``yaw`` (its y axis is mirrored)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, s], [s, -c]])


def _placed(step: Step, held: str | None) -> dict[str, Any] | None:
    """The held object in (or resting on) the target once released (placed)."""
    return {"placed": {"object": held, "on": step.target}} if held else None


ACTION = ActionDef(
    "PLACE_ON", "Carry the held object above a target object and lower it onto it.",
    common(target=target("object to place onto (e.g. tray)"), hover_mm=HOVER,
           clearance_mm=Param("number", "gap between held object and target when released", "mm",
                              "plan_bounds.place_clearance_mm", default_key="defaults.place_clearance_mm"),
           speed_mm_s=SPEED),
    place_on, success=_placed)
