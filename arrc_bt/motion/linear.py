"""Cartesian moves: a 1-DOF jerk-limited profile along a :class:`~arrc_bt.motion.path.LinePath`, fitted to
every cap.

ruckig shapes a single degree of freedom, the arc length ``s`` along the path, so the TCP speed, acceleration
and jerk caps hold along the path. The joint caps hold too: a priori bounds from the path's tangents set the
first limits, the sampled profile is verified against the joint speed and acceleration caps and slowed where it
would exceed them, then the limits grow back towards the caps while the verified peaks allow it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.motion.caps import MotionCaps, MotionError, check_joints, check_speed_request, resolve_caps
from arrc_bt.motion.path import LinePath
from arrc_bt.motion.profile import Profile1D, ruckig_1d
from arrc_bt.motion.trajectory import HoldTrajectory, LinearTrajectory, MoveInfo, sample_times

Vec3 = tuple[float, float, float]

#: Slow-downs tried before a path is refused, and grow-back steps after the first fit.
_SLOWDOWNS, _GROWTHS = 12, 4


def _joint_peaks(path: LinePath, profile: Profile1D) -> tuple[float, float]:
    ts = sample_times(profile.duration)
    s, sd, sdd = profile.sample(ts)
    d1, d2 = path.dq(s)
    qd = d1 * sd[:, None]
    qdd = d1 * sdd[:, None] + d2 * (sd**2)[:, None]
    return float(np.max(np.abs(qd))), float(np.max(np.abs(qdd)))


def default_r_rot(tcp_offset_mm: Vec3, r_rot_mm: float | None) -> float:
    """The lever (mm) that turns a re-orientation into path length: the TCP offset, or 100 mm at the flange."""
    if r_rot_mm is not None:
        return float(r_rot_mm)
    r = float(np.linalg.norm(tcp_offset_mm))
    return r if r > 1.0 else 100.0   # a flange-mounted TCP: rotate as if on a 100 mm lever


@dataclass(frozen=True)
class _Fitted:
    """A verified profile, the limits it was shaped with, and its joint peaks as fractions of the caps (the
    joint speed's less its headroom)."""

    profile: Profile1D
    v: float
    a: float
    j: float
    rv: float
    ra: float


class _Fit:
    """Profiles on one path from one state (s, ṡ, s̈), each verified against the joint caps."""

    def __init__(self, path: LinePath, state: tuple[float, float, float], caps: MotionCaps):
        self.path, self.state, self.caps = path, state, caps

    def attempt(self, v: float, a: float, j: float) -> _Fitted:
        profile = ruckig_1d(*self.state, self.path.S, v, a, j)
        pv, pa = _joint_peaks(self.path, profile)
        return _Fitted(profile, v, a, j, pv / self.caps.joint_speed_plan_rad_s, pa / self.caps.joint_acc_rad_s2)


def _nominal_binding(requested: bool, v_request: float, caps: MotionCaps) -> str:
    return "requested" if requested and v_request < caps.tcp_speed_mm_s else "tcp_speed"


def _a_priori(g1: float, g2: float, v: float, a: float, j: float, caps: MotionCaps, binding: str
              ) -> tuple[float, float, float, str]:
    """Limits from the path's tangent bounds: joint speed ``|q'| ṡ <= w``, acceleration ``|q'| s̈ + |q''| ṡ² <= α``."""
    if g1 <= 0:
        return v, a, j, binding
    if caps.joint_speed_plan_rad_s / g1 < v:
        v, binding = caps.joint_speed_plan_rad_s / g1, "joint_speed"
    alpha = caps.joint_acc_rad_s2
    if g2 * v * v > 0.5 * alpha:
        v, binding = math.sqrt(0.5 * alpha / g2), "joint_acc"
    aj = (alpha - g2 * v * v) / g1
    if aj < a:
        a, j = aj, min(j, aj * caps.tcp_jerk_mm_s3 / caps.tcp_acc_mm_s2)
        binding = binding if binding.startswith("joint") else "joint_acc"
    return v, a, j, binding


def _slow_until_it_fits(fit: _Fit, v: float, a: float, j: float, binding: str, v_req: float
                        ) -> tuple[_Fitted, str]:
    caps = fit.caps
    for _ in range(_SLOWDOWNS):
        if v < caps.min_speed_mm_s and v < 0.99 * v_req:
            raise MotionError(f"joint caps would slow this move to {v:.2f} mm/s, below plan_bounds."
                              f"min_speed_mm_s {caps.min_speed_mm_s} (a near-singular path)",
                              limit="min_speed_mm_s", value=v, limit_value=caps.min_speed_mm_s)
        got = fit.attempt(v, a, j)
        if got.rv <= 1.0 and got.ra <= 1.0:
            return got, binding
        if got.rv > 1.0:
            v /= got.rv * 1.002
            binding = "joint_speed"
        if got.ra > 1.0:
            # Slowing time by sqrt(ra) divides every joint acceleration by ra (both the s̈ and ṡ² terms).
            k = math.sqrt(got.ra) * 1.002
            v, a, j = v / k, a / k**2, j / k**3
            binding = "joint_acc" if binding != "joint_speed" else binding
    raise MotionError(f"could not fit the joint caps along this path after {_SLOWDOWNS} slow-downs",
                      limit="joint_caps")


def _grow_back(fit: _Fit, best: _Fitted, v_req: float, a_cap: float) -> _Fitted:
    """The a-priori bounds are conservative (peaks of |q'| and |q''| rarely coincide): grow the limits back
    towards the caps while the verified joint peaks allow it and the move gets shorter."""
    for _ in range(_GROWTHS):
        v2 = min(v_req, best.v / max(best.rv, 1e-9) * 0.998) if best.rv < 0.995 else best.v
        a2 = min(a_cap, best.a / max(best.ra, 1e-9) * 0.998) if best.ra < 0.995 else best.a
        if v2 <= best.v * 1.001 and a2 <= best.a * 1.001:
            break
        got = fit.attempt(v2, a2, a2 * fit.caps.tcp_jerk_mm_s3 / fit.caps.tcp_acc_mm_s2)
        if got.rv > 1.0 or got.ra > 1.0 or got.profile.duration >= best.profile.duration:
            break
        best = got
    return best


def shape_line(path: LinePath, state: tuple[float, float, float], v_req: float, caps: MotionCaps,
               requested: bool) -> LinearTrajectory:
    """Fit the 1-DOF profile on ``path`` from ``state`` = (s, ṡ, s̈) under all caps; verify; slow if needed."""
    # ṡ <= v keeps both the TCP speed (|dp| <= 1) and the rotation lever speed (theta r / S <= 1) under v.
    g1, g2, g_tcp = path.tangent_bounds()
    # The joints follow an interpolant whose TCP runs up to g_tcp mm per path mm: keep its real speed capped
    # (with 0.1 % for what the sampling between points may miss).
    k_tcp = max(1.0, g_tcp * 1.001)
    binding = _nominal_binding(requested, v_req, caps)
    v_path, a_cap = v_req / k_tcp, caps.tcp_acc_mm_s2 / k_tcp
    v, a, j, binding = _a_priori(g1, g2, v_path, a_cap, caps.tcp_jerk_mm_s3 / k_tcp, caps, binding)
    fit = _Fit(path, state, caps)
    best, binding = _slow_until_it_fits(fit, v, a, j, binding, v_path)
    best = _grow_back(fit, best, v_path, a_cap)
    if best.v >= v_path * 0.999 and best.a >= a_cap * 0.999:
        binding = _nominal_binding(requested, v_req, caps)
    peak_path_speed = float(np.max(np.abs(best.profile.sample(sample_times(best.profile.duration))[1])))
    info = MoveInfo(kind="linear", length_mm=path.length_mm, rotation_deg=math.degrees(path.theta),
                    path_mm=path.S, speed_mm_s=best.v, acc_mm_s2=best.a, jerk_mm_s3=best.j, binding=binding,
                    samples=len(path.s_grid), peak_joint_speed_rad_s=best.rv * caps.joint_speed_plan_rad_s,
                    peak_joint_acc_rad_s2=best.ra * caps.joint_acc_rad_s2,
                    peak_tcp_speed_mm_s=peak_path_speed * g_tcp,
                    extra={"r_rot_mm": path.r_rot_mm, "interpolation_speed_factor": g_tcp})
    return LinearTrajectory(path, best.profile, info, caps)


def plan_linear(q_start: Any, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
                tcp_offset_mm: Vec3 | None = None, caps: MotionCaps | None = None,
                r_rot_mm: float | None = None) -> LinearTrajectory | HoldTrajectory:
    """A rest-to-rest straight-line TCP move from the arm's joints ``q_start`` to the pose ``goal_T``.

    Args:
        q_start: (6,) current joints (rad); the path starts at ``fk(q_start)``.
        goal_T: 4x4 TCP goal (mm) in the base frame.
        config: the cell configuration (caps from ``config.robot.limits``).
        speed_mm_s: a plan's requested TCP speed; lower than the cap is honoured, higher is refused.
        tcp_offset_mm: TCP in the flange frame; default ``config.gripper.tcp_offset_mm``.
        caps: override the caps (the safety-caps-off ablation); default from ``config``.
        r_rot_mm: lever turning a re-orientation into path length; default ``|tcp_offset|``.

    Returns:
        A :class:`LinearTrajectory` (or a zero-length :class:`HoldTrajectory` when already at the goal).

    Raises:
        MotionError: a speed above the cap, IK failing or jumping along the path, a singular path.
    """
    caps = resolve_caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0 = check_joints(q_start, "start joints")
    v_req = check_speed_request(speed_mm_s, caps.tcp_speed_mm_s, "max_tcp_speed_mm_s", "mm/s")
    goal_T = np.asarray(goal_T, dtype=float)
    if goal_T.shape != (4, 4) or not np.all(np.isfinite(goal_T)):
        raise MotionError(f"goal must be a finite 4x4 pose, got shape {goal_T.shape}", limit="input")
    T0 = kin.fk(q0, offset)
    r_rot = default_r_rot(offset, r_rot_mm)
    L = float(np.linalg.norm(goal_T[:3, 3] - T0[:3, 3]))
    theta = float(np.linalg.norm(kin.rotation_log(goal_T[:3, :3] @ T0[:3, :3].T)))
    if max(L, theta * r_rot) < 1e-3:
        return HoldTrajectory(q0, offset)
    path = LinePath(T0, goal_T, q0, offset, r_rot)
    return shape_line(path, (0.0, 0.0, 0.0), v_req, caps, requested=speed_mm_s is not None)


def brake_line(traj: LinearTrajectory, t: float) -> LinearTrajectory:
    """Stop along ``traj``'s own line from its state at ``t``, jerk-limited, never past its goal."""
    s, sd, sdd = traj.path_state(t)
    rest = traj.duration - t
    info = replace(traj.info, kind="brake")
    if rest <= 0:
        return LinearTrajectory(traj.path, ruckig_1d(s, 0.0, 0.0, s, 1.0, 1.0, 1.0), info, traj.caps)
    lim = traj.info
    stop = ruckig_1d(s, sd, sdd, None, max(lim.speed_mm_s, abs(sd)), lim.acc_mm_s2, lim.jerk_mm_s3)
    s_stop = stop.at(stop.duration)[0]
    if s_stop > traj.path.S + 1e-6 or s_stop < -1e-6 or stop.duration >= rest:
        # The time-optimal stop would overrun the goal: finishing the old profile is the shorter stop.
        stop = ruckig_1d(s, sd, sdd, traj.path.S, max(lim.speed_mm_s, abs(sd)), lim.acc_mm_s2, lim.jerk_mm_s3)
    return LinearTrajectory(traj.path, stop, info, traj.caps)
