"""Typed, frozen configuration loaded from ``config/``.

The cell's hard limits live in these files and nowhere else: plans, prompts and knowledge entries are
checked against them but can never change them. Loading is strict so that a typo cannot silently turn a
limit off: a missing file, an unknown key, a wrong type or an impossible value (``min > max``, a negative
speed) raises :class:`ConfigError` naming the file, the key and the reason.

Other modules describe their own files (objects, scenes) with dataclasses and load them with
:func:`load_dataclass`, so every config file in the project fails the same way.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

#: The ``config/`` folder of this checkout; ``ARRC_CONFIG`` or ``--config`` point elsewhere.
DEFAULT_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


class ConfigError(ValueError):
    """A configuration file is missing, malformed or holds an impossible value.

    Attributes:
        file: the file at fault.
        problems: ``(key, reason)`` pairs, the key as a dotted path inside the file.
    """

    def __init__(self, file: str | Path, problems: list[tuple[str, str]]):
        self.file = str(file)
        self.problems = problems
        lines = [f"{self.file}: {key or '<top>'}: {reason}" for key, reason in problems]
        super().__init__("\n".join(lines))


# ----------------------------------------------------------------------------------------------- loading


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file, turning I/O and syntax errors into :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, [("", "file not found")]) from None
    except OSError as exc:
        raise ConfigError(path, [("", f"cannot read: {exc.strerror}")]) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        raise ConfigError(path, [("", f"not valid YAML: {where}{getattr(exc, 'problem', exc)}")]) from None


def load_dataclass(cls: type[T], path: str | Path, data: Any = None) -> T:
    """Build the frozen dataclass ``cls`` from a YAML file (or from ``data`` read from it).

    Every key must be a field of the dataclass, every field without a default must be present, values
    must have the annotated type (ints are accepted for floats; lists for tuples), and each dataclass's
    ``check()`` may add value problems. All problems are collected before raising.
    """
    if data is None:
        data = read_yaml(path)
    problems: list[tuple[str, str]] = []
    value = _build(cls, data, "", problems)
    if problems:
        raise ConfigError(path, problems)
    return value


def _join(prefix: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{prefix}[{key}]"
    return f"{prefix}.{key}" if prefix else key


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _build(tp: Any, data: Any, key: str, problems: list[tuple[str, str]]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _build_dataclass(tp, data, key, problems)
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _build(inner[0], data, key, problems)
    if tp is Any:
        return data
    if tp is float:
        if isinstance(data, bool) or not isinstance(data, (int, float)):
            problems.append((key, f"expected a number, got {data!r}"))
            return math.nan
        if not math.isfinite(data):
            problems.append((key, f"must be finite, got {data!r}"))
        return float(data)
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            problems.append((key, f"expected an integer, got {data!r}"))
            return 0
        return data
    if tp is bool:
        if not isinstance(data, bool):
            problems.append((key, f"expected true or false, got {data!r}"))
        return bool(data)
    if tp is str:
        if not isinstance(data, str):
            problems.append((key, f"expected a string, got {data!r}"))
            return ""
        return data
    if origin is tuple:
        if not isinstance(data, (list, tuple)):
            problems.append((key, f"expected a list, got {data!r}"))
            return ()
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, _join(key, i), problems) for i, v in enumerate(data))
        if len(data) != len(args):
            problems.append((key, f"expected {len(args)} values, got {len(data)}"))
            return ()
        return tuple(_build(a, v, _join(key, i), problems) for i, (a, v) in enumerate(zip(args, data)))
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(data, dict):
            problems.append((key, f"expected a mapping, got {data!r}"))
            return types.MappingProxyType({})
        vt = args[1] if args else Any
        return types.MappingProxyType({str(k): _build(vt, v, _join(key, str(k)), problems) for k, v in data.items()})
    raise TypeError(f"unsupported config type {tp!r} at {key}")  # a programming error, not a user's


def _build_dataclass(cls: Any, data: Any, key: str, problems: list[tuple[str, str]]) -> Any:
    if not isinstance(data, dict):
        problems.append((key, f"expected a mapping for {_type_name(cls)}, got {data!r}"))
        return None
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for unknown in sorted(set(data) - set(fields)):
        known = ", ".join(fields)
        problems.append((_join(key, str(unknown)), f"unknown key (known keys: {known})"))
    kwargs: dict[str, Any] = {}
    before = len(problems)
    for name, field in fields.items():
        if name in data:
            kwargs[name] = _build(hints[name], data[name], _join(key, name), problems)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            problems.append((_join(key, name), "missing"))
    if len(problems) > before:
        return None
    value = cls(**kwargs)
    check = getattr(value, "check", None)
    if check is not None:
        for sub, reason in check():
            problems.append((_join(key, sub), reason))
    return value


def _positive(obj: Any, *names: str) -> list[tuple[str, str]]:
    return [(n, f"must be > 0, got {getattr(obj, n)}") for n in names if not getattr(obj, n) > 0]


# ---------------------------------------------------------------------------------------------- robot.yaml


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

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(
            self, "max_tcp_speed_mm_s", "max_tcp_acc_mm_s2", "max_tcp_jerk_mm_s3", "max_joint_speed_deg_s",
            "max_joint_acc_deg_s2", "gripper_max_speed", "gripper_max_force", "check_interval_s",
            "max_single_move_mm",
        )
        if not 0 <= self.measurement_tolerance < 0.5:
            problems.append(("measurement_tolerance", f"must be in [0, 0.5), got {self.measurement_tolerance}"))
        return problems


@dataclass(frozen=True)
class Control:
    rate_hz: float

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def check(self) -> list[tuple[str, str]]:
        return [] if 1 <= self.rate_hz <= 1000 else [("rate_hz", f"must be in [1, 1000] Hz, got {self.rate_hz}")]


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

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "step_timeout_s", "plan_timeout_s", "retreat_timeout_s", "speed_mm_s", "hover_mm",
                             "max_plan_steps")
        problems += [(n, f"must be >= 0, got {getattr(self, n)}")
                     for n in ("retries", "max_replans", "max_reprompts") if getattr(self, n) < 0]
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

    def check(self) -> list[tuple[str, str]]:
        return _positive(self, "approach_tolerance_mm", "travel_clearance_mm", "place_lower_speed_mm_s",
                         "overhang_speed_mm_s") + [
            (n, f"must be >= 0, got {getattr(self, n)}")
            for n in ("jaw_margin_mm", "overhang_lift_mm", "overhang_extract_mm") if getattr(self, n) < 0]


@dataclass(frozen=True)
class PlanBounds:
    hover_mm: tuple[float, float]
    retreat_mm: tuple[float, float]
    timeout_sec: tuple[float, float]
    retries: tuple[int, int]
    wait_sec: tuple[float, float]
    min_speed_mm_s: float
    min_joint_speed_deg_s: float
    place_clearance_mm: tuple[float, float]

    def check(self) -> list[tuple[str, str]]:
        problems = []
        for name in ("hover_mm", "retreat_mm", "timeout_sec", "retries", "wait_sec", "place_clearance_mm"):
            lo, hi = getattr(self, name)
            if lo > hi:
                problems.append((name, f"min {lo} > max {hi}"))
            if lo < 0:
                problems.append((name, f"must not be negative, got {lo}"))
        return problems + _positive(self, "min_speed_mm_s", "min_joint_speed_deg_s")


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
class RobotConfig:
    limits: Limits
    control: Control
    defaults: Defaults
    executor: ExecutorSettings
    plan_bounds: PlanBounds
    poses: Poses
    scan: Scan

    def check(self) -> list[tuple[str, str]]:
        problems = []
        lim, ws = self.limits, self.limits.workspace_mm
        if self.defaults.speed_mm_s > lim.max_tcp_speed_mm_s:
            problems.append(("defaults.speed_mm_s",
                             f"{self.defaults.speed_mm_s} exceeds limits.max_tcp_speed_mm_s {lim.max_tcp_speed_mm_s}"))
        for key in ("place_lower_speed_mm_s", "overhang_speed_mm_s"):
            if getattr(self.executor, key) > lim.max_tcp_speed_mm_s:
                problems.append((f"executor.{key}", f"{getattr(self.executor, key)} exceeds "
                                 f"limits.max_tcp_speed_mm_s {lim.max_tcp_speed_mm_s}"))
        if self.scan.horizontal.speed_mm_s > lim.max_tcp_speed_mm_s:
            problems.append(("scan.horizontal.speed_mm_s", f"{self.scan.horizontal.speed_mm_s} exceeds "
                             f"limits.max_tcp_speed_mm_s {lim.max_tcp_speed_mm_s}"))
        if self.scan.arc.joint_speed_deg_s > lim.max_joint_speed_deg_s:
            problems.append(("scan.arc.joint_speed_deg_s", f"{self.scan.arc.joint_speed_deg_s} exceeds "
                             f"limits.max_joint_speed_deg_s {lim.max_joint_speed_deg_s}"))
        if self.poses.safe_height_mm not in Range(*ws.z):
            problems.append(("poses.safe_height_mm", f"{self.poses.safe_height_mm} is outside workspace z {ws.z}"))
        if self.scan.horizontal.height_mm not in Range(*ws.z):
            problems.append(("scan.horizontal.height_mm",
                             f"{self.scan.horizontal.height_mm} is outside workspace z {ws.z}"))
        for i, (x, y) in enumerate(self.scan.horizontal.waypoints_xy_mm):
            if x not in Range(*ws.x) or y not in Range(*ws.y):
                problems.append((f"scan.horizontal.waypoints_xy_mm[{i}]", f"({x}, {y}) is outside the workspace"))
        return problems


# ----------------------------------------------------------------------------------- camera and gripper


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


@dataclass(frozen=True)
class ServoConfig:
    id: int
    model: str
    baudrate: int
    port: str
    position_closed: int
    position_open: int


@dataclass(frozen=True)
class GripperConfig:
    stroke_mm: tuple[float, float]
    tcp_offset_mm: tuple[float, float, float]
    finger_below_tcp_mm: float
    sdk_speed_to_mm_s: float
    sdk_force_to_n: float
    grasp_min_load: float
    servo: ServoConfig

    @property
    def max_width_mm(self) -> float:
        return self.stroke_mm[1]

    def check(self) -> list[tuple[str, str]]:
        problems = _positive(self, "sdk_speed_to_mm_s", "sdk_force_to_n", "grasp_min_load")
        if self.finger_below_tcp_mm < 0:
            problems.append(("finger_below_tcp_mm", f"must be >= 0, got {self.finger_below_tcp_mm}"))
        lo, hi = self.stroke_mm
        if not 0 <= lo < hi:
            problems.append(("stroke_mm", f"needs 0 <= closed < open, got [{lo}, {hi}]"))
        return problems


# ------------------------------------------------------------------------------------------------ the lot


@dataclass(frozen=True)
class Config:
    """Everything a run needs to know about the cell, loaded from one ``config/`` folder."""

    root: Path
    robot: RobotConfig
    camera: CameraConfig
    gripper: GripperConfig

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
    """The config folder to use: an explicit path, else ``$ARRC_CONFIG``, else this checkout's ``config/``."""
    if path is not None:
        return Path(path)
    env = os.environ.get("ARRC_CONFIG")
    return Path(env) if env else DEFAULT_CONFIG_DIR


def load_config(path: str | Path | None = None) -> Config:
    """Load and check ``robot.yaml``, ``camera.yaml`` and ``gripper/gripper_config.yaml``.

    Raises:
        ConfigError: naming the file and key of the first file that is wrong.
    """
    root = config_dir(path)
    if not root.is_dir():
        raise ConfigError(root, [("", "config folder not found")])
    return Config(
        root=root,
        robot=load_dataclass(RobotConfig, root / "robot.yaml"),
        camera=load_dataclass(CameraConfig, root / "camera.yaml"),
        gripper=load_dataclass(GripperConfig, root / "gripper" / "gripper_config.yaml"),
    )
