"""What the executor follows: the :class:`Trajectory` protocol and its kinds (hold, linear, joint, composite)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.motion.caps import MotionCaps
from arrc_bt.motion.profile import Profile1D, RuckigTrajectory

if TYPE_CHECKING:
    from arrc_bt.motion.path import LinePath

Vec3 = tuple[float, float, float]


@runtime_checkable
class Trajectory(Protocol):
    """What the executor follows: time runs from 0 to ``duration``; after it, the final state holds."""

    duration: float

    def joints_at(self, t: float) -> np.ndarray:
        """Joint setpoint (rad, shape (6,)) at ``t`` seconds after the start."""
        ...

    def tcp_at(self, t: float) -> np.ndarray:
        """Nominal TCP pose (4x4, mm) at ``t``."""
        ...


@dataclass(frozen=True)
class MoveInfo:
    """How a move was shaped, for logs, tests and the benchmark.

    ``binding`` names what set the path speed: ``"tcp_speed"`` (the cap), ``"requested"`` (a slower speed
    asked by the plan), ``"joint_speed"`` / ``"joint_acc"`` (the joint caps slowed the move), ``"tcp"``
    (a joint move slowed by the TCP caps) or ``""`` (nothing moved).
    """

    kind: str
    length_mm: float = 0.0
    rotation_deg: float = 0.0
    path_mm: float = 0.0            # the 1-DOF path length S = max(L, theta * r_rot)
    speed_mm_s: float = 0.0         # path speed limit used by ruckig
    acc_mm_s2: float = 0.0
    jerk_mm_s3: float = 0.0
    binding: str = ""
    samples: int = 0
    peak_joint_speed_rad_s: float = 0.0
    peak_joint_acc_rad_s2: float = 0.0
    peak_tcp_speed_mm_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


class HoldTrajectory:
    """Stay at one configuration (a zero-length move, or a hold after a cancel)."""

    kind = "hold"

    def __init__(self, q: np.ndarray, tcp_offset_mm: Vec3 = (0.0, 0.0, 0.0), duration: float = 0.0):
        self.q = np.array(q, dtype=float)
        self.duration = float(duration)
        self._T = kin.fk(self.q, tcp_offset_mm)
        self.info = MoveInfo(kind="hold")

    def joints_at(self, t: float) -> np.ndarray:
        return self.q.copy()

    def tcp_at(self, t: float) -> np.ndarray:
        return self._T.copy()


class LinearTrajectory:
    """A TCP move along a :class:`LinePath`, timed by a 1-DOF jerk-limited profile of the path parameter."""

    kind = "linear"

    def __init__(self, path: LinePath, profile: Profile1D, info: MoveInfo, caps: MotionCaps):
        self.path, self.profile, self.info, self.caps = path, profile, info, caps
        self.duration = profile.duration

    def path_state(self, t: float) -> tuple[float, float, float]:
        """Path position (mm), speed (mm/s) and acceleration (mm/s²) along the path at ``t``."""
        return self.profile.at(t)

    def joints_at(self, t: float) -> np.ndarray:
        return self.path.q(self.profile.at(t)[0])

    def joints_many(self, ts: np.ndarray) -> np.ndarray:
        """:meth:`joints_at` at each of the times ``ts``, (n, 6), row k exactly ``joints_at(ts[k])``."""
        return self.path.q_each(self.profile.sample(ts)[0])

    def tcp_at(self, t: float) -> np.ndarray:
        return self.path.pose(self.profile.at(t)[0])

    def tcp_speed_at(self, t: float) -> float:
        """Nominal TCP speed (mm/s) at ``t``."""
        return abs(self.profile.at(t)[1]) * float(np.linalg.norm(self.path.dp))

    @property
    def goal(self) -> np.ndarray:
        return self.path.pose(self.profile.at(self.duration)[0])


class JointTrajectory:
    """A 6-DOF ruckig profile in joint space (rad), phase-synchronised: a straight line in joint space."""

    kind = "joint"

    def __init__(self, traj: RuckigTrajectory, tcp_offset_mm: Vec3, info: MoveInfo, goal: np.ndarray | None = None):
        self.traj, self.tcp_offset_mm, self.info = traj, tuple(tcp_offset_mm), info
        self.duration = float(traj.duration)
        self.goal = None if goal is None else np.array(goal, dtype=float)

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t >= self.duration and self.goal is not None:
            return self.goal.copy(), np.zeros(6), np.zeros(6)     # exactly the goal, not ruckig's 1e-9 off it
        p, v, a = self.traj.at_time(min(max(t, 0.0), self.duration))
        return np.array(p), np.array(v), np.array(a)

    def joints_at(self, t: float) -> np.ndarray:
        return self.state_at(t)[0]

    def tcp_at(self, t: float) -> np.ndarray:
        return kin.fk(self.joints_at(t), self.tcp_offset_mm)


class CompositeTrajectory:
    """Segments run back to back (a brake along the old path, then a new segment)."""

    kind = "composite"

    def __init__(self, segments: list[Any]):
        self.segments = [s for s in segments if s.duration > 0] or segments[-1:]
        self.starts = np.cumsum([0.0] + [s.duration for s in self.segments[:-1]])
        self.duration = float(sum(s.duration for s in self.segments))
        self.info = replace(self.segments[-1].info, kind="composite",
                            extra={"segments": [s.info.kind for s in self.segments]})

    def _find(self, t: float) -> tuple[Any, float]:
        i = int(np.searchsorted(self.starts, t, side="right")) - 1
        i = min(max(i, 0), len(self.segments) - 1)
        return self.segments[i], t - self.starts[i]

    def joints_at(self, t: float) -> np.ndarray:
        seg, tl = self._find(t)
        return seg.joints_at(tl)

    def tcp_at(self, t: float) -> np.ndarray:
        seg, tl = self._find(t)
        return seg.tcp_at(tl)

    @property
    def last(self) -> Any:
        return self.segments[-1]


class Shifted:
    """The part of a segment after ``t0``, with its time starting at 0."""

    def __init__(self, seg: Any, t0: float):
        self.seg, self.t0 = seg, t0
        self.duration = max(0.0, seg.duration - t0)
        self.info = seg.info

    def joints_at(self, t: float) -> np.ndarray:
        return self.seg.joints_at(t + self.t0)

    def tcp_at(self, t: float) -> np.ndarray:
        return self.seg.tcp_at(t + self.t0)


def sample_times(duration: float, n_min: int = 200, dt_max: float = 0.004) -> np.ndarray:
    return np.linspace(0.0, duration, max(n_min, math.ceil(duration / dt_max) + 1))
