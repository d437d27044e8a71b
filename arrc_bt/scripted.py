"""Scripted ports: an in-memory cell whose arm, gripper and camera do exactly what they are told.

The executor's real action scripts run on it without a simulator or a device, tick by tick, in
microseconds: for the example that ticks a plan without a simulator (``examples/02``) and for the tests of
the action scripts (the registry-wide test runs every action on it).
The arm reaches each setpoint at once (a perfect servo); the gripper closes on an object whose grasp point
is under the TCP (within ``grasp_radius_mm``), and the held object then moves with the TCP; the camera
returns empty frames and :class:`ScriptedPerception` reports every tag of the scene exactly where it is.
Nothing here is physics: what a scripted run proves is the control flow, the gates and the bookkeeping.

Example:
    >>> from arrc_bt.config import load_config
    >>> cell, scene = scripted_cell(load_config())
    >>> cell.backend, cell.is_hardware, round(float(scene.tcp()[2, 3]))
    ('scripted', False, 350)
"""

from __future__ import annotations

import math

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.perception import Observation
from arrc_bt.ports import Frame, GripperState, Intrinsics, ManualClock, PortCell


class ScriptedArm:
    """Joint positions follow the commanded setpoints exactly (a perfect servo)."""

    def __init__(self, q0: np.ndarray):
        self.q = np.asarray(q0, dtype=float).copy()
        self.commands = 0

    def joint_positions(self) -> np.ndarray:
        return self.q.copy()

    def command_joints(self, q: np.ndarray) -> None:
        self.q = np.asarray(q, dtype=float).copy()
        self.commands += 1

    def fault(self) -> str | None:
        return None

    def stop(self) -> None:
        pass

    def clear_fault(self) -> None:
        pass


class ScriptedGripper:
    """Jaws that reach the commanded width one tick after the command, unless an object is in between."""

    def __init__(self, scene: ScriptedScene, width_mm: float):
        self.scene, self.width, self.load, self.moving = scene, width_mm, 0.0, False

    def command(self, width_mm: float, speed: float, force: float) -> None:
        self.moving = True
        grasped = self.scene.object_between_jaws() if width_mm < self.width else None
        if grasped is not None:
            self.width, self.load = self.scene.library[grasped].grasp.width_mm, force
            self.scene.attach(grasped)
        else:
            self.width, self.load = width_mm, 0.0
            self.scene.release()

    def state(self) -> GripperState:
        moving, self.moving = self.moving, False
        return GripperState(width_mm=self.width, load=self.load, moving=moving)

    def emergency_open(self) -> None:
        self.command(self.scene.config.gripper.stroke_mm[1], 1.0, 0.0)


class ScriptedScene:
    """Where the objects are (object frames in the base frame, mm) and which one hangs in the gripper."""

    def __init__(self, config: Config, arm: ScriptedArm, scene: str = "default", grasp_radius_mm: float = 15.0):
        from arrc_bt.objects import load_objects
        from arrc_bt.scene import load_layout

        self.config, self.arm, self.grasp_radius_mm = config, arm, grasp_radius_mm
        self.library = load_objects(config.objects_file)
        top = self.library.table.top_z_mm
        self.poses = {p.label: p.T_world_object(top) for p in load_layout(config, scene).objects}
        self.held: str | None = None
        self._held_in_tcp: np.ndarray | None = None

    def tcp(self) -> np.ndarray:
        return kin.fk(self.arm.q, tuple(self.config.gripper.tcp_offset_mm))

    def object_T(self, label: str) -> np.ndarray:
        if label == self.held and self._held_in_tcp is not None:
            return self.tcp() @ self._held_in_tcp
        return self.poses[label]

    def object_between_jaws(self) -> str | None:
        tcp = self.tcp()[:3, 3]
        for label in self.poses:
            spec = self.library[label]
            if spec.grasp is None:
                continue
            if np.linalg.norm((self.object_T(label) @ spec.grasp_in_object())[:3, 3] - tcp) < self.grasp_radius_mm:
                return label
        return None

    def attach(self, label: str) -> None:
        self.held, self._held_in_tcp = label, np.linalg.inv(self.tcp()) @ self.object_T(label)

    def release(self) -> None:
        if self.held is not None:
            self.poses[self.held] = self.object_T(self.held)
        self.held, self._held_in_tcp = None, None


class ScriptedCamera:
    """Frames of nothing but the clock and the joints: ScriptedPerception knows what they show."""

    def __init__(self, arm: ScriptedArm, clock: ManualClock):
        self.arm, self.clock = arm, clock
        self.intrinsics = Intrinsics(width=4, height=4, fx=1.0, fy=1.0, cx=2.0, cy=2.0)

    def capture(self) -> Frame:
        return Frame(color=np.zeros((4, 4, 3), np.uint8), depth_m=np.zeros((4, 4), np.float32),
                     intrinsics=self.intrinsics, stamp=self.clock.now(), joints=self.arm.q.copy())


class ScriptedPerception:
    """Every tag of the scene, seen exactly where it is (``hidden`` labels are never seen)."""

    def __init__(self, scene: ScriptedScene, hidden: tuple[str, ...] = ()):
        self.scene, self.hidden = scene, set(hidden)

    def observe(self, frame: Frame) -> list[Observation]:
        cam = self.scene.tcp()[:3, 3]
        out = []
        for label in self.scene.poses:
            spec = self.scene.library[label]
            if label in self.hidden or spec.tag is None:
                continue
            T = self.scene.object_T(label) @ spec.tag_in_object()
            out.append(Observation(
                tag_id=spec.tag.id, label=label, bbox=(0.0, 0.0, 1.0, 1.0),
                position_mm=tuple(float(v) for v in T[:3, 3]), yaw_deg=math.degrees(math.atan2(T[1, 0], T[0, 0])),
                confidence=1.0, stamp=frame.stamp, pixel_size=60.0, depth_spread_mm=0.5, source="depth",
                consistent=True, hamming=0, decision_margin=80.0, R_base_tag=T[:3, :3],
                camera_xyz_mm=(float(cam[0]), float(cam[1]), float(cam[2]))))
        return out


def scripted_cell(config: Config, scene: str = "default") -> tuple[PortCell, ScriptedScene]:
    """An in-memory cell at the home pose with the scene's objects where its layout puts them."""
    clock = ManualClock()
    arm = ScriptedArm(np.radians(config.robot.poses.home_joints_deg))
    world = ScriptedScene(config, arm, scene)
    cell = PortCell(arm, ScriptedGripper(world, config.gripper.stroke_mm[1]), ScriptedCamera(arm, clock), clock,
                    clock.advance, backend="scripted", hardware=False)
    return cell, world
