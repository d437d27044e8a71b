"""Free space in a container: where a held object fits beside what is already there.

With the container empty a placement is centred (``PLACE_ON``'s :func:`~arrc_bt.actions.place_on.fit_in`).
With objects already in it ("put the bottle and the box on the tray": the box must not be lowered onto the
bottle), the footprint of the held object is searched over a grid of positions (``config/manipulation.yaml``
``placement.cell_mm``) and the placement yaws, and ranked by its clearance: the least of its margin to the
walls and its gap to every object the world model sees inside the container. A placement is free when that
clearance is at least ``placement.gap_mm``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from arrc_bt.config import Config
    from arrc_bt.objects import ObjectSpec


@dataclass(frozen=True)
class Occupant:
    """An object standing in the container: its footprint rectangle in the container frame."""

    label: str
    centre: np.ndarray          # (2,) mm
    rotation: np.ndarray        # (2, 2): its x/y axes in the container frame
    half: np.ndarray            # (2,) half sizes, mm
    top_mm: float = math.inf    # the height of its top in the frame of its footprint (unknown: as tall as any)

    def corners(self) -> np.ndarray:
        signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
        return self.centre + (signs * self.half) @ self.rotation.T


@dataclass(frozen=True)
class Spot:
    """A placement: the footprint centre's position in the container frame, the TCP yaw, the clearance."""

    xy: np.ndarray
    yaw: float
    clearance_mm: float


@dataclass(frozen=True)
class Fingers:
    """Where the open fingers are while a held object is released: the placement box (:func:`placement_box`)
    counts against an occupant or the walls only if they reach up to the fingers. A bottle held at its neck
    opens its fingers 180 mm above the floor, over a box beside it; a screwdriver's open at its own height.

    Attributes:
        bodies: per candidate yaw (as the footprints), the held object's own footprint corners, relative to the
            same centre as its placement box.
        low_mm: the fingers' lowest point at the release, in the frame of the occupants' tops.
        wall_top_mm: the container's wall tops in that frame (None: no walls, a plain surface).
        margin_mm: what counts as reaching the fingers: a top less than this under them.
    """

    bodies: list[np.ndarray]
    low_mm: float
    wall_top_mm: float | None
    margin_mm: float


#: Clearances equal to within this are equal (mm): a footprint that fits with exactly the gap fits. Half a
#: millimetre: the 230 mm screwdriver squared in the 260 mm tray leaves exactly 15 mm at each end, and a grasp
#: measured 0.1 degrees off its axes takes a few hundredths of that away.
_EPS_MM = 0.5

#: Spots whose clearances round to the same tenth of a millimetre rank the same (``free_spots``' ``prefer_yaw``
#: then orders them): far finer than the grid, far coarser than the rounding noise between equivalent yaws.
TIE_MM = 0.1


def occupant(label: str, T_dest_obj: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> Occupant:
    """The footprint (object-frame bounds ``lo``/``hi``) of an object at ``T_dest_obj`` in the container frame;
    its top at ``T_dest_obj``'s height plus ``hi[2]``, in that frame."""
    centre = T_dest_obj[:2, :2] @ ((lo[:2] + hi[:2]) / 2.0) + T_dest_obj[:2, 3]
    top = float(T_dest_obj[2, 3] + hi[2]) if len(hi) > 2 else math.inf
    return Occupant(label, centre, T_dest_obj[:2, :2].copy(), (hi[:2] - lo[:2]) / 2.0, top)


def inside(occ: Occupant, half_inner: np.ndarray) -> bool:
    """Whether any of its footprint lies inside the container's inner rectangle."""
    return bool((np.abs(occ.corners()) <= half_inner).all(axis=1).any() or (np.abs(occ.centre) <= half_inner).all())


def free_spots(footprints: list[tuple[float, np.ndarray]], half_inner: np.ndarray, occupants: list[Occupant],
               cell_mm: float, pack: float | None = None, fingers: Fingers | None = None,
               spread: tuple[int, float] = (0, 0.0), prefer_yaw: float | None = None) -> list[Spot]:
    """Placements ranked by clearance, best first; with ``pack`` (a clearance), the spots with at least that
    clearance ranked by how far towards a wall they sit (leaving the rest of the container in one piece).
    With ``spread`` ``(n, clearance)``, up to ``n`` more spots per yaw with at least that clearance follow all
    of those, each as far as it goes from the yaw's spots before it: what the footprints cannot tell (the
    gripper body under a shelf's plate over one end of the tray) the lowering's check may rule out in the best
    spots, and another part of the free space is then tried.

    Args:
        footprints: per candidate TCP yaw, the held footprint's corners (4, 2) relative to its centre, in the
            container frame.
        half_inner: half the container's inner size.
        occupants: what already stands in it.
        cell_mm: the grid pitch of footprint centres.
        fingers: with it, an occupant (or the walls) lower than the open fingers by ``margin_mm`` is kept clear
            of the held object's own footprint only, not of the fingers around it.
        prefer_yaw: the TCP's yaw now (rad): of spots that rank the same (to :data:`TIE_MM`), the one at the
            smaller wrist turn from it comes first. A symmetric footprint (a bottle's square, a cube) fits
            equally at yaws 90 degrees apart; left to rounding noise, the pick after the look from above could
            differ from the hover's by a quarter turn, and the lowering then turned the wrist with the object
            held all the way down (slowed to the joints' accelerations, and in the twin the pads' kept contacts
            then let a bottle's neck squeeze out: docs/PLACEMENT_SLIPS.md).
    """
    xs = np.arange(-half_inner[0], half_inner[0] + 1e-9, cell_mm)
    ys = np.arange(-half_inner[1], half_inner[1] + 1e-9, cell_mm)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    spots: list[Spot] = []
    more: list[Spot] = []
    for i, (yaw, corners) in enumerate(footprints):
        walls = _against(fingers, i, corners, fingers.wall_top_mm if fingers is not None else None)
        at = walls[None, :, :] + grid[:, None, :]                          # (M, 4, 2)
        clearance = np.min(half_inner - np.abs(at), axis=(1, 2))            # to the walls
        for occ in occupants:
            c = _against(fingers, i, corners, occ.top_mm)
            clearance = np.minimum(clearance, _gap(grid, _edge_points(c), c, occ))
        clearance = clearance + _EPS_MM
        if pack is not None and (clearance >= pack).any():
            k = int(np.argmax(np.where(clearance >= pack, _towards_a_wall(grid, half_inner), -np.inf)))
        else:                                   # equal clearance: the spot nearer the middle
            k = int(np.argmax(np.round(clearance, 0) - 1e-3 * np.linalg.norm(grid, axis=1)))
        spots.append(Spot(grid[k], yaw, float(clearance[k])))
        more += _spread(grid, clearance, k, yaw, *spread, cell_mm)
    def turn(s: Spot) -> float:
        return 0.0 if prefer_yaw is None else abs(math.remainder(s.yaw - prefer_yaw, math.tau))

    def roomy(s: Spot) -> float:
        return -round(s.clearance_mm / TIE_MM)

    if pack is not None:
        ranked = sorted(spots, key=lambda s: (s.clearance_mm < pack,
                                              -round(float(_towards_a_wall(s.xy[None], half_inner)[0]), 2),
                                              roomy(s), turn(s)))
    else:
        ranked = sorted(spots, key=lambda s: (roomy(s), turn(s)))
    return ranked + sorted(more, key=lambda s: (roomy(s), turn(s)))


def _spread(grid: np.ndarray, clearance: np.ndarray, first: int, yaw: float, count: int, at_least: float,
            cell_mm: float) -> list[Spot]:
    """Up to ``count`` grid positions with ``at_least`` clearance, each the farthest from ``first`` and those
    picked before it (more than a cell away)."""
    ok = np.flatnonzero(clearance >= at_least)
    picked, out = [grid[first]], []
    for _ in range(count if len(ok) else 0):
        d = np.min(np.linalg.norm(grid[ok][:, None, :] - np.asarray(picked)[None], axis=-1), axis=1)
        j = int(np.argmax(d))
        if d[j] <= cell_mm:
            break
        picked.append(grid[ok[j]])
        out.append(Spot(grid[ok[j]], yaw, float(clearance[ok[j]])))
    return out


def _towards_a_wall(xy: np.ndarray, half_inner: np.ndarray) -> np.ndarray:
    """How far each position sits towards the container's nearest wall, as a fraction of the half size along
    that axis: packing pushes a short object to one end and a long one (which has no room to move along the
    long side) to one side, so what is left stays in one piece."""
    return np.max(np.abs(xy) / half_inner, axis=-1)


def _against(fingers: Fingers | None, i: int, box: np.ndarray, top: float | None) -> np.ndarray:
    """What of the held object must keep clear of something whose top is at ``top``: its placement box, or only
    its own footprint when that top is under the open fingers."""
    if fingers is not None and top is not None and top + fingers.margin_mm <= fingers.low_mm:
        return fingers.bodies[i]
    return box


def _edge_points(corners: np.ndarray, per_edge: int = 8) -> np.ndarray:
    t = np.linspace(0.0, 1.0, per_edge, endpoint=False)[:, None]
    return np.concatenate([corners[i] + t * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])


def _gap(grid: np.ndarray, edge: np.ndarray, corners: np.ndarray, occ: Occupant) -> np.ndarray:
    """Signed gap (mm, negative when they overlap) between the held footprint at each grid position and ``occ``,
    from both outlines sampled (rectangles: the nearest points are on their outlines)."""
    pts = edge[None, :, :] + grid[:, None, :]                               # (M, K, 2) held outline
    local = (pts - occ.centre) @ occ.rotation                               # into the occupant's frame
    d = np.abs(local) - occ.half
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    signed = np.where((d <= 0).all(axis=-1), d.max(axis=-1), outside)
    held_to_occ = signed.min(axis=1)
    # the occupant's corners inside the held footprint (a small occupant under a large footprint)
    lo, hi = corners.min(axis=0), corners.max(axis=0)                        # the footprint's box (it may be turned)
    oc = occ.corners()[None, :, :] - grid[:, None, :]                       # (M, 4, 2)
    within = ((oc >= lo) & (oc <= hi)).all(axis=-1).any(axis=1)
    return np.where(within, np.minimum(held_to_occ, -1.0), held_to_occ)


def face_spots(footprints: list[tuple[float, np.ndarray]], face_lo: np.ndarray, face_hi: np.ndarray,
               occupants: Sequence[Occupant], cell_mm: float, gap_mm: float,
               fingers: Fingers | None = None) -> list[Spot]:
    """Free spots on an object's top face (a box's lid) that already holds something: per yaw, the position
    keeping ``gap_mm`` to every occupant whose footprint lies most inside the face (``face_lo``..``face_hi``,
    the support's frame), best first. Unlike a container's floor the face has no walls: the footprint may
    overhang its edge, the stability check (:func:`arrc_bt.safety.support.stability`) decides what stands.
    ``Spot.clearance_mm`` is the gap to the nearest occupant."""
    lo, hi = np.asarray(face_lo, float), np.asarray(face_hi, float)
    middle, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    xs = np.arange(lo[0], hi[0] + 1e-9, cell_mm)
    ys = np.arange(lo[1], hi[1] + 1e-9, cell_mm)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    spots = []
    for i, (yaw, corners) in enumerate(footprints):
        body = fingers.bodies[i] if fingers is not None else corners
        on_face = np.min(half - np.abs(body[None, :, :] + grid[:, None, :] - middle), axis=(1, 2))
        clearance = np.full(len(grid), np.inf)
        for occ in occupants:
            c = _against(fingers, i, corners, occ.top_mm)
            clearance = np.minimum(clearance, _gap(grid, _edge_points(c), c, occ))
        ok = clearance + _EPS_MM >= gap_mm
        if ok.any():
            k = int(np.argmax(np.where(ok, on_face, -np.inf)))
            spots.append(Spot(grid[k], yaw, float(clearance[k])))
    return sorted(spots, key=lambda sp: -sp.clearance_mm)


def depth_occupants(cells_xy: np.ndarray, cell_mm: float, min_cells: int = 2,
                    known: Sequence[Occupant] = (), margin_mm: float = 0.0,
                    where: str = "in the container") -> list[Occupant]:
    """What the depth height map sees standing in the container, as rectangles: the occupied cells (their
    centres, container frame) grouped into 8-connected clusters, each cluster's bounding rectangle grown by half
    a cell. Things with no tag (a sponge put in the tray, an object whose tag is hidden) take space too; a
    cluster smaller than ``min_cells`` is a flying pixel's, not an object's.

    The cells of what is already known to stand there (``known``: tagged objects seen inside, objects this run
    placed), each rectangle grown by ``margin_mm`` (its pose error and the map's smear), are those objects and
    are left out first: counted twice, an object placed this run and its own depth blob block the free space
    beside it (a third object refused "no free space" in a tray with room for it).
    """
    cells_xy = np.asarray(cells_xy, float).reshape(-1, 2)
    for occ in known:
        local = (cells_xy - occ.centre) @ occ.rotation
        cells_xy = cells_xy[~(np.abs(local) <= occ.half + margin_mm).all(axis=1)]
    if len(cells_xy) == 0:
        return []
    idx = np.round((cells_xy - cells_xy.min(axis=0)) / cell_mm).astype(int)
    todo = {tuple(map(int, p)): k for k, p in enumerate(idx)}
    out = []
    while todo:
        seed, _ = todo.popitem()
        group, stack = [seed], [seed]
        while stack:
            i, j = stack.pop()
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    if (i + di, j + dj) in todo:
                        todo.pop((i + di, j + dj))
                        group.append((i + di, j + dj))
                        stack.append((i + di, j + dj))
        if len(group) < min_cells:
            continue
        g = np.asarray(group, float) * cell_mm + cells_xy.min(axis=0)
        middle = (g.min(axis=0) + g.max(axis=0)) / 2
        name = f"something seen in depth at ({middle[0]:.0f}, {middle[1]:.0f}) mm {where}"
        origin = np.asarray(group).min(axis=0)
        for a, b in _rectangles(np.asarray(group) - origin):
            lo = (a + origin) * cell_mm + cells_xy.min(axis=0) - cell_mm / 2
            hi = (b + origin) * cell_mm + cells_xy.min(axis=0) + cell_mm / 2
            out.append(Occupant(name, (lo + hi) / 2, np.eye(2), (hi - lo) / 2))
    return out


#: A depth cluster's rectangle must be at least this full of its cells, else it is split in two: the shelf's
#: plate and the tray's walls beside it are one cluster, and its bounding box took the free table around both.
_MIN_FILL = 0.9


def _rectangles(idx: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Cell-index rectangles (inclusive corners) covering one cluster's cells (``idx``, from 0) and what they
    enclose (a tray's walls enclose its floor: no table spot), each at least ``_MIN_FILL`` full: the cluster's
    bounding box, halved across its longer side until each part is full enough or a few cells across. The
    one-cell notches of its outline are closed first: cells taken into a container's turned frame fall on a
    turned lattice, and rounded back onto the grid a straight edge comes out jagged."""
    solid = np.zeros(idx.max(axis=0) + 3, bool)
    solid[idx[:, 0] + 1, idx[:, 1] + 1] = True
    solid = (solid | _erode(_dilate(solid)))[1:-1, 1:-1]
    solid |= ~_outside(~solid)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    todo = [(np.zeros(2, int), np.array(solid.shape) - 1)]
    while todo:
        a, b = todo.pop()
        part = solid[a[0]:b[0] + 1, a[1]:b[1] + 1]
        if not part.any():
            continue
        rows, cols = np.flatnonzero(part.any(axis=1)), np.flatnonzero(part.any(axis=0))
        a, b = a + np.array([rows[0], cols[0]]), a + np.array([rows[-1], cols[-1]])     # trimmed to its cells
        size = b - a + 1
        if solid[a[0]:b[0] + 1, a[1]:b[1] + 1].mean() >= _MIN_FILL or size.max() <= 3:
            out.append((a, b))
            continue
        k = int(np.argmax(size))
        cut = a[k] + size[k] // 2
        b1, a2 = b.copy(), a.copy()
        b1[k], a2[k] = cut - 1, cut
        todo += [(a, b1), (a2, b)]
    return out


def _dilate(m: np.ndarray) -> np.ndarray:
    """A raster grown by one cell (8-neighbours)."""
    out = m.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            out |= np.roll(np.roll(m, di, axis=0), dj, axis=1)
    return out


def _erode(m: np.ndarray) -> np.ndarray:
    """A raster shrunk by one cell (8-neighbours); nothing comes in past its border."""
    return ~_dilate(~m)


def _outside(free: np.ndarray) -> np.ndarray:
    """The free cells of a raster connected (4-neighbours) to its border: the rest are enclosed."""
    out = np.zeros_like(free)
    out[[0, -1], :], out[:, [0, -1]] = free[[0, -1], :], free[:, [0, -1]]
    while True:
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        grown &= free
        if (grown == out).all():
            return out
        out = grown


def release_opening_mm(spec: ObjectSpec, in_object: np.ndarray, config: Config,
                       held_width_mm: float | None = None) -> float:
    """How wide the jaws open to let go of ``spec`` held at ``in_object`` (the TCP pose in its frame): just wide
    enough, not the full stroke, so the open fingers take no more of a container than they must and a second
    object fits beside the first.

    That is the wider of the held width (the jaws' reading, else the grasp's width between the pads) and what
    the fingers pass as they rise out (the grasp's descent opening less its allowances for the observed pose,
    ``grasping.position_uncertainty_mm`` and ``descent_clearance_mm``: the object is in the hand now), plus
    ``placement.release_margin_mm`` on each side; never past the stroke.
    """
    from arrc_bt import grasping
    from arrc_bt.manipulation import manipulation

    m = manipulation(config)
    stroke = float(config.gripper.stroke_mm[1])
    g = grasping.check(spec, in_object, config)
    if g.opening_mm >= stroke - 1e-6:                  # what it passes is not known past the stroke: all of it
        return stroke
    rise = g.opening_mm - 2.0 * (m.grasping.position_uncertainty_mm + m.grasping.descent_clearance_mm)
    held = g.width_mm if held_width_mm is None else max(float(held_width_mm), g.width_mm)
    return min(stroke, max(held, rise) + 2.0 * m.placement.release_margin_mm)


def finger_reach_mm(config: Config, opening_mm: float) -> tuple[float, float]:
    """How far the open fingers reach from the TCP at the jaw opening ``opening_mm``: along the jaws (half the
    opening plus a finger's pad and plate) and across them (half a pad's width): :func:`placement_box`'s
    ``reach_mm``."""
    fingers = config.gripper.geometry
    return opening_mm / 2.0 + fingers.finger_thickness_mm, fingers.pad_width_mm / 2.0


def placement_box(footprint_in_tcp: np.ndarray, reach_mm: tuple[float, float]) -> np.ndarray:
    """The rectangle (4, 2), TCP frame, that a held footprint takes while it is lowered and released: its own
    corners and the open fingers around the TCP (``reach_mm``: :func:`finger_reach_mm` at the release opening,
    half of it plus a finger's thickness along the jaws, half a pad's width across them). What
    :func:`free_spots` places; the same construction as ``PLACE_ON``'s."""
    fingers = [[sx * reach_mm[1], sy * reach_mm[0]] for sx in (-1, 1) for sy in (-1, 1)]
    outline = np.vstack([footprint_in_tcp, fingers])
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


@dataclass(frozen=True)
class Packed:
    """One object of a packing estimate: where it would go (container frame), or why it would not fit."""

    label: str
    spot: Spot | None
    why: str = ""


def pack(items: Sequence[tuple[str, np.ndarray, np.ndarray, float, float]], half_inner: np.ndarray, cell_mm: float,
         gap_mm: float, yaw_step_deg: float, yaw_count: int, wall_top_mm: float | None = None) -> list[Packed]:
    """Estimate which of several objects fit one container when placed in this order, each as ``PLACE_ON``
    places it (beside what is there, the first pushed towards a wall so the next has room).

    Args:
        items: per object, its label, its footprint corners (4, 2) in the TCP frame of its grasp, its placement
            box (:func:`placement_box`) in the same frame, the open fingers' lowest point at its release and its
            top once placed (container frame heights: :class:`Fingers`).
        half_inner: half the container's inner size.
        wall_top_mm: the container's wall height (None: the walls count against the fingers).

    Returns:
        One :class:`Packed` per item, in order: those with no spot keeping ``gap_mm`` to the walls and to the
        objects before them have ``spot`` None and the reason. A planner uses it to leave out, saying so, what
        would not fit instead of carrying it to a full container; the executor still searches the free space it
        sees when it gets there.
    """
    from arrc_bt.kinematics import rot_z

    placed: list[Occupant] = []
    out: list[Packed] = []
    for label, own, box, low, top in items:
        centre = box.mean(axis=0)
        yaws = [math.radians(yaw_step_deg * k) for k in range(yaw_count)]
        turn = [rot_z(y)[:2, :2].T for y in yaws]
        footprints = [(y, (box - centre) @ R) for y, R in zip(yaws, turn)]
        fingers = Fingers([(own - centre) @ R for R in turn], low, wall_top_mm, gap_mm)
        spots = [s for s in free_spots(footprints, half_inner, placed, cell_mm, pack=gap_mm, fingers=fingers)
                 if s.clearance_mm >= gap_mm]
        if not spots:
            beside = f" beside the {', the '.join(o.label for o in placed)}" if placed else ""
            out.append(Packed(label, None, f"no free space for it{beside} (estimated from the footprints)"))
            continue
        sp = spots[0]
        corners = (own - centre) @ rot_z(sp.yaw)[:2, :2].T + sp.xy
        u, v = corners[1] - corners[0], corners[3] - corners[0]
        rotation = np.c_[u / np.linalg.norm(u), v / np.linalg.norm(v)]
        placed.append(Occupant(label, corners.mean(axis=0), rotation,
                               np.array([np.linalg.norm(u), np.linalg.norm(v)]) / 2.0, top))
        out.append(Packed(label, sp))
    return out


@dataclass(frozen=True)
class ToolPart:
    """A part of what the arm wears (the fingers, the gripper body, the camera housing) as a move-aside sees it:
    how high its lowest point is above the TCP (negative: below it) and how far it reaches from the tool axis."""

    name: str
    low_mm: float
    reach_mm: float


def work_clearance_mm(parts: Sequence[ToolPart], tcp_z_mm: float, top_z_mm: float,
                      margin_mm: float) -> tuple[float, str | None]:
    """How far something whose top is at ``top_z_mm`` must stand from an object's footprint for the tool to work
    there with its TCP as low as ``tcp_z_mm`` (its grasp, or its release into a container), and the part that
    decides it: the reach of the farthest-reaching part whose lowest point comes within ``margin_mm`` of that
    top (0 and None when none does: the tool passes above it). The TCP is over the footprint, so no part reaches
    farther than that beyond it. A box set down beside a bottle held at its neck is under the open fingers; a
    bottle beside a screwdriver is in the way of the camera housing."""
    low = [p for p in parts if tcp_z_mm + p.low_mm < top_z_mm + margin_mm]
    if not low:
        return 0.0, None
    far = max(low, key=lambda p: p.reach_mm)
    return far.reach_mm, far.name


def surface_spots(footprints: list[tuple[float, np.ndarray]], near_xy: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  occupants: Sequence[Occupant], cell_mm: float, gap_mm: float, window_mm: float) -> list[Spot]:
    """Free spots on a plain surface (the table: base frame x/y), the nearest to ``near_xy`` first, one per yaw.

    A spot keeps ``gap_mm`` to every occupant and to the edges of the region ``lo``..``hi`` (the reachable table
    inside the workspace). Only the square of half-size ``window_mm`` around ``near_xy`` is searched: the object
    is put down near where it was, not across the table.
    """
    lo = np.maximum(np.asarray(lo, float), near_xy - window_mm)
    hi = np.minimum(np.asarray(hi, float), near_xy + window_mm)
    if (hi <= lo).any():
        return []
    xs = np.arange(lo[0], hi[0] + 1e-9, cell_mm)
    ys = np.arange(lo[1], hi[1] + 1e-9, cell_mm)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    far = np.linalg.norm(grid - near_xy, axis=1)
    spots = []
    for yaw, corners in footprints:
        at = corners[None, :, :] + grid[:, None, :]
        clearance = np.minimum(np.min(at - lo, axis=(1, 2)), np.min(hi - at, axis=(1, 2)))
        edge = _edge_points(corners)
        for occ in occupants:                   # only where it may still fit: the whole table is searched too
            alive = np.flatnonzero(clearance >= gap_mm)
            if len(alive) == 0:
                break
            clearance[alive] = np.minimum(clearance[alive], _gap(grid[alive], edge, corners, occ))
        ok = clearance >= gap_mm
        if ok.any():
            k = int(np.argmin(np.where(ok, far, np.inf)))
            spots.append(Spot(grid[k], yaw, float(clearance[k])))
    return sorted(spots, key=lambda s: (round(float(np.linalg.norm(s.xy - near_xy)) / cell_mm), -s.clearance_mm))
