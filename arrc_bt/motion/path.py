"""The straight TCP path of a Cartesian move: position and orientation on one parameter, and its IK table."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.motion.caps import MotionError

Vec3 = tuple[float, float, float]


def jacobian(q: np.ndarray, tcp_offset_mm: Vec3) -> np.ndarray:
    """:func:`arrc_bt.kinematics.jacobian`, vectorised (the planners call it thousands of times per move)."""
    F = kin.frame_stack(q)
    z = F[:, :3, 2]
    p = F[5, :3, :3] @ np.asarray(tcp_offset_mm, dtype=float) + F[5, :3, 3]
    r = p - F[:, :3, 3]
    J = np.empty((6, 6))
    J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    J[3:] = z.T
    return J


def linear_jacobians(Q: np.ndarray, tcp_offset_mm: Vec3) -> np.ndarray:
    """The translational rows ``jacobian(q)[:3]`` of every row of ``Q`` at once: (K, 3, 6).

    The same frames (:func:`kinematics.frame_stacks`, equal to :func:`kinematics.frame_stack` row by row) and
    the same element-wise arithmetic as :func:`jacobian`, stacked, so each slice equals its single-configuration
    rows exactly; the planners' peak checks ask for hundreds per move, where numpy's per-call overhead, not the
    arithmetic, was the cost.
    """
    F = kin.frame_stacks(Q)
    z, o = F[:, :, :3, 2], F[:, :, :3, 3]
    p = F[:, 5, :3, :3] @ np.asarray(tcp_offset_mm, dtype=float) + F[:, 5, :3, 3]
    r = p[:, None, :] - o
    J = np.empty((len(F), 3, 6))
    J[:, 0] = z[:, :, 1] * r[:, :, 2] - z[:, :, 2] * r[:, :, 1]
    J[:, 1] = z[:, :, 2] * r[:, :, 0] - z[:, :, 0] * r[:, :, 2]
    J[:, 2] = z[:, :, 0] * r[:, :, 1] - z[:, :, 1] * r[:, :, 0]
    return J


def tcp_velocities(Q: np.ndarray, Qd: np.ndarray, tcp_offset_mm: Vec3) -> np.ndarray:
    """``jacobian(q)[:3] @ qd`` for every row pair of ``Q`` and ``Qd``: (K, 3) TCP velocities."""
    Qd = np.asarray(Qd, dtype=float)
    return np.matmul(linear_jacobians(Q, tcp_offset_mm), Qd[:, :, None])[:, :, 0]


def so3_exp(w: np.ndarray) -> np.ndarray:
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
            J = jacobian(q, self.tcp_offset_mm)
            cond = np.linalg.cond(J)
            if not np.isfinite(cond) or cond > 1e6:
                raise MotionError(f"path passes a singularity at {sk:.1f} mm (Jacobian condition {cond:.3g})",
                                  limit="singularity")
            ms[k] = np.linalg.solve(J, self.twist)
        self.s_grid, self.q_grid, self.m_grid, self.h = s, qs, ms, s[1] - s[0]
        # The Hermite cubic of each interval as power coefficients in u (one multiply-add per power per tick).
        hm0, hm1, dq = self.h * ms[:-1], self.h * ms[1:], qs[1:] - qs[:-1]
        self._coef = (qs[:-1], hm0, 3 * dq - 2 * hm0 - hm1, hm0 + hm1 - 2 * dq)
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
        T[:3, :3] = so3_exp(self.dw * s) @ self.R0
        T[:3, 3] = self.p0 + self.dp * s
        return T

    def _seg(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.S)
        k = np.minimum((s / self.h).astype(int), len(self.s_grid) - 2)
        u = (s - self.s_grid[k]) / self.h
        return k, u

    def q(self, s: Any) -> np.ndarray:
        """Joints (rad) at path position(s) ``s``: shape (6,) for a scalar, (n, 6) for an array."""
        a, b, c, d = self._coef
        if np.ndim(s) == 0:
            # One sample per control tick: the interval and its parameter in plain floats.
            x = min(max(float(s), 0.0), self.S) / self.h
            k = min(int(x), len(a) - 1)
            u = x - k
            return ((d[k] * u + c[k]) * u + b[k]) * u + a[k]
        k, u = self._seg(np.atleast_1d(s))
        u = u[:, None]
        return ((d[k] * u + c[k]) * u + b[k]) * u + a[k]

    def q_each(self, s: np.ndarray) -> np.ndarray:
        """:meth:`q` of each of the path positions ``s``, (n, 6): the scalar branch's arithmetic on arrays, so
        row k is exactly ``q(s[k])`` (the fence check samples a whole move this way in one pass)."""
        a, b, c, d = self._coef
        x = np.clip(np.asarray(s, dtype=float), 0.0, self.S) / self.h
        k = np.minimum(x.astype(int), len(a) - 1)
        u = (x - k)[:, None]
        return ((d[k] * u + c[k]) * u + b[k]) * u + a[k]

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
        g_tcp = float(np.max(np.linalg.norm(tcp_velocities(q, d1, self.tcp_offset_mm), axis=1)))
        return float(np.max(np.abs(d1))), float(np.max(np.abs(d2))), g_tcp
