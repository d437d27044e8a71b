"""Tagged objects as data: ``config/objects.yaml`` declares them, this module checks them.

A new object needs no code: its label, tag, shape (a box, a cylinder, or a compound of those), size, mass,
friction, colour, where its tag sits and how to grasp it are all in the YAML. Loading is strict (unknown
keys and shapes, non-positive sizes, reused tag ids, tags that do not fit their face fail with file and key).
The specifications are backend-neutral: the executor reads grasp hints and containers from them on any cell,
and the simulator (``arrc_bt.sim.objects``) builds PyBullet bodies from them.

Frames (lengths in mm here; PyBullet gets metres):

- **object frame**: origin at the centre of the object's footprint on its resting surface, z up. Parts are
  placed in it; ``Cell.ground_truth.object_pose`` reports it.
- **tag frame** (the detector's convention, so perception can compare ``pose_R``/``pose_t`` directly):
  origin at the tag centre, x along the printed rows (to the right), y down the printed columns, z into
  the surface. On a ``top`` face at ``yaw_deg`` 0 the printed tag's top edge faces the part's +y and its
  right edge +x; on a side face the print is upright (its top edge faces +z).
- **grasp**: the TCP at ``grasp.offset_mm`` / ``grasp.height_mm`` in the object frame, pointing down, with the
  jaws closing along the horizontal direction at ``grasp.yaw_deg`` from the tag's x axis (the TCP height is
  the pads' centre height: ``sim/robot.py``).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from arrc_bt import tags
from arrc_bt.config import ConfigError, load_dataclass, read_yaml
from arrc_bt.kinematics import pose, rot_z, xyz_rpy

SHAPES = ("box", "cylinder", "compound")
PRIMITIVES = ("box", "cylinder")
FACES = ("top", "bottom", "+x", "-x", "+y", "-y")
ROLES = ("object", "container", "clutter", "obstacle")

RGBA = tuple[float, float, float, float]
XYZ = tuple[float, float, float]


def _rgba_problems(key: str, rgba: RGBA | None) -> list[tuple[str, str]]:
    if rgba is None or all(0.0 <= c <= 1.0 for c in rgba):
        return []
    return [(key, f"colour components must be in [0, 1], got {list(rgba)}")]


@dataclass(frozen=True)
class PartSpec:
    """One primitive of a compound object.

    ``size_mm``: box ``[x, y, z]`` full extents; cylinder ``[diameter, height]`` with its axis along the
    part's z. ``xyz_mm``/``rpy_deg`` place the part's centre in the object frame.
    """

    shape: str
    size_mm: tuple[float, ...]
    xyz_mm: XYZ = (0.0, 0.0, 0.0)
    rpy_deg: XYZ = (0.0, 0.0, 0.0)
    colour: RGBA | None = None

    def check(self) -> list[tuple[str, str]]:
        return _primitive_problems(self.shape, self.size_mm) + _rgba_problems("colour", self.colour)

    def half_extents_mm(self) -> np.ndarray:
        """Half extents of the part's bounding box in its own frame."""
        if self.shape == "box":
            return np.asarray(self.size_mm, float) / 2.0
        d, h = self.size_mm
        return np.array([d / 2.0, d / 2.0, h / 2.0])

    def volume_mm3(self) -> float:
        if self.shape == "box":
            return float(np.prod(self.size_mm))
        d, h = self.size_mm
        return math.pi * d * d / 4.0 * h

    def transform(self) -> np.ndarray:
        return pose(self.xyz_mm, self.rpy_deg)

    def corners_mm(self) -> np.ndarray:
        """The 8 corners of the part's bounding box in the object frame, (8, 3)."""
        h = self.half_extents_mm()
        local = np.array(list(itertools.product(*[(-v, v) for v in h])))
        T = self.transform()
        return local @ T[:3, :3].T + T[:3, 3]


def _primitive_problems(shape: str, size: tuple[float, ...]) -> list[tuple[str, str]]:
    if shape not in PRIMITIVES:
        return [("shape", f"unknown shape {shape!r} (known: {', '.join(PRIMITIVES)})")]
    want = 3 if shape == "box" else 2
    what = "[x, y, z]" if shape == "box" else "[diameter, height]"
    if len(size) != want:
        return [("size_mm", f"a {shape} needs {want} sizes {what}, got {list(size)}")]
    if not all(v > 0 for v in size):
        return [("size_mm", f"sizes must be > 0, got {list(size)}")]
    return []


@dataclass(frozen=True)
class TagSpec:
    """Where the object's AprilTag (tagStandard41h12) sits.

    ``size_mm`` is the printed width (9 modules); the pose tag size is 5/9 of it
    (:func:`arrc_bt.tags.pose_tag_size_mm`). ``offset_mm`` moves the tag in the face plane along the
    printed (right, up) directions before ``yaw_deg`` turns it about the face normal.
    """

    id: int
    size_mm: float
    face: str = "top"
    part: int = 0
    offset_mm: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0

    def check(self) -> list[tuple[str, str]]:
        problems = []
        if not 0 <= self.id < tags.num_codes():
            problems.append(("id", f"{tags.FAMILY} ids are 0..{tags.num_codes() - 1}, got {self.id}"))
        if not self.size_mm > 0:
            problems.append(("size_mm", f"must be > 0, got {self.size_mm}"))
        if self.face not in FACES:
            problems.append(("face", f"unknown face {self.face!r} (known: {', '.join(FACES)})"))
        if self.part < 0:
            problems.append(("part", f"must be >= 0, got {self.part}"))
        return problems


@dataclass(frozen=True)
class GraspSpec:
    """What the executor needs to pick the object up from above.

    Attributes:
        height_mm: TCP height above the object's base (its resting surface) when grasping.
        yaw_deg: direction the jaws close along, measured from the tag's x axis about the vertical.
        width_mm: jaw width across the object at the grasp (the gripper closes below this to squeeze).
        offset_mm: horizontal position of the grasp point in the object frame.
    """

    height_mm: float
    yaw_deg: float
    width_mm: float
    offset_mm: tuple[float, float] = (0.0, 0.0)

    def check(self) -> list[tuple[str, str]]:
        return [(n, f"must be > 0, got {getattr(self, n)}") for n in ("height_mm", "width_mm")
                if not getattr(self, n) > 0]


@dataclass(frozen=True)
class ContainerSpec:
    """The open volume of a container (a tray): what ``in_tray`` tests against, in the object frame."""

    inner_size_mm: tuple[float, float]
    floor_mm: float
    wall_height_mm: float

    def check(self) -> list[tuple[str, str]]:
        problems = [] if all(v > 0 for v in self.inner_size_mm) else [
            ("inner_size_mm", f"must be > 0, got {list(self.inner_size_mm)}")]
        if self.floor_mm < 0:
            problems.append(("floor_mm", f"must be >= 0, got {self.floor_mm}"))
        if not self.wall_height_mm > self.floor_mm:
            problems.append(("wall_height_mm", f"must be above floor_mm {self.floor_mm}, got {self.wall_height_mm}"))
        return problems


@dataclass(frozen=True)
class RestSpec:
    """Another way the object may lie on the table, with the tag on the face that then faces up.

    A tag on an upright object's top faces sideways once the object lies, where a camera looking down cannot
    read it; each rest pose carries its own tag (its own id), so the tag read says how the object lies.

    Attributes:
        name: the rest pose's name (``side``, ``end``), as scenes name it (``upright`` is the object as given).
        rpy_deg: how the upright object is turned to lie so (``[90, 0, 0]``: on its side, the old +y face up).
        tag: the tag for this rest pose: ``part`` and ``face`` name the face in the upright object's parts, the
            one that faces up once the object lies so.
    """

    name: str
    rpy_deg: XYZ
    tag: TagSpec

    def check(self) -> list[tuple[str, str]]:
        problems = [("tag." + k, r) for k, r in self.tag.check()]
        if not self.name or self.name == UPRIGHT or not self.name.replace("_", "").isalnum():
            problems.append(("name", f"a rest pose is named by a lower-case word other than {UPRIGHT!r}, "
                                     f"got {self.name!r}"))
        return problems


#: The rest pose an object has as declared (its parts and ``tag`` as given).
UPRIGHT = "upright"


@dataclass(frozen=True)
class ObjectSpec:
    """One object kind. ``shape`` box/cylinder uses ``size_mm``; ``compound`` uses ``parts``.

    ``role``: ``object`` (a task target), ``container`` (a tray; needs ``container``), ``clutter``
    (randomised filler) or ``obstacle`` (fixed furniture such as a shelf; static, never moves).
    """

    shape: str
    mass_kg: float
    friction: float
    colour: RGBA
    size_mm: tuple[float, ...] = ()
    parts: tuple[PartSpec, ...] = ()
    tag: TagSpec | None = None
    grasp: GraspSpec | None = None
    container: ContainerSpec | None = None
    role: str = "object"
    description: str = ""
    rests: tuple[RestSpec, ...] = ()

    def check(self) -> list[tuple[str, str]]:
        problems = _rgba_problems("colour", self.colour)
        if self.shape not in SHAPES:
            return [*problems, ("shape", f"unknown shape {self.shape!r} (known: {', '.join(SHAPES)})")]
        if self.shape == "compound":
            if self.size_mm:
                problems.append(("size_mm", "a compound takes its sizes from parts; remove size_mm"))
            if not self.parts:
                problems.append(("parts", "a compound needs at least one part"))
        else:
            if self.parts:
                problems.append(("parts", f"only a compound has parts (shape is {self.shape!r})"))
            problems += _primitive_problems(self.shape, self.size_mm)
        if problems:
            return problems
        if self.role not in ROLES:
            problems.append(("role", f"unknown role {self.role!r} (known: {', '.join(ROLES)})"))
        if self.role != "obstacle" and not self.mass_kg > 0:
            problems.append(("mass_kg", f"must be > 0, got {self.mass_kg}"))
        if self.mass_kg < 0:
            problems.append(("mass_kg", f"must be >= 0, got {self.mass_kg}"))
        if not self.friction > 0:
            problems.append(("friction", f"must be > 0, got {self.friction}"))
        if self.role == "container" and self.container is None:
            problems.append(("container", "a container needs its inner volume (inner_size_mm, floor_mm, ...)"))
        low = float(np.min(np.concatenate([p.corners_mm() for p in self.all_parts()])[:, 2]))
        if abs(low) > 0.5:
            problems.append(("parts", f"the object frame sits on the resting surface: the lowest part point "
                                      f"must be at z = 0, got {low:.1f} mm"))
        if self.tag is not None:
            problems += [(f"tag.{k}", r) for k, r in self._tag_problems()]
        problems += self._rest_problems()
        return problems

    def _rest_problems(self) -> list[tuple[str, str]]:
        problems: list[tuple[str, str]] = []
        names = [r.name for r in self.rests]
        for i, rest in enumerate(self.rests):
            key = f"rests[{i}]"
            if names.index(rest.name) != i:
                problems.append((f"{key}.name", f"rest pose {rest.name!r} is declared twice"))
                continue
            lying = replace(self, tag=rest.tag, rests=())
            found = [(f"{key}.tag.{k}", r) for k, r in lying._tag_problems()]
            if not found:
                T = lying.resting(rest.rpy_deg).tag_in_object()
                if T[2, 2] > -0.99:                      # the tag's z points into its face: down, when it faces up
                    found.append((f"{key}.tag.face", f"the {rest.tag.face} face of part {rest.tag.part} does not "
                                                     f"face up when the object lies turned by {list(rest.rpy_deg)}"))
            problems += found
        return problems

    def _tag_problems(self) -> list[tuple[str, str]]:
        tag = self.tag
        assert tag is not None
        parts = self.all_parts()
        if tag.part >= len(parts):
            return [("part", f"object has {len(parts)} part(s), got part {tag.part}")]
        part = parts[tag.part]
        if part.shape == "cylinder" and tag.face not in ("top", "bottom"):
            return [("face", f"a cylinder carries its tag on top or bottom, got {tag.face!r}")]
        ox, oy = tag.offset_mm
        if part.shape == "cylinder":
            reach = math.hypot(ox, oy) + tag.size_mm * math.sqrt(2.0) / 2.0
            if reach > part.size_mm[0] / 2.0 + 1e-6:
                return [("size_mm", f"a {tag.size_mm} mm tag at offset {list(tag.offset_mm)} does not fit the "
                                    f"{part.size_mm[0]:.0f} mm diameter top of part {tag.part}")]
            return []
        normal, up = _FACE_AXES[tag.face]
        h = part.half_extents_mm()
        half_right = abs(float(np.dot(np.cross(up, normal), h)))
        half_up = abs(float(np.dot(up, h)))
        yaw = math.radians(tag.yaw_deg)
        a = tag.size_mm / 2.0 * (abs(math.cos(yaw)) + abs(math.sin(yaw)))
        if abs(ox) + a > half_right + 1e-6 or abs(oy) + a > half_up + 1e-6:
            return [("size_mm", f"a {tag.size_mm} mm tag at offset {list(tag.offset_mm)} yaw {tag.yaw_deg} does "
                                f"not fit the {2 * half_right:.0f} x {2 * half_up:.0f} mm {tag.face} face of "
                                f"part {tag.part}")]
        return []

    # ------------------------------------------------------------------------------------ geometry

    def all_parts(self) -> tuple[PartSpec, ...]:
        """The primitives, in the object frame (a single box/cylinder rests centred on z = 0)."""
        if self.shape == "compound":
            return self.parts
        h = self.size_mm[2] if self.shape == "box" else self.size_mm[1]
        return (PartSpec(self.shape, self.size_mm, (0.0, 0.0, h / 2.0)),)

    def part_boxes(self, T_world_obj: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Each part's bounding box in the object frame, the object at ``T_world_obj``: (centre xy in the world,
        half extents along the object's own x and y, top z in the world), mm. With the object's yaw that is what
        ``HeightMap.box_mask`` takes to find the map cells a part stands over."""
        boxes = []
        for part in self.all_parts():
            c = part.corners_mm()
            lo, hi = c.min(axis=0), c.max(axis=0)
            centre = T_world_obj @ np.r_[(lo[:2] + hi[:2]) / 2, 0.0, 1.0]
            boxes.append((centre[:2], (hi[:2] - lo[:2]) / 2, float(T_world_obj[2, 3] + hi[2])))
        return boxes

    @functools.cached_property
    def _corners(self) -> np.ndarray:
        return np.concatenate([p.corners_mm() for p in self.all_parts()])

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (min, max) of the object in its own frame."""
        return self._corners.min(axis=0), self._corners.max(axis=0)

    def footprint_radius_mm(self) -> float:
        """Radius of the circle about the object origin that covers its footprint (for non-overlap)."""
        return float(np.max(np.hypot(self._corners[:, 0], self._corners[:, 1])))

    def footprint_corners_mm(self) -> np.ndarray:
        """The 4 corners of the footprint rectangle in the object frame (x, y), (4, 2)."""
        lo, hi = self.bounds_mm()
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])

    def height_mm(self) -> float:
        return float(self.bounds_mm()[1][2])

    def center_of_mass_mm(self) -> np.ndarray:
        """Volume-weighted centroid of the parts (uniform density), object frame."""
        parts = self.all_parts()
        vols = np.array([p.volume_mm3() for p in parts])
        centres = np.array([p.xyz_mm for p in parts], float)
        return (vols[:, None] * centres).sum(axis=0) / vols.sum()

    def tag_in_object(self) -> np.ndarray:
        """4x4 pose (mm) of the tag frame in the object frame (see the module docstring)."""
        if self.tag is None:
            raise ValueError("object has no tag")
        tag = self.tag
        part = self.all_parts()[tag.part]
        normal, up = _FACE_AXES[tag.face]
        n, u = np.array(normal, float), np.array(up, float)
        h = part.half_extents_mm()
        centre = n * h  # face centre in the part frame
        right = np.cross(u, n)
        centre = centre + right * tag.offset_mm[0] + u * tag.offset_mm[1]
        R_face = np.column_stack([right, -u, -n])  # tag x, y, z in the part frame at yaw 0
        # yaw about the face normal (counter-clockwise seen from outside the face)
        R = R_face @ rot_z(-math.radians(tag.yaw_deg))
        T_part_tag = np.eye(4)
        T_part_tag[:3, :3] = R
        T_part_tag[:3, 3] = centre
        return part.transform() @ T_part_tag

    def resting(self, rpy_deg: XYZ) -> ObjectSpec:
        """The same object set down turned by ``rpy_deg`` (a bottle lying on its side: ``[90, 0, 0]``): its parts
        turned and moved so the frame is again at the footprint's centre on the resting surface. The grasp hint
        is dropped (it was measured for the upright pose: grasps come from the shape, :mod:`arrc_bt.grasping`);
        the tag stays on its face, wherever that now faces."""
        R = pose((0.0, 0.0, 0.0), rpy_deg)
        turned = [R @ p.transform() for p in self.all_parts()]
        corners = np.concatenate([(R[:3, :3] @ p.corners_mm().T).T for p in self.all_parts()])
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        shift = np.array([-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, -lo[2]])
        parts = []
        for p, T in zip(self.all_parts(), turned):
            xyz, rpy = xyz_rpy(T)
            parts.append(replace(p, xyz_mm=tuple(float(v) for v in xyz + shift),
                                             rpy_deg=tuple(float(v) for v in rpy)))
        return replace(self, shape="compound", size_mm=(), parts=tuple(parts), grasp=None)

    def rest_names(self) -> list[str]:
        """The ways it may lie: ``upright`` (as declared, when it has a tag) and each rest pose."""
        return [UPRIGHT, *(r.name for r in self.rests)]

    def at_rest(self, name: str | None) -> ObjectSpec:
        """The object lying in rest pose ``name`` (None or ``upright``: as declared): its parts turned
        (:meth:`resting`) and its tag the one that faces up then.

        Raises:
            KeyError: no such rest pose.
        """
        if name in (None, UPRIGHT):
            return self
        return _at_rest(self, name)

    def grasp_in_object(self) -> np.ndarray:
        """4x4 TCP pose (mm) of the grasp in the object frame, pointing down (roll 180°).

        The sim gripper's jaws close along the TCP y axis (``sim/robot.py``), so the TCP yaw is the jaw
        direction minus 90°: ``kinematics.down_pose(xyz, yaw)`` closes along ``(-sin yaw, cos yaw, 0)``.
        """
        if self.grasp is None or self.tag is None:
            raise ValueError("object has no grasp hint (or no tag to measure its yaw from)")
        T_tag = self.tag_in_object()
        tag_x = T_tag[:3, 0]
        base = math.atan2(tag_x[1], tag_x[0]) if math.hypot(tag_x[0], tag_x[1]) > 1e-6 else 0.0
        yaw = base + math.radians(self.grasp.yaw_deg)
        ox, oy = self.grasp.offset_mm
        return pose((ox, oy, self.grasp.height_mm), (180.0, 0.0, math.degrees(yaw) - 90.0))


@functools.lru_cache(maxsize=256)
def _at_rest(spec: ObjectSpec, name: str) -> ObjectSpec:
    """:meth:`ObjectSpec.at_rest`, once per object and rest pose (the executor asks for it at every step)."""
    for rest in spec.rests:
        if rest.name == name:
            return replace(spec, tag=rest.tag, rests=()).resting(rest.rpy_deg)
    raise KeyError(name)


_FACE_AXES: dict[str, tuple[XYZ, XYZ]] = {  # face -> (outward normal, printed "up") in the part frame
    "top": ((0, 0, 1), (0, 1, 0)),
    "bottom": ((0, 0, -1), (0, 1, 0)),
    "+x": ((1, 0, 0), (0, 0, 1)),
    "-x": ((-1, 0, 0), (0, 0, 1)),
    "+y": ((0, 1, 0), (0, 0, 1)),
    "-y": ((0, -1, 0), (0, 0, 1)),
}


def grasp_from_tag(spec: ObjectSpec, T_world_tag: np.ndarray) -> np.ndarray:
    """The grasp TCP pose (4x4, mm) in the world from an observed tag pose, using the object's hints.

    Assumes the object rests upright (the usual case on the table): only the tag's yaw is trusted, since a
    top-down view determines tilt poorly (docs/CELL.md §4); the height comes from the tag's z.
    """
    T_obj_tag = spec.tag_in_object()
    T_world_obj = np.asarray(T_world_tag, float) @ np.linalg.inv(T_obj_tag)
    yaw = math.atan2(T_world_obj[1, 0], T_world_obj[0, 0])
    upright = pose(T_world_obj[:3, 3], (0.0, 0.0, math.degrees(yaw)))
    return upright @ spec.grasp_in_object()


# ----------------------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class TableSpec:
    """The work table, in the robot base frame (the robot stands on a recessed plinth beside it)."""

    top_z_mm: float
    center_xy_mm: tuple[float, float]
    size_mm: tuple[float, float, float]
    colour: RGBA
    friction: float
    floor_z_mm: float
    min_grasp_clearance_mm: float

    def check(self) -> list[tuple[str, str]]:
        problems = _rgba_problems("colour", self.colour)
        if not all(v > 0 for v in self.size_mm):
            problems.append(("size_mm", f"must be > 0, got {list(self.size_mm)}"))
        if not self.friction > 0:
            problems.append(("friction", f"must be > 0, got {self.friction}"))
        if self.floor_z_mm >= self.top_z_mm - self.size_mm[2]:
            problems.append(("floor_z_mm", f"must be below the table slab, got {self.floor_z_mm}"))
        if self.min_grasp_clearance_mm < 0:
            problems.append(("min_grasp_clearance_mm", f"must be >= 0, got {self.min_grasp_clearance_mm}"))
        return problems

    def contains_xy(self, xy_mm: Any, pad_mm: float = 0.0) -> bool:
        cx, cy = self.center_xy_mm
        hx, hy = self.size_mm[0] / 2 - pad_mm, self.size_mm[1] / 2 - pad_mm
        return abs(xy_mm[0] - cx) <= hx and abs(xy_mm[1] - cy) <= hy


@dataclass(frozen=True)
class ObjectsFile:
    table: TableSpec
    objects: dict[str, ObjectSpec]


@dataclass(frozen=True)
class ObjectLibrary:
    """The checked contents of ``objects.yaml``."""

    path: Path
    table: TableSpec
    objects: MappingProxyType

    def __getitem__(self, label: str) -> ObjectSpec:
        return self.objects[label]

    def __contains__(self, label: object) -> bool:
        return label in self.objects

    def labels(self, role: str | None = None) -> list[str]:
        return [k for k, v in self.objects.items() if role is None or v.role == role]

    def by_tag(self, tag_id: int) -> str | None:
        """The label carrying ``tag_id`` (in any rest pose), or None."""
        found = self.rest_of_tag(tag_id)
        return None if found is None else found[0]

    def rest_of_tag(self, tag_id: int) -> tuple[str, str] | None:
        """The object and rest pose a tag says: ``(label, rest name)`` (``upright`` for its own tag), or None."""
        for label, spec in self.objects.items():
            if spec.tag is not None and spec.tag.id == tag_id:
                return label, UPRIGHT
            for rest in spec.rests:
                if rest.tag.id == tag_id:
                    return label, rest.name
        return None

    def as_seen(self, label: str, tag_id: int | None) -> ObjectSpec:
        """``label`` lying as its tag ``tag_id`` says (as declared when the tag is its own, or unknown)."""
        spec = self.objects[label]
        found = None if tag_id is None or not spec.rests else self.rest_of_tag(tag_id)
        return spec.at_rest(found[1]) if found is not None and found[0] == label else spec


#: Checked libraries by (path as given, modification time, size): a run asks for the same file several times
#: (the session, the scene, the plan checks), and the library is immutable.
_LOADED: dict[tuple[str, int, int], ObjectLibrary] = {}


def load_objects(path: str | Path) -> ObjectLibrary:
    """Load and check an objects file (parsed again only when the file changes).

    Raises:
        ConfigError: with the file and key of every problem (unknown key or shape, bad size, reused tag id,
            a tag that does not fit its face, a grasp below the workspace floor).
    """
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return _load_objects(path)                  # reading it says what is wrong
    key = (str(path), st.st_mtime_ns, st.st_size)
    lib = _LOADED.get(key)
    if lib is None:
        lib = _LOADED[key] = _load_objects(path)
    return lib


def _load_objects(path: Path) -> ObjectLibrary:
    data = read_yaml(path)
    lib = load_dataclass(ObjectsFile, path, data)
    problems: list[tuple[str, str]] = []
    seen: dict[int, str] = {}
    for label, spec in lib.objects.items():
        if not label or not label.replace("_", "").isalnum() or label != label.lower():
            problems.append((f"objects.{label}", "labels are lower-case words (letters, digits, _)"))
        tagged = [] if spec.tag is None else [(f"objects.{label}.tag.id", spec.tag.id)]
        tagged += [(f"objects.{label}.rests[{i}].tag.id", r.tag.id) for i, r in enumerate(spec.rests)]
        for key, tag_id in tagged:
            if tag_id in seen:
                problems.append((key, f"tag id {tag_id} is already used by {seen[tag_id]!r}"))
            seen.setdefault(tag_id, label)
        if spec.rests and spec.tag is None:
            problems.append((f"objects.{label}.rests", "rest poses are told apart by their tags: add the "
                                                        "upright tag too"))
        if spec.grasp is not None and spec.tag is None:
            problems.append((f"objects.{label}.grasp", "a grasp hint is measured from the tag: add a tag"))
        if spec.grasp is not None and spec.grasp.height_mm > spec.height_mm():
            problems.append((f"objects.{label}.grasp.height_mm",
                             f"{spec.grasp.height_mm} is above the object's top ({spec.height_mm():.0f} mm)"))
    if problems:
        raise ConfigError(path, problems)
    return ObjectLibrary(path=path, table=lib.table, objects=lib.objects)
