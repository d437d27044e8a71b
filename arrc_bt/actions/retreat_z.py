"""RETREAT_Z: straight up by a distance, never above the workspace ceiling.

An object grasped from under an overhang (see APPROACH_OBJECT) is first lifted just clear of the table and drawn
out, slowly, along the direction the approach noted, before it rises. The draw-out needs no space a look has not
seen: the object slides along its own length through the volume it filled itself, which is free once it moves
(whatever the height map could see of it), and on into space ahead of it, which the looks saw. A higher lift
would need the space above the object, and a look from the shelf's back (the arc scan's view from the far
side) sees neither that nor the space beside the object under the plate: the map keeps both solid (unknown
below a seen surface), and the check refuses them. Where a look did see free space above the object under the
overhang, the slide may go that much higher (over a tray's wall beside it); it goes on until the object has left
the overhang's footprint, not just the usual distance, and, stopped under the overhang by the workspace's face,
on sideways (:func:`_first_clear`), so nothing rises while the held object is still under it.
"""

from __future__ import annotations

import copy
import itertools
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
    tried: list[str] = []
    found = _first_clear(ex, held, q0, _turns(out), slow, distance, speed, tried)
    if found is None:                  # none clears the rise too: the noted way, as far as the workspace allows
        lift = kin.fk(q0, ex.offset)
        lift[2, 3] += ex.settings.overhang_lift_mm
        length = _inside_length(ex, lift[:2, 3], out, ex.settings.overhang_extract_mm)
        slide = lift.copy()
        slide[:2, 3] += out * (length if length > 0 else ex.settings.overhang_extract_mm)
        found = (out, lift, [slide])
    direction, lift, slides = found
    ex.context.events.emit("extract", target=held, direction=[round(float(v), 3) for v in direction],
                           distance_mm=_path_mm(lift, slides), legs=len(slides),
                           lift_mm=round(float(lift[2, 3] - kin.fk(q0, ex.offset)[2, 3]), 1), reason=why,
                           refused=tried)
    yield from ex.move(_vacated_line(ex, held, lift, slow), "lift clear of the table")
    for slide in slides:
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
    for centre, half, top_z in ex.spec(held).part_boxes(pose):
        mask = hm.box_mask(centre, half, psi)
        top = top_z + hm.settings.table_band_mm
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
    """The noted way out first, then turned ever farther either side, 30 degrees a step, to straight back: among
    clutter the open way may lie between the four a coarser fan tries (shelf family, seed 74)."""
    angles = [0.0, *(sign * a for a in (30.0, 60.0, 90.0, 120.0, 150.0) for sign in (1.0, -1.0)), 180.0]
    return [kin.rot_z(math.radians(a))[:2, :2] @ out for a in angles]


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
                 distance: float, speed: float, tried: list[str] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None:
    """The first way out whose lift, draw-out and the rise after them all plan and clear: (direction, lift goal,
    the draw-out's goals: one, or two legs).

    Each of ``directions`` is tried at the full draw-out (as far as the workspace allows when that is shorter)
    and, when that leaves the object under something the map knows, as far as it takes to leave it
    (:func:`_leaving_length`: a long object held near one end reaches farther under the plate than the full
    draw-out), each at the usual lift and at the heights the seen space under the overhang allows
    (:func:`_lift_heights`: a slide just above the table drags the fingers through a tray's wall beside it).
    Ways that leave the object under nothing the map knows come first, then lower lifts: a draw-out that stops
    under the plate lets a rise shorter than the gap clear, but not the carry after it. When no straight way
    clears, a way whose slide cleared but whose rise did not (the workspace's face stopped it under the plate)
    goes on sideways until the object leaves the overhang (:func:`_second_leg`). Why each way tried was refused
    is appended to ``tried`` (the record's ``extract`` event)."""
    from arrc_bt.safety import Refusal

    full, start = ex.settings.overhang_extract_mm, kin.fk(q0, ex.offset)[:2, 3]
    ways: list[tuple[bool, int, np.ndarray, float]] = []
    for i, out in enumerate(directions):
        length = _inside_length(ex, start, out, full)
        if length < ex.settings.arrival_tolerance_mm:
            continue
        leaves = _mapped_above(ex, held, out * length) is None
        ways.append((leaves, i, out, length))
        longer = None if leaves else _leaving_length(ex, held, start, out, length)
        if longer is not None:
            ways.append((True, i, out, longer))
    lifts = _lift_heights(ex, held, q0)
    order = sorted(((not leaves, h, i, out, length) for leaves, i, out, length in ways for h in range(len(lifts))),
                   key=lambda w: w[:3])
    lifted: dict[int, tuple[np.ndarray, np.ndarray] | Refusal] = {}
    stuck: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []   # slid, but the rise was refused

    def note(out: np.ndarray, length: float, h: float, err: Refusal) -> None:
        if tried is not None:
            tried.append(f"({out[0]:.2f}, {out[1]:.2f}) {length:.0f} mm at {h:.0f} mm up: {err.reason}")

    for _, h, _, out, length in order:
        if h not in lifted:
            lifted[h] = _lift_plan(ex, held, q0, slow, lifts[h])
            if isinstance(lifted[h], Refusal):
                note(out, 0.0, lifts[h], lifted[h])
        if isinstance(lifted[h], Refusal):
            continue
        lift, q1 = lifted[h]
        slide = lift.copy()
        slide[:2, 3] += out * length
        try:
            q2 = _end(_vacated_line(ex, held, slide, slow)(q1))
        except Refusal as err:
            note(out, length, lifts[h], err)
            continue
        try:
            ex.gated_line(_above(ex, slide, distance), speed)(q2)
        except Refusal as err:
            note(out, length, lifts[h], err)
            if _mapped_above(ex, held, slide[:2, 3] - start) is not None:
                stuck.append((out, lift, slide, q2))
            continue
        return out, lift, [slide]
    for out, lift, slide, q2 in stuck:
        second = _second_leg(ex, held, start, slide, q2, out, slow, distance, speed, tried)
        if second is not None:
            return out, lift, [slide, second]
    return None


def _lift_plan(ex: CellExecutor, held: str, q0: np.ndarray, slow: float, lift_mm: float) -> Any:
    """The lift ``lift_mm`` straight up from joints ``q0``, checked: (goal, end joints), or its refusal."""
    from arrc_bt.safety import Refusal

    lift = kin.fk(q0, ex.offset)
    lift[2, 3] += lift_mm
    try:
        return lift, _end(_vacated_line(ex, held, lift, slow)(q0))
    except Refusal as err:
        return err


def _second_leg(ex: CellExecutor, held: str, start: np.ndarray, slide: np.ndarray, q2: np.ndarray,
                out: np.ndarray, slow: float, distance: float, speed: float,
                tried: list[str] | None) -> np.ndarray | None:
    """From the end of a draw-out that leaves the object under the overhang, a second slide sideways (turned
    90 degrees either way, then 60), as far as it takes to leave it, after which the rise clears; its goal, or
    None."""
    from arrc_bt.safety import Refusal

    for angle in (90.0, -90.0, 60.0, -60.0):
        way = kin.rot_z(math.radians(angle))[:2, :2] @ out
        length = _leaving_length(ex, held, slide[:2, 3], way, 0.0, shift0=slide[:2, 3] - start)
        if length is None:
            continue
        goal = slide.copy()
        goal[:2, 3] += way * length
        try:
            q3 = _end(_vacated_line(ex, held, goal, slow)(q2))
            ex.gated_line(_above(ex, goal, distance), speed)(q3)
        except Refusal as err:
            if tried is not None:
                tried.append(f"then ({way[0]:.2f}, {way[1]:.2f}) {length:.0f} mm: {err.reason}")
            continue
        return goal
    return None


def _leaving_length(ex: CellExecutor, held: str, start: np.ndarray, out: np.ndarray, beyond: float,
                    shift0: np.ndarray | None = None) -> float | None:
    """The shortest draw-out from ``start`` along ``out``, longer than ``beyond``, after which the map knows
    nothing above the held object (moved by ``shift0`` already; in steps of two map cells), within the workspace
    and one move's limit; None when there is none."""
    hm = ex.world.height_map
    step = 2.0 * (hm.cell_mm if hm is not None else 5.0)
    most = _inside_length(ex, start, out, ex.settings.single_move_leg_factor * ex.config.limits.max_single_move_mm)
    base = np.zeros(2) if shift0 is None else shift0
    length = beyond + step
    while length <= most + 1e-6:
        if _mapped_above(ex, held, base + out * length) is None:
            return length
        length += step
    return None


def _lift_heights(ex: CellExecutor, held: str, q0: np.ndarray) -> list[float]:
    """How high the held object may be lifted from joints ``q0`` before it slides out: the usual
    ``overhang_lift_mm``, and, where a look saw free space between the object's top and the overhang above it,
    half that room and all of it (less the check's margin); each only when the lift's two ends pass the check
    (:func:`_lift_ends_clear`). Only the map's seen gap can hold a higher lift: unseen space above the object is
    solid to the check, and such a lift is refused. The room is measured over the object's footprint where it
    lay; the check sweeps the whole tool (the gripper's body, the camera, the object as the hand holds it), which
    may meet the overhang lower down."""
    return [h for h in _room_heights(ex, held) if _lift_ends_clear(ex, held, q0, h)]


def _lift_ends_clear(ex: CellExecutor, held: str, q0: np.ndarray, lift_mm: float) -> bool:
    """Whether the lift ``lift_mm`` straight up from joints ``q0`` passes the swept-volume check's rule at its
    start and its end, against the world the lift is checked in (:func:`vacated`), with the margin
    :data:`_BOUNDARY_MM` wider. The check of the whole lift looks at those two instants among others, so a lift
    this finds touching is one it refuses, or passes only by the planner's rounding: the full room is, by its
    measure, a lift that ends exactly at the margin (family_occluded seed 7: 58 mm, refused 0.000005 mm inside
    it). This costs an IK and two samples, not a planned path."""
    from dataclasses import replace

    from arrc_bt.safety.collision import first_contact

    if lift_mm < ex.settings.arrival_tolerance_mm:
        return True                         # no move: nothing is checked
    goal = kin.fk(q0, ex.offset)
    goal[2, 3] += lift_mm
    res = kin.ik(goal, q0, ex.offset)
    if not res.ok:
        return True                         # its gate will say why not
    world = vacated(ex, held)
    world = replace(world, settings=replace(world.settings, margin_mm=world.settings.margin_mm + _BOUNDARY_MM))
    return first_contact([q0, res.q], ex.offset, ex.tool(), world) is None


#: How near the check's margin a lift may end before it is not offered (mm): the planned line ends within
#: microns of its goal, and a lift ending that near the margin passes or fails by where exactly it ends.
_BOUNDARY_MM = 0.05


def _room_heights(ex: CellExecutor, held: str) -> list[float]:
    """The lifts the map's seen gap above the held object's footprint offers (:func:`_lift_heights`)."""
    base = float(ex.settings.overhang_lift_mm)
    world, pose = ex.obstacles(), ex.state.target(held).pose
    layers, hm = world.obstacle_layers(), world.height_map
    if layers is None or hm is None or pose is None or held not in ex.objects:
        return [base]
    _, under, _ = layers
    psi = math.degrees(math.atan2(pose[1, 0], pose[0, 0]))
    room = math.inf
    for centre, half, top_z in ex.spec(held).part_boxes(pose):
        cells = under[hm.box_mask(centre, half, psi)]
        cells = cells[np.isfinite(cells)]
        if len(cells):
            room = min(room, float(cells.min()) - top_z - world.settings.margin_mm)
    if not math.isfinite(room) or room < base + hm.cell_mm:
        return [base]
    return [base, base + (room - base) / 2.0, room]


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
    out, lift, slides = found
    ex.context.events.emit("extract", target=held, direction=[round(float(v), 3) for v in out],
                           distance_mm=_path_mm(lift, slides), legs=len(slides),
                           reason=f"the straight rise was refused: {err.reason}")
    yield from ex.move(_vacated_line(ex, held, lift, slow), "lift clear of the table")
    for slide in slides:
        yield from ex.move(_vacated_line(ex, held, slide, slow), f"draw {held} out along its length")


def _path_mm(lift: np.ndarray, slides: list[np.ndarray]) -> float:
    """How far the draw-out's legs go (x/y), for the record."""
    pts = [lift[:2, 3], *(g[:2, 3] for g in slides)]
    return round(float(sum(np.linalg.norm(b - a) for a, b in itertools.pairwise(pts))), 1)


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
    for centre, half, top_z in ex.spec(held).part_boxes(pose):
        free_to = top_z + hm.settings.table_band_mm
        mask = hm.box_mask(centre, half + hm.cell_mm / math.sqrt(2.0), psi)   # cells it touches
        solid = mask & hm.known & np.isnan(over_lo) & (top > free_to)
        over_lo[solid], base_top[solid] = free_to, hm.table_z
    vac = copy.copy(hm)
    vac.over_lo, vac.base_top = over_lo, base_top
    return world.with_height_map(vac)


ACTION = ActionDef(
    "RETREAT_Z", "Move straight up by a distance (never above the workspace ceiling).",
    common(distance_mm=Param("number", "how far to rise", "mm", "plan_bounds.retreat_mm",
                             default_key="defaults.retreat_mm", limit="limits.max_single_move_mm"),
           speed_mm_s=SPEED),
    retreat_z)
