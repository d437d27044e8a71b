"""Typed, frozen configuration loaded from ``config/``.

The cell's hard limits live in these files and nowhere else: plans, prompts and knowledge entries are
checked against them but can never change them. Loading is strict so that a typo cannot silently turn a
limit off: a missing file, an unknown key, a wrong type or an impossible value (``min > max``, a negative
speed) raises :class:`ConfigError` naming the file, the key and the reason.

Other modules describe their own files (objects, scenes) with dataclasses and load them with
:func:`load_dataclass`, so every config file in the project fails the same way.

One module per concept: :mod:`~arrc_bt.config.loader` (the strict loader), and one per file it reads:
:mod:`~arrc_bt.config.robot`, :mod:`~arrc_bt.config.camera`, :mod:`~arrc_bt.config.gripper`,
:mod:`~arrc_bt.config.perception`, :mod:`~arrc_bt.config.planning`, :mod:`~arrc_bt.config.success`. This
package puts them together (:class:`Config`, :func:`load_config`) and re-exports every name, so
``from arrc_bt.config import X`` is the one import a caller needs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from arrc_bt import defaults
from arrc_bt.config.camera import CameraConfig, DepthConfig, IntrinsicsConfig, MountConfig
from arrc_bt.config.gripper import GraspMonitorSettings, GripperConfig, ServoConfig
from arrc_bt.config.loader import ConfigError, _load_complete, load_dataclass, read_yaml
from arrc_bt.config.perception import PerceptionConfig, PerceptionOptions, WorldOptions
from arrc_bt.config.planning import (
    ModelSettings,
    OfflineSettings,
    PlanningConfig,
    RetrievalSettings,
)
from arrc_bt.config.robot import (
    ArcScan,
    Control,
    Defaults,
    ExecutorSettings,
    HorizontalScan,
    Limits,
    PlanBounds,
    Poses,
    Range,
    ReviewSettings,
    RobotConfig,
    SafetySettings,
    Scan,
    Workspace,
)
from arrc_bt.config.success import (
    HoldingThresholds,
    HoveringThresholds,
    InsideThresholds,
    RestingOnThresholds,
    SuccessSettings,
    Threshold,
    ToleranceThresholds,
)

__all__ = [
    "DEFAULT_CONFIG_DIR", "ArcScan", "CameraConfig", "Config", "ConfigError", "Control", "Defaults",
    "DepthConfig", "ExecutorSettings", "GraspMonitorSettings", "GripperConfig", "HoldingThresholds",
    "HorizontalScan", "HoveringThresholds", "InsideThresholds", "IntrinsicsConfig", "Limits",
    "ModelSettings", "MountConfig", "OfflineSettings", "PerceptionConfig", "PerceptionOptions", "PlanBounds",
    "PlanningConfig", "Poses", "Range", "RestingOnThresholds", "RetrievalSettings", "ReviewSettings", "RobotConfig",
    "SafetySettings", "Scan", "ServoConfig", "SuccessSettings", "Threshold", "ToleranceThresholds", "Workspace",
    "WorldOptions", "config_dir", "load_config", "load_dataclass", "read_yaml",
]

#: The shipped ``config/`` (the checkout's, or the installed package's copy); ``ARRC_CONFIG`` or ``--config``
#: point elsewhere.
DEFAULT_CONFIG_DIR = defaults.config_dir()


@dataclass(frozen=True)
class Config:
    """Everything a run needs to know about the cell, loaded from one ``config/`` folder."""

    root: Path
    robot: RobotConfig
    camera: CameraConfig
    gripper: GripperConfig
    perception: PerceptionOptions
    world: WorldOptions
    planning: PlanningConfig
    success: SuccessSettings

    @property
    def limits(self) -> Limits:
        return self.robot.limits

    @property
    def objects_file(self) -> Path:
        return self.root / "objects.yaml"

    def scene_file(self, name: str) -> Path:
        return self.root / "scenes" / f"{name}.yaml"

    def scene_names(self) -> list[str]:
        return sorted(p.stem for p in (self.root / "scenes").glob("*.yaml"))


def config_dir(path: str | Path | None = None) -> Path:
    """The config folder to use: an explicit path, else ``$ARRC_CONFIG``, else the shipped defaults.

    The defaults are this checkout's ``config/`` or, in an installed package, its copy
    (:func:`arrc_bt.defaults.config_dir`).
    """
    if path is not None:
        return Path(path)
    env = os.environ.get("ARRC_CONFIG")
    return Path(env) if env else defaults.config_dir()


def load_config(path: str | Path | None = None) -> Config:
    """Load and check ``robot.yaml``, ``camera.yaml``, ``gripper/gripper_config.yaml``, ``perception.yaml``,
    ``planning.yaml`` and ``success.yaml``.

    Raises:
        ConfigError: naming the file and key of the first file that is wrong.
    """
    root = config_dir(path)
    if not root.is_dir():
        raise ConfigError(root, [("", "config folder not found")])
    robot = load_dataclass(RobotConfig, root / "robot.yaml")
    camera = load_dataclass(CameraConfig, root / "camera.yaml")
    gripper = load_dataclass(GripperConfig, root / "gripper" / "gripper_config.yaml")
    sensing = _load_complete(PerceptionConfig, root / "perception.yaml")
    planning = load_dataclass(PlanningConfig, root / "planning.yaml")
    problems = planning.check_against(robot)
    if problems:
        raise ConfigError(root / "planning.yaml", problems)
    success = load_dataclass(SuccessSettings, root / "success.yaml")
    return Config(root=root, robot=robot, camera=camera, gripper=gripper, perception=sensing.perception,
                  world=sensing.world, planning=planning, success=success)

