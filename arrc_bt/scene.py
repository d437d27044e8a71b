"""Scenes as data: ``config/scenes/NAME.yaml`` says which objects stand where, or how to draw them at random.

A scene has ``fixed`` placements (object, xy, yaw, rest pose) and, optionally, ``groups`` (rigid arrangements
drawn as one), ``random`` placements (an object drawn in a region with a yaw range and one of a list of rest
poses) and ``clutter`` (a count range of objects drawn from a pool). A rest pose other than ``upright`` is one
of the object's ``objects.yaml: rests``: the object lies turned so, with that rest pose's tag facing up.

A group keeps a geometry that matters (a screwdriver's tagged butt under a shelf's plate, its handle out of
the open side) while the whole arrangement moves: its ``members`` are placed by ``xy_mm`` and ``yaw_deg``
*relative to the group's frame*, and the frame's origin is drawn in ``region`` (default the scene's) with its
yaw in ``yaw_deg``. A member may carry ``jitter``, drawn per layout in the member's own frame: ``along_mm``
slides it along its x axis, ``across_mm`` along its y axis, ``yaw_deg`` turns it about its origin::

    groups:
      - name: nook
        region: {x_mm: [420, 520], y_mm: [-60, 60]}
        yaw_deg: [15, 165]
        members:
          - {object: shelf, xy_mm: [0, 0]}
          - {object: screwdriver, xy_mm: [0, 98], yaw_deg: 90, jitter: {along_mm: [0, 20], yaw_deg: [-4, 4]}}

Members may touch or nest (part by part in 3D: a handle under a plate) but not overlap, at their nominal poses
and at every extreme of their jitter (checked at load); against everything else a member keeps ``min_gap_mm``.

A seed fixes every random choice: the same scene and seed give the same layout, on any machine, because the
layout is computed here from a numpy ``Generator`` before any physics runs. Groups are drawn after the fixed
placements and before the random ones (so the largest things find room first).

Checks at load (file and key in the error): unknown keys and objects, fixed objects overlapping one another
or hanging off the table, group members overlapping one another, regions outside the table, grasp points below
the workspace floor or outside its x/y range, a clutter pool smaller than the count. Random draws that cannot
be placed without overlap fail with the scene, seed and object (or group).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arrc_bt.config import Config, ConfigError, load_dataclass
from arrc_bt.kinematics import pose
from arrc_bt.objects import UPRIGHT, ObjectLibrary, ObjectSpec, load_objects


@dataclass(frozen=True)
class Region:
    """A rectangle on the table (robot base frame, mm) where an object's origin may be drawn."""

    x_mm: tuple[float, float]
    y_mm: tuple[float, float]

    def check(self) -> list[tuple[str, str]]:
        return [(k, f"min {lo} > max {hi}") for k, (lo, hi) in (("x_mm", self.x_mm), ("y_mm", self.y_mm)) if lo > hi]


@dataclass(frozen=True)
class Placement:
    """An object at a fixed pose on the table."""

    object: str
    xy_mm: tuple[float, float]
    yaw_deg: float = 0.0
    rest: str = UPRIGHT                 # how it lies: ``upright`` or one of its ``objects.yaml: rests``


@dataclass(frozen=True)
class RandomPlacement:
    """An object always present, at a random pose (``region`` defaults to the scene's), lying in one of
    ``rests`` drawn at random (``upright`` and the names of its ``objects.yaml: rests``)."""

    object: str
    region: Region | None = None
    yaw_deg: tuple[float, float] = (-180.0, 180.0)
    rests: tuple[str, ...] = (UPRIGHT,)

    def check(self) -> list[tuple[str, str]]:
        return [] if self.rests else [("rests", "name at least one rest pose (upright, or one of the object's)")]


def _range_problems(**ranges: tuple[float, float]) -> list[tuple[str, str]]:
    return [(k, f"min {lo} > max {hi}") for k, (lo, hi) in ranges.items() if lo > hi]


@dataclass(frozen=True)
class Jitter:
    """How a group member varies per layout, in its own frame: slid ``along_mm`` its x axis and ``across_mm``
    its y axis, turned ``yaw_deg`` about its origin (each drawn uniformly from its range)."""

    along_mm: tuple[float, float] = (0.0, 0.0)
    across_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: tuple[float, float] = (0.0, 0.0)

    def check(self) -> list[tuple[str, str]]:
        return _range_problems(along_mm=self.along_mm, across_mm=self.across_mm, yaw_deg=self.yaw_deg)

    def extremes(self) -> list[tuple[float, float, float]]:
        """Every corner of the jitter box (along, across, yaw): where a member is checked against its group."""
        return sorted(set(itertools.product(self.along_mm, self.across_mm, self.yaw_deg)))

    def draw(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return (float(rng.uniform(*self.along_mm)), float(rng.uniform(*self.across_mm)),
                float(rng.uniform(*self.yaw_deg)))


NO_JITTER = Jitter()


@dataclass(frozen=True)
class GroupMember:
    """An object of a group, at a pose in the group's frame (mm, degrees), optionally jittered."""

    object: str
    xy_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    rest: str = UPRIGHT
    jitter: Jitter | None = None


@dataclass(frozen=True)
class Group:
    """Objects kept in one arrangement (``members``, relative poses) whose frame is drawn as one: origin in
    ``region`` (default the scene's), yaw in ``yaw_deg``. ``name`` is for messages."""

    members: tuple[GroupMember, ...]
    name: str = ""
    region: Region | None = None
    yaw_deg: tuple[float, float] = (-180.0, 180.0)

    def check(self) -> list[tuple[str, str]]:
        problems = _range_problems(yaw_deg=self.yaw_deg)
        return problems + ([] if self.members else [("members", "a group needs at least one member")])

    def title(self, index: int) -> str:
        labels = ", ".join(m.object for m in self.members)
        return f"group {self.name or index!r} ({labels})"


@dataclass(frozen=True)
class Clutter:
    """Between ``count[0]`` and ``count[1]`` distinct objects drawn from ``pool``, at random poses."""

    pool: tuple[str, ...]
    count: tuple[int, int]
    region: Region | None = None
    yaw_deg: tuple[float, float] = (-180.0, 180.0)

    def check(self) -> list[tuple[str, str]]:
        lo, hi = self.count
        problems = [] if 0 <= lo <= hi else [("count", f"needs 0 <= min <= max, got [{lo}, {hi}]")]
        if len(set(self.pool)) != len(self.pool):
            problems.append(("pool", "lists an object twice"))
        if hi > len(self.pool):
            problems.append(("count", f"max {hi} exceeds the {len(self.pool)} objects in the pool"))
        return problems


@dataclass(frozen=True)
class SceneSpec:
    description: str = ""
    fixed: tuple[Placement, ...] = ()
    groups: tuple[Group, ...] = ()
    random: tuple[RandomPlacement, ...] = ()
    clutter: Clutter | None = None
    region: Region | None = None
    min_gap_mm: float = 15.0
    max_tries: int = 300

    def check(self) -> list[tuple[str, str]]:
        problems = []
        if self.min_gap_mm < 0:
            problems.append(("min_gap_mm", f"must be >= 0, got {self.min_gap_mm}"))
        if self.max_tries < 1:
            problems.append(("max_tries", f"must be >= 1, got {self.max_tries}"))
        needs_region = [r for r in (*self.random, *self.groups) if r.region is None]
        if self.region is None and (needs_region or (self.clutter is not None and self.clutter.region is None)):
            problems.append(("region", "random placements and groups without their own region need the "
                                       "scene's region"))
        if not (self.fixed or self.groups or self.random or self.clutter):
            problems.append(("", "a scene needs at least one of fixed, groups, random, clutter"))
        return problems


@dataclass(frozen=True)
class PlacedObject:
    """One object of a resolved layout: its label (= object name), kind and pose on the table; ``spec`` is the
    object lying as ``rest`` says (:meth:`arrc_bt.objects.ObjectSpec.at_rest`)."""

    label: str
    spec: ObjectSpec
    xy_mm: tuple[float, float]
    yaw_deg: float
    rest: str = UPRIGHT

    def footprint_xy(self) -> np.ndarray:
        """The footprint rectangle's corners in the world (4, 2), mm."""
        return self.spec.footprint_corners_mm() @ self._R().T + np.asarray(self.xy_mm)

    def _R(self) -> np.ndarray:
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array([[c, -s], [s, c]])

    @functools.cached_property
    def part_volumes(self) -> list[tuple[np.ndarray, float, float]]:
        """Per part: its footprint as a convex polygon in the world (k, 2) and its z range above the table.

        Overlap is judged part by part in 3D, so an object may stand under a shelf's plate without touching it.
        """
        out = []
        for part in self.spec.all_parts():
            pts = part.corners_mm()
            xy = pts[:, :2] @ self._R().T + np.asarray(self.xy_mm)
            out.append((convex_hull(xy), float(pts[:, 2].min()), float(pts[:, 2].max())))
        return out

    def T_world_object(self, table_top_z_mm: float) -> np.ndarray:
        return pose((self.xy_mm[0], self.xy_mm[1], table_top_z_mm), (0.0, 0.0, self.yaw_deg))


@dataclass(frozen=True)
class Layout:
    """A scene resolved for one seed: what to build, in order."""

    name: str
    seed: int
    objects: tuple[PlacedObject, ...]
    library: ObjectLibrary

    def labels(self) -> list[str]:
        return [o.label for o in self.objects]

    def __getitem__(self, label: str) -> PlacedObject:
        for o in self.objects:
            if o.label == label:
                return o
        raise KeyError(label)


# ------------------------------------------------------------------------------------------ geometry


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """Separation (mm) of two convex polygons by the separating-axis test; negative when they overlap."""
    edges = np.concatenate([np.roll(a, -1, axis=0) - a, np.roll(b, -1, axis=0) - b])
    normals = np.c_[-edges[:, 1], edges[:, 0]]
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pa, pb = a @ normals.T, b @ normals.T                    # every vertex on every edge normal at once
    return float(np.maximum(pb.min(axis=0) - pa.max(axis=0), pa.min(axis=0) - pb.max(axis=0)).max())


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points (monotone chain), counter-clockwise."""
    p = sorted({(round(float(x), 6), round(float(y), 6)) for x, y in pts})
    if len(p) <= 2:
        return np.asarray(p, float)

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for q in p:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list = []
    for q in reversed(p):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.asarray(lower[:-1] + upper[:-1], float)


def clearance_mm(a: PlacedObject, b: PlacedObject, enough: float = math.inf) -> float:
    """Horizontal gap (mm) between the closest pair of parts whose heights overlap; negative = collision.

    ``enough``: when the bounding circles alone show a gap of at least this much, that lower bound is
    returned without the exact test (the answer to "is the gap >= enough?" is the same).
    """
    bound = math.dist(a.xy_mm, b.xy_mm) - a.spec.footprint_radius_mm() - b.spec.footprint_radius_mm()
    if bound >= enough:
        return bound
    best = math.inf
    for pa, za0, za1 in a.part_volumes:
        for pb_, zb0, zb1 in b.part_volumes:
            if za1 <= zb0 or zb1 <= za0:
                continue  # one passes over the other
            best = min(best, _gap(pa, pb_))
    return best


def _off_table(placed: PlacedObject, library: ObjectLibrary) -> np.ndarray | None:
    corners = placed.footprint_xy()
    for c in corners:
        if not library.table.contains_xy(c):
            return c
    return None


# -------------------------------------------------------------------------------------------- loading


def load_scene_spec(path: str | Path, library: ObjectLibrary, config: Config) -> SceneSpec:
    """Load and check a scene file against the objects and the cell's limits.

    Raises:
        ConfigError: naming the file and key (unknown object, overlap, off the table, unreachable grasp...).
    """
    path = Path(path)
    spec = load_dataclass(SceneSpec, path)
    problems: list[tuple[str, str]] = []
    used: dict[str, str] = {}

    def known(key: str, name: str) -> bool:
        if name not in library:
            problems.append((key, f"unknown object {name!r} (objects.yaml has: {', '.join(library.labels())})"))
            return False
        return True

    def rests_ok(key: str, name: str, rests: tuple[str, ...]) -> bool:
        have = library[name].rest_names()
        bad = [r for r in rests if r not in have]
        if bad:
            problems.append((key, f"{name!r} has no rest pose {bad[0]!r} (objects.yaml: {', '.join(have)})"))
        return not bad

    def once(key: str, name: str) -> None:
        if name in used:
            problems.append((key, f"{name!r} is already placed by {used[name]} (each object appears once)"))
        used.setdefault(name, key)

    def region_ok(key: str, region: Region | None) -> None:
        problems.extend(_region_problems(key, region, library))

    region_ok("region", spec.region)
    placed: list[tuple[str, PlacedObject]] = []
    for i, fx in enumerate(spec.fixed):
        key = f"fixed[{i}]"
        if not known(f"{key}.object", fx.object) or not rests_ok(f"{key}.rest", fx.object, (fx.rest,)):
            continue
        once(f"{key}.object", fx.object)
        p = _placed(library, fx.object, tuple(fx.xy_mm), fx.yaw_deg, fx.rest)
        problems += _placement_problems(key, p, placed, library, config)
        placed.append((key, p))
    for i, group in enumerate(spec.groups):
        key = f"groups[{i}]"
        region_ok(f"{key}.region", group.region)
        members_ok = True
        for j, m in enumerate(group.members):
            mkey = f"{key}.members[{j}]"
            if not known(f"{mkey}.object", m.object) or not rests_ok(f"{mkey}.rest", m.object, (m.rest,)):
                members_ok = False
                continue
            once(f"{mkey}.object", m.object)
        if members_ok:
            problems += _group_problems(key, group, library)
    for i, rp in enumerate(spec.random):
        key = f"random[{i}]"
        if known(f"{key}.object", rp.object):
            once(f"{key}.object", rp.object)
            region_ok(f"{key}.region", rp.region)
            rests_ok(f"{key}.rests", rp.object, rp.rests)
    if spec.clutter is not None:
        region_ok("clutter.region", spec.clutter.region)
        for j, name in enumerate(spec.clutter.pool):
            if known(f"clutter.pool[{j}]", name):
                once(f"clutter.pool[{j}]", name)
    if problems:
        raise ConfigError(path, problems)
    return spec


def _region_problems(key: str, region: Region | None, library: ObjectLibrary) -> list[tuple[str, str]]:
    """A region must lie on the table."""
    if region is None:
        return []
    t = library.table
    for corner in ((region.x_mm[0], region.y_mm[0]), (region.x_mm[1], region.y_mm[1])):
        if not t.contains_xy(corner):
            return [(key, f"region corner {list(corner)} is off the table "
                          f"(centre {list(t.center_xy_mm)}, size {list(t.size_mm[:2])})")]
    return []


def _group_problems(key: str, group: Group, library: ObjectLibrary) -> list[tuple[str, str]]:
    """Members may nest but not overlap: each at every extreme of its jitter against the others as declared."""
    nominal = [_member(library, m, (0.0, 0.0), 0.0, (0.0, 0.0, 0.0)) for m in group.members]
    problems: list[tuple[str, str]] = []
    reported: set[tuple[int, int]] = set()
    for j, m in enumerate(group.members):
        for jit in (m.jitter or NO_JITTER).extremes():
            a = _member(library, m, (0.0, 0.0), 0.0, jit)
            for k, b in enumerate(nominal):
                pair = (min(j, k), max(j, k))
                if k == j or pair in reported or (g := clearance_mm(a, b)) >= 0:
                    continue
                reported.add(pair)
                at = "" if jit == (0.0, 0.0, 0.0) else \
                    f" with jitter along {jit[0]:g} mm, across {jit[1]:g} mm, yaw {jit[2]:g} deg"
                problems.append((f"{key}.members[{j}]", f"{m.object!r} overlaps {b.label!r} (members[{k}]) "
                                                        f"by {-g:.1f} mm{at}"))
    return problems


def _placement_problems(key: str, p: PlacedObject, placed: list[tuple[str, PlacedObject]], library: ObjectLibrary,
                        config: Config) -> list[tuple[str, str]]:
    """A fixed placement must stand on the table, clear of the placements before it, its grasp in reach."""
    problems: list[tuple[str, str]] = []
    corner = _off_table(p, library)
    if corner is not None:
        problems.append((f"{key}.xy_mm", f"{p.label!r} at {list(p.xy_mm)} hangs off the table "
                                         f"(corner at {np.round(corner, 1).tolist()} mm)"))
    for other_key, q in placed:
        g = clearance_mm(p, q)
        if g < 0:
            problems.append((f"{key}.xy_mm", f"{p.label!r} overlaps {q.label!r} ({other_key}) by {-g:.1f} mm"))
    return problems + _reach_problems(key, p, library, config)


def _reach_problems(key: str, p: PlacedObject, library: ObjectLibrary, config: Config) -> list[tuple[str, str]]:
    """A graspable object's grasp point must lie inside the workspace box, above its floor by the clearance."""
    if p.spec.grasp is None or p.spec.role == "obstacle":
        return []
    T = p.T_world_object(library.table.top_z_mm) @ p.spec.grasp_in_object()
    x, y, z = T[:3, 3]
    ws = config.robot.limits.workspace_mm
    z_min = ws.z[0] + library.table.min_grasp_clearance_mm
    problems = []
    if z < z_min:
        problems.append((f"{key}.object", f"{p.label!r}: grasp point z {z:.0f} mm is below workspace z min "
                                          f"{ws.z[0]} + clearance {library.table.min_grasp_clearance_mm} mm"))
    if not (ws.x[0] <= x <= ws.x[1] and ws.y[0] <= y <= ws.y[1]):
        problems.append((f"{key}.xy_mm", f"{p.label!r}: grasp point ({x:.0f}, {y:.0f}) mm is outside the "
                                         f"workspace x {list(ws.x)}, y {list(ws.y)}"))
    return problems


#: Whole-layout redraws before a crowded random scene is declared impossible.
RESTARTS = 20


def resolve(spec: SceneSpec, library: ObjectLibrary, config: Config, seed: int, name: str = "",
            path: str | Path = "") -> Layout:
    """Draw the random parts of ``spec`` with ``seed``: a layout with no overlaps, all on the table.

    Objects are drawn one after another by rejection sampling. When one cannot be placed in ``max_tries``
    draws, the whole layout is redrawn (up to :data:`RESTARTS` times) from a stream derived from
    ``(seed, attempt)``, so the result still depends on the seed alone.

    Raises:
        ConfigError: the objects cannot be placed (the region is too crowded for them).
    """
    fixed = [_placed(library, f.object, tuple(f.xy_mm), f.yaw_deg, f.rest) for f in spec.fixed]
    failure: tuple[str, str, Region] | None = None
    for attempt in range(RESTARTS):
        rng = np.random.default_rng([seed, attempt]) if attempt else np.random.default_rng(seed)
        placed, failure = _draw(spec, library, config, rng, list(fixed))
        if failure is None:
            return Layout(name=name, seed=seed, objects=tuple(placed), library=library)
    assert failure is not None
    key, what, region = failure
    raise ConfigError(path or name, [(key, f"scene {name!r} seed {seed}: could not place {what} without overlap "
                                          f"({spec.max_tries} draws x {RESTARTS} layouts) in region x "
                                          f"{list(region.x_mm)}, y {list(region.y_mm)}; widen it or place fewer")])


def _draw(spec: SceneSpec, library: ObjectLibrary, config: Config, rng: np.random.Generator,
          placed: list[PlacedObject]) -> tuple[list[PlacedObject], tuple[str, str, Region] | None]:
    todo: list[tuple[str, str, Region, tuple[float, float], tuple[str, ...]]] = []
    for i, rp in enumerate(spec.random):
        region = rp.region or spec.region
        assert region is not None
        todo.append((f"random[{i}]", rp.object, region, rp.yaw_deg, rp.rests))
    if spec.clutter is not None:
        c = spec.clutter
        n = int(rng.integers(c.count[0], c.count[1] + 1))
        names = [str(v) for v in rng.permutation(np.array(c.pool, dtype=object))[:n]]
        region = c.region or spec.region
        assert region is not None
        todo += [(f"clutter.pool ({nm})", nm, region, c.yaw_deg, (UPRIGHT,)) for nm in names]
    for i, group in enumerate(spec.groups):
        region = group.region or spec.region
        assert region is not None
        members = _draw_group(spec, group, region, library, config, rng, placed)
        if members is None:
            return placed, (f"groups[{i}]", group.title(i), region)
        placed += members
    for key, obj, region, yaw_range, rests in todo:
        rest = rests[int(rng.integers(len(rests)))] if len(rests) > 1 else rests[0]
        ospec = library[obj].at_rest(rest)
        for _ in range(spec.max_tries):
            xy = (float(rng.uniform(*region.x_mm)), float(rng.uniform(*region.y_mm)))
            yaw = float(rng.uniform(*yaw_range))
            cand = PlacedObject(obj, ospec, xy, yaw, rest)
            if _off_table(cand, library) is not None or _reach_problems(key, cand, library, config):
                continue
            if all(clearance_mm(cand, q, spec.min_gap_mm) >= spec.min_gap_mm for q in placed):
                placed.append(cand)
                break
        else:
            return placed, (key, repr(obj), region)
    return placed, None


def _draw_group(spec: SceneSpec, group: Group, region: Region, library: ObjectLibrary, config: Config,
                rng: np.random.Generator, placed: list[PlacedObject]) -> list[PlacedObject] | None:
    """The group's members at one drawn pose of its frame (and of their jitter), or None after max_tries."""
    for _ in range(spec.max_tries):
        origin = (float(rng.uniform(*region.x_mm)), float(rng.uniform(*region.y_mm)))
        yaw = float(rng.uniform(*group.yaw_deg))
        members = [_member(library, m, origin, yaw, m.jitter.draw(rng) if m.jitter else (0.0, 0.0, 0.0))
                   for m in group.members]
        if any(_off_table(m, library) is not None or _reach_problems("", m, library, config) for m in members):
            continue
        if any(clearance_mm(a, b) < 0 for a, b in itertools.combinations(members, 2)):
            continue
        if all(clearance_mm(m, q, spec.min_gap_mm) >= spec.min_gap_mm for m in members for q in placed):
            return members
    return None


def _member(library: ObjectLibrary, m: GroupMember, origin: tuple[float, float], group_yaw_deg: float,
            jitter: tuple[float, float, float]) -> PlacedObject:
    """A group member in the world: its jitter applied in its own frame, then the group's frame."""
    along, across, dyaw = jitter
    c, s = math.cos(math.radians(m.yaw_deg)), math.sin(math.radians(m.yaw_deg))
    px, py = m.xy_mm[0] + c * along - s * across, m.xy_mm[1] + s * along + c * across
    c, s = math.cos(math.radians(group_yaw_deg)), math.sin(math.radians(group_yaw_deg))
    xy = (origin[0] + c * px - s * py, origin[1] + s * px + c * py)
    yaw = (group_yaw_deg + m.yaw_deg + dyaw + 180.0) % 360.0 - 180.0
    return _placed(library, m.object, xy, yaw, m.rest)


def _placed(library: ObjectLibrary, name: str, xy: tuple[float, float], yaw: float, rest: str) -> PlacedObject:
    return PlacedObject(name, library[name].at_rest(rest), xy, yaw, rest)


def load_layout(config: Config, name: str, seed: int = 0, library: ObjectLibrary | None = None) -> Layout:
    """Load ``config/scenes/NAME.yaml`` with ``config/objects.yaml`` and resolve it for ``seed``.

    Raises:
        ConfigError: the scene does not exist (listing the ones that do) or is wrong.
    """
    path = config.scene_file(name)
    if not path.is_file():
        raise ConfigError(path, [("", f"no scene {name!r} (scenes: {', '.join(config.scene_names()) or 'none'})")])
    library = library or load_objects(config.objects_file)
    spec = load_scene_spec(path, library, config)
    return resolve(spec, library, config, seed, name=name, path=path)
