"""``config/camera.yaml``: the wrist camera's intrinsics, its depth range and its hand-eye mount.

:class:`MountConfig` is also the form of every rigid transform a config or calibration file holds.
"""

from __future__ import annotations

from dataclasses import dataclass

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
