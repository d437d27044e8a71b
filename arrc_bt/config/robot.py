"""``config/robot.yaml``: the cell's hard limits and the values the executor, the validator and the
safety layer work with inside them.

:class:`RobotConfig` checks the sections against each other (a default speed above the speed limit, a
scan waypoint outside the workspace), so no working value in this file can exceed a limit it must respect.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from arrc_bt.config.loader import _non_negative, _positive
from arrc_bt.config.rated import rated_problems


@dataclass(frozen=True)
class Range:
    """A closed interval; YAML ``[lo, hi]``."""

    lo: float
    hi: float

    def __contains__(self, v: float) -> bool:
        return self.lo <= v <= self.hi

    def margin(self, v: float) -> float:
        """Distance from ``v`` to the nearer end (negative outside)."""
        return min(v - self.lo, self.hi - v)


@dataclass(frozen=True)
class Workspace:
    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def check(self) -> list[tuple[str, str]]:
        return [(n, f"min {lo} > max {hi}") for n, (lo, hi) in self.axes() if lo > hi]

    def axes(self) -> list[tuple[str, tuple[float, float]]]:
        return [("x", self.x), ("y", self.y), ("z", self.z)]

    def contains(self, xyz_mm: Any, pad_mm: float = 0.0) -> bool:
        """True when the point lies inside the box shrunk by ``pad_mm`` on every side."""
        return self.margin(xyz_mm) >= pad_mm

    def margin(self, xyz_mm: Any) -> float:
        """Signed distance (mm) to the nearest face: positive inside, negative outside."""
        return min(min(v - lo, hi - v) for v, (_, (lo, hi)) in zip(xyz_mm, self.axes()))


@dataclass(frozen=True)
class Limits:
    max_tcp_speed_mm_s: float
    max_tcp_acc_mm_s2: float
    max_tcp_jerk_mm_s3: float
    max_joint_speed_deg_s: float
    max_joint_acc_deg_s2: float
    workspace_mm: Workspace
    gripper_max_speed: float
    gripper_max_force: float
    check_interval_s: float
    max_single_move_mm: float
    measurement_tolerance: float
    speed_window_s: float               # the monitor's speeds: distance over this much of its readings
    boundary_tolerance_mm: float        # a realised TCP may sit this far past a face (arrc_bt.safety.bounds)

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(
            self, "max_tcp_speed_mm_s", "max_tcp_acc_mm_s2", "max_tcp_jerk_mm_s3", "max_joint_speed_deg_s",
            "max_joint_acc_deg_s2", "gripper_max_speed", "gripper_max_force", "check_interval_s",
            "max_single_move_mm",
        )
        if not 0 <= self.measurement_tolerance < 0.5:
            problems.append(("measurement_tolerance", f"must be in [0, 0.5), got {self.measurement_tolerance}"))
        if not 0 <= self.speed_window_s <= self.check_interval_s:     # detection stays within the check interval
            problems.append(("speed_window_s", f"must be in [0, check_interval_s {self.check_interval_s}] s, got "
                             f"{self.speed_window_s}"))
        if not 0.1 <= self.boundary_tolerance_mm <= 2.0:      # at least a path sample's IK error (safety.bounds)
            problems.append(("boundary_tolerance_mm", f"must be in [0.1, 2] mm, got {self.boundary_tolerance_mm}"))
        return problems + rated_problems(self)       # no cap above what the hardware is rated for


@dataclass(frozen=True)
class Control:
    rate_hz: float
    joint_speed_headroom: float = 0.0   # motions are shaped this fraction below each joint's speed cap

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def check(self) -> list[tuple[str, str]]:
        problems = [] if 1 <= self.rate_hz <= 1000 else [("rate_hz", f"must be in [1, 1000] Hz, got {self.rate_hz}")]
        if not 0 <= self.joint_speed_headroom <= 0.2:
            problems.append(("joint_speed_headroom", f"must be in [0, 0.2], got {self.joint_speed_headroom}"))
        return problems


@dataclass(frozen=True)
class Defaults:
    retries: int
    step_timeout_s: float
    plan_timeout_s: float
    retreat_timeout_s: float
    speed_mm_s: float
    hover_mm: float
    max_plan_steps: int
    max_replans: int
    max_reprompts: int
    grip_force_sdk: float               # parameter defaults an action names by key (each checked against its
    grip_speed_sdk: float               # bound when the action registry meets this config)
    retreat_mm: float
    place_clearance_mm: float
    joint_speed_deg_s: float            # GO_HOME joint_speed_deg_s (checked against limits.max_joint_speed_deg_s)

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "step_timeout_s", "plan_timeout_s", "retreat_timeout_s", "speed_mm_s", "hover_mm",
                             "max_plan_steps", "grip_force_sdk", "grip_speed_sdk", "retreat_mm", "joint_speed_deg_s")
        problems += _non_negative(self, "retries", "max_replans", "max_reprompts")
        return problems


@dataclass(frozen=True)
class ExecutorSettings:
    """Working values of the executor's actions; the limits bound them (checked by RobotConfig)."""

    approach_tolerance_mm: float
    travel_clearance_mm: float
    jaw_margin_mm: float
    place_lower_speed_mm_s: float
    overhang_lift_mm: float
    overhang_extract_mm: float
    overhang_speed_mm_s: float
    approach_attempts: int
    approach_look_s: float
    settle_look_s: float
    dispute_looks: int
    place_look_s: float
    place_yaw_step_deg: float
    place_yaw_count: int
    overhang_coincide_mm: float
    held_floor_slack_mm: float
    ceiling_margin_mm: float
    min_rise_mm: float
    single_move_leg_factor: float
    servo_catch_up_s: float
    settle_tolerance_deg: float
    arrival_tolerance_mm: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "approach_tolerance_mm", "travel_clearance_mm", "place_lower_speed_mm_s",
                             "overhang_speed_mm_s", "approach_attempts", "place_yaw_step_deg", "place_yaw_count",
                             "settle_tolerance_deg", "arrival_tolerance_mm")
        problems += _non_negative(self, "jaw_margin_mm", "overhang_lift_mm", "overhang_extract_mm", "approach_look_s",
                                  "settle_look_s", "dispute_looks", "place_look_s", "overhang_coincide_mm",
                                  "held_floor_slack_mm", "ceiling_margin_mm", "min_rise_mm", "servo_catch_up_s")
        if not 0 < self.single_move_leg_factor <= 1:
            problems.append(("single_move_leg_factor", f"must be in (0, 1] (a leg may never exceed "
                             f"limits.max_single_move_mm), got {self.single_move_leg_factor}"))
        if self.place_yaw_step_deg * self.place_yaw_count > 360.0 + 1e-9:
            problems.append(("place_yaw_count", f"{self.place_yaw_count} steps of {self.place_yaw_step_deg} deg "
                             "go round more than once"))
        return problems


#: plan_bounds keys that are floors under a limit (a single number), not ``[lo, hi]`` ranges.
_FLOOR_OF = {"min_speed_mm_s": "max_tcp_speed_mm_s", "min_joint_speed_deg_s": "max_joint_speed_deg_s",
             "min_grip_force_sdk": "gripper_max_force", "min_grip_speed_sdk": "gripper_max_speed"}


class PlanBounds(Mapping[str, Any]):
    """The named ranges a plan's parameters must fall in: ``name: [lo, hi]``, or ``name: number`` for a floor.

    An action's parameter names its bound by key (``plan_bounds.hover_mm``), so a new action's range is one
    line in ``robot.yaml`` and no code. Floors (``min_speed_mm_s``) sit under a limit: the upper end of a
    speed or a force is always a ``limits.*`` key, never a plan bound. Attribute access
    (``plan_bounds.min_speed_mm_s``) reads an entry.
    """

    def __init__(self, entries: Mapping[str, Any]):
        self._entries = {str(k): tuple(v) if isinstance(v, (list, tuple)) else v for k, v in entries.items()}

    def __getitem__(self, name: str) -> Any:
        return self._entries[name]

    def __iter__(self) -> Any:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["_entries"][name]
        except KeyError:
            raise AttributeError(f"plan_bounds has no entry {name!r} (known: {', '.join(self)})") from None

    def __repr__(self) -> str:
        return f"PlanBounds({self._entries!r})"

    def range(self, name: str) -> tuple[float, float]:
        """The ``[lo, hi]`` entry ``name``; a KeyError names the entries there are."""
        value = self._entries.get(name)
        if not isinstance(value, tuple):
            raise KeyError(f"plan_bounds.{name} is not a [lo, hi] range (known: {', '.join(self)})")
        return value  # type: ignore[return-value]

    def check(self, limits: Limits | None = None) -> list[tuple[str, str]]:
        problems: list[tuple[str, str]] = []
        for name, value in self._entries.items():
            problems += _check_bound(name, value, limits)
        needed = [("timeout_sec", "range"), ("retries", "range")] + [(f, "floor") for f in _FLOOR_OF]
        for name, what in needed:
            if name not in self._entries:
                problems.append((name, f"missing (a {what} every plan needs)"))
        return problems


def _check_bound(name: str, value: Any, limits: Limits | None) -> list[tuple[str, str]]:
    def number(v: Any) -> bool:
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

    if name in _FLOOR_OF:
        if not number(value) or value <= 0:
            return [(name, f"must be a number > 0, got {value!r}")]
        cap = getattr(limits, _FLOOR_OF[name]) if limits is not None else math.inf
        return [(name, f"{value} is above limits.{_FLOOR_OF[name]} {cap}")] if value > cap else []
    if not (isinstance(value, tuple) and len(value) == 2 and all(number(v) for v in value)):
        shown = list(value) if isinstance(value, tuple) else value
        return [(name, f"expected [lo, hi] (two finite numbers) or a floor min_*, got {shown!r}")]
    lo, hi = value
    if lo > hi:
        return [(name, f"min {lo} > max {hi}")]
    if name in ("timeout_sec", "retries") and lo < 0:
        return [(name, f"must not be negative, got {lo}")]
    return []


@dataclass(frozen=True)
class ReviewSettings:
    """When the validator marks a step for a person to confirm (``arrc run --confirm``)."""

    speed_fraction: float               # a speed over this fraction of limits.max_tcp_speed_mm_s
    force_fraction: float               # a grip force over this fraction of limits.gripper_max_force
    workspace_margin_mm: float          # an absolute target closer than this to the workspace boundary

    def check(self) -> list[tuple[str, str]]:
        problems = [(n, f"must be in (0, 1], got {getattr(self, n)}")
                    for n in ("speed_fraction", "force_fraction") if not 0 < getattr(self, n) <= 1]
        return problems + _non_negative(self, "workspace_margin_mm")


@dataclass(frozen=True)
class Poses:
    home_joints_deg: tuple[float, float, float, float, float, float]
    safe_height_mm: float


@dataclass(frozen=True)
class HorizontalScan:
    height_mm: float
    waypoints_xy_mm: tuple[tuple[float, float], ...]
    speed_mm_s: float
    dwell_s: float

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "height_mm", "speed_mm_s")
        if not self.waypoints_xy_mm:
            problems.append(("waypoints_xy_mm", "needs at least one waypoint"))
        return problems


Joints6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class ArcScan:
    LEFT: Joints6
    CENTER: Joints6
    RIGHT: Joints6
    joint_speed_deg_s: float
    dwell_s: float

    def views(self) -> list[tuple[str, Joints6]]:
        return [("LEFT", self.LEFT), ("CENTER", self.CENTER), ("RIGHT", self.RIGHT)]

    def check(self) -> list[tuple[str, str]]:
        return _positive(self, "joint_speed_deg_s")


@dataclass(frozen=True)
class Scan:
    horizontal: HorizontalScan
    arc: ArcScan



@dataclass(frozen=True)
class SafetySettings:
    """Working values of the safety layer's responses (``safety:`` in robot.yaml); the limits bound them.

    Attributes:
        retreat_speed_mm_s: TCP speed of the emergency retreat (at most ``limits.max_tcp_speed_mm_s``).
        retreat_fractions: parts of the rise to ``poses.safe_height_mm`` tried in turn, largest first, when
            the whole rise cannot be planned (IK or the joint caps on the way up).
    """

    retreat_speed_mm_s: float
    retreat_fractions: tuple[float, ...]

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "retreat_speed_mm_s")
        fr = list(self.retreat_fractions)
        if not fr or any(not 0 < f <= 1 for f in fr) or fr != sorted(fr, reverse=True):
            problems.append(("retreat_fractions", f"needs fractions in (0, 1], largest first, got {fr}"))
        return problems



#: Working values a limit caps: (key in robot.yaml, the ``limits`` key it may not exceed), checked in this order.
_CAPPED = (
    ("defaults.speed_mm_s", "max_tcp_speed_mm_s"),
    ("defaults.joint_speed_deg_s", "max_joint_speed_deg_s"),
    ("safety.retreat_speed_mm_s", "max_tcp_speed_mm_s"),
    ("executor.place_lower_speed_mm_s", "max_tcp_speed_mm_s"),
    ("executor.overhang_speed_mm_s", "max_tcp_speed_mm_s"),
    ("scan.horizontal.speed_mm_s", "max_tcp_speed_mm_s"),
    ("scan.arc.joint_speed_deg_s", "max_joint_speed_deg_s"),
)


@dataclass(frozen=True)
class RobotConfig:
    """``config/robot.yaml``, its sections checked against each other.

    ``action_modules`` lists action modules of your own (``.py`` files, relative to the config folder) that
    :func:`arrc_bt.actions.prepare` registers, so an installed package gains an action without code changes.
    """

    limits: Limits
    control: Control
    defaults: Defaults
    executor: ExecutorSettings
    plan_bounds: Mapping[str, Any]        # read as written, held as a PlanBounds (checked below)
    review: ReviewSettings
    poses: Poses
    scan: Scan
    safety: SafetySettings
    action_modules: tuple[str, ...] = ()  # your action modules (.py), relative to the config folder

    def __post_init__(self) -> None:
        if not isinstance(self.plan_bounds, PlanBounds):
            object.__setattr__(self, "plan_bounds", PlanBounds(self.plan_bounds))

    def check(self) -> list[tuple[str, str]]:
        problems = [(f"plan_bounds.{k}", why) for k, why in self.plan_bounds.check(self.limits)]  # type: ignore[attr-defined]
        lim, ws = self.limits, self.limits.workspace_mm
        for key, cap in _CAPPED:
            value = functools.reduce(getattr, key.split("."), self)
            if value > getattr(lim, cap):
                problems.append((key, f"{value} exceeds limits.{cap} {getattr(lim, cap)}"))
        if self.poses.safe_height_mm not in Range(*ws.z):
            problems.append(("poses.safe_height_mm", f"{self.poses.safe_height_mm} is outside workspace z {ws.z}"))
        if self.scan.horizontal.height_mm not in Range(*ws.z):
            problems.append(("scan.horizontal.height_mm",
                             f"{self.scan.horizontal.height_mm} is outside workspace z {ws.z}"))
        for i, (x, y) in enumerate(self.scan.horizontal.waypoints_xy_mm):
            if x not in Range(*ws.x) or y not in Range(*ws.y):
                problems.append((f"scan.horizontal.waypoints_xy_mm[{i}]", f"({x}, {y}) is outside the workspace"))
        for i, entry in enumerate(self.action_modules):
            if not entry.strip().endswith(".py"):
                problems.append((f"action_modules[{i}]", f"{entry!r}: expected the path of a .py file, relative to "
                                 "the config folder (e.g. actions/nudge_z.py)"))
        return problems
