"""Motion shaping: capped, jerk-limited trajectories the executor follows one control tick at a time.

Every motion the arm makes is a :class:`Trajectory` computed here, so the cell's caps
(``config.robot.limits``) hold **by construction**, not by hoping the controller clips them:

- **Cartesian moves** (:func:`plan_linear`) run the TCP on a straight line. ruckig shapes a single degree of
  freedom, the arc length ``s`` along the path, so the TCP speed, acceleration and jerk caps hold along the
  path (a 3-DOF per-axis profile would let a diagonal run sqrt(3) faster than the cap, FIELD_NOTES §8).
  The orientation is slerped with the same parameter. A re-orientation needs time too: the path length is
  ``S = max(L, theta * r_rot)`` where ``r_rot`` is the tool lever (the TCP offset), so turning the tool never
  swings the flange around the TCP faster than the TCP speed cap.
- The **joint caps** hold as well: the path is sampled through IK (each sample seeded from the previous one),
  the joint velocity per unit of path (``dq/ds = J^-1 · twist``) bounds the path speed, and the sampled
  trajectory is verified against the joint speed and acceleration caps; where it would exceed them, the whole
  move is slowed (never sped up past a cap). A path where IK fails, the joint branch jumps, or the joint cap
  would force a crawl below ``plan_bounds.min_speed_mm_s`` (a singularity) is refused before it starts, with
  a :class:`MotionError` naming the reason.
- **Joint moves** (:func:`plan_joint`) use a 6-DOF ruckig profile, phase-synchronised so all joints start and
  finish together on a straight line in joint space; the TCP speed and acceleration the move causes are
  verified from forward kinematics and the profile is slowed until they fit.
- **Re-targeting** (:func:`retarget`): a new goal from the current state. When the new straight segment
  continues the current path tangent (same direction and rotation rate), one 1-DOF profile starts from the
  current path position, speed and acceleration: no stop. Otherwise the arm brakes along the *current*
  line (jerk-limited) and then runs a new straight segment from the stop point. Choosing stop-then-go over a
  curved 3-DOF blend keeps every motion a straight segment between two gated points: the workspace box is
  convex, so a straight segment between two points inside it cannot leave it, and the caps hold along the
  path without a separate check of a curve's speed. The cost is at most ``v/a + a/j`` (0.25 s at the caps).

The executor drives a :class:`MotionFollower`: one ``setpoint(now)`` per control tick, ``cancel(now)`` holds
within the tick.

Example (runs as is)::

    import numpy as np
    from arrc_bt import kinematics as kin
    from arrc_bt.config import load_config
    from arrc_bt.motion import MotionFollower, plan_joint, plan_linear

    config = load_config()
    offset = config.gripper.tcp_offset_mm
    q_home = np.radians(config.robot.poses.home_joints_deg)     # TCP at (300, 0, 350) mm, pointing down
    traj = plan_linear(q_home, kin.down_pose((450.0, 100.0, 200.0)), config, speed_mm_s=100.0,
                       tcp_offset_mm=offset)
    follower = MotionFollower()
    follower.start(traj, t0=0.0)
    t, dt = 0.0, config.robot.control.period_s
    while not follower.done(t):
        q = follower.setpoint(t)          # send to arm.command_joints(q)
        t += dt
    print(round(traj.duration, 3), np.round(kin.fk(q, offset)[:3, 3], 2))
    back = plan_joint(q, q_home, config)  # all joints finish together
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Synchronization
from ruckig import Trajectory as _RuckigTrajectory

from arrc_bt import kinematics as kin
from arrc_bt.config import Config

Vec3 = tuple[float, float, float]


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


# --------------------------------------------------------------------------------------------- caps


@dataclass(frozen=True)
class MotionCaps:
    """The rate limits a trajectory must respect, in the units the planners use (mm, s, rad).

    Build it from the config with :meth:`from_config`; the "safety caps off" ablation builds a looser one in
    :mod:`arrc_bt.safety` (simulation only). The joint jerk cap has no config key: it is derived so that the
    joint profile's jerk time constant (acc / jerk) equals the Cartesian one.
    """

    tcp_speed_mm_s: float
    tcp_acc_mm_s2: float
    tcp_jerk_mm_s3: float
    joint_speed_rad_s: float
    joint_acc_rad_s2: float
    joint_jerk_rad_s3: float
    min_speed_mm_s: float = 0.0      # below this a Cartesian move is refused (singular path)
    source: str = "config"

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
        )


def _caps(config: Config, caps: MotionCaps | None) -> MotionCaps:
    return MotionCaps.from_config(config) if caps is None else caps


# --------------------------------------------------------------------------------------- trajectories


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


def _jacobian(q: np.ndarray, tcp_offset_mm: Vec3) -> np.ndarray:
    """:func:`arrc_bt.kinematics.jacobian`, vectorised (the planners call it thousands of times per move)."""
    fr = kin.frames(q)
    F = np.stack(fr)
    z = F[:, :3, 2]
    p = fr[5][:3, :3] @ np.asarray(tcp_offset_mm, dtype=float) + fr[5][:3, 3]
    r = p - F[:, :3, 3]
    J = np.empty((6, 6))
    J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    J[3:] = z.T
    return J


def _so3_exp(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


class LinePath:
    """A straight TCP segment with slerped orientation, parametrised by ``s`` in [0, S] mm, and its IK table.

    ``p(s) = p0 + s * dp``, ``R(s) = exp(s * dw) @ R0`` with ``dp = (p1 - p0) / S`` and ``dw = log(R1 R0^T) / S``
    (world-frame rotation), so position and orientation share the parameter. The joints along the path come
    from IK at grid points (each seeded by the previous), with exact tangents ``dq/ds = J^-1 [dp; dw]``, and
    a cubic Hermite interpolant between them; the grid is refined until the interpolated joints put the TCP
    within ``tol_mm`` of the line.

    Raises:
        MotionError: IK fails at some point, the joint branch jumps, or the path passes a singularity.
    """

    #: Coarsest grid steps; refined where the interpolation error demands it.
    DS_MM = 8.0
    DANG_RAD = math.radians(4.0)
    TOL_MM = 0.05
    TOL_RAD = math.radians(0.05)

    def __init__(self, T0: np.ndarray, T1: np.ndarray, q0: np.ndarray, tcp_offset_mm: Vec3, r_rot_mm: float):
        self.T0, self.T1 = np.array(T0, dtype=float), np.array(T1, dtype=float)
        self.tcp_offset_mm = tuple(float(v) for v in tcp_offset_mm)
        self.p0, self.p1 = self.T0[:3, 3].copy(), self.T1[:3, 3].copy()
        self.R0 = self.T0[:3, :3].copy()
        self.length_mm = float(np.linalg.norm(self.p1 - self.p0))
        self.w = kin.rotation_log(self.T1[:3, :3] @ self.R0.T)
        self.theta = float(np.linalg.norm(self.w))
        self.r_rot_mm = float(r_rot_mm)
        self.S = max(self.length_mm, self.theta * self.r_rot_mm)
        self.dp = (self.p1 - self.p0) / self.S
        self.dw = self.w / self.S
        self.twist = np.concatenate([self.dp, self.dw])
        n = max(2, math.ceil(self.S / self.DS_MM), math.ceil(self.theta / self.DANG_RAD))
        for _ in range(4):
            if self._build(np.asarray(q0, dtype=float), n):
                return
            n *= 2
        raise MotionError(f"joint path does not follow the line within {self.TOL_MM} mm even with {n // 2} "
                          f"IK samples (near a singularity or a joint limit)", limit="straightness")

    # -- construction
    def _build(self, q0: np.ndarray, n: int) -> bool:
        s = np.linspace(0.0, self.S, n + 1)
        qs = np.empty((n + 1, 6))
        ms = np.empty((n + 1, 6))
        q = q0
        for k, sk in enumerate(s):
            T = self.pose(sk)
            if k == 0:
                q = q0
            else:
                # Seeded by the previous sample moved along its tangent: one or two IK iterations.
                seed = np.clip(q + ms[k - 1] * (sk - s[k - 1]), kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1])
                res = kin.ik(T, seed, self.tcp_offset_mm)
                if not res.ok:
                    xyz = np.round(T[:3, 3], 1).tolist()
                    raise MotionError(f"no IK within joint limits at {sk:.1f} of {self.S:.1f} mm along the path "
                                      f"(TCP {xyz} mm): {res.reason}", limit="ik")
                if np.max(np.abs(res.q - q)) > max(0.35, 3.0 * np.max(np.abs(ms[k - 1])) * (sk - s[k - 1])):
                    raise MotionError(f"IK branch jumps at {sk:.1f} mm along the path (joint change "
                                      f"{math.degrees(np.max(np.abs(res.q - q))):.1f} deg in one sample)",
                                      limit="ik_continuity")
                q = res.q
            qs[k] = q
            J = _jacobian(q, self.tcp_offset_mm)
            cond = np.linalg.cond(J)
            if not np.isfinite(cond) or cond > 1e6:
                raise MotionError(f"path passes a singularity at {sk:.1f} mm (Jacobian condition {cond:.3g})",
                                  limit="singularity")
            ms[k] = np.linalg.solve(J, self.twist)
        self.s_grid, self.q_grid, self.m_grid, self.h = s, qs, ms, s[1] - s[0]
        # Interpolation check at the midpoints, where a cubic's error peaks.
        mid = (s[:-1] + s[1:]) / 2.0
        qm = self.q(mid)
        for sk, qk in zip(mid, qm):
            T = kin.fk(qk, self.tcp_offset_mm)
            Tn = self.pose(sk)
            if np.linalg.norm(T[:3, 3] - Tn[:3, 3]) > self.TOL_MM:
                return False
            if np.linalg.norm(kin.rotation_log(T[:3, :3] @ Tn[:3, :3].T)) > self.TOL_RAD:
                return False
        return True

    # -- geometry
    def pose(self, s: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = _so3_exp(self.dw * s) @ self.R0
        T[:3, 3] = self.p0 + self.dp * s
        return T

    def _seg(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.S)
        k = np.minimum((s / self.h).astype(int), len(self.s_grid) - 2)
        u = (s - self.s_grid[k]) / self.h
        return k, u

    def q(self, s: Any) -> np.ndarray:
        """Joints (rad) at path position(s) ``s``: shape (6,) for a scalar, (n, 6) for an array."""
        scalar = np.ndim(s) == 0
        k, u = self._seg(np.atleast_1d(s))
        u = u[:, None]
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        out = (h00 * self.q_grid[k] + h10 * self.h * self.m_grid[k]
               + h01 * self.q_grid[k + 1] + h11 * self.h * self.m_grid[k + 1])
        return out[0] if scalar else out

    def dq(self, s: Any) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivatives dq/ds (rad/mm) and d2q/ds2 at path positions ``s`` (arrays)."""
        k, u = self._seg(np.atleast_1d(s))
        u = u[:, None]
        q0, q1, m0, m1, h = self.q_grid[k], self.q_grid[k + 1], self.m_grid[k], self.m_grid[k + 1], self.h
        d1 = ((6 * u**2 - 6 * u) * q0 + (3 * u**2 - 4 * u + 1) * h * m0
              + (-6 * u**2 + 6 * u) * q1 + (3 * u**2 - 2 * u) * h * m1) / h
        d2 = ((12 * u - 6) * q0 + (6 * u - 4) * h * m0 + (-12 * u + 6) * q1 + (6 * u - 2) * h * m1) / h**2
        return d1, d2

    def tangent_bounds(self) -> tuple[float, float, float]:
        """Largest |dq_i/ds| (rad/mm), |d2q_i/ds2| and TCP mm per path mm over the path.

        Sampled on the interpolant the arm will actually follow; the last figure is the real
        ``|d fk(q(s)) / ds|`` (nominally ``|dp| <= 1``; the interpolation adds a fraction of a percent).
        """
        s = np.linspace(0.0, self.S, 4 * (len(self.s_grid) - 1) + 1)
        d1, d2 = self.dq(s)
        q = self.q(s)
        lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
        out = (q < lo - 1e-9) | (q > hi + 1e-9)
        if out.any():
            k, i = (int(v[0]) for v in np.nonzero(out))
            raise MotionError(f"the path needs J{i + 1} = {math.degrees(q[k, i]):.2f} deg at {s[k]:.1f} mm, outside "
                              f"the joint limits [{math.degrees(lo[i]):.2f}, {math.degrees(hi[i]):.2f}] deg",
                              limit="joint_limits", value=math.degrees(q[k, i]))
        g_tcp = max(float(np.linalg.norm(_jacobian(qk, self.tcp_offset_mm)[:3] @ dk)) for qk, dk in zip(q, d1))
        return float(np.max(np.abs(d1))), float(np.max(np.abs(d2))), g_tcp


class _Profile1D:
    """A 1-DOF ruckig profile on the path parameter, with its start offset."""

    def __init__(self, traj: _RuckigTrajectory):
        self.traj = traj
        self.duration = float(traj.duration)

    def at(self, t: float) -> tuple[float, float, float]:
        t = min(max(t, 0.0), self.duration)
        p, v, a = self.traj.at_time(t)
        return float(p[0]), float(v[0]), float(a[0])

    def sample(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        out = np.array([self.traj.at_time(float(min(max(t, 0.0), self.duration))) for t in ts])[:, :, 0]
        return out[:, 0], out[:, 1], out[:, 2]


def _ruckig_1d(s0: float, v0: float, a0: float, target: float | None, v: float, a: float, j: float
               ) -> _Profile1D:
    """Time-optimal 1-DOF profile to rest at ``target`` (or, with ``target=None``, to zero velocity)."""
    otg, inp, out = Ruckig(1), InputParameter(1), _RuckigTrajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [s0], [v0], [a0]
    if target is None:
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    else:
        inp.target_position, inp.target_velocity, inp.target_acceleration = [target], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    result = otg.calculate(inp, out)
    if result != Result.Working:
        raise MotionError(f"ruckig could not shape the path profile ({result}) from s={s0:.2f}, v={v0:.2f}, "
                          f"a={a0:.2f} with limits v={v:.2f}, a={a:.2f}, j={j:.2f}", limit="ruckig")
    return _Profile1D(out)


class LinearTrajectory:
    """A TCP move along a :class:`LinePath`, timed by a 1-DOF jerk-limited profile of the path parameter."""

    kind = "linear"

    def __init__(self, path: LinePath, profile: _Profile1D, info: MoveInfo, caps: MotionCaps):
        self.path, self.profile, self.info, self.caps = path, profile, info, caps
        self.duration = profile.duration

    def path_state(self, t: float) -> tuple[float, float, float]:
        """Path position (mm), speed (mm/s) and acceleration (mm/s²) along the path at ``t``."""
        return self.profile.at(t)

    def joints_at(self, t: float) -> np.ndarray:
        return self.path.q(self.profile.at(t)[0])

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

    def __init__(self, traj: _RuckigTrajectory, tcp_offset_mm: Vec3, info: MoveInfo, goal: np.ndarray | None = None):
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


# ---------------------------------------------------------------------------------------- Cartesian


def _sample_times(duration: float, n_min: int = 200, dt_max: float = 0.004) -> np.ndarray:
    return np.linspace(0.0, duration, max(n_min, math.ceil(duration / dt_max) + 1))


def _joint_peaks(path: LinePath, profile: _Profile1D) -> tuple[float, float]:
    ts = _sample_times(profile.duration)
    s, sd, sdd = profile.sample(ts)
    d1, d2 = path.dq(s)
    qd = d1 * sd[:, None]
    qdd = d1 * sdd[:, None] + d2 * (sd**2)[:, None]
    return float(np.max(np.abs(qd))), float(np.max(np.abs(qdd)))


def _check_speed_request(speed: float | None, cap: float, name: str, unit: str) -> float:
    if speed is None:
        return cap
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise MotionError(f"requested speed {speed!r} {unit} must be a positive number", limit=name)
    if speed > cap * (1 + 1e-9):
        raise MotionError(f"requested speed {speed} {unit} exceeds {name} {cap}", limit=name, value=float(speed),
                          limit_value=cap)
    return float(speed)


def _default_r_rot(tcp_offset_mm: Vec3, r_rot_mm: float | None) -> float:
    if r_rot_mm is not None:
        return float(r_rot_mm)
    r = float(np.linalg.norm(tcp_offset_mm))
    return r if r > 1.0 else 100.0   # a flange-mounted TCP: rotate as if on a 100 mm lever


def _check_q(q: Any, what: str) -> np.ndarray:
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


def _shape_line(path: LinePath, state: tuple[float, float, float], v_req: float, caps: MotionCaps,
                requested: bool) -> LinearTrajectory:
    """Fit the 1-DOF profile on ``path`` from ``state`` = (s, ṡ, s̈) under all caps; verify; slow if needed."""
    # ṡ <= v keeps both the TCP speed (|dp| <= 1) and the rotation lever speed (theta r / S <= 1) under v.
    g1, g2, g_tcp = path.tangent_bounds()
    # The joints follow an interpolant whose TCP runs up to g_tcp mm per path mm: keep its real speed capped
    # (with 0.1 % for what the sampling between points may miss).
    k_tcp = max(1.0, g_tcp * 1.001)
    v_req = v_req / k_tcp
    v, a, j = v_req, caps.tcp_acc_mm_s2 / k_tcp, caps.tcp_jerk_mm_s3 / k_tcp
    a_cap = a
    binding = "requested" if requested and v_req * k_tcp < caps.tcp_speed_mm_s else "tcp_speed"
    if g1 > 0:
        # Joint speed: |q'| ṡ <= w. Joint acceleration: |q'| s̈ + |q''| ṡ² <= alpha.
        if caps.joint_speed_rad_s / g1 < v:
            v, binding = caps.joint_speed_rad_s / g1, "joint_speed"
        alpha = caps.joint_acc_rad_s2
        if g2 * v * v > 0.5 * alpha:
            v, binding = math.sqrt(0.5 * alpha / g2), "joint_acc"
        aj = (alpha - g2 * v * v) / g1
        if aj < a:
            a, j = aj, min(j, aj * caps.tcp_jerk_mm_s3 / caps.tcp_acc_mm_s2)
            binding = binding if binding.startswith("joint") else "joint_acc"
    s0, v0, a0 = state

    def attempt(v: float, a: float, j: float) -> tuple[_Profile1D, float, float]:
        profile = _ruckig_1d(s0, v0, a0, path.S, v, a, j)
        pv, pa = _joint_peaks(path, profile)
        return profile, pv / caps.joint_speed_rad_s, pa / caps.joint_acc_rad_s2

    best = None
    for _ in range(12):
        if v < caps.min_speed_mm_s and v < 0.99 * v_req:
            raise MotionError(f"joint caps would slow this move to {v:.2f} mm/s, below plan_bounds."
                              f"min_speed_mm_s {caps.min_speed_mm_s} (a near-singular path)",
                              limit="min_speed_mm_s", value=v, limit_value=caps.min_speed_mm_s)
        profile, rv, ra = attempt(v, a, j)
        if rv <= 1.0 and ra <= 1.0:
            best = (profile, v, a, j, rv, ra)
            break
        if rv > 1.0:
            v /= rv * 1.002
            binding = "joint_speed"
        if ra > 1.0:
            # Slowing time by sqrt(ra) divides every joint acceleration by ra (both the s̈ and ṡ² terms).
            k = math.sqrt(ra) * 1.002
            v, a, j = v / k, a / k**2, j / k**3
            binding = "joint_acc" if binding != "joint_speed" else binding
    if best is None:
        raise MotionError("could not fit the joint caps along this path after 12 slow-downs", limit="joint_caps")
    # The a-priori bounds above are conservative (peaks of |q'| and |q''| rarely coincide): grow the limits
    # back towards the caps while the verified joint peaks allow it.
    for _ in range(4):
        profile, v, a, j, rv, ra = best
        v2 = min(v_req, v / max(rv, 1e-9) * 0.998) if rv < 0.995 else v
        a2 = min(a_cap, a / max(ra, 1e-9) * 0.998) if ra < 0.995 else a
        if v2 <= v * 1.001 and a2 <= a * 1.001:
            break
        j2 = a2 * caps.tcp_jerk_mm_s3 / caps.tcp_acc_mm_s2
        p2, rv2, ra2 = attempt(v2, a2, j2)
        if rv2 > 1.0 or ra2 > 1.0 or p2.duration >= profile.duration:
            break
        best = (p2, v2, a2, j2, rv2, ra2)
    profile, v, a, j, rv, ra = best
    if v >= v_req * 0.999 and a >= a_cap * 0.999:
        binding = "requested" if requested and v_req * k_tcp < caps.tcp_speed_mm_s else "tcp_speed"
    info = MoveInfo(kind="linear", length_mm=path.length_mm, rotation_deg=math.degrees(path.theta),
                    path_mm=path.S, speed_mm_s=v, acc_mm_s2=a, jerk_mm_s3=j, binding=binding,
                    samples=len(path.s_grid), peak_joint_speed_rad_s=rv * caps.joint_speed_rad_s,
                    peak_joint_acc_rad_s2=ra * caps.joint_acc_rad_s2,
                    peak_tcp_speed_mm_s=float(np.max(np.abs(profile.sample(
                        _sample_times(profile.duration))[1]))) * g_tcp,
                    extra={"r_rot_mm": path.r_rot_mm, "interpolation_speed_factor": g_tcp})
    return LinearTrajectory(path, profile, info, caps)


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
    caps = _caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0 = _check_q(q_start, "start joints")
    v_req = _check_speed_request(speed_mm_s, caps.tcp_speed_mm_s, "max_tcp_speed_mm_s", "mm/s")
    goal_T = np.asarray(goal_T, dtype=float)
    if goal_T.shape != (4, 4) or not np.all(np.isfinite(goal_T)):
        raise MotionError(f"goal must be a finite 4x4 pose, got shape {goal_T.shape}", limit="input")
    T0 = kin.fk(q0, offset)
    r_rot = _default_r_rot(offset, r_rot_mm)
    L = float(np.linalg.norm(goal_T[:3, 3] - T0[:3, 3]))
    theta = float(np.linalg.norm(kin.rotation_log(goal_T[:3, :3] @ T0[:3, :3].T)))
    if max(L, theta * r_rot) < 1e-3:
        return HoldTrajectory(q0, offset)
    path = LinePath(T0, goal_T, q0, offset, r_rot)
    return _shape_line(path, (0.0, 0.0, 0.0), v_req, caps, requested=speed_mm_s is not None)


def _brake_line(traj: LinearTrajectory, t: float) -> LinearTrajectory:
    """Stop along ``traj``'s own line from its state at ``t``, jerk-limited, never past its goal."""
    s, sd, sdd = traj.path_state(t)
    rest = traj.duration - t
    info = replace(traj.info, kind="brake")
    if rest <= 0:
        return LinearTrajectory(traj.path, _ruckig_1d(s, 0.0, 0.0, s, 1.0, 1.0, 1.0), info, traj.caps)
    lim = traj.info
    brake = _ruckig_1d(s, sd, sdd, None, max(lim.speed_mm_s, abs(sd)), lim.acc_mm_s2, lim.jerk_mm_s3)
    s_stop = brake.at(brake.duration)[0]
    if s_stop > traj.path.S + 1e-6 or s_stop < -1e-6 or brake.duration >= rest:
        # The time-optimal stop would overrun the goal: finishing the old profile is the shorter stop.
        brake = _ruckig_1d(s, sd, sdd, traj.path.S, max(lim.speed_mm_s, abs(sd)), lim.acc_mm_s2, lim.jerk_mm_s3)
    return LinearTrajectory(traj.path, brake, info, traj.caps)


def retarget(traj: Trajectory, t: float, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
             tcp_offset_mm: Vec3 | None = None, caps: MotionCaps | None = None) -> Trajectory:
    """A new straight-line goal from the state of ``traj`` at ``t`` seconds; the result starts at that instant.

    If the new segment continues the current path tangent (same direction and rotation per mm, e.g. an
    extended or shortened goal on the same line), the new profile starts from the current path speed and
    acceleration with no stop. Otherwise the arm brakes along the current line and a fresh rest-to-rest
    segment runs from the stop point (see the module docstring for why).

    Raises:
        MotionError: as :func:`plan_linear`, for the new segment.
    """
    caps = _caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    if isinstance(traj, CompositeTrajectory):
        seg, tl = traj._find(t)
        if seg is traj.last:
            return retarget(seg, tl, goal_T, config, speed_mm_s, offset, caps)
        # Still stopping from an earlier re-target: finish the stop, then go to the newest goal from there.
        i = traj.segments.index(seg)
        head = [_Shifted(seg, tl), *traj.segments[i + 1:-1]]
        q_stop = head[-1].joints_at(head[-1].duration)
        return CompositeTrajectory([*head, plan_linear(q_stop, goal_T, config, speed_mm_s, offset, caps)])
    if not isinstance(traj, LinearTrajectory):
        # Joint moves and holds: stop (joint brake), then a straight line from where the arm stops.
        if isinstance(traj, JointTrajectory):
            stop = brake_joint(traj, t, config, caps)
            q_stop = stop.joints_at(stop.duration)
            return CompositeTrajectory([stop, plan_linear(q_stop, goal_T, config, speed_mm_s, offset, caps)])
        return plan_linear(traj.joints_at(t), goal_T, config, speed_mm_s, offset, caps)
    s, sd, sdd = traj.path_state(t)
    if abs(sd) < 1e-6 and abs(sdd) < 1e-6:
        return plan_linear(traj.path.q(s), goal_T, config, speed_mm_s, offset, caps)
    v_req = _check_speed_request(speed_mm_s, caps.tcp_speed_mm_s, "max_tcp_speed_mm_s", "mm/s")
    q_now = traj.path.q(s)
    T_now = traj.path.pose(s)
    r_rot = traj.path.r_rot_mm
    L = float(np.linalg.norm(goal_T[:3, 3] - T_now[:3, 3]))
    theta = float(np.linalg.norm(kin.rotation_log(goal_T[:3, :3] @ T_now[:3, :3].T)))
    if max(L, theta * r_rot) > 1e-3:
        new_path = LinePath(T_now, goal_T, q_now, offset, r_rot)
        if np.linalg.norm(new_path.twist - traj.path.twist) < 1e-3 * np.linalg.norm(traj.path.twist):
            try:
                return _shape_line(new_path, (0.0, sd, sdd), v_req, caps, requested=speed_mm_s is not None)
            except MotionError:
                pass   # the continued profile would break a joint cap: stop first
    stop = _brake_line(traj, t)
    q_stop = stop.joints_at(stop.duration)
    return CompositeTrajectory([stop, plan_linear(q_stop, goal_T, config, speed_mm_s, offset, caps)])


class _Shifted:
    """The part of a segment after ``t0``, with its time starting at 0."""

    def __init__(self, seg: Any, t0: float):
        self.seg, self.t0 = seg, t0
        self.duration = max(0.0, seg.duration - t0)
        self.info = seg.info

    def joints_at(self, t: float) -> np.ndarray:
        return self.seg.joints_at(t + self.t0)

    def tcp_at(self, t: float) -> np.ndarray:
        return self.seg.tcp_at(t + self.t0)


# -------------------------------------------------------------------------------------------- joints


def _ruckig_joint(q0: np.ndarray, v0: np.ndarray, a0: np.ndarray, q1: np.ndarray | None, v: float, a: float,
                  j: float) -> _RuckigTrajectory:
    otg, inp, out = Ruckig(6), InputParameter(6), _RuckigTrajectory(6)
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


def _tcp_peaks(traj: _RuckigTrajectory, offset: Vec3) -> tuple[float, float]:
    """Peak TCP speed (mm/s, exact from J q̇) and acceleration (finite difference of those) of a joint profile."""
    ts = _sample_times(traj.duration, n_min=100, dt_max=0.01)
    vel = np.empty((len(ts), 3))
    for i, t in enumerate(ts):
        p, v, _ = traj.at_time(float(t))
        vel[i] = _jacobian(np.array(p), offset)[:3] @ np.array(v)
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
    caps = _caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0, q1 = _check_q(q_start, "start joints"), _check_q(q_goal, "goal joints")
    if speed_deg_s is None:
        v = caps.joint_speed_rad_s
    else:
        v = math.radians(_check_speed_request(speed_deg_s, math.degrees(caps.joint_speed_rad_s),
                                              "max_joint_speed_deg_s", "deg/s"))
    if np.max(np.abs(q1 - q0)) < 1e-7:
        return HoldTrajectory(q0, offset)
    a, j = caps.joint_acc_rad_s2, caps.joint_jerk_rad_s3
    binding = "requested" if speed_deg_s is not None else "joint_speed"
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
    caps = _caps(config, caps)
    q, v, a = traj.state_at(t)
    lim = traj.info.extra
    vmax = max(lim.get("joint_speed_rad_s", caps.joint_speed_rad_s), float(np.max(np.abs(v))))
    amax = lim.get("joint_acc_rad_s2", caps.joint_acc_rad_s2)
    out = _ruckig_joint(q, v, a, None, vmax, amax, amax * caps.joint_jerk_rad_s3 / caps.joint_acc_rad_s2)
    return JointTrajectory(out, traj.tcp_offset_mm, replace(traj.info, kind="brake"))


def brake(traj: Trajectory, t: float, config: Config, caps: MotionCaps | None = None) -> Trajectory:
    """A short, capped stop of any trajectory from its state at ``t`` (holds if it is not moving)."""
    if isinstance(traj, LinearTrajectory):
        return _brake_line(traj, t)
    if isinstance(traj, JointTrajectory):
        return brake_joint(traj, t, config, caps)
    if isinstance(traj, CompositeTrajectory):
        seg, tl = traj._find(t)
        return brake(seg.seg if isinstance(seg, _Shifted) else seg,
                     tl + (seg.t0 if isinstance(seg, _Shifted) else 0.0), config, caps)
    return HoldTrajectory(traj.joints_at(t))


_brake_any = brake      # MotionFollower.cancel's ``brake`` flag shadows the name


# ------------------------------------------------------------------------------------------ follower


class MotionFollower:
    """Tick-driven following of a trajectory on the cell's clock.

    ``start(traj, t0)``; each control tick ``q = setpoint(now)`` goes to ``arm.command_joints(q)``;
    ``done(now)`` says when the trajectory is over. ``cancel(now)`` freezes the setpoint at the last one
    sent (the motion stops within the tick); ``cancel(now, brake=True, config=...)`` instead switches to a
    short jerk-limited stop along the path, for polite interruptions. ``retarget(now, goal_T, config)``
    switches to a new goal from the current state.
    """

    def __init__(self) -> None:
        self.traj: Trajectory | None = None
        self.t0 = 0.0
        self.cancelled = False
        self._last: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.traj is not None

    def start(self, traj: Trajectory, t0: float) -> None:
        self.traj, self.t0, self.cancelled = traj, float(t0), False
        self._last = None

    def setpoint(self, now: float) -> np.ndarray:
        if self.traj is None:
            raise RuntimeError("MotionFollower.setpoint() before start()")
        if self.cancelled and self._last is not None:
            return self._last.copy()
        q = self.traj.joints_at(now - self.t0)
        self._last = q
        return q.copy()

    def done(self, now: float) -> bool:
        if self.traj is None:
            return True
        return self.cancelled or now - self.t0 >= self.traj.duration

    def elapsed(self, now: float) -> float:
        return now - self.t0

    def cancel(self, now: float, brake: bool = False, config: Config | None = None) -> np.ndarray | None:
        """Stop following. Returns the held setpoint (None if nothing was started).

        With ``brake=False`` (the default, used by timeouts and violations) the setpoint freezes at the last
        one sent, so the commanded motion stops within the current tick. With ``brake=True`` the follower
        switches to a jerk-limited stop along the path (``done`` turns true when it has stopped).
        """
        if self.traj is None:
            return None
        if brake:
            if config is None:
                raise ValueError("cancel(brake=True) needs the config for the caps")
            stop = _brake_any(self.traj, now - self.t0, config)
            self.start(stop, now)
            return stop.joints_at(stop.duration)
        if self._last is None:
            self._last = self.traj.joints_at(now - self.t0)
        self.cancelled = True
        return self._last.copy()

    def retarget(self, now: float, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
                 tcp_offset_mm: Vec3 | None = None, caps: MotionCaps | None = None) -> Trajectory:
        """Switch to a new straight-line goal from the current state; returns the new trajectory."""
        if self.traj is None or self.cancelled:
            raise RuntimeError("retarget() needs a running trajectory")
        new = retarget(self.traj, now - self.t0, goal_T, config, speed_mm_s, tcp_offset_mm, caps)
        self.start(new, now)
        return new


# ------------------------------------------------------------------------------------------ bounds


def time_optimal_duration(length: float, v: float, a: float, j: float) -> float:
    """Closed-form minimum time of a rest-to-rest 1-DOF move of ``length`` under v, a, j limits.

    Independent of ruckig (used to check it): the optimal profile is symmetric; accelerating from rest to a
    peak speed ``vp`` takes ``vp/a + a/j`` when ``vp >= a²/j`` (a constant-acceleration phase exists), else
    ``2 sqrt(vp/j)``, covering ``vp * t_acc / 2``. With a cruise the time is ``2 t_acc + (L - 2 d_acc) / v``;
    otherwise ``vp`` is found by bisection so that ``2 d_acc(vp) = L``.
    """
    length = abs(length)
    if length == 0:
        return 0.0

    def t_acc(vp: float) -> float:
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)

    d = v * t_acc(v)   # distance to accelerate to v and brake back to rest
    if d <= length:
        return 2.0 * t_acc(v) + (length - d) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = (lo + hi) / 2
        if mid * t_acc(mid) > length:
            hi = mid
        else:
            lo = mid
    return 2.0 * t_acc((lo + hi) / 2)
