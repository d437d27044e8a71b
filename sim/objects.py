"""PyBullet bodies for the tagged objects that ``arrc_bt.objects`` specifies.

The specifications (shapes, tags, grasp hints, containers, the table) are domain data and live in
:mod:`arrc_bt.objects`; this module only turns them into bodies, tag meshes and textures for the twin.
"""

from __future__ import annotations

import itertools
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from arrc_bt import tags
from arrc_bt.kinematics import pose
from arrc_bt.objects import ObjectSpec, TableSpec

# -------------------------------------------------------------------------------------- PyBullet bodies


class MeshDir:
    """A private folder for generated tag meshes and textures, with names unique to this process.

    PyBullet caches meshes by file name, even across ``resetSimulation``: reusing a name would show the
    previous tag's texture. Each file therefore carries the pid and a counter.
    """

    _counter = itertools.count()

    def __init__(self, root: str | Path | None = None):
        self.path = Path(tempfile.mkdtemp(prefix="arrc_tags_", dir=root))

    def unique(self, stem: str) -> str:
        return f"{stem}_{os.getpid()}_{next(self._counter)}"

    def tag_quad(self, tag_id: int, width_mm: float, px_per_module: int = 16) -> Path:
        """Write an OBJ quad (+ .mtl + .png) ``width_mm`` wide showing ``tag_id`` on its +z side."""
        import imageio.v2 as imageio

        stem = self.unique(f"tag{tag_id}")
        img = tags.tag_image(tag_id, px_per_module)
        imageio.imwrite(self.path / f"{stem}.png", np.repeat(img[:, :, None], 3, axis=2))
        s = width_mm / 2000.0  # half width in metres
        # UV v runs up the image: vertex at +y gets v = 1 (the printed top row).
        (self.path / f"{stem}.mtl").write_text(
            f"newmtl {stem}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {stem}.png\n")
        (self.path / f"{stem}.obj").write_text(
            f"mtllib {stem}.mtl\no {stem}\n"
            f"v {-s} {-s} 0\nv {s} {-s} 0\nv {s} {s} 0\nv {-s} {s} 0\n"
            "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
            f"usemtl {stem}\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
        return self.path / f"{stem}.obj"

    def cleanup(self) -> None:
        for f in self.path.glob("*"):
            f.unlink(missing_ok=True)
        self.path.rmdir()


#: The tag quad floats this far above its face so it never z-fights with the face.
TAG_LIFT_MM = 0.4
#: PyBullet draws a visual cylinder's end caps ~0.9 mm beyond its nominal length (measured, TinyRenderer):
#: a tag on a cylinder's top is lifted this much more or the cap hides it.
CYLINDER_CAP_BULGE_MM = 1.2
#: Spinning and rolling friction given to every object (lateral friction comes from the YAML).
SPINNING_FRICTION = 0.002
ROLLING_FRICTION = 0.0001


def matrix_to_quat(R: np.ndarray) -> list[float]:
    """Rotation matrix -> PyBullet quaternion (x, y, z, w)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    return [x, y, z, w]


def quat_to_matrix(q: Any) -> np.ndarray:
    """PyBullet quaternion (x, y, z, w) -> 3x3 rotation matrix."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass
class BuiltObject:
    """A spawned object: its body and the fixed transforms the ground truth needs (mm)."""

    label: str
    spec: ObjectSpec
    body_id: int
    com_in_object: np.ndarray            # body (COM) frame origin in the object frame
    tag_in_body: np.ndarray | None       # 4x4, the drawn tag's frame in the body (COM) frame (<= 1.6 mm above
    #                                      the face: see TAG_LIFT_MM)


def build_object(client: int, label: str, spec: ObjectSpec, T_world_obj: np.ndarray,
                 meshes: MeshDir) -> BuiltObject:
    """Create the PyBullet body of ``spec`` with its object frame at ``T_world_obj`` (4x4, mm)."""
    import pybullet as p

    com = spec.center_of_mass_mm()
    shapes = _part_shapes(spec, com)
    col = p.createCollisionShapeArray(
        shapeTypes=shapes["types"], halfExtents=shapes["half"], radii=shapes["radii"], lengths=shapes["lengths"],
        collisionFramePositions=shapes["pos"], collisionFrameOrientations=shapes["orn"], physicsClientId=client)
    visual = {key: list(value) for key, value in shapes.items()}
    visual["files"] = [""] * len(shapes["types"])
    tag_in_body = None
    if spec.tag is not None:
        tag_in_body = _add_tag_quad(visual, spec, com, meshes)
    vis = p.createVisualShapeArray(
        shapeTypes=visual["types"], halfExtents=visual["half"], radii=visual["radii"], lengths=visual["lengths"],
        fileNames=visual["files"], meshScales=[[1.0, 1.0, 1.0]] * len(visual["types"]),
        rgbaColors=visual["colours"], visualFramePositions=visual["pos"], visualFrameOrientations=visual["orn"],
        physicsClientId=client)
    T_world_body = np.asarray(T_world_obj, float) @ pose(com, (0.0, 0.0, 0.0))
    mass = 0.0 if spec.role == "obstacle" else spec.mass_kg
    body = p.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
        basePosition=(T_world_body[:3, 3] / 1000.0).tolist(),
        baseOrientation=matrix_to_quat(T_world_body[:3, :3]), physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=spec.friction, spinningFriction=SPINNING_FRICTION,
                     rollingFriction=ROLLING_FRICTION, restitution=0.0, physicsClientId=client)
    return BuiltObject(label=label, spec=spec, body_id=body, com_in_object=com, tag_in_body=tag_in_body)


def _part_shapes(spec: ObjectSpec, com: np.ndarray) -> dict[str, list]:
    """PyBullet shape-array arguments for the object's parts, placed relative to its centre of mass (m)."""
    import pybullet as p

    out: dict[str, list] = {key: [] for key in ("types", "half", "radii", "lengths", "pos", "orn", "colours")}
    for part in spec.all_parts():
        T = part.transform()
        he = part.half_extents_mm() / 1000.0
        out["types"].append(p.GEOM_BOX if part.shape == "box" else p.GEOM_CYLINDER)
        out["half"].append(he.tolist())
        out["radii"].append(float(he[0]))
        out["lengths"].append(float(2 * he[2]))
        out["pos"].append(((T[:3, 3] - com) / 1000.0).tolist())
        out["orn"].append(matrix_to_quat(T[:3, :3]))
        out["colours"].append(list(part.colour or spec.colour))
    return out


def _add_tag_quad(visual: dict[str, list], spec: ObjectSpec, com: np.ndarray, meshes: MeshDir) -> np.ndarray:
    """Append the tag's textured quad to the visual shapes; returns the drawn tag's frame in the body frame."""
    import pybullet as p

    assert spec.tag is not None
    T_obj_tag = spec.tag_in_object()
    T_body_tag = np.eye(4)
    T_body_tag[:3, :3] = T_obj_tag[:3, :3]
    T_body_tag[:3, 3] = T_obj_tag[:3, 3] - com
    # The quad's +z is the visible side: it faces out of the surface, i.e. the tag frame's -z.
    R_quad = T_body_tag[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    lift = TAG_LIFT_MM + (CYLINDER_CAP_BULGE_MM if spec.all_parts()[spec.tag.part].shape == "cylinder" else 0.0)
    p_quad = T_body_tag[:3, 3] - T_body_tag[:3, 2] * lift
    # Ground truth is the tag as drawn (what any camera sees), i.e. at the lifted quad.
    T_body_tag[:3, 3] = p_quad
    for key, value in (("types", p.GEOM_MESH), ("files", str(meshes.tag_quad(spec.tag.id, spec.tag.size_mm))),
                       ("half", [0.0, 0.0, 0.0]), ("radii", 0.0), ("lengths", 0.0),
                       ("pos", (p_quad / 1000.0).tolist()), ("orn", matrix_to_quat(R_quad)),
                       ("colours", [1.0, 1.0, 1.0, 1.0])):
        visual[key].append(value)
    return T_body_tag


def build_table(client: int, table: TableSpec) -> int:
    """The static table slab (top at ``table.top_z_mm``) and a floor plane under it; returns the slab id."""
    import pybullet as p

    sx, sy, sz = (v / 1000.0 for v in table.size_mm)
    cx, cy = (v / 1000.0 for v in table.center_xy_mm)
    top = table.top_z_mm / 1000.0
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[sx / 2, sy / 2, sz / 2], rgbaColor=list(table.colour),
                              physicsClientId=client)
    slab = p.createMultiBody(0.0, col, vis, [cx, cy, top - sz / 2], physicsClientId=client)
    p.changeDynamics(slab, -1, lateralFriction=table.friction, physicsClientId=client)
    floor_z = table.floor_z_mm / 1000.0
    fcol = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    fvis = p.createVisualShape(p.GEOM_BOX, halfExtents=[2.0, 2.0, 0.001], rgbaColor=[0.35, 0.36, 0.38, 1.0],
                               physicsClientId=client)
    p.createMultiBody(0.0, fcol, fvis, [0, 0, floor_z], physicsClientId=client)
    # Legs, for the eye only (no collision: nothing reaches under the table).
    leg_h = (top - sz) - floor_z
    leg = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.025, 0.025, leg_h / 2], rgbaColor=[0.3, 0.3, 0.3, 1.0],
                              physicsClientId=client)
    for dx, dy in itertools.product((-1, 1), (-1, 1)):
        p.createMultiBody(0.0, -1, leg, [cx + dx * (sx / 2 - 0.04), cy + dy * (sy / 2 - 0.04), floor_z + leg_h / 2],
                          physicsClientId=client)
    # The recessed plinth the robot stands on (its top is the robot base, z = 0).
    pvis = p.createVisualShape(p.GEOM_CYLINDER, radius=0.11, length=-floor_z, rgbaColor=[0.22, 0.22, 0.25, 1.0],
                               physicsClientId=client)
    pcol = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.11, height=-floor_z, physicsClientId=client)
    p.createMultiBody(0.0, pcol, pvis, [0, 0, floor_z / 2], physicsClientId=client)
    return slab
