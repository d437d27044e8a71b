"""The emergency retreat: where the arm goes after a violation, and whether the gripper opens.

:func:`plan_retreat` is a capped straight move up to ``poses.safe_height_mm``; :func:`emergency_response`
says whether the gripper must open first (only on a gripper anomaly: opening on an arm fault would drop the
object).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.motion import HoldTrajectory, MotionError, Trajectory, check_joints, plan_linear
from arrc_bt.safety.modes import SafetyMode, resolve_mode
from arrc_bt.safety.monitor import Violation

Vec3 = tuple[float, float, float]


def plan_retreat(q_now: Any, config: Config, tcp_offset_mm: Vec3 | None = None, speed_mm_s: float | None = None,
                 mode: SafetyMode | None = None) -> Trajectory:
    """The emergency retreat: a capped straight move up to ``poses.safe_height_mm``, orientation kept.

    The speed is ``safety.retreat_speed_mm_s`` unless given (never above the TCP cap).

    It starts from rest at ``q_now`` (stop the arm first: ``MotionFollower.cancel`` + ``Arm.stop``). The
    target is not gated against the workspace box: the retreat must work when the violation was the TCP
    leaving the box, and rising is the safe direction. If the straight line up cannot be followed (IK or
    joint caps), the highest reachable point on the way up is used (``safety.retreat_fractions`` of the rise,
    tried in turn). Already above the safe height: a hold.

    Raises:
        MotionError: not even a short rise can be planned (then hold still).
    """
    mode = resolve_mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0 = check_joints(q_now, "retreat start joints")
    T0 = kin.fk(q0, offset)
    z0, z_safe = float(T0[2, 3]), config.robot.poses.safe_height_mm
    settings = config.robot.safety
    if speed_mm_s is None:
        speed_mm_s = min(settings.retreat_speed_mm_s, config.robot.limits.max_tcp_speed_mm_s)
    if z0 >= z_safe - 0.5:
        return HoldTrajectory(q0, offset)
    caps = mode.motion_caps(config)
    last: MotionError | None = None
    for frac in settings.retreat_fractions:
        T1 = T0.copy()
        T1[2, 3] = z0 + frac * (z_safe - z0)
        try:
            return plan_linear(q0, T1, config, speed_mm_s, offset, caps=caps)
        except MotionError as err:
            last = err
    raise MotionError(f"no retreat upwards from TCP z {z0:.1f} mm can be planned: {last}", limit="retreat")


@dataclass(frozen=True)
class EmergencyResponse:
    """What to do after a violation: follow ``trajectory``; open the gripper first if ``open_gripper``."""

    trajectory: Trajectory
    open_gripper: bool
    reason: str


def emergency_response(violation: Violation, q_now: Any, config: Config, tcp_offset_mm: Vec3 | None = None,
                       mode: SafetyMode | None = None) -> EmergencyResponse:
    """The retreat for ``violation``: the gripper opens only on a gripper anomaly (overload, fault)."""
    try:
        traj: Trajectory = plan_retreat(q_now, config, tcp_offset_mm, mode=mode)
        reason = f"retreat to z {config.robot.poses.safe_height_mm:.0f} mm after: {violation.message}"
    except MotionError as err:
        traj = HoldTrajectory(np.asarray(q_now, dtype=float))
        reason = f"holding (retreat impossible: {err}) after: {violation.message}"
    return EmergencyResponse(traj, violation.gripper_anomaly, reason)
