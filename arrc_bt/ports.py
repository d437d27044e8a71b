"""The four ports the executor sees: Arm, Gripper, Camera and Clock.

One compiled tree runs on the PyBullet twin or on the real cell because executor actions touch nothing
else. The simulator (``arrc_bt.sim``) implements these protocols, and so will the hardware adapters (xArm
SDK, Dynamixel, RealSense; not written yet); a :class:`Cell` bundles one implementation of each with the
call that advances time.

Units: joint angles in radians, lengths in millimetres, gripper speed and force in the gripper SDK's units,
time in seconds of the cell's :class:`Clock` (sim time in simulation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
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


@dataclass
class Cell:
    """One implementation of each port plus the call that moves time forward by one control period.

    ``advance(dt)`` steps physics in simulation and sleeps to the next period on hardware. ``ground_truth``
    is the simulator's oracle (object poses, contacts) and is None on hardware. ``close`` releases devices.
    """

    arm: Arm
    gripper: Gripper
    camera: Camera
    clock: Clock
    advance: Callable[[float], None]
    backend: str = "sim"
    ground_truth: Any = None
    close: Callable[[], None] = field(default=lambda: None)

    @property
    def is_hardware(self) -> bool:
        return self.backend != "sim"
