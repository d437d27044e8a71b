"""Joint moves: a 6-DOF jerk-limited profile, all joints finishing together, slowed until the TCP caps hold."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization
from ruckig import Trajectory as RuckigTrajectory

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.motion.caps import MotionCaps, MotionError, check_joints, check_speed_request, resolve_caps
from arrc_bt.motion.path import tcp_velocities
from arrc_bt.motion.trajectory import HoldTrajectory, JointTrajectory, MoveInfo, sample_times

Vec3 = tuple[float, float, float]


def _ruckig_joint(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray | None, v: float, a: float,
                  j: float) -> RuckigTrajectory:
    otg, inp, out = Ruckig(6), InputParameter(6), RuckigTrajectory(6)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q0.tolist(), v0.tolist(), a0.tolist()
    if q1 is None:
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity, inp.target_acceleration = [0.0] * 6, [0.0] * 6
    else:
        inp.target_position, inp.target_velocity, inp.target_acceleration = q1.tolist(), [0.0] * 6, [0.0] * 6
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v] * 6, [a] * 6, [j] * 6
    inp.synchronization = Synchronization.Phase
    result = otg.calculate(inp, out)
    if result != Result.Working:
        raise MotionError(f"ruckig could not shape the joint move ({result})", limit="ruckig")
    return out


def _tcp_peaks(traj: RuckigTrajectory, offset: Vec3) -> tuple[float, float]:
    """Peak TCP speed (mm/s, exact from J q̇) and acceleration (finite difference of those) of a joint profile."""
    ts = sample_times(traj.duration, n_min=100, dt_max=0.01)
    states = [traj.at_time(t)[:2] for t in ts.tolist()]
    vel = tcp_velocities(np.array([p for p, _ in states]), np.array([v for _, v in states]), offset)
    speed = np.linalg.norm(vel, axis=1)
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=1) / np.diff(ts) if len(ts) > 1 else np.zeros(1)
    return float(np.max(speed)), float(np.max(acc))


def plan_joint(q_start: Any, q_goal: Any, config: Config, speed_deg_s: float | None = None,
               tcp_offset_mm: Vec3 | None = None, caps: MotionCaps | None = None) -> JointTrajectory | HoldTrajectory:
    """A rest-to-rest joint move, all joints finishing together, within the joint and TCP caps.

    Args:
        q_start, q_goal: (6,) joints (rad), both inside the joint limits.
        speed_deg_s: a requested joint speed (e.g. ``scan.arc.joint_speed_deg_s``), never above the cap.

    Raises:
        MotionError: a joint outside its limits, a speed above the cap, or no profile within the TCP caps.
    """
    caps = resolve_caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0, q1 = check_joints(q_start, "start joints"), check_joints(q_goal, "goal joints")
    v = caps.joint_speed_plan_rad_s           # a request is checked against the cap, shaped within its headroom
    if speed_deg_s is not None:
        v = min(v, math.radians(check_speed_request(speed_deg_s, math.degrees(caps.joint_speed_rad_s),
                                                     "max_joint_speed_deg_s", "deg/s")))
    if np.max(np.abs(q1 - q0)) < 1e-7:
        return HoldTrajectory(q0, offset)
    a, j = caps.joint_acc_rad_s2, caps.joint_jerk_rad_s3
    binding = "requested" if speed_deg_s is not None and v < caps.joint_speed_plan_rad_s else "joint_speed"
    zeros = np.zeros(6)
    for _ in range(12):
        traj = _ruckig_joint(q0, zeros, zeros, q1, v, a, j)
        pv, pa = _tcp_peaks(traj, offset)
        rv, ra = pv / caps.tcp_speed_mm_s, pa / caps.tcp_acc_mm_s2
        if rv <= 0.995 and ra <= 0.995:
            info = MoveInfo(kind="joint", speed_mm_s=0.0, binding=binding, peak_tcp_speed_mm_s=pv,
                            peak_joint_speed_rad_s=v,
                            extra={"joint_speed_rad_s": v, "joint_acc_rad_s2": a, "peak_tcp_acc_mm_s2": pa,
                                   "length_mm": float(np.linalg.norm(kin.fk(q1, offset)[:3, 3]
                                                                     - kin.fk(q0, offset)[:3, 3]))})
            return JointTrajectory(traj, offset, info, goal=q1)
        k = max(rv, math.sqrt(ra)) * 1.01
        v, a, j = v / k, a / k**2, j / k**3
        binding = "tcp"
    raise MotionError("could not fit the TCP caps for this joint move after 12 slow-downs", limit="tcp_caps")


def brake_joint(traj: JointTrajectory, t: float, config: Config, caps: MotionCaps | None = None
                ) -> JointTrajectory:
    """A jerk-limited stop of a joint move from its state at ``t`` (phase-synchronised: stays on the line)."""
    caps = resolve_caps(config, caps)
    q, v, a = traj.state_at(t)
    lim = traj.info.extra
    vmax = max(lim.get("joint_speed_rad_s", caps.joint_speed_rad_s), float(np.max(np.abs(v))))
    amax = lim.get("joint_acc_rad_s2", caps.joint_acc_rad_s2)
    out = _ruckig_joint(q, v, a, None, vmax, amax, amax * caps.joint_jerk_rad_s3 / caps.joint_acc_rad_s2)
    return JointTrajectory(out, traj.tcp_offset_mm, replace(traj.info, kind="brake"))
