"""Forward and inverse kinematics of the UFactory xArm 850 (UF850), in pure numpy.

Validation, motion shaping, the safety monitor, perception and the simulator all need the TCP pose of a
joint configuration, and none of them may depend on a controller being connected (the xArm SDK's own
IK/FK run on the controller). So the arm's geometry lives here, once, as the joint-origin table of
UFactory's URDF (``xarm_description/urdf/uf850``). The simulator generates its URDF from the same table
(:data:`UF850_JOINTS`), so the twin and this module cannot drift apart. The modified-DH table published
by UFactory (:data:`UF850_MDH`) is kept as an independent cross-check (see ``tests/test_kinematics.py``).

Conventions:

- Lengths in millimetres, angles in radians (``_deg`` names are degrees). Poses are 4x4 homogeneous
  matrices of a frame in the robot base frame.
- Every joint rotates about the z axis of its own frame. The flange frame is the frame of joint 6; at
  zero joints it sits at (150, 0, 238) mm with its z axis pointing straight down.
- The TCP is the flange frame translated by ``tcp_offset_mm`` (expressed in the flange frame), e.g.
  ``config.gripper.tcp_offset_mm``.
- The URDF writes the quarter turns of the joint origins as 1.5708 rad; this table uses exact pi/2 (the
  difference moves the flange by < 0.01 mm and makes the URDF table agree with the DH table exactly).
- Roll-pitch-yaw are extrinsic X-Y-Z angles (``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``), the xArm SDK's
  convention and the URDF's. A tool pointing straight down has roll 180°, pitch 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ArrayLike = Sequence[float] | np.ndarray


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint of the URDF: the fixed origin from the parent frame, then a rotation about z.

    Attributes:
        name: the joint's name in the generated URDF.
        origin_xyz_m: translation of the joint frame in its parent frame (metres, as in the URDF).
        origin_rpy: rotation of the joint frame in its parent frame (rad, extrinsic XYZ).
        lower, upper: joint limits (rad).
        child_mass_kg: mass of the link this joint moves (for the simulator).
    """

    name: str
    origin_xyz_m: tuple[float, float, float]
    origin_rpy: tuple[float, float, float]
    lower: float
    upper: float
    child_mass_kg: float


_PI = math.pi
_HALF = math.pi / 2

#: The UF850's joints, from UFactory's xarm_description.
UF850_JOINTS: tuple[JointSpec, ...] = (
    JointSpec("joint1", (0.0, 0.0, 0.364), (0.0, 0.0, 0.0), -2 * _PI, 2 * _PI, 4.807),
    JointSpec("joint2", (0.0, 0.0, 0.0), (_HALF, -_HALF, 0.0), -2.3038, 2.3038, 3.28),
    JointSpec("joint3", (0.39, 0.0, 0.0), (-_PI, 0.0, -_HALF), -4.2237, 0.0611, 2.237),
    JointSpec("joint4", (0.15, 0.426, 0.0), (-_HALF, 0.0, 0.0), -2 * _PI, 2 * _PI, 2.041),
    JointSpec("joint5", (0.0, 0.0, 0.0), (-_HALF, 0.0, 0.0), -2.1642, 2.1642, 1.385),
    JointSpec("joint6", (0.0, -0.09, 0.0), (_HALF, 0.0, 0.0), -2 * _PI, 2 * _PI, 0.225),
)

#: Mass of the base link (kg), for the simulator.
UF850_BASE_MASS_KG = 2.2684

#: (6, 2) joint limits in radians, rows ``[lower, upper]``.
JOINT_LIMITS_RAD: np.ndarray = np.array([[j.lower, j.upper] for j in UF850_JOINTS])
JOINT_LIMITS_RAD.setflags(write=False)

#: UFactory's modified-DH table for the 850: (theta offset deg, d mm, alpha deg, a mm) per joint, where
#: ``T_{i-1,i} = Rx(alpha) Tx(a) Rz(q_i + theta_offset) Tz(d)``. Kept only to cross-check the URDF table.
UF850_MDH: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 364.0, 0.0, 0.0),
    (90.0, 0.0, 90.0, 0.0),
    (90.0, 0.0, 180.0, 390.0),
    (0.0, 426.0, -90.0, 150.0),
    (0.0, 0.0, -90.0, 0.0),
    (0.0, 90.0, 90.0, 0.0),
)


# ----------------------------------------------------------------------------------------- rotations


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(rpy_rad: ArrayLike) -> np.ndarray:
    """3x3 rotation of extrinsic X-Y-Z angles (URDF / xArm convention)."""
    r, p, y = (float(v) for v in rpy_rad)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rpy_to_matrix` (rad). At pitch ±90° (gimbal lock) roll is set to 0."""
    sp = -float(R[2, 0])
    if abs(sp) > 1.0 - 1e-12:
        pitch = math.copysign(_HALF, sp)
        yaw = math.atan2(-R[0, 1], R[1, 1])
        return np.array([0.0, pitch, yaw])
    pitch = math.asin(max(-1.0, min(1.0, sp)))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def rotation_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (rad) of a rotation matrix; robust near 0 and near pi."""
    cos = (np.trace(R) - 1.0) / 2.0
    cos = max(-1.0, min(1.0, cos))
    angle = math.acos(cos)
    if angle < 1e-9:
        return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if angle > _PI - 1e-6:
        # Near pi the antisymmetric part vanishes: take the axis from the symmetric part.
        M = (R + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(M)))
        axis = M[:, k] / math.sqrt(max(M[k, k], 1e-300))
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (angle / (2.0 * math.sin(angle)))


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle (deg) of the rotation taking ``Rb`` to ``Ra``."""
    c = (np.trace(Ra @ Rb.T) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


# ------------------------------------------------------------------------------------------ poses


def pose(xyz_mm: ArrayLike, rpy_deg: ArrayLike) -> np.ndarray:
    """4x4 pose from a position (mm) and extrinsic XYZ roll-pitch-yaw (deg)."""
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(np.radians(np.asarray(rpy_deg, dtype=float)))
    T[:3, 3] = np.asarray(xyz_mm, dtype=float)
    return T


def xyz_rpy(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and extrinsic XYZ roll-pitch-yaw (deg) of a 4x4 pose."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), np.degrees(matrix_to_rpy(T[:3, :3]))


def down_pose(xyz_mm: ArrayLike, yaw_deg: float = 0.0) -> np.ndarray:
    """A TCP pose at ``xyz_mm`` pointing straight down (roll 180°), turned by ``yaw_deg`` about base z.

    At yaw 0 the tool x axis is the base x axis, as at zero joints.
    """
    return pose(xyz_mm, (180.0, 0.0, yaw_deg))


def _tool(tcp_offset_mm: ArrayLike) -> np.ndarray:
    """The flange-to-TCP transform (read-only; one per offset, as every tick asks for the same one)."""
    try:
        key = tuple(map(float, tcp_offset_mm))        # type: ignore[call-overload]
    except TypeError:
        key = tuple(float(v) for v in np.asarray(tcp_offset_mm, dtype=float).reshape(-1))
    T = _TOOLS.get(key)
    if T is None:
        T = np.eye(4)
        T[:3, 3] = np.asarray(key, dtype=float)
        T.setflags(write=False)
        if len(_TOOLS) < 64:
            _TOOLS[key] = T
    return T


_TOOLS: dict[tuple[float, ...], np.ndarray] = {}


def _origin(j: JointSpec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix(j.origin_rpy)
    T[:3, 3] = np.asarray(j.origin_xyz_m) * 1000.0
    return T


_ORIGINS = tuple(_origin(j) for j in UF850_JOINTS)


def _check_q(q: ArrayLike) -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (6,):
        raise ValueError(f"expected 6 joint angles, got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"joint angles must be finite, got {q.tolist()}")
    return q


# ------------------------------------------------------------------------------------------- FK


def _origin_floats(T: np.ndarray) -> tuple[tuple[float, ...], ...]:
    """A joint origin as plain floats: its rotation's three columns, then its translation."""
    return tuple(tuple(float(v) for v in col) for col in (T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3]))


_ORIGIN_FLOATS = tuple(_origin_floats(T) for T in _ORIGINS)
#: The last few configurations composed, and their frames (read-only). Within one tick the monitor, the
#: executor and the trace ask for the pose of the same measured joints, between the executor's other poses.
_RECENT: dict[bytes, np.ndarray] = {}
_RECENT_MAX = 8
#: From this many configurations on, :func:`frame_stacks` composes them as columns.
_STACKS_MIN = 24


def _compose(q: list[float]) -> np.ndarray:
    """The six joint frames composed in Python floats: (6, 4, 4).

    For one configuration, 4x4 numpy products (two per joint, each a call of a few microseconds) cost more
    than the arithmetic itself; plain floats give the same frames about three times faster.
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    out = []
    for (a, b, z, t), qi in zip(_ORIGIN_FLOATS, q):
        c, s = math.cos(qi), math.sin(qi)
        # The joint's x and y axes in its parent frame (the origin's rotation times Rz(qi)); z is the origin's.
        x0, x1, x2 = c * a[0] + s * b[0], c * a[1] + s * b[1], c * a[2] + s * b[2]
        y0, y1, y2 = c * b[0] - s * a[0], c * b[1] - s * a[1], c * b[2] - s * a[2]
        px, py, pz = (r00 * t[0] + r01 * t[1] + r02 * t[2] + px, r10 * t[0] + r11 * t[1] + r12 * t[2] + py,
                      r20 * t[0] + r21 * t[1] + r22 * t[2] + pz)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * x0 + r01 * x1 + r02 * x2, r00 * y0 + r01 * y1 + r02 * y2, r00 * z[0] + r01 * z[1] + r02 * z[2],
            r10 * x0 + r11 * x1 + r12 * x2, r10 * y0 + r11 * y1 + r12 * y2, r10 * z[0] + r11 * z[1] + r12 * z[2],
            r20 * x0 + r21 * x1 + r22 * x2, r20 * y0 + r21 * y1 + r22 * y2, r20 * z[0] + r21 * z[1] + r22 * z[2])
        out.append((r00, r01, r02, px, r10, r11, r12, py, r20, r21, r22, pz, 0.0, 0.0, 0.0, 1.0))
    F = np.array(out).reshape(6, 4, 4)
    F.setflags(write=False)
    return F


def frame_stack(q: ArrayLike) -> np.ndarray:
    """:func:`frames` as one read-only (6, 4, 4) array, shared by callers asking for the same joints."""
    q = _check_q(q)
    key = q.tobytes()
    F = _RECENT.get(key)
    if F is None:
        F = _compose(q.tolist())
        if len(_RECENT) >= _RECENT_MAX:
            _RECENT.clear()
        _RECENT[key] = F
    return F


def frame_stacks(Q: ArrayLike) -> np.ndarray:
    """:func:`frame_stack` of every row of ``Q`` at once: (K, 6, 4, 4), each slice equal to it to the bit.

    :func:`_compose`'s arithmetic, each float operation applied to a column of K values in the same order (numpy's
    element-wise products and sums round as Python's floats do), with ``math.cos``/``math.sin`` of each angle as
    there. The planners' peak checks ask for hundreds of configurations per move, where one
    :func:`frame_stack` call each cost more than their arithmetic. Below ``_STACKS_MIN`` rows (the columns'
    ~0.3 ms of numpy calls would cost more) it is :func:`frame_stack` row by row. The stacked frames are not
    kept in the cache.
    """
    Q = np.asarray(Q, dtype=float)
    if Q.size == 0:
        return np.zeros((0, 6, 4, 4))
    if Q.ndim != 2 or Q.shape[1] != 6:
        raise ValueError(f"expected K x 6 joint angles, got shape {Q.shape}")
    K = len(Q)
    if K < _STACKS_MIN:
        return np.array([frame_stack(q) for q in Q]).reshape(K, 6, 4, 4)
    if not np.isfinite(Q).all():
        for q in Q:
            _check_q(q)                                   # the single configuration's own error
    F = np.zeros((K, 6, 4, 4))
    F[:, :, 3, 3] = 1.0
    rows = Q.T.tolist()
    r00, r01, r02 = np.ones(K), np.zeros(K), np.zeros(K)
    r10, r11, r12 = np.zeros(K), np.ones(K), np.zeros(K)
    r20, r21, r22 = np.zeros(K), np.zeros(K), np.ones(K)
    px, py, pz = np.zeros(K), np.zeros(K), np.zeros(K)
    for i, ((a, b, z, t), qi) in enumerate(zip(_ORIGIN_FLOATS, rows)):
        c, s = np.array([math.cos(v) for v in qi]), np.array([math.sin(v) for v in qi])
        x0, x1, x2 = c * a[0] + s * b[0], c * a[1] + s * b[1], c * a[2] + s * b[2]
        y0, y1, y2 = c * b[0] - s * a[0], c * b[1] - s * a[1], c * b[2] - s * a[2]
        px, py, pz = (r00 * t[0] + r01 * t[1] + r02 * t[2] + px, r10 * t[0] + r11 * t[1] + r12 * t[2] + py,
                      r20 * t[0] + r21 * t[1] + r22 * t[2] + pz)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * x0 + r01 * x1 + r02 * x2, r00 * y0 + r01 * y1 + r02 * y2, r00 * z[0] + r01 * z[1] + r02 * z[2],
            r10 * x0 + r11 * x1 + r12 * x2, r10 * y0 + r11 * y1 + r12 * y2, r10 * z[0] + r11 * z[1] + r12 * z[2],
            r20 * x0 + r21 * x1 + r22 * x2, r20 * y0 + r21 * y1 + r22 * y2, r20 * z[0] + r21 * z[1] + r22 * z[2])
        Fi = F[:, i]
        Fi[:, 0, 0], Fi[:, 0, 1], Fi[:, 0, 2], Fi[:, 0, 3] = r00, r01, r02, px
        Fi[:, 1, 0], Fi[:, 1, 1], Fi[:, 1, 2], Fi[:, 1, 3] = r10, r11, r12, py
        Fi[:, 2, 0], Fi[:, 2, 1], Fi[:, 2, 2], Fi[:, 2, 3] = r20, r21, r22, pz
    return F


def frames(q: ArrayLike) -> list[np.ndarray]:
    """The frame of each joint after its rotation (= the frame of the link it moves), in mm.

    ``frames(q)[i][:3, 2]`` is joint i's rotation axis in the base frame; ``frames(q)[5]`` is the flange.
    The arrays are the caller's own.
    """
    return list(frame_stack(q).copy())


def fk(q: ArrayLike, tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 TCP pose (mm) in the base frame; with no offset, the flange."""
    return frame_stack(q)[5] @ _tool(tcp_offset_mm)


def fk_batch(Q: ArrayLike, tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """:func:`fk` for K joint vectors at once: (K, 4, 4), the same chain composed over arrays.

    For screening many samples of a trajectory (one numpy pass instead of K calls); it agrees with
    :func:`fk` to rounding (~1e-13 mm), so a caller that must decide exactly near a bound re-checks those
    samples with :func:`fk`.
    """
    Q = np.asarray(Q, dtype=float).reshape(-1, 6)
    K = len(Q)
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    p = np.zeros((K, 3))
    for (a, b, z, t), qi in zip(_ORIGIN_FLOATS, Q.T):
        c, s = np.cos(qi)[:, None], np.sin(qi)[:, None]
        a, b = np.asarray(a), np.asarray(b)
        cols = np.stack([c * a + s * b, c * b - s * a, np.broadcast_to(np.asarray(z), (K, 3))], axis=-1)
        p = R @ np.asarray(t) + p
        R = R @ cols
    T = np.zeros((K, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = R @ np.asarray(tcp_offset_mm, dtype=float).reshape(3) + p
    T[:, 3, 3] = 1.0
    return T


def fk_mdh(q: ArrayLike, tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """FK from the modified-DH table: an independent check of :func:`fk`, not used for control."""
    q = _check_q(q)
    T = np.eye(4)
    for qi, (th_deg, d, al_deg, a) in zip(q, UF850_MDH):
        A = np.eye(4)
        A[:3, :3] = rot_x(math.radians(al_deg))
        A[0, 3] = a
        B = np.eye(4)
        B[:3, :3] = rot_z(qi + math.radians(th_deg))
        B[2, 3] = d
        T = T @ A @ B
    return T @ _tool(tcp_offset_mm)


def jacobian(q: ArrayLike, tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Geometric Jacobian at the TCP in the base frame: rows 0-2 linear (mm/rad), rows 3-5 angular (1)."""
    fr = frame_stack(q)
    p = (fr[5] @ _tool(tcp_offset_mm))[:3, 3]
    J = np.empty((6, 6))
    z = fr[:, :3, 2]
    r = p - fr[:, :3, 3]
    # z x r for the six columns at once, written out: the products np.cross forms, without its axis handling
    # (which cost more than the arithmetic on IK's every iteration).
    J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    J[3:] = z.T
    return J


# ------------------------------------------------------------------------------------------- IK


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`ik`.

    ``q`` is the solution when ``ok``; on failure it is the unchanged seed (so commanding it is harmless)
    and ``pos_err_mm`` / ``rot_err_deg`` describe the best configuration found, ``reason`` says why.
    """

    q: np.ndarray
    ok: bool
    pos_err_mm: float
    rot_err_deg: float
    reason: str


#: Weight (mm per rad) that puts rotation errors on the scale of position errors in the IK step.
_ROT_WEIGHT_MM = 200.0
#: Largest joint change (rad) of one IK iteration, so the solver stays on the seed's branch.
_MAX_STEP_RAD = 0.25


def _error(T: np.ndarray, target: np.ndarray) -> np.ndarray:
    e = np.empty(6)
    e[:3] = target[:3, 3] - T[:3, 3]
    e[3:] = rotation_log(target[:3, :3] @ T[:3, :3].T)
    return e


#: The weights of :func:`_weighted_norm`'s vector: 1.0 times a position error is that error, to the bit.
_WEIGHTS = np.array([1.0, 1.0, 1.0, _ROT_WEIGHT_MM, _ROT_WEIGHT_MM, _ROT_WEIGHT_MM])
_EYE6 = np.eye(6)
_EYE6.setflags(write=False)
#: The step's weights as the matrix :func:`_descend` multiplies the Jacobian and the error by.
_W = np.diag(_WEIGHTS)
_W.setflags(write=False)
_ALL6 = np.ones(6, dtype=bool)


def _norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a 1-D float vector, which is ``sqrt(v.dot(v))``, without its argument handling."""
    return math.sqrt(v.dot(v))


def _weighted_norm(e: np.ndarray) -> float:
    """The norm of ``[e[:3], _ROT_WEIGHT_MM * e[3:]]`` (the same six products, the same dot)."""
    return _norm(e * _WEIGHTS)


def _constrained_step(J: np.ndarray, ew: np.ndarray, lam: float, q: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray) -> np.ndarray:
    """One damped least-squares step where joints resting on a limit and pushed outward are frozen.

    Clamping the plain step would make the solver stall against a limit; freezing those joints lets the
    others take up the motion (a simple active set). The usual case, no joint frozen, is the first pass of
    :func:`_constrained_steps` with its limit test on floats. ``J[:, mask]`` is kept: it is column-major,
    and ``Jf.T @ ew`` sums in another order on ``J``'s own row-major layout.
    """
    Jf = J[:, _ALL6]
    dq = np.linalg.solve(Jf.T @ Jf + lam * _EYE6, Jf.T @ ew)
    for qi, d, low, high in zip(q.tolist(), dq.tolist(), lo.tolist(), hi.tolist()):
        if (qi <= low + 1e-9 and d < 0) or (qi >= high - 1e-9 and d > 0):
            return _constrained_steps(J, ew, lam, q, lo, hi)
    return dq


def _constrained_steps(J: np.ndarray, ew: np.ndarray, lam: float, q: np.ndarray, lo: np.ndarray,
                       hi: np.ndarray) -> np.ndarray:
    """:func:`_constrained_step` with its active set: joints blocked at a limit are frozen one pass at a time."""
    free = np.ones(6, dtype=bool)
    for _ in range(6):
        Jf = J[:, free]
        dqf = np.linalg.solve(Jf.T @ Jf + lam * np.eye(int(free.sum())), Jf.T @ ew)
        dq = np.zeros(6)
        dq[free] = dqf
        blocked = free & (((q <= lo + 1e-9) & (dq < 0)) | ((q >= hi - 1e-9) & (dq > 0)))
        if not blocked.any():
            return dq
        free &= ~blocked
        if not free.any():
            return np.zeros(6)
    return dq


def _errors(e: np.ndarray) -> tuple[float, float]:
    """Position (mm) and rotation (deg) error of an error twist."""
    return _norm(e[:3]), math.degrees(_norm(e[3:]))


def _descend(q: np.ndarray, target: np.ndarray, tool: np.ndarray, tcp_offset_mm: ArrayLike, lo: np.ndarray,
             hi: np.ndarray, pos_tol_mm: float, rot_tol: float, max_iter: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """Levenberg-Marquardt from ``q``: ``(q, error, converged)``, the best iterate when not converged.

    The damping adapts (down after a step that lowers the weighted error, up after one that does not), and
    every step is bounded by ``_MAX_STEP_RAD`` and clamped into the limits.
    """
    e = _error(frame_stack(q)[5] @ tool, target)
    cost = _weighted_norm(e)
    lam = 1e-2 * _ROT_WEIGHT_MM**2
    best_q, best_e, best_cost = q.copy(), e, cost
    for _ in range(max_iter):
        if _norm(e[:3]) <= pos_tol_mm and _norm(e[3:]) <= rot_tol:
            return q, e, True
        J = _W @ jacobian(q, tcp_offset_mm)
        ew = _W @ e
        improved = False
        for _ in range(12):
            dq = _constrained_step(J, ew, lam, q, lo, hi)
            m = float(np.max(np.abs(dq)))
            if m > _MAX_STEP_RAD:
                dq *= _MAX_STEP_RAD / m
            q_new = np.minimum(np.maximum(q + dq, lo), hi)      # np.clip's values, without its wrapper
            e_new = _error(frame_stack(q_new)[5] @ tool, target)
            c_new = _weighted_norm(e_new)
            if c_new < cost:
                q, e, cost = q_new, e_new, c_new
                lam = max(lam / 3.0, 1e-9)
                improved = True
                break
            lam *= 4.0
        if cost < best_cost:                   # cost is always _weighted_norm(e)
            best_q, best_e, best_cost = q.copy(), e, cost
        if not improved:
            break
    return best_q, best_e, False


def _failure_reason(seed: np.ndarray, best_q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> str:
    """Why the solver stopped short: a seed outside the limits, a joint held at its limit, or no convergence."""
    outside = np.nonzero((seed < lo - 1e-9) | (seed > hi + 1e-9))[0]
    at_limit = [i + 1 for i in range(6) if min(best_q[i] - lo[i], hi[i] - best_q[i]) < 1e-6]
    if len(outside):
        return f"seed outside joint limits at J{', J'.join(str(i + 1) for i in outside)}"
    if at_limit:
        return f"joint limit at J{', J'.join(str(i) for i in at_limit)} blocks the target"
    return "did not converge (singular or unreachable orientation)"


def ik(
    target_T: np.ndarray,
    q_seed: ArrayLike,
    tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0),
    pos_tol_mm: float = 0.05,
    rot_tol_deg: float = 0.05,
    max_iter: int = 300,
    limits: np.ndarray | None = None,
) -> IKResult:
    """Joint angles that put the TCP at ``target_T``, found by damped least squares from ``q_seed``.

    The solver is a Levenberg-Marquardt iteration on the geometric Jacobian with adaptive damping (so it
    stays stable near singularities) and a bounded step (so it stays on the seed's branch instead of
    jumping to a far-away elbow/wrist flip). Every iterate is clamped into the joint limits. The first
    configuration within both tolerances is returned; otherwise the result says why not.

    Args:
        target_T: 4x4 TCP pose in the base frame (mm).
        q_seed: (6,) start configuration (rad), normally the arm's current joints.
        tcp_offset_mm: TCP in the flange frame.
        pos_tol_mm, rot_tol_deg: acceptance tolerances.
        max_iter: iteration budget.
        limits: (6, 2) joint limits, default :data:`JOINT_LIMITS_RAD`.

    Returns:
        An :class:`IKResult`; ``ok`` is False with a ``reason`` when the target was not reached.

    Raises:
        ValueError: the target is not a finite 4x4 pose or the seed is not 6 finite angles.
    """
    target = np.asarray(target_T, dtype=float)
    if target.shape != (4, 4) or not np.all(np.isfinite(target)):
        raise ValueError(f"ik target must be a finite 4x4 pose, got shape {target.shape}")
    seed = _check_q(q_seed)
    lim = JOINT_LIMITS_RAD if limits is None else np.asarray(limits, dtype=float)
    lo, hi = lim[:, 0], lim[:, 1]
    tool = _tool(tcp_offset_mm)
    q = np.clip(seed, lo, hi)
    if _out_of_reach(target, tool):
        pos_err, rot_err = _errors(_error(frame_stack(q)[5] @ tool, target))
        return IKResult(seed.copy(), False, pos_err, rot_err,
                        f"target out of reach: the wrist centre would be beyond {_MAX_SHOULDER_TO_WRIST_MM:.0f} mm "
                        f"from the shoulder (error from the seed {pos_err:.1f} mm / {rot_err:.1f} deg)")
    q, e, ok = _descend(q, target, tool, tcp_offset_mm, lo, hi, pos_tol_mm, math.radians(rot_tol_deg), max_iter)
    pos_err, rot_err = _errors(e)
    if ok:
        return IKResult(q, True, pos_err, rot_err, "")
    return IKResult(seed.copy(), False, pos_err, rot_err,
                    f"{_failure_reason(seed, q, lo, hi)}: best error {pos_err:.2f} mm / {rot_err:.2f} deg")


#: Shoulder (J2 axis) height and the longest shoulder-to-wrist-centre distance (mm), for a clear reason
#: when a target is simply too far.
_SHOULDER_MM = np.array([0.0, 0.0, 364.0])
_MAX_SHOULDER_TO_WRIST_MM = 390.0 + math.hypot(150.0, 426.0)
_TOOL_INVERSES: dict[bytes, np.ndarray] = {}


def _out_of_reach(target: np.ndarray, tool: np.ndarray) -> bool:
    key = tool.tobytes()
    inv = _TOOL_INVERSES.get(key)
    if inv is None:                           # one per tool: every IK call asks again for the same inverse
        inv = np.linalg.inv(tool)
        inv.setflags(write=False)
        if len(_TOOL_INVERSES) < 64:
            _TOOL_INVERSES[key] = inv
    flange = target @ inv
    # The wrist centre (J5 axis) sits 90 mm behind the flange along the flange z axis.
    wrist = flange[:3, 3] - 90.0 * flange[:3, 2]
    return float(np.linalg.norm(wrist - _SHOULDER_MM)) > _MAX_SHOULDER_TO_WRIST_MM + 1e-6


def tcp_xyz(q: ArrayLike, tcp_offset_mm: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """TCP position (mm): the common case of :func:`fk`."""
    return fk(q, tcp_offset_mm)[:3, 3].copy()
