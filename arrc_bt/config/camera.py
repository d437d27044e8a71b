"""``config/camera.yaml``: the wrist camera's intrinsics, its depth range and its hand-eye mount.

:class:`MountConfig` is also the form of every rigid transform a config or calibration file holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from arrc_bt.config.loader import _positive


@dataclass(frozen=True)
class IntrinsicsConfig:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def check(self) -> list[tuple[str, str]]:
        return _positive(self, "width", "height", "fx", "fy")


@dataclass(frozen=True)
class DepthConfig:
    min_m: float
    max_m: float
    scale_m: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "min_m", "max_m", "scale_m")
        if self.min_m >= self.max_m:
            problems.append(("min_m", f"min_m {self.min_m} >= max_m {self.max_m}"))
        return problems


#: The rates a D435 streams both colour and depth at 640x480 (Intel's datasheet): the device refuses others.
D435_RATES = (6, 15, 30, 60)


@dataclass(frozen=True)
class DeviceConfig:
    """The RealSense on the real cell (``arrc_bt/hardware/realsense.py``); the twin's camera ignores it.

    ``serial`` is the camera to open when ``--camera`` names none (None: it must be named); ``fps`` the rate
    asked of it; ``timeout_s`` how long a capture waits for a pair before it reports a dropout; ``warmup_s`` how
    long opening waits for the first complete pair.
    """

    serial: str | None = None
    fps: int = 30
    timeout_s: float = 2.0
    warmup_s: float = 5.0

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "timeout_s", "warmup_s")
        if self.fps not in D435_RATES:
            problems.append(("fps", f"{self.fps} is not a D435 rate for colour and depth at 640x480 "
                                    f"({', '.join(map(str, D435_RATES))})"))
        if self.serial is not None and not (self.serial.strip() and self.serial.isalnum()):
            problems.append(("serial", f"{self.serial!r} is not a RealSense serial number (letters and digits)"))
        return problems


@dataclass(frozen=True)
class MountConfig:
    """A rigid transform as translation (mm) and roll-pitch-yaw (deg, extrinsic XYZ)."""

    xyz_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]


@dataclass(frozen=True)
class CameraConfig:
    intrinsics: IntrinsicsConfig
    depth: DepthConfig
    hand_eye: MountConfig
    device: DeviceConfig = field(default_factory=DeviceConfig)
