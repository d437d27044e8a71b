"""The ports the executor sees: Arm, Gripper, Camera and Clock, and the :class:`Cell` that bundles them.

One compiled tree runs on the PyBullet twin or on the real cell because executor actions touch nothing
else. Every backend (the simulator in ``arrc_bt.sim``; the hardware adapters for the xArm SDK, Dynamixel and
RealSense next) subclasses :class:`Cell` and is built by :func:`arrc_bt.backends.make_cell`; the core never
imports a backend itself.

Units: joint angles in radians, lengths in millimetres, gripper speed and force in the gripper SDK's units,
time in seconds of the cell's :class:`Clock` (sim time in simulation).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Clock(Protocol):
    """The one source of time for timeouts, rates and traces. Never read the wall clock instead."""

    def now(self) -> float: ...


class ManualClock:
    """A clock that only moves when told to: for tests and for anything driven tick by tick."""

    def __init__(self, start: float = 0.0):
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        if dt < 0:
            raise ValueError(f"time cannot go backwards (dt={dt})")
        self._t += dt


@runtime_checkable
class Arm(Protocol):
    """A six-joint arm in servo-mode semantics: one joint setpoint per control tick.

    ``command_joints`` does not block; the setpoint is followed until the next one. Cartesian poses come
    from our own kinematics (``arrc_bt.kinematics``), never from the controller.
    """

    def joint_positions(self) -> np.ndarray:
        """Measured joint angles (rad), shape (6,)."""
        ...

    def command_joints(self, q: np.ndarray) -> None:
        """Send one joint setpoint (rad). Hardware adapters refuse setpoints while faulted."""
        ...

    def fault(self) -> str | None:
        """A description of the current controller fault, or None when healthy."""
        ...

    def stop(self) -> None:
        """Hold the current position now (setpoint := measured)."""
        ...

    def clear_fault(self) -> None:
        """Clear a controller fault and hold (xArm: ``clean_error``, ``motion_enable``, ``set_state(0)``).

        Only the emergency retreat calls it, to rise clear after a fault; a fault that does not clear
        leaves the arm holding still.
        """
        ...


@dataclass(frozen=True)
class GripperState:
    width_mm: float
    load: float          # SDK units, >= 0; grows with grip force on an object
    moving: bool
    fault: str | None = None


@runtime_checkable
class Gripper(Protocol):
    """A parallel-jaw gripper. Speed and force are in SDK units; callers have already capped them."""

    def command(self, width_mm: float, speed: float, force: float) -> None: ...

    def state(self) -> GripperState: ...

    def emergency_open(self) -> None:
        """Open at once with the lowest force, whatever was commanded."""
        ...


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in the OpenCV convention (pixel centres at integer coordinates)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Frame:
    """One RGB-D capture: colour, metric depth aligned to colour, intrinsics and when it was taken.

    ``joints`` holds the arm's joint angles (rad) at capture time when the camera's driver knows them,
    so perception can place the camera through forward kinematics at that instant.
    """

    color: np.ndarray            # (H, W, 3) uint8, RGB
    depth_m: np.ndarray          # (H, W) float32 metres; 0 where invalid
    intrinsics: Intrinsics
    stamp: float                 # Clock time of capture
    joints: np.ndarray | None = None


@runtime_checkable
class Camera(Protocol):
    def capture(self) -> Frame: ...


@runtime_checkable
class GroundTruth(Protocol):
    """The simulator's oracle: what really is where (mm, robot base frame). Absent on hardware.

    Only evaluation reads it (the success judge, the run summary, tests); nothing on the execution path may,
    or the twin would know more than the real cell can.
    """

    def labels(self) -> list[str]:
        """The scene's object labels."""
        ...

    def spec(self, label: str) -> Any:
        """The object's :class:`arrc_bt.objects.ObjectSpec`."""
        ...

    def object_T(self, label: str) -> np.ndarray:
        """4x4 pose (mm) of the object frame (footprint centre on its resting surface, z up)."""
        ...

    def object_pose(self, label: str) -> tuple[np.ndarray, np.ndarray]:
        """(xyz_mm, quaternion x, y, z, w) of the object frame."""
        ...

    def tag_world_pose(self, label: str) -> np.ndarray:
        """4x4 pose (mm) of the object's tag; raises ValueError when it has none."""
        ...

    def contacts(self, label: str) -> list[str]:
        """What the object touched in the last physics step: labels, ``"table"``, ``"robot"``."""
        ...


class Cell(ABC):
    """One implementation of each port plus the call that moves time forward by one control period.

    Each backend subclasses it (``arrc_bt.sim.cell.SimCell``; the real cell next) and is built by
    :func:`arrc_bt.backends.make_cell`, so nothing downstream knows which one it drives. A cell is a context
    manager: ``with make_cell(config) as cell: ...`` releases its devices whatever happens.

    Attributes:
        arm, gripper, camera, clock: the ports.
        backend: a name for records, messages and the safety mode: a backend built by
            :func:`arrc_bt.backends.make_cell` reports its row's name in :data:`arrc_bt.backends.BACKENDS`
            (``"sim"``, ...); a :class:`PortCell` reports whatever it was given (``"scripted"``, ``"ports"``).
            Whether the cell moves a real arm is :attr:`is_hardware`, not this name.
    """

    backend: str = ""

    def __init__(self, arm: Arm, gripper: Gripper, camera: Camera, clock: Clock):
        self.arm, self.gripper, self.camera, self.clock = arm, gripper, camera, clock

    @abstractmethod
    def advance(self, dt: float) -> None:
        """Move time forward by ``dt`` seconds: step physics in simulation, sleep to the next period on hardware."""

    @abstractmethod
    def close(self) -> None:
        """Release the devices (or the physics client). Safe to call twice."""

    @property
    @abstractmethod
    def is_hardware(self) -> bool:
        """True when commands move a real arm (the safety mode refuses ``caps_off`` then)."""

    @property
    def ground_truth(self) -> GroundTruth | None:
        """The simulator's oracle; None on hardware, where nobody knows the truth."""
        return None

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PortCell(Cell):
    """A cell assembled from ports you already hold: scripted ports in tests and examples, an adapter being written.

    Args:
        arm, gripper, camera, clock: the ports.
        advance: what moving time by ``dt`` means (e.g. ``ManualClock.advance``).
        backend: the name reported in records and to the safety mode.
        hardware: whether the ports drive a real device. The default guesses from the name (anything but
            ``"sim"`` is hardware) because ports handed in from outside may well be an adapter on a real arm,
            and a wrong "hardware" only refuses the caps-off ablation while a wrong "simulated" would allow it
            on a real arm; scripted or simulated ports say ``hardware=False``.
        close: releases the ports.
    """

    def __init__(self, arm: Any, gripper: Any, camera: Any, clock: Clock, advance: Callable[[float], None],
                 backend: str = "ports", hardware: bool | None = None, close: Callable[[], None] | None = None):
        super().__init__(arm, gripper, camera, clock)
        self.backend = backend
        self._advance, self._close = advance, close
        self._hardware = backend != "sim" if hardware is None else hardware

    def advance(self, dt: float) -> None:
        self._advance(dt)

    def close(self) -> None:
        if self._close is not None:
            self._close()

    @property
    def is_hardware(self) -> bool:
        return self._hardware
