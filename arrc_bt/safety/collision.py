"""The swept-volume check: before a move starts, nothing the arm wears or carries may run into what is known.

The workspace box and the floor check (:mod:`arrc_bt.safety.gates`) fence the TCP and the tool's lowest
point; they know nothing of the bottle beside the path. This check samples the planned joint path and, at
every sample, places

- the **tool** (:class:`ToolModel`): the gripper body, both fingers (pad and plate) at the current jaw opening,
  the camera housing (``config/gripper/gripper_config.yaml`` ``geometry``) and the held object (its parts from
  ``config/objects.yaml`` where the grasp put them), as points on their surfaces;
- the **arm**: the upper arm, forearm and wrist as tubes (``collision.link_radius_mm``) between the joint
  origins,

and checks them against the **known world** (:class:`Obstacles`): the table top, every tagged object at its
observed pose (its boxes and cylinders), and the height map's runs that stand higher than the tagged objects
explain (:mod:`arrc_bt.height_map`: the shelf, untagged clutter, something already put in the tray). A map
cell is solid over ``[table, base]`` and, under an overhang whose underside a look saw, ``[underside, top]``:
a move under a shelf's plate is checked against the plate, not against a column from the plate to the table;
a cell only partly covered is solid over the x/y extent of the points that filled it.

A point within ``collision.margin_mm`` of an obstacle touches it. A move that starts touching something
(the fingers round an object just let go) may leave it, but never press more than
``start_contact_slack_mm`` deeper; two tagged estimates that already overlap by no more than
``separating_depth_mm`` may be moved apart, never deeper (:func:`_unless_separating`). The objects a step
means to touch (the one being grasped, the one placed on) are left out of that step's obstacles, except a
container's walls: what is placed into the tray must not meet them. A refusal
(:class:`~arrc_bt.safety.gates.Refusal`, limit ``collision``) names the part, the obstacle, how deep (at the
deepest) and where in the move: ``the move to (330, 0, 140) mm would put the right finger 3 mm into the
bottle at (333, 54, 150) mm (at 96 % of the move, TCP at (330, 0, 142) mm; within the margin from 68 %)``.

Unknown space below a seen surface is solid (the map's top run reaches down to the first free gap); unknown
space with nothing seen above it is not an obstacle here (the travel height covers it: :meth:`Obstacles.clear_top`
plus the executor's library-wide bound); everything is vectorised over samples x points.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.height_map import to_frame
from arrc_bt.safety.gates import Refusal

if TYPE_CHECKING:
    from arrc_bt.config import Config
    from arrc_bt.height_map import Box, HeightMap
    from arrc_bt.manipulation import CollisionSettings
    from arrc_bt.motion import Trajectory
    from arrc_bt.objects import ObjectSpec

#: Joint frames (indices into :func:`arrc_bt.kinematics.frames`) joined by the tubes that are checked: the
#: shoulder to the elbow (the upper arm), on to the wrist and the flange.
_ARM_CHAIN = (1, 2, 3, 4, 5)
#: Points along each tube, at most this far apart (mm).
_TUBE_STEP_MM = 20.0


# ------------------------------------------------------------------------------------------------ tool


@dataclass(frozen=True)
class ToolModel:
    """Points (TCP frame, mm) on the surfaces of what the arm wears and carries, each tagged with its part.

    Build one with :meth:`build`; ``boxes`` keeps the boxes the points came from (the height map drops the depth
    points that fall inside them: the camera sees its own fingers).
    """

    points: np.ndarray                    # (M, 3)
    part: np.ndarray                      # (M,) index into names
    names: tuple[str, ...]
    boxes: tuple[Box, ...] = ()
    held_reach_mm: float = 0.0            # how far the held object reaches from the TCP (0: nothing held)

    @property
    def corners(self) -> np.ndarray:
        """The corners of every box (the broad phase bounds the tool by them)."""
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        return np.concatenate([c + signs * h for c, h in self.boxes]) if self.boxes else self.points

    @classmethod
    def build(cls, config: Config, width_mm: float, held: tuple[str, ObjectSpec, np.ndarray] | None = None,
              step_mm: float | None = None) -> ToolModel:
        """The gripper at jaw opening ``width_mm``, and ``held = (label, spec, object frame in the TCP frame)``."""
        from arrc_bt.manipulation import manipulation

        g = config.gripper
        geo = g.geometry
        step = manipulation(config).collision.surface_step_mm if step_mm is None else step_mm
        tcp_z, tip = float(g.tcp_offset_mm[2]), float(g.finger_below_tcp_mm)
        body_bottom = -(tcp_z - geo.body_size_mm[2])
        pw, pt, ft = geo.pad_width_mm, geo.pad_thickness_mm, geo.plate_thickness_mm
        w = max(0.0, width_mm) / 2.0
        boxes: list[tuple[str, np.ndarray, np.ndarray]] = [
            ("gripper body", np.array([0.0, 0.0, -tcp_z + geo.body_size_mm[2] / 2]), np.asarray(geo.body_size_mm) / 2)]
        for name, side in (("left finger", 1.0), ("right finger", -1.0)):
            boxes.append((name, np.array([0.0, side * (w + pt / 2), 0.0]), np.array([pw / 2, pt / 2, pw / 2])))
            boxes.append((name, np.array([0.0, side * (w + pt + ft / 2), (tip + body_bottom) / 2]),
                          np.array([pw / 2, ft / 2, (tip - body_bottom) / 2])))
        mount = config.camera.hand_eye.xyz_mm
        boxes.append(("camera housing", np.array([mount[0], mount[1], mount[2] - tcp_z]),
                      np.asarray(geo.camera_size_mm) / 2))
        names: list[str] = []
        pts, part = [], []
        for name, centre, half in boxes:
            if name not in names:
                names.append(name)
            p = _box_surface(half, step) + centre
            pts.append(p)
            part.append(np.full(len(p), names.index(name)))
        solids = [(c, h) for _, c, h in boxes]
        reach = 0.0
        if held is not None:
            label, spec, in_tcp = held
            names.append(f"held {label}")
            for p_T, half, shape in _part_solids(spec, in_tcp):
                local = _cylinder_surface(half, step) if shape == "cylinder" else _box_surface(half, step)
                pts.append(local @ p_T[:3, :3].T + p_T[:3, 3])
                part.append(np.full(len(local), len(names) - 1))
                corners = np.abs(np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                                 * half) @ np.abs(p_T[:3, :3]).T
                solids.append((p_T[:3, 3], corners.max(axis=0)))
                reach = max(reach, float(np.linalg.norm(p_T[:3, 3])) + float(np.linalg.norm(half)))
        return cls(np.concatenate(pts), np.concatenate(part), tuple(names), tuple(solids), reach)


def _box_surface(half: np.ndarray, step: float) -> np.ndarray:
    """Points on a box's six faces, at most ``step`` apart (corners and edges included)."""
    axes = [np.linspace(-h, h, max(2, math.ceil(2 * h / step) + 1)) for h in half]
    out = []
    for a in range(3):
        b, c = [i for i in range(3) if i != a]
        gb, gc = np.meshgrid(axes[b], axes[c], indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((gb.size, 3))
            face[:, a], face[:, b], face[:, c] = sign * half[a], gb.ravel(), gc.ravel()
            out.append(face)
    return np.unique(np.round(np.concatenate(out), 6), axis=0)


def _cylinder_surface(half: np.ndarray, step: float) -> np.ndarray:
    """Points on a cylinder (radius ``half[0]``, half height ``half[2]``, axis z): rings and the two caps."""
    r, hz = float(half[0]), float(half[2])
    n = max(8, math.ceil(2 * math.pi * r / step))
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    zs = np.linspace(-hz, hz, max(2, math.ceil(2 * hz / step) + 1))
    ring = np.c_[np.cos(a), np.sin(a)] * r
    side = np.concatenate([np.c_[ring, np.full(n, z)] for z in zs])
    caps = [np.c_[np.cos(a) * rr, np.sin(a) * rr, np.full(n, z)] for z in (-hz, hz)
            for rr in np.linspace(0.0, r, max(2, math.ceil(r / step) + 1))[:-1]]
    return np.concatenate([side, *caps])


def _part_solids(spec: ObjectSpec, T_world_obj: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Each part of ``spec`` as (its centre pose in the frame of ``T_world_obj``, half extents, shape)."""
    return [(T_world_obj @ p.transform(), p.half_extents_mm(), p.shape) for p in spec.all_parts()]


# ------------------------------------------------------------------------------------------- obstacles


@dataclass
class Solid:
    """One primitive of a known object: its centre pose (base frame), half extents and shape."""

    label: str
    T: np.ndarray
    half: np.ndarray
    shape: str


@dataclass
class Obstacles:
    """The known world one move is checked against (base frame, mm).

    Attributes:
        table_z: the table top; ``table_xy`` its x/y extent (min, max) over which it is an obstacle.
        solids: the tagged (and placed) objects' primitives, the step's contact objects left out.
        height_map: the depth map, or None before any scan.
        explained: per map cell, the highest point the tagged objects account for (table z where none).
    """

    table_z: float
    table_xy: tuple[tuple[float, float], tuple[float, float]]
    settings: CollisionSettings
    solids: list[Solid] = field(default_factory=list)
    height_map: HeightMap | None = None
    explained: np.ndarray | None = None
    _grid: np.ndarray | None = field(default=None, repr=False)
    _layers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False)
    _cells: np.ndarray | None = field(default=None, repr=False)

    def add_object(self, label: str, spec: ObjectSpec, T_world_obj: np.ndarray, solid: bool = True) -> None:
        """A tagged object at its pose: its parts become solids (unless ``solid`` is False: a step's contact
        object, of which only a container's walls stay solid), and the map cells it covers are explained up to
        its own top."""
        parts = _part_solids(spec, T_world_obj)
        if solid:
            self.solids += [Solid(label, T, half, shape) for T, half, shape in parts]
        elif spec.container is not None:
            self.solids += [Solid(f"{label}'s wall", T, half, shape) for (T, half, shape), part
                            in zip(parts, spec.all_parts()) if part.corners_mm()[:, 2].max()
                            > spec.container.floor_mm + 0.5]
        if self.height_map is None:
            return
        if self.explained is None:
            self.explained = np.full(self.height_map.shape, self.table_z)
        hm, pad = self.height_map, self.settings.contact_pad_mm + self.height_map.cell_mm / 2
        psi = math.degrees(math.atan2(T_world_obj[1, 0], T_world_obj[0, 0]))
        for centre, half, top_z in spec.part_boxes(T_world_obj):
            mask = hm.box_mask(centre, half + pad, psi)
            top = top_z + hm.settings.table_band_mm
            self.explained[mask] = np.maximum(self.explained[mask], top)
        self._grid = self._cells = self._layers = None

    def with_height_map(self, height_map: HeightMap) -> Obstacles:
        """The same world with another depth map (the objects, and what they explain, kept): a reading of the
        map that one choice or check prefers, the caches derived from the map left behind."""
        return replace(self, height_map=height_map, _grid=None, _layers=None, _cells=None)

    def obstacle_grid(self) -> np.ndarray | None:
        """Per map cell, the top of the highest run only the map knows (NaN: unknown, or explained)."""
        layers = self.obstacle_layers()
        if layers is None:
            return None
        if self._grid is None:
            lower, _, upper = layers
            self._grid = np.fmax(lower, upper)
        return self._grid

    def obstacle_layers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Per map cell, the runs only the map knows (NaN where none, or explained by a tagged object):
        the top of the run standing on the table, and the underside and top of an overhang above a seen gap."""
        if self.height_map is None:
            return None
        if self._layers is None:
            hm = self.height_map
            floor = self.explained if self.explained is not None else np.full(hm.shape, self.table_z)
            floor = np.maximum(floor, self.table_z + hm.settings.table_band_mm)
            top = np.where(hm.known, np.nan_to_num(hm.top, nan=-np.inf), -np.inf)
            gap = np.isfinite(hm.over_lo) & np.isfinite(top)
            standing = np.where(gap, hm.base_top, top)
            lower = np.where(standing > floor, standing, np.nan)
            over = gap & (top > floor)
            self._layers = (lower, np.where(over, hm.over_lo, np.nan), np.where(over, top, np.nan))
        return self._layers

    def obstacle_cells(self) -> np.ndarray:
        """Centre xy and top (N, 3) of the map cells that are obstacles (:meth:`obstacle_grid`)."""
        if self._cells is None:
            grid = self.obstacle_grid()
            if grid is None or self.height_map is None:
                self._cells = np.zeros((0, 3))
            else:
                have = np.isfinite(grid)
                gx, gy = self.height_map.cell_centres()
                self._cells = np.c_[gx[have], gy[have], grid[have]]
        return self._cells

    def clear_top(self, xy_path: np.ndarray, reach_mm: float) -> float:
        """The highest obstacle top (solids and map) within ``reach_mm`` of the xy polyline ``xy_path``
        (table z when nothing is there): what a level travel along it must pass above."""
        tops = [self.table_z]
        for s in self.solids:
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s.half
            world = corners @ s.T[:3, :3].T + s.T[:3, 3]
            if _near_path(world[:, :2], xy_path, reach_mm + float(np.max(s.half[:2]))):
                tops.append(float(world[:, 2].max()))
        grid = self.obstacle_grid()
        if grid is not None and self.height_map is not None:
            gx, gy = self.height_map.cell_centres()
            have = np.isfinite(grid)
            if have.any():
                cells = np.c_[gx[have], gy[have]]
                near = _distance_to_path(cells, xy_path) <= reach_mm + self.height_map.cell_mm
                if near.any():
                    tops.append(float(grid[have][near].max()))
        return max(tops)

    def top_under(self, xy: np.ndarray, pad_mm: float) -> tuple[float, str]:
        """The highest obstacle top (solids and map) within ``pad_mm`` of any of the points ``xy`` (N, 2), and
        what it is: what a tool whose footprint is those points must hover above. The table when nothing is."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        best, name = self.table_z, f"the table (top z {self.table_z:.0f} mm)"
        for s in self.solids:
            local = to_frame(np.c_[pts, np.full(len(pts), s.T[2, 3])], s.T)
            if s.shape == "cylinder":
                near = np.hypot(local[:, 0], local[:, 1]) <= s.half[0] + pad_mm
            else:
                near = (np.abs(local[:, 0]) <= s.half[0] + pad_mm) & (np.abs(local[:, 1]) <= s.half[1] + pad_mm)
            top = float(s.T[2, 3] + (np.abs(s.T[:3, :3]) @ s.half)[2])
            if near.any() and top > best:
                best, name = top, f"the {s.label}"
        cells = self.obstacle_cells()
        if len(cells) and self.height_map is not None:
            reach = pad_mm + self.height_map.cell_mm / 2
            box = np.all((cells[:, :2] >= pts.min(axis=0) - reach) & (cells[:, :2] <= pts.max(axis=0) + reach), axis=1)
            cells = cells[box]
            foot = np.unique(np.round(pts / 2.0) * 2.0, axis=0)
            d = np.min(np.abs(cells[None, :, :2] - foot[:, None, :]).max(axis=2), axis=0, initial=np.inf)
            under = cells[d <= reach]                                    # Chebyshev distance: the cell's square
            if len(under) and float(under[:, 2].max()) > best:
                best = float(under[:, 2].max())
                name = f"an untagged obstacle {best - self.table_z:.0f} mm tall (seen in depth)"
        return best, name


def _distance_to_path(pts: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each xy point to the polyline ``path`` (K, 2)."""
    if len(path) == 1:
        return np.linalg.norm(pts - path[0], axis=1)
    best = np.full(len(pts), np.inf)
    for a, b in itertools.pairwise(path):
        ab = b - a
        t = np.clip(((pts - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(pts - (a + t[:, None] * ab), axis=1))
    return best


def _near_path(pts: np.ndarray, path: np.ndarray, reach: float) -> bool:
    return bool(np.any(_distance_to_path(pts, path) <= reach))


# ------------------------------------------------------------------------------------------------ check


@dataclass(frozen=True)
class Contact:
    """The first place along a move where something touches an obstacle."""

    part: str
    obstacle: str
    depth_mm: float                 # > 0: into it; <= 0: within the margin of it
    at_xyz_mm: tuple[float, float, float]
    fraction: float                 # of the move's duration, where it is deepest
    tcp_xyz_mm: tuple[float, float, float]
    goal_xyz_mm: tuple[float, float, float]
    first_fraction: float = 0.0     # where it first comes within the margin

    def text(self) -> str:
        into = (f"{self.depth_mm:.0f} mm into" if self.depth_mm >= 0.5 else
                f"within {max(0.0, -self.depth_mm):.0f} mm of")

        def xyz(v: Sequence[float]) -> str:
            return "(" + ", ".join(f"{c:.0f}" for c in v) + ") mm"

        first = (f"; within the margin from {100 * self.first_fraction:.0f} %"
                 if self.first_fraction < self.fraction - 0.005 else "")
        return (f"the move to {xyz(self.goal_xyz_mm)} would put the {self.part} {into} {self.obstacle} at "
                f"{xyz(self.at_xyz_mm)} (at {100 * self.fraction:.0f} % of the move, TCP at {xyz(self.tcp_xyz_mm)}"
                f"{first})")


def sample_times(traj: Trajectory, settings: CollisionSettings, tcp_offset_mm: Sequence[float]) -> np.ndarray:
    """Sample instants along ``traj``, about ``path_step_mm`` of travel apart for the point of the tool that moves
    most (a probe of the path: TCP travel plus the turn times the tool's length)."""
    probe = np.linspace(0.0, traj.duration, _PROBES)
    F = _frames(np.array([traj.joints_at(float(t)) for t in probe]))
    tool = F[:, 5] @ kin.pose(tuple(tcp_offset_mm), (0.0, 0.0, 0.0))
    travel = np.linalg.norm(np.diff(tool[:, :3, 3], axis=0), axis=1)
    elbow = np.linalg.norm(np.diff(F[:, 2, :3, 3], axis=0), axis=1)
    cos = (np.einsum("kij,kij->k", tool[1:, :3, :3], tool[:-1, :3, :3]) - 1.0) / 2.0    # trace(Rb Ra^T)
    turn = np.arccos(np.clip(cos, -1.0, 1.0))
    span = float(np.sum(np.maximum.reduce([travel, elbow, turn * _TOOL_LENGTH_MM])))
    n = math.ceil(span / settings.path_step_mm) + 1
    return np.linspace(0.0, traj.duration, int(min(max(2, n), settings.max_samples)))


#: Probes of a path to measure how far it goes (a joint move's TCP path is not straight).
_PROBES = 9
#: How far the tool reaches from the flange (mm): a turn of the wrist moves its tip this much per radian.
_TOOL_LENGTH_MM = 200.0


def first_contact(joints: Sequence[np.ndarray], tcp_offset_mm: Sequence[float], tool: ToolModel,
                  world: Obstacles, times: np.ndarray | None = None,
                  separations: list[Separation] | None = None) -> Contact | None:
    """The first sample of the joint path where the tool or the arm touches an obstacle, or None.

    A broad phase first: the samples whose bounding box (the tool's boxes, the arm's tubes) comes near no
    obstacle are not looked at point by point (on most moves, most of the path is high above everything).
    A contact allowed only because the move separates it (:func:`_unless_separating`) is appended to
    ``separations``, for the record.
    """
    s = world.settings
    F = _frames(np.asarray(joints, dtype=float))                      # (K, 6, 4, 4)
    tool_T = F[:, 5] @ kin.pose(tuple(tcp_offset_mm), (0.0, 0.0, 0.0))
    R, o = tool_T[:, :3, :3], tool_T[:, :3, 3]
    arm, link = _tubes(F[:, list(_ARM_CHAIN)][:, :, :3, 3])           # (K, A, 3)
    hull = _place(tool.corners, R, o)
    r = s.link_radius_mm
    lo = np.minimum(hull.min(axis=1), arm.min(axis=1) - r) - s.margin_mm
    hi = np.maximum(hull.max(axis=1), arm.max(axis=1) + r) + s.margin_mm
    near = _near_anything(lo, hi, world)
    if not near[1:].any():
        return None
    near[0] = near[-1] = True                    # the start (what it already touches) and the end (left it?)
    idx = np.flatnonzero(near)
    pts = np.concatenate([_place(tool.points, R[idx], o[idx]), arm[idx]], axis=1)
    radius = np.r_[np.zeros(len(tool.points)), np.full(arm.shape[1], r)]
    names = [*tool.names, *_LINK_NAMES]
    part = np.r_[tool.part, len(tool.names) + link]
    depth, which = _depths(pts, radius, world)
    touching = depth > -s.margin_mm
    start = np.where(touching[0], depth[0] + s.start_contact_slack_mm, -np.inf)
    bad = touching & (depth > start[None, :])
    bad[0] = False
    if bad.any():
        bad = _unless_separating(bad, depth, which, touching, world, [names[i] for i in part], separations)
    if not bad.any():
        return None
    first = int(idx[int(np.argmax(bad.any(axis=1)))])
    j, m = np.unravel_index(int(np.argmax(np.where(bad, depth, -np.inf))), bad.shape)   # the deepest
    k = int(idx[j])
    t = times if times is not None else np.linspace(0.0, 1.0, len(joints))

    def frac(i: int) -> float:
        return float(t[i] / t[-1]) if t[-1] > 0 else 1.0

    p = pts[j, m]
    return Contact(names[part[m]], _obstacle_name(world, int(which[j, m]), p), float(depth[j, m]),
                   tuple(float(v) for v in p), frac(k), tuple(float(v) for v in o[k]), tuple(float(v) for v in o[-1]),
                   frac(first))


@dataclass(frozen=True)
class Separation:
    """A contact with a tagged object that a move starts in and only leaves: allowed, and said in the record."""

    part: str
    obstacle: str
    start_depth_mm: float           # the contact's depth where the move starts (its deepest point)
    depth_mm: float                 # the deepest any of its points gets along the move

    def text(self) -> str:
        return (f"the {self.part} starts {self.start_depth_mm:.1f} mm into {self.obstacle} and the move only "
                f"separates them (never deeper than {self.depth_mm:.1f} mm)")


def _unless_separating(bad: np.ndarray, depth: np.ndarray, which: np.ndarray, touching: np.ndarray,
                       world: Obstacles, part_names: list[str], separations: list[Separation] | None) -> np.ndarray:
    """``bad`` (samples x points) less what only separates two things already in contact.

    Two estimates that touch where they stand (the held bottle and the screwdriver beside it: each pose a few
    mm off, or the screwdriver leaning on the bottle while its estimate lies flat) overlap by a few mm. Rising
    out of that overlap, a point on the bottle's base that started at the screwdriver's underside passes
    through its middle: deeper, point by point, though the overlap never grows.
    So, per tagged object the move starts in contact with no deeper than ``collision.separating_depth_mm``
    (the estimates' noise), the points in that contact at the start may go as deep as the contact was
    (``start_contact_slack_mm`` more), while they stay in that object, and the move must end shallower in it
    than it began by more than that slack: it separates them. A point not in it at the start may not come to
    touch it (a move that pushes a new face in, or slides through a thin wall, is refused); a move that drags
    the overlap along is refused; a contact deeper at the start than the tolerance keeps the point-by-point
    rule.
    """
    s = world.settings
    out = bad.copy()
    for obstacle in np.unique(which[0][touching[0]]):
        if obstacle < 2:                          # the table and the map: only tagged estimates carry that noise
            continue
        members = touching[0] & (which[0] == obstacle)
        start = float(depth[0][members].max())
        if start > s.separating_depth_mm:
            continue
        ok = members[None, :] & (which == obstacle) & (depth <= start + s.start_contact_slack_mm)
        eased = out & ok
        end = float(np.max(np.where(members & (which[-1] == obstacle), depth[-1], -np.inf)))
        if not eased.any() or end > start - s.start_contact_slack_mm:    # it must end shallower: it separates
            continue
        out &= ~ok
        if separations is not None:
            m = int(np.argmax(np.where(members, depth[0], -np.inf)))
            separations.append(Separation(part_names[m], f"the {world.solids[obstacle - 2].label}", start,
                                          float(np.max(np.where(ok, depth, -np.inf)))))
    return out


def _frames(q: np.ndarray) -> np.ndarray:
    """:func:`arrc_bt.kinematics.frames` for K joint vectors at once: (K, 6, 4, 4)."""
    K = len(q)
    T = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
    Rz = np.broadcast_to(np.eye(4), (K, 4, 4)).copy()
    out = np.empty((K, 6, 4, 4))
    for i, origin in enumerate(_joint_origins()):
        c, s = np.cos(q[:, i]), np.sin(q[:, i])
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        T = T @ origin @ Rz
        out[:, i] = T
    return out


@functools.lru_cache(maxsize=1)
def _joint_origins() -> tuple[np.ndarray, ...]:
    """Each joint's origin in its parent's frame, from the public frames at zero joints (where every joint's
    rotation is the identity, frame i is the product of the origins up to i)."""
    F = kin.frames(np.zeros(6))
    return (F[0], *(np.linalg.inv(a) @ b for a, b in itertools.pairwise(F)))


def arm_tubes(q: Sequence[float], settings: CollisionSettings) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The arm's checked links at joints ``q`` as (start, end, radius) in the base frame: what the height map
    drops from a depth frame taken there (an oblique view can see the forearm)."""
    F = _frames(np.asarray(q, dtype=float).reshape(1, 6))[0]
    origins = [F[i, :3, 3] for i in _ARM_CHAIN]
    return [(a, b, settings.link_radius_mm) for a, b in itertools.pairwise(origins)]


def capture_mask(q: Sequence[float], T_base_tcp: np.ndarray, tool: ToolModel, settings: CollisionSettings
                 ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """What of a depth frame taken at joints ``q`` is the arm's own, as tubes for the height map: the links
    (:func:`arm_tubes`) and, while something is held, a ball round the TCP as far as the held object reaches.
    A held object can pivot in the pads when the wrist tilts for an oblique view, so its modelled boxes miss
    it; seen in depth it was a phantom overhang in front of the camera (shelf family, seed 14)."""
    tubes = arm_tubes(q, settings)
    if tool.held_reach_mm > 0:
        tcp = np.asarray(T_base_tcp[:3, 3], dtype=float)
        tubes.append((tcp, tcp, tool.held_reach_mm))
    return tubes


def _place(points: np.ndarray, R: np.ndarray, o: np.ndarray) -> np.ndarray:
    """``points`` (M, 3) placed at each of K poses (R: K x 3 x 3, o: K x 3): (K, M, 3)."""
    return np.stack([points[:, 0] * R[:, i, 0, None] + points[:, 1] * R[:, i, 1, None]
                     + points[:, 2] * R[:, i, 2, None] + o[:, i, None] for i in range(3)], axis=-1)


def tool_contact(tcp_poses: np.ndarray, tool: ToolModel, world: Obstacles) -> Contact | None:
    """The first of the TCP poses (K x 4 x 4) where the tool alone touches an obstacle, or None: a cheap check of
    a candidate (a grasp's descent) before any path is planned; the arm's tubes are left to the move's check."""
    s = world.settings
    R, o = tcp_poses[:, :3, :3], tcp_poses[:, :3, 3]
    hull = _place(tool.corners, R, o)
    near = _near_anything(hull.min(axis=1) - s.margin_mm, hull.max(axis=1) + s.margin_mm, world)
    idx = np.flatnonzero(near)
    if len(idx) == 0:
        return None
    pts = _place(tool.points, R[idx], o[idx])
    depth, which = _depths(pts, np.zeros(len(tool.points)), world)
    bad = depth > -s.margin_mm
    if not bad.any():
        return None
    j, m = np.unravel_index(int(np.argmax(np.where(bad, depth, -np.inf))), bad.shape)
    k, p = int(idx[j]), pts[j, m]
    frac = k / max(1, len(tcp_poses) - 1)
    return Contact(tool.names[tool.part[m]], _obstacle_name(world, int(which[j, m]), p), float(depth[j, m]),
                   tuple(float(v) for v in p), frac, tuple(float(v) for v in o[k]), tuple(float(v) for v in o[-1]))


def _near_anything(lo: np.ndarray, hi: np.ndarray, world: Obstacles) -> np.ndarray:
    """Per sample (bounding boxes ``lo``..``hi``, K x 3): could it touch the table, a solid or the map?"""
    near = lo[:, 2] < world.table_z
    for solid in world.solids:
        ext = np.abs(solid.T[:3, :3]) @ solid.half
        near |= np.all((lo <= solid.T[:3, 3] + ext) & (hi >= solid.T[:3, 3] - ext), axis=1)
    cells = world.obstacle_cells()
    rest = np.flatnonzero(~near)
    if len(cells) and len(rest):
        half = world.height_map.cell_mm / 2 if world.height_map is not None else 0.0
        x, y, top = cells[:, 0], cells[:, 1], cells[:, 2]
        L, H = lo[rest], hi[rest]
        inside = ((x[None] + half >= L[:, :1]) & (x[None] - half <= H[:, :1]) & (y[None] + half >= L[:, 1:2])
                  & (y[None] - half <= H[:, 1:2]) & (top[None] >= L[:, 2:3]))
        near[rest] = inside.any(axis=1)
    return near


def check_swept(traj: Trajectory, tcp_offset_mm: Sequence[float], tool: ToolModel, world: Obstacles,
                on_separation: Callable[[Separation], None] | None = None) -> None:
    """Raise :class:`Refusal` (limit ``collision``) when the planned ``traj`` would touch an obstacle.

    ``on_separation`` hears of every contact the move was allowed only because it separates it (the
    executor writes it to the record)."""
    times = sample_times(traj, world.settings, tcp_offset_mm)
    separations: list[Separation] = []
    many = getattr(traj, "joints_many", None)     # a straight line: every sample in one pass, each row joints_at's
    joints = many(times) if many is not None else [traj.joints_at(float(t)) for t in times]
    hit = first_contact(joints, tcp_offset_mm, tool, world, times, separations)
    if hit is not None:
        raise Refusal(hit.text(), limit="collision", value=hit.depth_mm, limit_value=-world.settings.margin_mm)
    if on_separation is not None:
        for sep in separations:
            on_separation(sep)


def _tubes(origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points along the segments joining consecutive joint origins, per sample: (K, N, 3), and each point's
    link (an index into :data:`_LINK_NAMES`)."""
    out, link = [], []
    for i in range(origins.shape[1] - 1):
        a, b = origins[:, i], origins[:, i + 1]
        n = max(2, math.ceil(float(np.max(np.linalg.norm(b - a, axis=1))) / _TUBE_STEP_MM) + 1)
        t = np.linspace(0.0, 1.0, n)
        out.append(a[:, None, :] + t[None, :, None] * (b - a)[:, None, :])
        link.append(np.full(n, min(i, len(_LINK_NAMES) - 1)))
    return np.concatenate(out, axis=1), np.concatenate(link)


#: The links between the joint origins of :data:`_ARM_CHAIN`, as a refusal names them.
_LINK_NAMES = ("upper arm", "forearm", "wrist")


def _depths(pts: np.ndarray, radius: np.ndarray, world: Obstacles) -> tuple[np.ndarray, np.ndarray]:
    """Per sample and point, how deep it is in the obstacle it is deepest in (``-inf`` when near none), and
    which: 0 the table, 1 the height map, 2 + i solid i. Each obstacle looks only at the points that can reach
    it (below its top; inside its box grown by the reach)."""
    K, M, _ = pts.shape
    flat = pts.reshape(-1, 3)
    rad = np.tile(radius, K)
    low = flat[:, 2] - rad                                           # each point's lowest reach
    depth = np.full(K * M, -np.inf)
    which = np.zeros(K * M, dtype=int)
    margin = world.settings.margin_mm

    def take(idx: np.ndarray, d: np.ndarray, obstacle: int) -> None:
        better = d > depth[idx]
        depth[idx[better]] = d[better]
        which[idx[better]] = obstacle

    (x0, y0), (x1, y1) = world.table_xy
    idx = np.flatnonzero(low < world.table_z + margin)
    p = flat[idx]
    idx = idx[(p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)]
    # the table is touched only below its top (fingertips may pass just above it), not within the margin
    take(idx, world.table_z - low[idx] - margin, 0)
    _map_depths(flat, rad, world, take)
    reach = float(radius.max(initial=0.0)) + margin
    for i, solid in enumerate(world.solids):
        c = solid.T[:3, 3]
        ext = np.abs(solid.T[:3, :3]) @ solid.half + reach
        idx = np.flatnonzero(np.abs(flat[:, 2] - c[2]) <= ext[2])
        p = flat[idx]
        close = (np.abs(p[:, 0] - c[0]) <= ext[0]) & (np.abs(p[:, 1] - c[1]) <= ext[1])
        if not close.any():
            continue
        idx = idx[close]
        local, r = to_frame(flat[idx], solid.T), rad[idx]
        if solid.shape == "cylinder":
            d = np.minimum(solid.half[0] + r - np.hypot(local[:, 0], local[:, 1]),
                           solid.half[2] + r - np.abs(local[:, 2]))
        else:
            d = np.min(solid.half + r[:, None] - np.abs(local), axis=-1)
        take(idx, d, 2 + i)
    return depth.reshape(K, M), which.reshape(K, M)


def _map_depths(flat: np.ndarray, rad: np.ndarray, world: Obstacles, take: Callable[..., None]) -> None:
    """How deep each point is in the map's runs (:meth:`Obstacles.obstacle_layers`), in the cell its centre
    is in; a tube's point also in the cells under its rim (four points at its radius, level with its axis).

    Depth in a run standing on the table is how far the point's bottom is below its top; in an overhang, the
    shorter way out, up or down. A point outside a partly covered cell's extent is at most within the margin.
    """
    layers = world.obstacle_layers()
    hm = world.height_map
    if layers is None or hm is None:
        return
    lower, under, upper = layers
    peak = np.fmax(np.nanmax(lower, initial=-np.inf), np.nanmax(upper, initial=-np.inf))
    if not np.isfinite(peak):
        return
    margin = world.settings.margin_mm
    idx = np.flatnonzero(flat[:, 2] - rad < peak + margin)
    p, r = flat[idx], rad[idx]
    tube = np.flatnonzero(r > 0)
    if len(tube):                                   # the rim of a tube, level with its axis, radius 0
        rim = np.concatenate([p[tube] + off * r[tube, None] for off in _RIM])
        p = np.concatenate([p, rim])
        idx = np.concatenate([idx, np.tile(idx[tube], len(_RIM))])
        r = np.concatenate([r, np.zeros(len(rim))])
    ix, iy, inside = hm._index(p[:, :2])
    idx, ix, iy, p, r = idx[inside], ix[inside], iy[inside], p[inside], r[inside]
    low, high = p[:, 2] - r, p[:, 2] + r
    d = np.fmax(lower[ix, iy] - low, np.fmin(upper[ix, iy] - low, high - under[ix, iy]))
    ext = hm.solid_extent()[ix, iy]
    out_x = np.fmax(np.fmax(ext[:, 0] - p[:, 0], p[:, 0] - ext[:, 1]), 0.0)
    out_y = np.fmax(np.fmax(ext[:, 2] - p[:, 1], p[:, 1] - ext[:, 3]), 0.0)
    outside = np.nan_to_num(np.hypot(out_x, out_y)) - r           # NaN extent: the whole cell
    d = np.where(outside > 0, np.minimum(d, -outside), d)          # NaN (no run in the cell) stays NaN
    have = np.isfinite(d)
    idx, d = idx[have], d[have]
    if len(idx) == 0:
        return
    order = np.lexsort((-d, idx))                   # a point and its rim: the deepest of them
    idx, d = idx[order], d[order]
    first = np.r_[True, idx[1:] != idx[:-1]]
    take(idx[first], d[first], 1)


#: Offsets (unit, level) of the points on a tube's rim that are checked against the map.
_RIM = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])


def _obstacle_name(world: Obstacles, which: int, p: np.ndarray) -> str:
    if which == 0:
        return f"the table (top z {world.table_z:.0f} mm)"
    hm = world.height_map
    if which == 1 and hm is not None:
        ix, iy, inside = hm._index(np.asarray(p[:2], dtype=float).reshape(1, 2))
        if inside[0] and np.isfinite(hm.over_lo[ix[0], iy[0]]) and p[2] >= hm.base_top[ix[0], iy[0]] + 0.5 * (
                hm.over_lo[ix[0], iy[0]] - hm.base_top[ix[0], iy[0]]):
            lo, hi = hm.over_lo[ix[0], iy[0]] - world.table_z, hm.top[ix[0], iy[0]] - world.table_z
            return f"an untagged overhang {lo:.0f}-{hi:.0f} mm above the table (seen in depth)"
        top = hm.height_at(p[:2]) if not inside[0] or not np.isfinite(hm.over_lo[ix[0], iy[0]]) else \
            float(hm.base_top[ix[0], iy[0]])
        tall = "" if top is None else f" {top - world.table_z:.0f} mm tall"
        return f"an untagged obstacle{tall} (seen in depth)"
    return f"the {world.solids[which - 2].label}"
