"""``config/manipulation.yaml``: how the executor searches the table, grasps from shape and places.

Working values, not limits: the caps in ``config/robot.yaml`` bound every motion these choices lead to.
Loaded strictly (unknown keys, missing keys and bad values fail with the file and key), once per config
folder.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path

from arrc_bt.config import Config, ConfigError, load_dataclass
from arrc_bt.config.gripper import GripperGeometry
from arrc_bt.config.loader import _non_negative, _positive

#: The finger and body sizes live in ``config/gripper/gripper_config.yaml`` (``geometry:``); the name is kept
#: for the modules that read them through :func:`manipulation`.
FingerGeometry = GripperGeometry

FILE = "manipulation.yaml"


@dataclass(frozen=True)
class CoverageSettings:
    """What a view counts as seen, and how far the search goes (see the file's comments)."""

    cell_mm: float
    border_px: float
    max_range_mm: float
    max_tilt_deg: float
    enough_fraction: float
    extra_views: int
    edge_pad_mm: float
    max_extra_views: int = 4                  # views the arc scan adds (oblique ones under overhangs included)
    min_new_cells: int = 3                    # a view adding fewer cells than this adds nothing
    surface_mm: float = 40.0                  # a surface seen from above only may be this thin (choosing views)
    oblique_elevations_deg: tuple[float, ...] = (40.0, 55.0)
    oblique_distances_mm: tuple[float, ...] = (320.0, 420.0)
    oblique_azimuth_step_deg: float = 30.0

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "cell_mm", "max_range_mm", "max_tilt_deg", "surface_mm",
                             "oblique_azimuth_step_deg")
        problems += _non_negative(self, "border_px", "extra_views", "edge_pad_mm", "max_extra_views",
                                  "min_new_cells")
        if any(not 0 < e < 90 for e in self.oblique_elevations_deg):
            problems.append(("oblique_elevations_deg", f"each must be in (0, 90), got {self.oblique_elevations_deg}"))
        if any(d <= 0 for d in self.oblique_distances_mm):
            problems.append(("oblique_distances_mm", f"each must be > 0, got {self.oblique_distances_mm}"))
        if not 0 < self.enough_fraction <= 1:
            problems.append(("enough_fraction", f"must be in (0, 1], got {self.enough_fraction}"))
        return problems


@dataclass(frozen=True)
class GraspSettings:
    """How a grasp is chosen from shape and pose, and how a doubtful one is retried."""

    descent_clearance_mm: float
    yaw_uncertainty_deg: float
    position_uncertainty_mm: float
    min_pad_overlap_mm: float
    max_squeeze_fraction: float
    grasp_depth_mm: float
    high_overlap_mm: float
    yaw_step_deg: float
    axial_step_mm: float
    regrasp_yaw_deg: float
    regrasp_offset_mm: float
    regrasp_attempts: int
    doubt_width_mm: float
    regrasp_speed_mm_s: float
    pitch_deg: tuple[float, ...] = (0.0,)

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "min_pad_overlap_mm", "grasp_depth_mm", "yaw_step_deg", "axial_step_mm",
                             "doubt_width_mm", "regrasp_speed_mm_s")
        if not self.pitch_deg or self.pitch_deg[0] != 0 or any(not 0 <= p < 60 for p in self.pitch_deg) \
                or list(self.pitch_deg) != sorted(set(self.pitch_deg)):
            problems.append(("pitch_deg", "must start at 0 and rise, each in [0, 60) deg (0: top-down), got "
                                          f"{list(self.pitch_deg)}"))
        problems += _non_negative(self, "descent_clearance_mm", "yaw_uncertainty_deg", "position_uncertainty_mm",
                                  "max_squeeze_fraction", "regrasp_yaw_deg", "regrasp_offset_mm", "regrasp_attempts")
        if self.high_overlap_mm < self.min_pad_overlap_mm:
            problems.append(("high_overlap_mm", f"must be at least min_pad_overlap_mm ({self.min_pad_overlap_mm:g}), "
                                                f"got {self.high_overlap_mm:g}"))
        return problems


@dataclass(frozen=True)
class PlacementSettings:
    """Free-space placement: the grid, the gap kept to what is there, the support a stack needs, and how far
    past the held width each jaw opens at the release (:func:`arrc_bt.placement.release_opening_mm`), how far
    from where it was picked a placement on the table may go, how many reachable placements have their lowering
    checked, and how long a release that stops short waits before it tries the full stroke."""

    cell_mm: float
    gap_mm: float
    stack_support_fraction: float
    release_margin_mm: float
    table_window_mm: float
    lowering_checks: int
    release_settle_s: float
    spread_spots: int = 3

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "cell_mm", "release_margin_mm", "table_window_mm", "lowering_checks",
                             "release_settle_s") + _non_negative(self, "gap_mm", "spread_spots")
        if not 0 < self.stack_support_fraction <= 1:
            problems.append(("stack_support_fraction", f"must be in (0, 1], got {self.stack_support_fraction}"))
        return problems


@dataclass(frozen=True)
class HeightMapSettings:
    """The depth height map of the reachable table (:mod:`arrc_bt.height_map`)."""

    cell_mm: float
    pixel_stride: int
    table_band_mm: float
    min_points: int
    max_range_mm: float
    arm_clearance_mm: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "cell_mm", "pixel_stride", "min_points", "max_range_mm")
        return problems + _non_negative(self, "table_band_mm", "arm_clearance_mm")


@dataclass(frozen=True)
class CollisionSettings:
    """The swept-volume check before every move (:mod:`arrc_bt.safety.collision`)."""

    margin_mm: float
    surface_step_mm: float
    path_step_mm: float
    max_samples: int
    link_radius_mm: float
    start_contact_slack_mm: float
    contact_pad_mm: float
    separating_depth_mm: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "surface_step_mm", "path_step_mm", "max_samples")
        return problems + _non_negative(self, "margin_mm", "link_radius_mm", "start_contact_slack_mm",
                                        "contact_pad_mm", "separating_depth_mm")


@dataclass(frozen=True)
class RecoverySettings:
    """How the approach and the descent get round a neighbour before a refusal reaches the planner
    (``docs/ROBUSTNESS.md``, "Recovering from a refusal")."""

    hover_clearance_mm: float
    narrow_slack_mm: float
    descent_alternatives: int

    def check(self) -> list[tuple[str, str]]:
        return _positive(self, "hover_clearance_mm") + _non_negative(self, "narrow_slack_mm", "descent_alternatives")


@dataclass(frozen=True)
class ManipulationConfig:
    coverage: CoverageSettings
    grasping: GraspSettings
    placement: PlacementSettings
    height_map: HeightMapSettings
    collision: CollisionSettings
    recovery: RecoverySettings
    fingers: GripperGeometry | None = None     # set from the gripper config by :func:`manipulation`, never the file

    def check(self) -> list[tuple[str, str]]:
        if self.fingers is not None:
            return [("fingers", "the finger and body sizes moved to gripper/gripper_config.yaml (geometry:); "
                                "remove them here")]
        return []


def manipulation(config: Config) -> ManipulationConfig:
    """The settings of ``manipulation.yaml`` in this config's folder, or the shipped ones when a folder made
    before the file existed has none (they are working values, not limits: the caps stay the folder's own).

    Raises:
        ConfigError: the file is wrong (file and key named).
    """
    path = Path(config.root) / FILE
    if not path.is_file():
        from arrc_bt import defaults

        path = defaults.config_dir() / FILE
    return _with_fingers(_load(path), config.gripper.geometry)


@functools.lru_cache(maxsize=8)
def _with_fingers(settings: ManipulationConfig, fingers: GripperGeometry) -> ManipulationConfig:
    return dataclasses.replace(settings, fingers=fingers)


@functools.lru_cache(maxsize=8)
def _load(path: Path) -> ManipulationConfig:
    if not path.is_file():
        raise ConfigError(path, [("", "missing: the search, grasp and placement settings")])
    return load_dataclass(ManipulationConfig, path)
