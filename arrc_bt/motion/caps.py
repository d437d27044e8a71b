"""The rate limits every trajectory respects, the error a motion that cannot fit them raises, input checks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config


class MotionError(ValueError):
    """A motion cannot be planned within the caps; nothing was sent to the arm.

    Attributes:
        reason: the human-readable explanation (also ``str(err)``).
        limit: the name of the limit or check at fault (e.g. ``"max_tcp_speed_mm_s"``, ``"ik"``).
        value: the offending value, when there is one number to report.
        limit_value: the limit it was compared with.
    """

    def __init__(self, reason: str, *, limit: str = "", value: float | None = None,
                 limit_value: float | None = None):
        super().__init__(reason)
        self.reason = reason
        self.limit = limit
        self.value = value
        self.limit_value = limit_value


@dataclass(frozen=True)
class MotionCaps:
    """The rate limits a trajectory must respect, in the units the planners use (mm, s, rad).

    Build it from the config with :meth:`from_config`; the "safety caps off" ablation builds a looser one in
    :mod:`arrc_bt.safety` (simulation only). The joint jerk cap has no config key: it is derived so that the
    joint profile's jerk time constant (acc / jerk) equals the Cartesian one.

    ``joint_headroom`` (``control.joint_speed_headroom``): motions are shaped with every joint at most this
    fraction below its speed cap (:attr:`joint_speed_plan_rad_s`); requests are still checked against the cap
    itself. A joint shaped exactly at its cap leaves the monitor only its measurement tolerance for the
    servo stream's timing: on a loaded host one late reading's catch-up put J6 over it (docs/HARDWARE.md).
    """

    tcp_speed_mm_s: float
    tcp_acc_mm_s2: float
    tcp_jerk_mm_s3: float
    joint_speed_rad_s: float
    joint_acc_rad_s2: float
    joint_jerk_rad_s3: float
    min_speed_mm_s: float = 0.0      # below this a Cartesian move is refused (singular path)
    source: str = "config"
    joint_headroom: float = 0.0      # joints are shaped this fraction below joint_speed_rad_s

    @property
    def joint_speed_plan_rad_s(self) -> float:
        """The joint speed motions are shaped to: the cap less the headroom."""
        return self.joint_speed_rad_s * (1.0 - self.joint_headroom)

    @classmethod
    def from_config(cls, config: Config) -> MotionCaps:
        lim = config.robot.limits
        jerk_per_acc = lim.max_tcp_jerk_mm_s3 / lim.max_tcp_acc_mm_s2
        return cls(
            tcp_speed_mm_s=lim.max_tcp_speed_mm_s,
            tcp_acc_mm_s2=lim.max_tcp_acc_mm_s2,
            tcp_jerk_mm_s3=lim.max_tcp_jerk_mm_s3,
            joint_speed_rad_s=math.radians(lim.max_joint_speed_deg_s),
            joint_acc_rad_s2=math.radians(lim.max_joint_acc_deg_s2),
            joint_jerk_rad_s3=math.radians(lim.max_joint_acc_deg_s2) * jerk_per_acc,
            min_speed_mm_s=config.robot.plan_bounds.min_speed_mm_s,
            joint_headroom=config.robot.control.joint_speed_headroom,
        )


def resolve_caps(config: Config, caps: MotionCaps | None) -> MotionCaps:
    """``caps``, or the config's own when None (the safety-caps-off ablation passes looser ones)."""
    return MotionCaps.from_config(config) if caps is None else caps


def check_speed_request(speed: float | None, cap: float, name: str, unit: str) -> float:
    """A requested speed, checked against ``cap`` (named ``name``); the cap itself when none was asked for."""
    if speed is None:
        return cap
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise MotionError(f"requested speed {speed!r} {unit} must be a positive number", limit=name)
    if speed > cap * (1 + 1e-9):
        raise MotionError(f"requested speed {speed} {unit} exceeds {name} {cap}", limit=name, value=float(speed),
                          limit_value=cap)
    return float(speed)


def check_joints(q: Any, what: str) -> np.ndarray:
    """``q`` as 6 finite joint angles (rad) inside the joint limits; a :class:`MotionError` names the joint."""
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (6,) or not np.all(np.isfinite(q)):
        raise MotionError(f"{what} must be 6 finite joint angles (rad), got {np.asarray(q).tolist()}", limit="input")
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    bad = np.nonzero((q < lo - 1e-9) | (q > hi + 1e-9))[0]
    if len(bad):
        i = int(bad[0])
        raise MotionError(f"{what} J{i + 1} = {math.degrees(q[i]):.2f} deg is outside the joint limits "
                          f"[{math.degrees(lo[i]):.2f}, {math.degrees(hi[i]):.2f}] deg", limit="joint_limits",
                          value=math.degrees(q[i]))
    return q
