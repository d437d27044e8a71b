"""RETREAT_Z: straight up by a distance, never above the workspace ceiling.

An object grasped from under an overhang (see APPROACH_OBJECT) is first lifted just clear of the table and drawn
out, slowly, along the direction the approach noted, before it rises. The draw-out needs no space a look has not
seen: the object slides along its own length through the volume it filled itself, which is free once it moves
(whatever the height map could see of it), and on into space ahead of it, which the looks saw. A higher lift
would need the space above the object, and a look from the shelf's back (the arc scan's view from the far
side) sees neither that nor the space beside the object under the plate: the map keeps both solid (unknown
below a seen surface), and the check refuses them.
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import SPEED
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from collections.abc import Callable

    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def retreat_z(ex: CellExecutor, step: Step) -> Script:
    """Rise straight up (after drawing a held object out from under an overhang)."""
    yield from _extract(ex, step)
    yield from _draw_out_if_blocked(ex, step)
    goal = ex.tcp()
    want = goal[2, 3] + step.params["distance_mm"]
    goal[2, 3] = min(want, ex.ceiling_z_mm)
    if want > goal[2, 3]:
        ex.context.events.emit("retreat_capped", wanted_z_mm=round(want, 1), z_mm=round(goal[2, 3], 1))
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"retreat {step.params['distance_mm']:g} mm")


def _extract(ex: CellExecutor, step: Step) -> Script:
    """An object whose tag the hover did not see (the approach noted a way out from under an overhang) is drawn
    out before it rises, unless the straight rise clears and the map knows nothing above it.

    A tag hidden from the hover says only that something hid it (a neighbour, the fingers' shadow), not that a
    plate is above: then the rise is the move that needs least space (family_tray_anywhere, seed 273, where the
    draw-out ran into an untagged neighbour and the rise was never tried). A plate the map knows above the
    object draws it out even when the rise clears: a 100 mm rise stops short of the shelf's plate, and the carry
    after it would not."""
    held = ex.held
    if not held or ex.state.target(held).overhang is None:
        return
    out, ex.state.target(held).overhang = ex.state.target(held).overhang, None
    distance, speed = step.params["distance_mm"], step.params["speed_mm_s"]
    q0 = ex.q()
    above, refused = _mapped_above(ex, held), _rise_refusal(ex, q0, distance, speed)
    if above is None and refused is None:
        ex.context.events.emit("extract_skipped", target=held,
                               reason="the straight rise clears and the map shows nothing above the object")
        return
    why = above or f"the straight rise was refused: {refused.reason}"
    slow = min(speed, ex.settings.overhang_speed_mm_s)
    found = _first_clear(ex, held, q0, _turns(out), slow, distance, speed)
    if found is None:                  # none clears the rise too: the noted way, as far as the workspace allows
        lift = kin.fk(q0, ex.offset)
        lift[2, 3] += ex.settings.overhang_lift_mm
        length = _inside_length(ex, lift[:2, 3], out, ex.settings.overhang_extract_mm)
        slide = lift.copy()
        slide[:2, 3] += out * (length if length > 0 else ex.settings.overhang_extract_mm)
        found = (out, lift, slide)
    direction, lift, slide = found
    ex.context.events.emit("extract", target=held, direction=[round(float(v), 3) for v in direction],
                           distance_mm=round(float(np.linalg.norm(slide[:2, 3] - lift[:2, 3])), 1), reason=why)
    yield from ex.move(_vacated_line(ex, held, lift, slow), "lift clear of the table")
    yield from ex.move(_vacated_line(ex, held, slide, slow), f"draw {held} out from under the overhang")


def _mapped_above(ex: CellExecutor, held: str, shift_xy: np.ndarray | None = None) -> str | None:
    """What the map knows above the held object where it lay (its footprint, no pad; moved by ``shift_xy``),
    or None: an overhang the tagged objects do not explain, or a column no look saw into standing higher than
    the object's top."""
    world, pose = ex.obstacles(), ex.state.target(held).pose
    layers, hm = world.obstacle_layers(), world.height_map
    if layers is None or hm is None or pose is None or held not in ex.objects:
        return None
    if shift_xy is not None:
        pose = pose.copy()
        pose[:2, 3] += shift_xy
    lower, under, _ = layers
    psi = math.degrees(math.atan2(pose[1, 0], pose[0, 0]))
    for part in ex.spec(held).all_parts():
        c = part.corners_mm()
        lo, hi = c.min(axis=0), c.max(axis=0)
        centre = pose @ np.r_[(lo[:2] + hi[:2]) / 2, 0.0, 1.0]
        mask = hm.box_mask(centre[:2], (hi[:2] - lo[:2]) / 2, psi)
        top = float(pose[2, 3] + hi[2]) + hm.settings.table_band_mm
        over = np.isfinite(under[mask]) | (np.nan_to_num(lower[mask], nan=-np.inf) > top)
        if over.any():
            return f"the map shows something above the {held} where it lay ({int(over.sum())} cells)"
    return None


def _rise_refusal(ex: CellExecutor, q0: np.ndarray, distance: float, speed: float) -> Any:
    """The refusal of the straight rise from joints ``q0``, or None when it plans and clears."""
    from arrc_bt.safety import Refusal

    try:
        ex.gated_line(_above(ex, kin.fk(q0, ex.offset), distance), speed)(q0)
    except Refusal as err:
        return err
    return None


def _turns(out: np.ndarray) -> list[np.ndarray]:
    """The noted way out first, then turned 45 and 90 degrees either side: the open directions tried in turn."""
    return [kin.rot_z(math.radians(a))[:2, :2] @ out for a in (0.0, 45.0, -45.0, 90.0, -90.0)]


def _inside_length(ex: CellExecutor, xy: np.ndarray, direction: np.ndarray, length: float) -> float:
    """How far (at most ``length``) the TCP may go from ``xy`` along ``direction`` and stay inside the
    workspace box's x/y faces (less the executor's ceiling margin, the same slack it keeps under the ceiling)."""
    ws, margin = ex.config.limits.workspace_mm, ex.settings.ceiling_margin_mm
    out = length
    for axis, (lo, hi) in enumerate((ws.x, ws.y)):
        d = float(direction[axis])
        if d > 1e-9:
            out = min(out, (hi - margin - float(xy[axis])) / d)
        elif d < -1e-9:
            out = min(out, (lo + margin - float(xy[axis])) / d)
    return max(0.0, out)


def _first_clear(ex: CellExecutor, held: str, q0: np.ndarray, directions: list[np.ndarray], slow: float,
                 distance: float, speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The first of ``directions`` (each at the full draw-out, or as far as the workspace allows when that is
    shorter) whose lift, draw-out and the rise after them all plan and clear: (direction, lift, slide goals).
    One that leaves the object under nothing the map knows is preferred (a shortened draw-out may stop under
    the plate, where a rise shorter than the gap still clears but the carry after it would not)."""
    from arrc_bt.safety import Refusal

    full, start = ex.settings.overhang_extract_mm, kin.fk(q0, ex.offset)[:2, 3]
    ways = [(out, _inside_length(ex, start, out, full)) for out in directions]
    ways = [(out, length) for out, length in ways if length >= ex.settings.arrival_tolerance_mm]
    cleared = [(out, length) for out, length in ways if _mapped_above(ex, held, out * length) is None]
    for out, length in [*cleared, *(w for w in ways if not any(w is c for c in cleared))]:
        try:
            lift, slide = _draw_out_plan(ex, held, q0, out, slow, distance, speed, length)
        except Refusal:
            continue
        return out, lift, slide
    return None


def _draw_out_if_blocked(ex: CellExecutor, step: Step) -> Script:
    """A held object whose straight rise the swept-volume check refuses (part of it under a plate whose space
    the map never saw, its tag seen from above so the approach noted no overhang) is drawn out along its own
    length first, the way (along its axis, either sense; as far as the workspace allows when the full draw-out
    would leave it) from which the rise then clears: the same lift and draw-out as :func:`_extract`. Nothing
    moves when neither way clears; the rise then refuses as before."""
    held, distance, speed = ex.held, step.params["distance_mm"], step.params["speed_mm_s"]
    pose = ex.state.target(held).pose if held else None
    if pose is None or np.linalg.norm(pose[:2, 0]) < 1e-6:
        return
    q0 = ex.q()
    err = _rise_refusal(ex, q0, distance, speed)
    if err is None or err.limit != "collision":
        return
    slow = min(speed, ex.settings.overhang_speed_mm_s)
    axis = pose[:2, 0] / np.linalg.norm(pose[:2, 0])
    found = _first_clear(ex, held, q0, [axis, -axis], slow, distance, speed)
    if found is None:
        return
    out, lift, slide = found
    ex.context.events.emit("extract", target=held, direction=[round(float(v), 3) for v in out],
                           distance_mm=round(float(np.linalg.norm(slide[:2, 3] - lift[:2, 3])), 1),
                           reason=f"the straight rise was refused: {err.reason}")
    yield from ex.move(_vacated_line(ex, held, lift, slow), "lift clear of the table")
    yield from ex.move(_vacated_line(ex, held, slide, slow), f"draw {held} out along its length")


def _draw_out_plan(ex: CellExecutor, held: str, q0: np.ndarray, out: np.ndarray, slow: float, distance: float,
                   speed: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """The lift and draw-out (``length`` along ``out``) goals from joints ``q0``, once the lift, the draw-out
    and the rise after them all plan and pass their checks (else :class:`~arrc_bt.safety.Refusal`)."""
    lift = kin.fk(q0, ex.offset)
    lift[2, 3] += ex.settings.overhang_lift_mm
    q1 = _end(_vacated_line(ex, held, lift, slow)(q0))
    slide = lift.copy()
    slide[:2, 3] += out * length
    q2 = _end(_vacated_line(ex, held, slide, slow)(q1))
    ex.gated_line(_above(ex, slide, distance), speed)(q2)
    return lift, slide


def _above(ex: CellExecutor, here: np.ndarray, distance: float) -> np.ndarray:
    goal = here.copy()
    goal[2, 3] = min(goal[2, 3] + distance, ex.ceiling_z_mm)
    return goal


def _end(traj: Any) -> np.ndarray:
    return np.asarray(traj.joints_at(traj.duration), dtype=float)


def _vacated_line(ex: CellExecutor, held: str, goal: np.ndarray, speed: float) -> Callable[[np.ndarray], Any]:
    """The executor's gated line move, its swept-volume check against the known world with ``held``'s former
    volume free (:func:`vacated`)."""
    from arrc_bt.motion import HoldTrajectory
    from arrc_bt.safety import gate_linear

    def plan(q: np.ndarray) -> Any:
        here = kin.fk(q, ex.offset)
        if np.linalg.norm(goal[:3, 3] - here[:3, 3]) < ex.settings.arrival_tolerance_mm:
            return HoldTrajectory(q, ex.offset)
        world = vacated(ex, held)
        return gate_linear(q, goal, ex.config, speed, ex.offset, envelope=ex.envelope(), floor_z_mm=ex.floor_z_mm,
                           mode=ex.mode, swept=ex.swept(world))

    return plan


def vacated(ex: CellExecutor, held: str) -> Any:
    """The known world (:meth:`CellExecutor.obstacles`) with the volume ``held`` filled before the grasp free.

    The object filled that volume, so nothing else is there; once it moves, it is free. The height map may not
    know it: a column under a shelf's plate that no look saw into is solid from the table to the plate (unknown
    below a seen surface). In every map cell the object's parts touched (a cell whose centre is within half a cell's
    diagonal of a part's footprint: a point on a thin shaft's surface lies in such a cell), a column with no seen
    gap that stands above the part becomes an overhang over it: free from the table to the part's top plus the
    map's ``table_band_mm`` (the band within which the map cannot tell a surface from its neighbour), solid above
    as before. Beside the object nothing is freed beyond the cells it touched (the map's own resolution), and
    nothing above it.
    """
    world = ex.obstacles()
    hm, pose = world.height_map, ex.state.target(held).pose
    if hm is None or pose is None or held not in ex.objects:
        return world
    over_lo, base_top = hm.over_lo.copy(), hm.base_top.copy()
    psi = math.degrees(math.atan2(pose[1, 0], pose[0, 0]))
    top = np.nan_to_num(hm.top, nan=-np.inf)
    for part in ex.spec(held).all_parts():
        c = part.corners_mm()
        lo, hi = c.min(axis=0), c.max(axis=0)
        centre = pose @ np.r_[(lo[:2] + hi[:2]) / 2, 0.0, 1.0]
        free_to = float(pose[2, 3] + hi[2]) + hm.settings.table_band_mm
        mask = hm.box_mask(centre[:2], (hi[:2] - lo[:2]) / 2 + hm.cell_mm / math.sqrt(2.0), psi)   # cells it touches
        solid = mask & hm.known & np.isnan(over_lo) & (top > free_to)
        over_lo[solid], base_top[solid] = free_to, hm.table_z
    vac = copy.copy(hm)
    vac.over_lo, vac.base_top = over_lo, base_top
    out = copy.copy(world)
    out.height_map, out._grid, out._cells, out._layers = vac, None, None, None
    return out


ACTION = ActionDef(
    "RETREAT_Z", "Move straight up by a distance (never above the workspace ceiling).",
    common(distance_mm=Param("number", "how far to rise", "mm", "plan_bounds.retreat_mm",
                             default_key="defaults.retreat_mm", limit="limits.max_single_move_mm"),
           speed_mm_s=SPEED),
    retreat_z)
