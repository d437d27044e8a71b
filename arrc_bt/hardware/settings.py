"""``config/xarm.yaml``: how the hardware cell talks to the xArm controller (timeouts, tolerances, identity).

The speed caps and the workspace boundary the controller is fenced with are not here: they are
``robot.yaml: limits``, the one home of every limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from arrc_bt.config import Config
from arrc_bt.config.loader import load_dataclass

FILE_NAME = "xarm.yaml"


@dataclass(frozen=True)
class XArmSettings:
    connect_timeout_s: float = 3.0
    command_timeout_s: float = 0.25
    report_timeout_s: float = 1.5
    forbid_uds: bool = True
    expected_device_type: int = 12
    expected_axes: int = 6
    kinematics_tolerance_mm: float = 1.0
    kinematics_tolerance_deg: float = 0.5
    fence_speed_tolerance: float = 0.5
    fence_boundary_tolerance_mm: float = 1.0
    silent_after_s: float = 2.0

    def check(self) -> list[tuple[str, str]]:
        problems = []
        for key in ("connect_timeout_s", "command_timeout_s", "report_timeout_s", "kinematics_tolerance_mm",
                    "kinematics_tolerance_deg", "fence_speed_tolerance", "fence_boundary_tolerance_mm",
                    "silent_after_s"):
            if not getattr(self, key) > 0:
                problems.append((key, f"must be > 0, got {getattr(self, key)}"))
        return problems


def load_xarm_settings(config: Config) -> XArmSettings:
    """The settings in ``<config>/xarm.yaml`` (the defaults above when the file is absent).

    Raises:
        ConfigError: the file exists but a key is unknown or a value impossible (file and key named).
    """
    path = Path(config.root) / FILE_NAME
    if not path.is_file():
        return XArmSettings()
    return load_dataclass(XArmSettings, path)
