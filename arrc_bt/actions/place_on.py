"""PLACE_ON: carry the held object above a target object, look again, and lower it onto (or into) it.

The target (a tray) does not have to be graspable or freshly seen to be carried to: its last estimate takes
the arm above it, and the look from there refines where to lower (vision gating for placing). The object
is lowered to ``clearance_mm`` above the target's surface (a container's floor), at the yaw that fits its
footprint best; the release is the OPEN_GRIPPER that follows.

How far a placement on the table may go from where the object was picked (``placement.table_window_mm``) and
how many reachable placements have their lowering checked (``placement.lowering_checks``) are in
``config/manipulation.yaml``. With ``away_from`` (the offline planner's move-aside after a collision refusal) a
placement on the table keeps from that object and from every object the rest of the plan approaches or places
onto what the tool needs to work there (the reach of the fingers, body or camera housing that would come down to
the put-down object's top), so what was in the way is out of it. Onto the table, an object that has not been
carried yet (it hangs over the table no higher than the release height: the move-aside after a refused draw-out
from under a shelf) is let go where it is (:func:`resting_here`, docs/PLACEMENT.md). A placement is chosen only
once the way to it passes the gates of the move that takes the arm there (:class:`Carry`): a spot the tray fits
but the arm cannot get to is passed over for one it can.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import HOVER, SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

#: The surface label of the table (``config/objects.yaml`` ``table``), a PLACE_ON target without a tag.
TABLE = "table"

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.objects import ObjectSpec
    from arrc_bt.placement import Occupant
    from arrc_bt.plan import Step
    from arrc_bt.world import ObjectEstimate


def place_on(ex: CellExecutor, step: Step) -> Script:
    """Carry above the target, look, lower onto the best-fitting placement."""
    held, dest = ex.held, step.target
    if held is None:                                 # before anything else: an empty hand is a refusal
        raise ActionFailed("nothing is held", FailureKind.REFUSED)
    if dest == TABLE:
        here = resting_here(ex, step)
        if here is not None:                         # not carried yet: let go where it is
            ex.placed[held] = here
            return
    est = ex.world.estimate(dest, ex.now())
    near = ex.tcp()[:2, 3].copy()                    # onto the table: near where it was picked
    hover, speed = float(step.params["hover_mm"]), float(step.params["speed_mm_s"])
    carried = f"carry {held} above {dest}"
    carry = Carry(ex, dest, lambda T: ex.travel_refusal(_raised(T, hover), speed, carried))
    # (an unobserved target is refused)
    place = table_pose(ex, step, near, carry) if dest == TABLE else place_pose(ex, step, est, carry)
    clearance = float(step.params["clearance_mm"])
    yield from carry.explained(place, ex.travel_above(_raised(place, hover), speed, carried))
    seen = yield from ex.observe(ex.settings.place_look_s)
    lower = min(speed, ex.settings.place_lower_speed_mm_s)
    lowered = f"lower {held} onto {dest}"
    way_down = Carry(ex, dest, lambda T: ex.line_refusal(T, lower, lowered))     # from the hover, straight to it
    if dest == TABLE:
        place = table_pose(ex, step, near, way_down)  # the look from above may have seen more of what is there
    elif any(o.label == dest for o in seen):
        place = place_pose(ex, step, ex.world.estimate(dest, ex.now()), way_down)
    else:
        ex.context.events.emit("place_unconfirmed", target=dest, age_s=round(ex.now() - est.last_seen, 2))
    x, y, z = place[:3, 3]
    ex.context.events.emit("place", target=dest, held=held, tcp_xyz_mm=[round(float(v), 1) for v in (x, y, z)],
                           yaw_deg=round(math.degrees(math.atan2(place[1, 0], place[0, 0])), 1))
    yield from way_down.explained(place, ex.move(ex.gated_line(place, lower), lowered))
    if ex.state.held is not None and ex.state.held.in_tcp is not None:
        ex.placed[held] = settled(ex.tcp() @ ex.state.held.in_tcp, clearance)
        T = ex.placed[held]
        ex.context.events.emit("placed_pose", target=dest, held=held, release_height_mm=round(clearance, 1),
                               xyz_mm=[round(float(v), 1) for v in T[:3, 3]],
                               yaw_deg=round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 1))


def resting_here(ex: CellExecutor, step: Step) -> np.ndarray | None:
    """Where the held object comes to rest if let go right here: when it still hangs over the table no higher
    than the step's release height (``clearance_mm``) and would stand there, else None.

    That is an object that has not been carried yet: the refusal of a move that makes room came as it was lifted
    or drawn out from where it lay (from under a shelf's plate, a bystander in the way of the draw-out). The
    table under it is its own place, or the free space the draw-out just swept through; the arm is already
    there. A search for another spot would have to lift it out from under the plate first (the very move that
    was refused), and the free-space search does not offer its own place under the plate (depth sees the plate
    over it). The event ``place_here`` says so."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.support import stability, table_support

    held = ex.state.held
    if held is None or held.in_tcp is None or held.label not in ex.objects:
        return None
    spec, table = ex.spec(held.label), ex.objects.table
    T_obj = ex.tcp() @ held.in_tcp
    corners = np.concatenate([p.corners_mm() for p in spec.all_parts()])
    lowest = float(np.min(corners @ T_obj[:3, :3].T[:, 2] + T_obj[2, 3]))
    height = lowest - table.top_z_mm
    if height > float(step.params["clearance_mm"]) + 1e-6:     # (below the top: resting there, its pose a bit off)
        return None
    T_rest = T_obj.copy()
    T_rest[2, 3] -= height
    m, support = manipulation(ex.config), table_support(table)
    st = stability(spec, np.linalg.inv(support.T) @ T_rest, support, min_fraction=m.placement.stack_support_fraction,
                   min_margin_mm=m.grasping.position_uncertainty_mm,
                   min_tip_deg=ex.config.success.resting_on.max_tilt_deg.default)
    if not st.ok:
        return None
    ex.context.events.emit("place_here", target=TABLE, held=held.label, height_mm=round(height, 1),
                           xyz_mm=[round(float(v), 1) for v in T_rest[:3, 3]],
                           reason="not carried yet: it hangs over the table no higher than its release height")
    return T_rest


def settled(T_released: np.ndarray, clearance_mm: float) -> np.ndarray:
    """Where an object let go ``clearance_mm`` above its surface comes to rest: the same x, y and yaw, on the
    surface. Recorded as the object's pose this run (an occupant, an obstacle) until a look sees it again; at
    the release height it stood taller than it is, and a neighbour's fingers then counted against it."""
    T = T_released.copy()
    T[2, 3] -= clearance_mm
    return T


def place_pose(ex: CellExecutor, step: Step, est: ObjectEstimate | None, carry: Carry | None = None) -> np.ndarray:
    """The best-fitting placement the arm can reach (IK, joint limits) from where it is; with ``carry``, the
    first whose way there it also clears (:func:`_first_placeable`).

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
    candidates = fit_in(ex.tcp(), held_spec, T_dest, dest, held_level(ex, held_spec)[0], d.place_yaw_step_deg,
                        d.place_yaw_count)
    known = _occupants(ex, step.target, T_dest)
    depth = _seen_in_depth(ex, dest, T_dest, known)
    more = _more_to_come(ex, step)
    if dest.container is not None and (known or depth or more):
        gap, opening = step.params["clearance_mm"], release_opening(ex, step)
        spots = beside(ex, held_spec, dest, T_dest, known + depth, pack=more, clearance_mm=gap, opening_mm=opening)
        if not spots and depth:
            # Depth cannot tell a thing on the floor from one above it (a shelf's plate overhanging the tray):
            # what only depth sees is avoided where there is room; else the free space is searched without it
            # and the tool's own check of each spot (_first_placeable) passes over those under the plate.
            ex.context.events.emit("place_depth_ignored", target=step.target, occupants=_names(depth))
            spots = beside(ex, held_spec, dest, T_dest, known, pack=more, clearance_mm=gap, opening_mm=opening)
        if not spots:
            raise ActionFailed(f"no free space in '{step.target}' for '{ex.state.held.label}' beside "
                               f"{', '.join(map(repr, _names(known + depth)))}", FailureKind.REFUSED)
        candidates = spots
    elif dest.container is not None:        # centred first; the free space spread out if the tool clears none
        candidates += beside(ex, held_spec, dest, T_dest, [], clearance_mm=step.params["clearance_mm"],
                             opening_mm=release_opening(ex, step))
    if dest.container is None:
        on_top = _on_top(ex, step.target, T_dest)
        if on_top:
            candidates = on_face(ex, held_spec, step.target, T_dest, on_top, step.params["clearance_mm"],
                                 release_opening(ex, step))
            if not candidates:
                raise ActionFailed(f"no free space on '{step.target}' for '{ex.state.held.label}' beside "
                                   f"{', '.join(map(repr, _names(on_top)))}", FailureKind.REFUSED)
        candidates = standing(ex, step.target, T_dest, candidates)
    for T in candidates:
        T[2, 3] = T_dest[2, 3] + surface + ex.held_below_mm() + step.params["clearance_mm"]
    tilt = held_level(ex, held_spec)[1]
    return _first_placeable(ex, step, [T @ tilt for T in candidates], carry)


def _first_placeable(ex: CellExecutor, step: Step, candidates: list[np.ndarray],
                     carry: Carry | None = None) -> np.ndarray:
    """The first candidate the arm reaches (clear of the joint limits first, then at their edge) whose lowering
    from above clears what the world knows (:func:`_lowering_clear`: beside a tall object already placed, one
    yaw puts the camera housing into it and another does not); else the first reachable one, else the first:
    the gate of the move then says why it cannot be done. The fingers opened for the release and rising from
    there must clear it too (:func:`_rise_clear`). A candidate whose column from the hover down is not clear
    for the tool as it is now, held object included (:func:`_column_clear`: under a shelf's plate the gripper
    body or the camera housing meets it, or the hover itself is in it), is passed over first, before it takes
    one of the ``placement.lowering_checks``; those passed over are tried last, as before, when none clears.

    With ``carry``, the candidate about to be chosen must also pass the gates of the way there
    (:class:`Carry`: the carry to its hover, or the straight move from the hover after the look); one refused
    is passed over for the next that clears its lowering; when none does, one whose lowering clears but not the
    rise of the open fingers (whose own gate judges them again) and whose way there passes; only when there is
    none is the choice as without it (its gate then refuses, and ``carry`` says what was tried)."""
    from arrc_bt.safety.collision import ToolModel

    released = ToolModel.build(ex.config, release_opening(ex, step))
    seen: dict[int, bool] = {}

    def clear(T: np.ndarray) -> bool:                   # looked at when first needed, once
        if id(T) not in seen:
            seen[id(T)] = _column_clear(ex, T, step.params["hover_mm"])
        return seen[id(T)]

    first: np.ndarray | None = None
    lowered: list[np.ndarray] = []
    reachable: list[np.ndarray] = []
    notes = carry.lowering if carry is not None else None
    for admit in (clear, lambda T: not clear(T)):
        low: list[np.ndarray] = []
        reach: list[np.ndarray] = []
        for T in _gated(ex, step, candidates, released, admit, low, reach, notes):
            if carry is None or carry.clears(T):
                return T
            first = T if first is None else first
        lowered, reachable = lowered + low, reachable + reach
    if carry is None:
        return first if first is not None else (lowered or reachable or candidates)[0]
    for T in lowered:
        if carry.clears(T):
            return T
    return carry.fallback(first if first is not None else (lowered or reachable or candidates)[0], candidates,
                          reachable)


def _gated(ex: CellExecutor, step: Step, candidates: list[np.ndarray], released: object, admit: Any,
           lowered: list[np.ndarray], reachable: list[np.ndarray],
           notes: list[str] | None = None) -> Iterator[np.ndarray]:
    """:func:`_first_placeable`'s search over the ``candidates`` that ``admit`` lets in: each whose lowering and
    rise clear, in order, looked at only when the one before is passed over; ``lowered`` gathers the reachable
    ones whose lowering clears (the rise not), ``reachable`` all the reachable ones, ``notes`` (when given) why
    each lowering checked was refused."""
    from arrc_bt.manipulation import manipulation

    checks = manipulation(ex.config).placement.lowering_checks
    margin = math.radians(ex.settings.place_yaw_step_deg)
    for inset in (margin, 0.0):
        for T in candidates:
            if not admit(T):
                continue
            above = _raised(T, step.params["hover_mm"])
            if not any(T is R for R in reachable) and _reachable(ex, (above, T), inset):
                if len(reachable) < checks and _lowering_clear(ex, above, T, step.params["speed_mm_s"], notes):
                    reachable.append(T)
                    if _rise_clear(ex, T, above, released):
                        yield T
                        continue
                    lowered.append(T)           # the retreat's own gate judges the open fingers again
                    continue
                reachable.append(T)


def _raised(T: np.ndarray, dz_mm: float) -> np.ndarray:
    """``T`` moved straight up ``dz_mm`` (a placement's hover)."""
    above = T.copy()
    above[2, 3] += dz_mm
    return above


class Carry:
    """The way to a placement, checked before the placement is chosen (:func:`_first_placeable`).

    The gates of the carry run only when it moves; a placement chosen on the tray's fit alone could be one the
    arm cannot get to (a long held object that meets a shelf's plate on the way down to the hover, a hover
    beside a tall thing) while another spot or yaw on the tray can be reached. ``refusal(T)`` plans the way to
    the placement ``T`` with the same gates as the move (nothing moves) and says why it is refused (None: it
    passes). Only the candidate about to be chosen is asked, the next only when it is refused, so an open scene
    pays for one carry's planning. The gates still run at the move: this is a preference, never a bypass.
    """

    def __init__(self, ex: CellExecutor, dest: str, refusal: Callable[[np.ndarray], str | None]):
        self.ex, self.dest, self.refusal = ex, dest, refusal
        self.refused: list[tuple[np.ndarray, str]] = []     # the placements whose way there was refused, and why
        self.lowering: list[str] = []                       # why each lowering checked was refused
        self.dead_end: tuple[np.ndarray, int, int] | None = None   # chosen with no way found; candidates, reachable

    def clears(self, T: np.ndarray) -> bool:
        """Whether the way to ``T`` passes; a refusal is kept, and written to the record (``place_carry_refused``:
        the placement passed over and why)."""
        why = self.refusal(T)
        if why is not None:
            self.refused.append((T, why))
            self.ex.context.events.emit("place_carry_refused", target=self.dest,
                                        tcp_xyz_mm=[round(float(v), 1) for v in T[:3, 3]],
                                        yaw_deg=round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 1), reason=why)
        return why is None

    def fallback(self, T: np.ndarray, candidates: list[np.ndarray], reachable: list[np.ndarray]) -> np.ndarray:
        """``T``, chosen with no placement found whose lowering and way there pass: noted for the refusal."""
        self.dead_end = (T, len(candidates), len(reachable))
        return T

    def explained(self, place: np.ndarray, script: Script) -> Script:
        """Run the move to ``place``; when it is refused and ``place`` was chosen with no way there found, the
        refusal also says how many placements were tried and what blocked them."""
        try:
            yield from script
        except ActionFailed as err:
            if self.dead_end is None or self.dead_end[0] is not place:
                raise
            raise ActionFailed(f"{err.reason}; {self.summary()}", err.kind) from None

    def summary(self) -> str:
        """How many placements on the destination were tried, and what blocked them (each blocker once)."""
        assert self.dead_end is not None
        _, n, reached = self.dead_end

        def why(count: int, what: str, reasons: list[str]) -> list[str]:
            blockers = list(dict.fromkeys(_blocker(r) for r in reasons))
            return [f"{what} of {count} refused ({'; '.join(blockers)})"] if count else []

        tried = len(self.lowering) + len(self.refused)
        parts = [*why(len(self.refused), "the way to the hover", [r for _, r in self.refused]),
                 *why(len(self.lowering), "the lowering", self.lowering)]
        if reached > tried:
            parts.append(f"{reached - tried} not tried (placement.lowering_checks)")
        if n > reached:
            parts.append(f"{n - reached} out of the arm's reach")
        return f"{tried} of {n} placements on '{self.dest}' tried: {', '.join(parts)}"


def _blocker(why: str) -> str:
    """What a refusal of a move says blocked it: the part and the obstacle of a collision (``... would put the
    held screwdriver 3 mm into an untagged overhang ... at``), else the refusal itself."""
    import re

    hit = re.search(r"would put the (.+?) (?:\d+ mm into|within \d+ mm of) (.+?) at \(", why)
    return f"the {hit.group(1)} met {hit.group(2)}" if hit else why


def _column_clear(ex: CellExecutor, T: np.ndarray, hover_mm: float) -> bool:
    """Whether the tool as it is now (the jaws on the held object, :meth:`CellExecutor.tool`) clears the known
    world at the hover ``hover_mm`` above ``T`` and all the way straight down to ``T``: a cheap look
    (:func:`~arrc_bt.safety.collision.tool_contact`, no path planned) at what the lowering's gate will check,
    which also sees a hover inside an obstacle (the gate lets a move that leaves a contact start in it)."""
    from arrc_bt.safety.collision import tool_contact

    return tool_contact(_column(T, hover_mm), ex.tool(), ex.obstacles()) is None


def _column(T: np.ndarray, rise_mm: float) -> np.ndarray:
    """TCP poses from ``T`` straight up ``rise_mm``, about 8 mm apart."""
    poses = []
    for dz in np.linspace(0.0, rise_mm, max(2, math.ceil(rise_mm / 8.0) + 1)):
        P = T.copy()
        P[2, 3] += dz
        poses.append(P)
    return np.array(poses)


def _rise_clear(ex: CellExecutor, T: np.ndarray, above: np.ndarray, released: object) -> bool:
    """Whether the gripper with its jaws at the release opening (``released``: a
    :class:`~arrc_bt.safety.collision.ToolModel`, nothing held) clears the known world at the release pose ``T``
    and on the way straight up to ``above``: the retreat after the release, whose own gate checks it again."""
    from arrc_bt.safety.collision import tool_contact

    return tool_contact(_column(T, float(above[2, 3] - T[2, 3])), released, ex.obstacles()) is None


def _lowering_clear(ex: CellExecutor, above: np.ndarray, T: np.ndarray, speed: float,
                    notes: list[str] | None = None) -> bool:
    """Whether the straight lowering from ``above`` to ``T`` passes the gate (its swept volume included) as the
    world stands now; False when it cannot be planned at all. Why not is added to ``notes`` when given."""
    from arrc_bt.safety import Refusal, gate_linear

    res = kin.ik(above, ex.q(), ex.offset)
    if not res.ok:
        if notes is not None:
            notes.append(f"the hover is out of reach: {res.reason}")
        return False
    try:
        gate_linear(res.q, T, ex.config, min(speed, ex.settings.place_lower_speed_mm_s), ex.offset,
                    envelope=ex.envelope(), floor_z_mm=ex.floor_z_mm, mode=ex.mode, swept=ex.swept())
    except Refusal as err:
        if notes is not None:
            notes.append(str(err))
        return False
    return True


def table_pose(ex: CellExecutor, step: Step, near_xy: np.ndarray, carry: Carry | None = None) -> np.ndarray:
    """A placement on the table itself: the free spot nearest ``near_xy`` (where the object was picked) that keeps
    ``placement.gap_mm`` to every object the world knows, what this run placed and what depth sees standing
    there (:func:`arrc_bt.placement.surface_spots`), the held object standing upright on it
    (:func:`arrc_bt.safety.support.stability` on the table's top), and the arm able to reach it.

    Raises:
        ActionFailed: ``refused`` with no free spot within ``placement.table_window_mm`` of it, or none it would
            stand at.
    """
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import surface_spots
    from arrc_bt.safety.support import stability, table_support

    assert ex.state.held is not None
    label, m, d = ex.state.held.label, manipulation(ex.config), ex.settings
    held = ex.spec(label)
    T_tcp_obj = held_level(ex, held)[0]
    box, centre = _placement_box(ex, held, T_tcp_obj, release_opening(ex, step))
    lo, hi = _table_region(ex)
    occupants = _table_occupants(ex, label, lo, hi) + _keep_clear(ex, step, label)
    yaw_now = math.atan2(ex.tcp()[1, 0], ex.tcp()[0, 0])
    yaws = [yaw_now + math.radians(d.place_yaw_step_deg * k) for k in range(d.place_yaw_count)]
    footprints = [(y, (box - centre) @ _tcp_xy(y).T) for y in yaws]
    spots = []
    reach = m.placement.table_window_mm
    # Near first; farther only when nothing is near. Something moved out of the way may go anywhere on the
    # reachable table: near its old place is near the move it blocked.
    windows = (reach / 2, reach, *((float(np.max(hi - lo)),) if step.params.get("away_from") else ()))
    for window in windows:
        spots = surface_spots(footprints, near_xy, lo, hi, occupants, max(m.placement.cell_mm, 10.0),
                              m.placement.gap_mm, window)
        if spots:
            break
    ex.context.events.emit("place_free_space", target=TABLE, occupants=_names(occupants),
                           clearance_mm=round(spots[0].clearance_mm, 1) if spots else None)
    if not spots:
        where = "anywhere on the table" if len(windows) > 2 else (
            f"within {reach:g} mm of ({near_xy[0]:.0f}, {near_xy[1]:.0f}) mm")
        raise ActionFailed(f"no free spot on the table for '{label}' {where} beside "
                           f"{', '.join(map(repr, _names(occupants))) or 'nothing'}", FailureKind.REFUSED)
    table = ex.objects.table
    support = table_support(table)
    z = table.top_z_mm + ex.held_below_mm() + step.params["clearance_mm"]
    candidates = []
    for sp in spots:
        T = kin.down_pose((0.0, 0.0, z), math.degrees(sp.yaw))
        T[:2, 3] = sp.xy - _tcp_xy(sp.yaw) @ centre
        T_rest = T.copy()
        T_rest[2, 3] = table.top_z_mm + ex.held_below_mm()
        st = stability(held, np.linalg.inv(support.T) @ T_rest @ T_tcp_obj, support,
                       min_fraction=m.placement.stack_support_fraction,
                       min_margin_mm=m.grasping.position_uncertainty_mm,
                       min_tip_deg=ex.config.success.resting_on.max_tilt_deg.default)
        if st.ok:
            candidates.append(T)
    if not candidates:
        raise ActionFailed(f"'{label}' would not stand on the table: {st.why}", FailureKind.REFUSED)
    tilt = held_level(ex, held)[1]
    return _first_placeable(ex, step, [T @ tilt for T in candidates], carry)


def held_level(ex: CellExecutor, held: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
    """How the held object sits in a top-down TCP frame, and the tilt back to the real tool (identity unless it
    was taken with a pitched grasp: :func:`arrc_bt.grasping.level_hold`). Placements are worked out for a TCP
    pointing straight down, so that the object is set down as it stood; the pose commanded is that pose
    ``@ tilt``. The pitch is the tool's at the grasp (the grasp pose the descent went to), not now: an arc view
    on the way tilts the camera, not the hold. Without a recorded hold, the object's declared grasp."""
    from arrc_bt import grasping

    assert ex.state.held is not None
    if ex.state.held.in_tcp is None:
        return np.linalg.inv(held.grasp_in_object()), np.eye(4)
    grasp = ex.state.target(ex.state.held.label).grasp
    if grasp is None:
        return ex.state.held.in_tcp, np.eye(4)
    return grasping.level_hold(ex.state.held.in_tcp, np.asarray(grasp)[:3, :3])


def release_opening(ex: CellExecutor, step: Step | None) -> float:
    """The jaw opening of the release that follows this placement: the next ``OPEN_GRIPPER`` of the plan, as
    it will open (:func:`arrc_bt.actions.open_gripper.release_width`: its ``width_mm`` if at least just wide
    enough, else just wide enough); just wide enough when the plan has no release after it."""
    from arrc_bt.actions.open_gripper import release_width

    plan = ex.state.plans[-1] if ex.state.plans else None
    given = None
    if step is not None and plan is not None and step.index < len(plan.steps) and plan.steps[step.index] is step:
        after = next((s for s in plan.steps[step.index + 1:] if s.action == "OPEN_GRIPPER"), None)
        given = after.params.get("width_mm") if after is not None else None
    return release_width(ex, given)


def _placement_box(ex: CellExecutor, held: ObjectSpec, T_tcp_obj: np.ndarray,
                   opening_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The held footprint with the fingers around it open to the release's ``opening_mm``, and its centre, TCP
    frame: the rectangle is the bounding box in the object's own frame (a grasp a few degrees off the object's
    axes does not inflate a 230 mm screwdriver's box past the tray's length), its corners mapped into the TCP
    frame."""
    from arrc_bt.placement import finger_reach_mm, placement_box

    finger_tcp = placement_box(np.zeros((1, 2)), finger_reach_mm(ex.config, opening_mm))   # the open fingers
    T_obj_tcp = np.linalg.inv(T_tcp_obj)
    finger_obj = finger_tcp @ T_obj_tcp[:2, :2].T + T_obj_tcp[:2, 3]
    box_obj = placement_box(held.footprint_corners_mm(), (0.0, 0.0))
    pts = np.vstack([box_obj, finger_obj])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    rect = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    box = rect @ T_tcp_obj[:2, :2].T + T_tcp_obj[:2, 3]
    return box, box.mean(axis=0)


def _table_region(ex: CellExecutor) -> tuple[np.ndarray, np.ndarray]:
    """The table top inside the workspace's x/y (base frame), the region a placement on the table may use."""
    t, ws = ex.objects.table, ex.config.limits.workspace_mm
    c, h = np.asarray(t.center_xy_mm, float), np.asarray(t.size_mm[:2], float) / 2.0
    return np.maximum(c - h, [ws.x[0], ws.y[0]]), np.minimum(c + h, [ws.x[1], ws.y[1]])


def _table_occupants(ex: CellExecutor, held: str, lo: np.ndarray, hi: np.ndarray) -> list[Occupant]:
    """What stands on the table, base frame: every object the world knows (seen, or placed by this run), and
    what depth sees there that no known object explains (each thing counted once)."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import depth_occupants, occupant

    poses = {label: T for label, T in ex.placed.items() if label != held}
    for label in ex.world.labels():
        est = ex.world.estimate(label, ex.now())
        if label == held or est is None or label not in ex.objects or ex.objects[label].tag is None:
            continue
        poses[label] = ex.object_pose(label, est)
    known = [occupant(label, T, *ex.objects[label].bounds_mm()) for label, T in poses.items()]
    hm = ex.world.height_map
    if hm is None:
        return known
    # Depth seen before the pick still shows the held object where it stood (the world forgets a held object;
    # the task state keeps where it was grasped), and the objects this run put down elsewhere where they stood:
    # those places are free now.
    gone = ex.world.estimate(held, ex.now())
    picked = ex.state.target(held).pose if gone is None else ex.object_pose(held, gone)
    emptied = dict(ex.vacated_places(held))
    if picked is not None:
        emptied[held] = picked
    ghost = [occupant(label, T, *ex.objects[label].bounds_mm()) for label, T in emptied.items()
             if label in ex.objects]
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    floor = ex.objects.table.top_z_mm + hm.settings.table_band_mm
    mask = hm.box_mask(centre, half, 0.0) & hm.known & (np.nan_to_num(hm.top, nan=-np.inf) > floor)
    gx, gy = hm.cell_centres()
    margin = 2 * hm.cell_mm + manipulation(ex.config).grasping.position_uncertainty_mm
    return known + depth_occupants(np.c_[gx[mask], gy[mask]], hm.cell_mm, known=known + ghost, margin_mm=margin,
                                   where="on the table")


def _keep_clear(ex: CellExecutor, step: Step, held: str) -> list[Occupant]:
    """With ``away_from`` (an object moved aside): the footprints of that object and of every object the rest
    of the plan approaches, grasps or places onto, each grown by what the tool needs to work there beside the
    held object once it stands on the table (:func:`arrc_bt.placement.work_clearance_mm`: the reach of the
    fingers, the gripper body or the camera housing, whichever comes down to the held object's top at that
    object's lowest grasp or release; the free-space search keeps ``placement.gap_mm`` from an occupant
    already); none otherwise. Only objects the world knows the pose of count."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import Occupant, occupant, work_clearance_mm

    away = step.params.get("away_from")
    if not away:
        return []
    plan = ex.state.plans[-1] if ex.state.plans else None
    later = plan.steps[step.index + 1:] if plan is not None and step.index < len(plan.steps) else []
    s = manipulation(ex.config).placement
    top = ex.objects.table.top_z_mm + ex.spec(held).height_mm()          # the held object, standing on the table
    parts = _tool_parts(ex.config)
    out: list[Occupant] = []
    for label, above in _work_heights(ex, away, later, held).items():
        T = ex.placed.get(label)
        if T is None:
            est = ex.world.estimate(label, ex.now())
            T = ex.object_pose(label, est) if est is not None else None
        if T is None:
            continue
        reach, part = work_clearance_mm(parts, float(T[2, 3]) + above, top, s.gap_mm)
        if label == away and _put_back(ex, label):          # the held object itself sweeps it, whatever the tool
            out.append(_draw_out_lane(ex, label, T, reach - s.gap_mm, held))
        if part is None:
            continue                          # the tool passes above it there: the gap alone (an occupant already)
        occ = occupant(label, T, *ex.objects[label].bounds_mm())
        out.append(Occupant(f"{label} (kept {reach:.0f} mm clear for the {part}: '{held}' is moved out of its way)",
                            occ.centre, occ.rotation, occ.half + max(0.0, reach - s.gap_mm), occ.top_mm))
    return out


def _put_back(ex: CellExecutor, label: str) -> bool:
    """Whether ``label`` was let go where it had been picked (:func:`resting_here`): the move it was making and a
    bystander blocked is the one out of its place (the draw-out from under a shelf)."""
    from arrc_bt.manipulation import manipulation

    T, picked = ex.placed.get(label), getattr(ex.state.target(label), "pose", None)
    near = manipulation(ex.config).grasping.position_uncertainty_mm
    return T is not None and picked is not None and float(np.linalg.norm(T[:2, 3] - picked[:2, 3])) <= near


def _draw_out_lane(ex: CellExecutor, label: str, T: np.ndarray, grow_mm: float, held: str) -> Occupant:
    """The lane an object put back under a shelf will be drawn out along once it is picked again: its footprint
    swept ``overhang_extract_mm`` the way RETREAT_Z first tries (from its tag towards its grasp point, along the
    object), grown by ``grow_mm`` for the tool that rides along. A bystander moved out of that way and
    put down near where it stood stayed in it (``family_occluded`` seed 11: the box moved 25 mm, and the
    draw-out met it again)."""
    from arrc_bt.placement import Occupant

    spec = ex.spec(label)
    lo, hi = spec.bounds_mm()
    way = spec.grasp_in_object()[:2, 3] - spec.tag_in_object()[:2, 3]
    d = way / np.linalg.norm(way) if np.linalg.norm(way) > 1e-6 else np.array([1.0, 0.0])
    across = np.array([-d[1], d[0]])
    corners = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    swept = np.vstack([corners, corners + d * ex.settings.overhang_extract_mm])
    a, b = swept @ d, swept @ across
    middle = d * (a.min() + a.max()) / 2 + across * (b.min() + b.max()) / 2
    R = T[:2, :2] @ np.c_[d, across]
    half = np.array([a.max() - a.min(), b.max() - b.min()]) / 2 + max(0.0, grow_mm)
    return Occupant(f"the way {label} is drawn out ('{held}' is moved out of it)", T[:2, :2] @ middle + T[:2, 3], R,
                    half, float(T[2, 3] + hi[2]))


def _work_heights(ex: CellExecutor, away: str, later: list[Step], held: str) -> dict[str, float]:
    """How low (mm above each object's base) the TCP goes at the objects the rest of the plan works at: the
    lowest feasible top-down grasp of what it grasps; at a destination its surface plus the grasp height of what
    is then held and the step's clearance. ``away`` with no later step: at its base (every part counts)."""
    out: dict[str, float] = {}
    holding: str | None = None

    def keep(label: str | None, z: float) -> None:
        if label and label not in (held, TABLE) and label in ex.objects:
            out[label] = min(z, out.get(label, math.inf))

    for s in later:
        label = s.params.get("target")
        if s.action in ("APPROACH_OBJECT", "DESCEND_TO_GRASP") and label in ex.objects:
            keep(label, _lowest_grasp_mm(ex, label))
            holding = label if s.action == "DESCEND_TO_GRASP" else holding
        elif s.action == "PLACE_ON" and label in ex.objects:
            dest = ex.spec(label)
            surface = dest.container.floor_mm if dest.container is not None else dest.height_mm()
            below = _lowest_grasp_mm(ex, holding) if holding in ex.objects else 0.0
            keep(label, surface + below + float(s.params.get("clearance_mm") or 0.0))
    if away not in out:
        keep(away, 0.0)
    return out


def _lowest_grasp_mm(ex: CellExecutor, label: str) -> float:
    """The lowest TCP height above its base of the feasible top-down grasps of ``label`` (0 when none)."""
    from arrc_bt import grasping

    heights = [g.height_mm for g in grasping.grasps(ex.spec(label), ex.config)
               if g.feasible and abs(getattr(g, "pitch_deg", 0.0)) < 1e-6]
    return min(heights, default=0.0)


def _tool_parts(config: Any) -> list[Any]:
    """The fingers at the full stroke, the gripper body and the camera housing as
    :class:`~arrc_bt.placement.ToolPart` (the collision model's geometry; its TCP frame's z points down)."""
    from arrc_bt.placement import ToolPart
    from arrc_bt.safety.collision import ToolModel

    tool = ToolModel.build(config, float(config.gripper.stroke_mm[1]))
    parts = []
    for i, name in enumerate(tool.names):
        p = tool.points[tool.part == i]
        parts.append(ToolPart(name, -float(p[:, 2].max()), float(np.hypot(p[:, 0], p[:, 1]).max())))
    return parts


def _reachable(ex: CellExecutor, poses: tuple[np.ndarray, ...], inset_rad: float) -> bool:
    """IK for each pose in turn from the last (the arm's joints first), the turning joints ``inset_rad`` inside
    their limits.

    J1, J4 and J6 turn two full turns and wind up: after a grasp from an arc-scan view J6 can sit near its
    limit, and a placement whose IK puts it at the edge passed this check within the solver's tolerance, then
    failed the gate of the carry's next leg. One yaw step of room (``place_yaw_step_deg``) is asked for first;
    another yaw usually fits as well.
    """
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    turning = (hi - lo) >= 4 * math.pi - 1e-6
    limits = np.stack([lo + inset_rad * turning, hi - inset_rad * turning], axis=1)
    q = ex.q()
    for P in poses:
        res = kin.ik(P, q, ex.offset, limits=limits)
        if not res.ok:
            return False
        q = res.q
    return True


def standing(ex: CellExecutor, dest: str, T_dest: np.ndarray, candidates: list[np.ndarray]) -> list[np.ndarray]:
    """The placements onto a surface object's top at which the held object would stand, the steadiest first
    (:func:`arrc_bt.safety.support.stability`: its footprint on the face, its centre of mass inside the contact
    by the placement's position uncertainty, not tipping before a tilt of ``resting_on.max_tilt_deg``).

    Raises:
        ActionFailed: ``refused`` when it would stand at none, with the numbers of the best one.
    """
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.support import object_support, stability

    assert ex.state.held is not None
    label = ex.state.held.label
    held = ex.spec(label)
    m = manipulation(ex.config)
    support = object_support(dest, ex.spec(dest), T_dest)
    in_tcp = held_level(ex, held)[0]
    T_inv = np.linalg.inv(T_dest)
    judged = [(T, stability(held, T_inv @ T @ in_tcp, support, min_fraction=m.placement.stack_support_fraction,
                            min_margin_mm=m.grasping.position_uncertainty_mm,
                            min_tip_deg=ex.config.success.resting_on.max_tilt_deg.default)) for T in candidates]
    stable = sorted((j for j in judged if j[1].ok), key=lambda j: -j[1].tip_deg)
    best = stable[0][1] if stable else max((j[1] for j in judged), key=lambda st: (st.support_fraction, st.tip_deg))
    ex.context.events.emit("place_stability", target=dest, held=label, stands=bool(stable),
                           support_fraction=best.support_fraction, com_margin_mm=best.com_margin_mm,
                           com_height_mm=best.com_height_mm, tip_deg=best.tip_deg)
    if not stable:
        raise ActionFailed(f"'{label}' would not stand on '{dest}': {best.why}", FailureKind.REFUSED)
    return [T for T, _ in stable]


def _occupants(ex: CellExecutor, dest: str, T_dest: np.ndarray) -> list[Occupant]:
    """The objects standing inside the container ``dest``: those the world model sees there, and those this run
    placed there and has not seen since (a tag hidden from the look above); none for a plain surface. What only
    depth sees there is :func:`_seen_in_depth`."""
    from arrc_bt.placement import inside, occupant

    spec = ex.spec(dest)
    if spec.container is None:
        return []
    half = np.asarray(spec.container.inner_size_mm, float) / 2.0
    poses = {label: T for label, T in ex.placed.items() if label not in (dest, ex.held)}   # what this run put there
    for label in ex.world.labels():
        est = ex.world.estimate(label, ex.now())
        if label in (dest, ex.held) or est is None or label not in ex.objects or ex.objects[label].tag is None:
            continue
        poses[label] = ex.object_pose(label, est)                   # seen: where it is now
    out = []
    for label, T in poses.items():
        lo, hi = ex.objects[label].bounds_mm()
        occ = occupant(label, np.linalg.inv(T_dest) @ T, lo, hi)
        if inside(occ, half):
            out.append(occ)
    return out


def _on_top(ex: CellExecutor, dest: str, T_dest: np.ndarray) -> list[Occupant]:
    """What already stands on the top face of the surface object ``dest`` (a box's lid), in its frame: the
    objects this run placed there and those the world model sees there, whose base is within
    ``placement.gap_mm`` of the face's height and whose footprint overlaps the face."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import occupant
    from arrc_bt.safety.support import object_support

    spec = ex.spec(dest)
    face = object_support(dest, spec, T_dest)
    lo, hi = np.asarray(face.face[:2], float), np.asarray(face.face[2:], float)
    poses = {label: T for label, T in ex.placed.items() if label not in (dest, ex.held)}
    for label in ex.world.labels():
        est = ex.world.estimate(label, ex.now())
        if label in (dest, ex.held) or est is None or label not in ex.objects or ex.objects[label].tag is None:
            continue
        poses[label] = ex.object_pose(label, est)
    gap = manipulation(ex.config).placement.gap_mm
    out = []
    for label, T in poses.items():
        local = np.linalg.inv(T_dest) @ T
        if abs(local[2, 3] - face.top_z) > gap:
            continue
        occ = occupant(label, local, *ex.objects[label].bounds_mm())
        if ((occ.centre + occ.half >= lo) & (occ.centre - occ.half <= hi)).all():
            out.append(occ)
    return out


def on_face(ex: CellExecutor, held: ObjectSpec, dest: str, T_dest: np.ndarray, occupants: list[Occupant],
            clearance_mm: float, opening_mm: float) -> list[np.ndarray]:
    """Down-pointing TCP poses that set the held object on ``dest``'s top face beside what already stands there
    (:func:`arrc_bt.placement.face_spots`: ``placement.gap_mm`` to each occupant, the fingers open to
    ``opening_mm`` counting against those that reach up to them); the stability check then keeps those at
    which it stands. Event ``place_free_space`` names the occupants."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import Fingers, face_spots
    from arrc_bt.safety.support import object_support

    assert ex.state.held is not None
    s = manipulation(ex.config).placement
    T_tcp_obj = held_level(ex, held)[0]
    in_tcp, centre = _placement_box(ex, held, T_tcp_obj, opening_mm)
    body = (T_tcp_obj @ np.c_[held.footprint_corners_mm(), np.zeros(4), np.ones(4)].T).T[:, :2]
    R_dest, here = T_dest[:2, :2], ex.tcp()
    yaws = _yaws(ex, here, math.atan2(T_dest[1, 0], T_dest[0, 0]), T_tcp_obj)
    face = object_support(dest, ex.spec(dest), T_dest)
    low = face.top_z + ex.held_below_mm() + clearance_mm - ex.config.gripper.finger_below_tcp_mm
    fingers = Fingers([(body - centre) @ _tcp_xy(y).T @ R_dest for y in yaws], low, None, s.gap_mm)
    footprints = [(y, (in_tcp - centre) @ _tcp_xy(y).T @ R_dest) for y in yaws]
    spots = face_spots(footprints, np.asarray(face.face[:2]), np.asarray(face.face[2:]), occupants, s.cell_mm,
                       s.gap_mm, fingers)
    ex.context.events.emit("place_free_space", target=dest, occupants=_names(occupants),
                           clearance_mm=round(spots[0].clearance_mm, 1) if spots else None)
    return _spot_poses(spots, here, T_dest, R_dest, centre)


def _seen_in_depth(ex: CellExecutor, spec: ObjectSpec, T_dest: np.ndarray,
                   known: list[Occupant] = ()) -> list[Occupant]:  # type: ignore[assignment]
    """What the run's depth height map (:mod:`arrc_bt.height_map`) sees standing on the container's floor, tags
    or not (:func:`arrc_bt.placement.depth_occupants`); none before any depth was mapped. The cells along the
    walls are left out (a wall's top is not an occupant), and so is anything within the map's table band of
    the floor; so are the cells of ``known`` occupants (each counted once)."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import depth_occupants

    hm = ex.world.height_map
    if hm is None or spec.container is None:
        return []
    half = np.asarray(spec.container.inner_size_mm, float) / 2.0 - 1.5 * hm.cell_mm
    if (half <= 0).any():
        return []
    yaw = math.degrees(math.atan2(T_dest[1, 0], T_dest[0, 0]))
    floor = T_dest[2, 3] + spec.container.floor_mm + hm.settings.table_band_mm
    mask = hm.box_mask(T_dest[:2, 3], half, yaw) & hm.known & (np.nan_to_num(hm.top, nan=-np.inf) > floor)
    gx, gy = hm.cell_centres()
    cells = (np.c_[gx[mask], gy[mask]] - T_dest[:2, 3]) @ T_dest[:2, :2]          # into the container frame
    margin = 2 * hm.cell_mm + manipulation(ex.config).grasping.position_uncertainty_mm if known else 0.0  # + smear
    return depth_occupants(cells, hm.cell_mm, known=known, margin_mm=margin)


def _more_to_come(ex: CellExecutor, step: Step) -> bool:
    """Whether a later step of the current plan places something else into the same destination."""
    plan = ex.state.plans[-1] if ex.state.plans else None
    if plan is None or step.index >= len(plan.steps) or plan.steps[step.index] is not step:
        return False
    return any(s.action == step.action and s.target == step.target for s in plan.steps[step.index + 1:])


def _yaws(ex: CellExecutor, here: np.ndarray, yaw_dest: float, T_tcp_obj: np.ndarray) -> list[float]:
    """The placement yaws tried: every ``place_yaw_step_deg`` from the TCP's, and the four that square the held
    object's own axes with the destination's sides (a long object fills a tray only along its side, at any tray
    yaw and whatever yaw it was grasped at). A down-pointing TCP at yaw ``y`` mirrors its frame, so an axis at
    ``phi`` in the TCP frame points at ``y - phi`` in the base frame."""
    d = ex.settings
    yaw_now = math.atan2(here[1, 0], here[0, 0])
    phi = math.atan2(T_tcp_obj[1, 0], T_tcp_obj[0, 0])
    return [*(yaw_dest + phi + k * math.pi / 2 for k in range(4)),
            *(yaw_now + math.radians(d.place_yaw_step_deg * k) for k in range(d.place_yaw_count))]


def beside(ex: CellExecutor, held: ObjectSpec, dest: ObjectSpec, T_dest: np.ndarray,
           occupants: list[Occupant], pack: bool = False, clearance_mm: float = 0.0,
           opening_mm: float | None = None) -> list[np.ndarray]:
    """Down-pointing TCP poses that set the held object's footprint, and the fingers around it open to
    ``opening_mm`` (the release's; default the full stroke), in the
    container's free space, the most clearance first (:func:`arrc_bt.placement.free_spots`); only those keeping
    ``placement.gap_mm`` to the walls and to what is there. With ``pack`` (more objects will follow) the free
    spot pushed furthest towards a wall comes first, leaving the rest of it free. The event
    ``place_free_space`` names the occupants and the clearance found."""
    from arrc_bt.manipulation import manipulation
    from arrc_bt.placement import Fingers, free_spots

    s = manipulation(ex.config).placement
    assert dest.container is not None and ex.state.held is not None
    opening_mm = float(ex.config.gripper.max_width_mm) if opening_mm is None else opening_mm
    T_tcp_obj = held_level(ex, held)[0]
    in_tcp, centre = _placement_box(ex, held, T_tcp_obj, opening_mm)
    body = (T_tcp_obj @ np.c_[held.footprint_corners_mm(), np.zeros(4), np.ones(4)].T).T[:, :2]
    R_dest = T_dest[:2, :2]
    here = ex.tcp()
    yaws = _yaws(ex, here, math.atan2(T_dest[1, 0], T_dest[0, 0]), T_tcp_obj)
    footprints = [(y, (in_tcp - centre) @ _tcp_xy(y).T @ R_dest) for y in yaws]
    low = dest.container.floor_mm + ex.held_below_mm() + clearance_mm - ex.config.gripper.finger_below_tcp_mm
    fingers = Fingers([(body - centre) @ _tcp_xy(y).T @ R_dest for y in yaws], low,
                      dest.container.wall_height_mm, s.gap_mm)
    half = np.asarray(dest.container.inner_size_mm, float) / 2.0
    spots = [sp for sp in free_spots(footprints, half, occupants, s.cell_mm, pack=s.gap_mm if pack else None,
                                     fingers=fingers, spread=(s.spread_spots, s.gap_mm),
                                     prefer_yaw=math.atan2(here[1, 0], here[0, 0]))   # no turn as it is lowered
             if sp.clearance_mm >= s.gap_mm]
    ex.context.events.emit("place_free_space", occupants=_names(occupants),
                           clearance_mm=round(spots[0].clearance_mm, 1) if spots else None)
    return _spot_poses(spots, here, T_dest, R_dest, centre)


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


def _names(occupants: list[Occupant]) -> list[str]:
    """The occupants' labels, each once (what depth sees of one thing may be several rectangles)."""
    return list(dict.fromkeys(o.label for o in occupants))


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
           speed_mm_s=SPEED,
           away_from=target("onto the table only: an object (and the rest of the plan's) to keep clear of, "
                            "as far as the tool needs to work there: moving a blocker aside", required=False)),
    place_on, success=_placed)


def _spot_poses(spots: list[Any], here: np.ndarray, T_dest: np.ndarray, R_dest: np.ndarray,
                centre: np.ndarray) -> list[np.ndarray]:
    """The TCP poses (at the current height) that put the placement box's centre on each free spot of a face or
    a container's floor, in the destination's frame."""
    poses = []
    for sp in spots:
        T = kin.down_pose((0.0, 0.0, here[2, 3]), math.degrees(sp.yaw))
        T[:2, 3] = T_dest[:2, 3] + R_dest @ sp.xy - _tcp_xy(sp.yaw) @ centre
        poses.append(T)
    return poses
