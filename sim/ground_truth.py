"""The simulator's oracle: what really is where in the PyBullet twin (mm, world = robot base frame).

:class:`GroundTruth` implements :class:`arrc_bt.ports.GroundTruth` for ``SimCell.ground_truth``. Tests and
evaluation (the success judge, the run summary) read it; nothing on the execution path may.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from arrc_bt.scene import Layout
from arrc_bt.sim.objects import BuiltObject, matrix_to_quat, quat_to_matrix


def _T(pos_m, quat) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(quat)
    T[:3, 3] = np.asarray(pos_m, float) * 1000.0
    return T


class GroundTruth:
    """What really is where (mm, world = robot base frame). For tests and evaluation only.

    Args:
        client: PyBullet client.
        objects: the spawned objects by label.
        robot_body: the robot's body id (contacts with it are reported as ``"robot"``).
        table_body: the table slab's body id (reported as ``"table"``).
        layout: the resolved scene.
    """

    def __init__(self, client: int, objects: dict[str, BuiltObject], robot_body: int | None, table_body: int,
                 layout: Layout):
        self._c = client
        self._objects = objects
        self._robot = robot_body
        self._table = table_body
        self.layout = layout
        self._names = {b.body_id: label for label, b in objects.items()}
        if robot_body is not None:
            self._names[robot_body] = "robot"
        self._names[table_body] = "table"
        self._rest_z: dict[str, float] = {}

    def _built(self, label: str) -> BuiltObject:
        try:
            return self._objects[label]
        except KeyError:
            raise KeyError(f"no object {label!r} in this scene (objects: {', '.join(self._objects)})") from None

    def mark_rest(self) -> None:
        """Remember every object's current height as its resting height (``lifted`` measures from it)."""
        self._rest_z = {label: float(self.object_pose(label)[0][2]) for label in self._objects}

    def labels(self) -> list[str]:
        return list(self._objects)

    def spec(self, label: str):
        return self._built(label).spec

    def body_id(self, label: str) -> int:
        return self._built(label).body_id

    def object_T(self, label: str) -> np.ndarray:
        """4x4 pose (mm) of the object frame (footprint centre on its resting surface, z up)."""
        b = self._built(label)
        pos, orn = pb.getBasePositionAndOrientation(b.body_id, physicsClientId=self._c)
        T_body = _T(pos, orn)
        T_obj_body = np.eye(4)
        T_obj_body[:3, 3] = b.com_in_object
        return T_body @ np.linalg.inv(T_obj_body)

    def object_pose(self, label: str) -> tuple[np.ndarray, np.ndarray]:
        """(xyz_mm, quaternion x, y, z, w) of the object frame."""
        T = self.object_T(label)
        return T[:3, 3].copy(), np.asarray(matrix_to_quat(T[:3, :3]))

    def tag_world_pose(self, label: str) -> np.ndarray:
        """4x4 pose (mm) of the object's tag in the detector's convention (x right, y down, z into the tag).

        Raises:
            ValueError: the object has no tag.
        """
        b = self._built(label)
        if b.tag_in_body is None:
            raise ValueError(f"{label!r} has no tag")
        pos, orn = pb.getBasePositionAndOrientation(b.body_id, physicsClientId=self._c)
        return _T(pos, orn) @ b.tag_in_body

    def tilt_deg(self, label: str) -> float:
        """Angle between the object's z axis and the world's (0 = upright)."""
        R = self.object_T(label)[:3, :3]
        return math.degrees(math.acos(max(-1.0, min(1.0, R[2, 2]))))

    def contacts(self, label: str) -> list[str]:
        """Names of what ``label`` touched in the last physics step: labels, ``"table"``, ``"robot"`` (sorted)."""
        b = self._built(label)
        pts = pb.getContactPoints(bodyA=b.body_id, physicsClientId=self._c)
        return sorted({self._names.get(p[2], f"body{p[2]}") for p in pts})

    def held(self, label: str) -> bool:
        """True when the robot touches the object and the table does not."""
        c = self.contacts(label)
        return "robot" in c and "table" not in c

    def lifted(self, label: str, min_mm: float = 20.0) -> bool:
        """True when the object is at least ``min_mm`` above where it rested when the scene settled."""
        z = float(self.object_pose(label)[0][2])
        return z - self._rest_z.get(label, z) >= min_mm

    def in_tray(self, label: str, tray: str | None = None) -> bool:
        """True when ``label`` rests inside the container ``tray`` (default: the scene's only container).

        Inside means: its centre of mass lies over the tray's inner floor, its lowest point is below the
        walls' top, and the robot is not holding it.
        """
        if tray is None:
            trays = [k for k, b in self._objects.items() if b.spec.container is not None]
            if len(trays) != 1:
                raise ValueError(f"name the tray: this scene has containers {trays}")
            tray = trays[0]
        t = self._built(tray)
        box = t.spec.container
        if box is None:
            raise ValueError(f"{tray!r} is not a container")
        if label == tray:
            return False
        b = self._built(label)
        T_tray_world = np.linalg.inv(self.object_T(tray))
        pos, _ = pb.getBasePositionAndOrientation(b.body_id, physicsClientId=self._c)
        com = T_tray_world @ np.append(np.asarray(pos) * 1000.0, 1.0)
        hx, hy = box.inner_size_mm[0] / 2, box.inner_size_mm[1] / 2
        if not (abs(com[0]) <= hx and abs(com[1]) <= hy):
            return False
        lo, _hi = pb.getAABB(b.body_id, physicsClientId=self._c)
        if lo[2] * 1000.0 > self.object_T(tray)[2, 3] + box.wall_height_mm:
            return False
        return "robot" not in self.contacts(label)

    def summary(self) -> list[dict]:
        """One line of facts per object: label, tag id, position (mm), tilt, in tray."""
        trays = [k for k, b in self._objects.items() if b.spec.container is not None]
        rows = []
        for label, b in self._objects.items():
            xyz, _ = self.object_pose(label)
            rows.append({
                "label": label,
                "tag_id": b.spec.tag.id if b.spec.tag else None,
                "role": b.spec.role,
                "xyz_mm": [round(float(v), 1) + 0.0 for v in xyz],
                "tilt_deg": round(self.tilt_deg(label), 1) + 0.0,
                "in_tray": bool(len(trays) == 1 and self.in_tray(label)) if b.spec.container is None else None,
            })
        return rows

    def tag_visible_from(self, label: str, cameras_mm: np.ndarray, max_incidence_deg: float = 70.0) -> list[bool]:
        """For each camera centre (N, 3 mm): could a camera there read ``label``'s tag, by line of sight alone?

        True when the camera is on the tag's front side, at most ``max_incidence_deg`` off its normal, and none
        of the four rays from the tag's printed corners to the camera centre meets a body on the way
        (``rayTestBatch``; the robot does not count: a candidate pose is not where the arm now is). The image
        frame is not checked. Used by the evaluation to say a target was unfindable, never by execution.
        """
        T = self.tag_world_pose(label)
        h = self.spec(label).tag.size_mm / 2.0
        normal = -T[:3, 2]                                  # the detector's z points into the tag
        corners = (T @ np.array([[x, y, 0.0, 1.0] for x, y in ((-h, -h), (h, -h), (h, h), (-h, h))]).T).T[:, :3]
        starts = corners + normal * 1.0                     # off the tag's own face
        cams = np.asarray(cameras_mm, float).reshape(-1, 3)
        to_cam = cams - T[:3, 3]
        facing = to_cam @ normal >= np.linalg.norm(to_cam, axis=1) * math.cos(math.radians(max_incidence_deg))
        frm = np.repeat(starts[None], len(cams), axis=0).reshape(-1, 3) / 1000.0
        to = np.repeat(cams, 4, axis=0) / 1000.0
        clear = np.zeros(len(frm), bool)
        todo = np.arange(len(frm))
        for _ in range(4):                                  # rays stopped by the robot go on past it
            hits = pb.rayTestBatch(frm[todo].tolist(), to[todo].tolist(), physicsClientId=self._c)
            body = np.array([hit[0] for hit in hits])
            clear[todo[body == -1]] = True
            robot = body == self._robot if self._robot is not None else np.zeros(len(todo), bool)
            if not robot.any():
                break
            past = np.array([hit[3] for hit in hits])[robot]
            direction = to[todo[robot]] - frm[todo[robot]]
            frm[todo[robot]] = past + direction / np.linalg.norm(direction, axis=1, keepdims=True) * 1e-3
            todo = todo[robot]
        return [bool(f and c) for f, c in zip(facing, clear.reshape(-1, 4).all(axis=1))]
