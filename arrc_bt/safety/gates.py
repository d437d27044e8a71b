"""Safety gates: every motion is checked, and planned within the caps, before it starts.

:func:`gate_linear`, :func:`gate_joint`, and :func:`gate_retarget` (a new goal mid-motion) check the target TCP
inside the workspace box, the tool and any held object above the floor, the single move no longer than
``max_single_move_mm``, IK within the joint limits, and every sampled point of the planned trajectory (through
forward kinematics of the joints the arm will be sent) inside the box. A refusal is a :class:`Refusal` naming
the limit and the value, e.g. ``target z 30.0 mm is below workspace z min 50.0 mm``.

**The tool and the held object.** The workspace box bounds the TCP (the point between the finger tips). The
fingers and a held object reach further: a :class:`ToolEnvelope` lists points in the TCP frame that bound them
(the finger tips at the current opening, a box around a held object below the TCP); transformed by the pose,
their lowest point must stay at or above ``floor_z_mm``. The default floor is the box's z min (conservative:
the box floor is meant for the TCP); pass the table-top height of the scene when an object is carried down to
be placed, so its bottom may touch the table but never go below it.

Every bound is judged by one rule (:mod:`arrc_bt.safety.bounds`): faces are inside; a commanded target must
lie in the box, a sampled trajectory point may sit ``limits.boundary_tolerance_mm`` past a face.

**Releases.** :func:`gate_release` checks an opening of the jaws while something is held: the object must
come to rest on a support (:mod:`arrc_bt.safety.support`: the table, a container, a surface) no further below
than a placement may release from, never fall to the floor.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.motion import MotionError, Trajectory, check_joints, plan_joint, plan_linear, retarget
from arrc_bt.safety import bounds
from arrc_bt.safety.modes import SafetyMode, resolve_mode

if TYPE_CHECKING:
    from arrc_bt.safety.support import Landing, Support

Vec3 = tuple[float, float, float]
#: A check of a planned trajectory that raises :class:`Refusal` (the swept-volume check:
#: :func:`arrc_bt.safety.collision.check_swept`).
Swept = Callable[[Trajectory], None]


class Refusal(MotionError):
    """A safety gate refused a motion or command before anything moved (a :class:`MotionError`)."""


@dataclass(frozen=True)
class ToolEnvelope:
    """Points (mm, TCP frame) bounding the fingers and a held object; their lowest point is checked.

    Build one with :meth:`gripper`; an empty envelope checks only the TCP.
    """

    points_tcp_mm: tuple[Vec3, ...] = ()

    @classmethod
    def gripper(cls, width_mm: float, held_below_mm: float = 0.0, held_radius_mm: float = 0.0,
                finger_below_mm: float = 0.0) -> ToolEnvelope:
        """Finger tips at the opening ``width_mm`` (the jaw axis may be either tool axis: both are listed),
        ``finger_below_mm`` past the TCP along the tool z, plus a held object reaching ``held_below_mm``
        beyond the TCP along the tool z within ``held_radius_mm`` of its axis."""
        w = width_mm / 2.0
        pts = [(sx * w, 0.0, finger_below_mm) for sx in (-1, 1)] + [(0.0, sy * w, finger_below_mm) for sy in (-1, 1)]
        if held_below_mm > 0 or held_radius_mm > 0:
            r = held_radius_mm
            pts += [(sx * r, sy * r, held_below_mm) for sx in (-1, 1) for sy in (-1, 1)]
        return cls(tuple(pts))

    def lowest_z(self, T: np.ndarray) -> float:
        if not self.points_tcp_mm:
            return float(T[2, 3])
        P = np.asarray(self.points_tcp_mm, dtype=float)
        return float(min(T[2, 3], np.min(P @ T[:3, :3].T[:, 2] + T[2, 3])))


def check_tcp_in_workspace(xyz_mm: Any, config: Config, what: str = "target", realised: bool = False) -> None:
    """Raise :class:`Refusal` naming the axis, value and face when ``xyz_mm`` is outside the box.

    The boundary rule of :mod:`arrc_bt.safety.bounds`: faces are inside; a ``realised`` point (a sampled
    trajectory point) may lie ``limits.boundary_tolerance_mm`` past one, a commanded target none.
    """
    breach = bounds.workspace_breach(xyz_mm, config, realised)
    if breach is not None:
        raise Refusal(breach.text(what), limit=f"workspace_mm.{breach.axis}", value=breach.value,
                      limit_value=breach.bound)


def check_pose(T: np.ndarray, config: Config, envelope: ToolEnvelope | None = None,
               floor_z_mm: float | None = None, what: str = "target", realised: bool = False) -> None:
    """The TCP of pose ``T`` inside the box and the envelope's lowest point at or above the floor (one rule:
    :mod:`arrc_bt.safety.bounds`)."""
    check_tcp_in_workspace(T[:3, 3], config, what, realised)
    if envelope is not None and envelope.points_tcp_mm:
        floor = config.robot.limits.workspace_mm.z[0] if floor_z_mm is None else float(floor_z_mm)
        low = envelope.lowest_z(T)
        if bounds.floor_breach(low, floor, config, realised) is not None:
            raise Refusal(f"{what}: lowest point of the tool/held object z {low:.1f} mm is below the floor "
                          f"{floor:.1f} mm", limit="floor_z_mm", value=low, limit_value=floor)


def check_single_move(p0: Any, p1: Any, config: Config) -> float:
    """The straight distance (mm) from ``p0`` to ``p1``; :class:`Refusal` when above ``max_single_move_mm``."""
    d = float(np.linalg.norm(np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)))
    cap = config.robot.limits.max_single_move_mm
    if not bounds.inside(d, 0.0, cap):
        raise Refusal(f"single move {d:.1f} mm exceeds max_single_move_mm {cap:.1f}", limit="max_single_move_mm",
                      value=d, limit_value=cap)
    return d


#: The least boundary tolerance a path sample needs (mm); the tolerance in force is the config's
#: ``limits.boundary_tolerance_mm`` (:mod:`arrc_bt.safety.bounds`).
SAMPLE_TOL_MM = bounds.MIN_TOLERANCE_MM


def check_trajectory(traj: Trajectory, config: Config, tcp_offset_mm: Vec3, envelope: ToolEnvelope | None = None,
                     floor_z_mm: float | None = None, dt: float = 0.02) -> None:
    """Every sampled point of ``traj`` (FK of the joints the arm will be sent) inside the fence.

    The samples are realised points: they may sit up to the IK tolerance (0.05 mm) off the exact path, so
    the boundary rule allows them ``limits.boundary_tolerance_mm`` past a face the exact target respected.
    """
    n = max(2, math.ceil(traj.duration / dt) + 1)
    ts = np.linspace(0.0, traj.duration, n)
    many = getattr(traj, "joints_many", None)        # a straight line: every sample in one pass
    Q = many(ts) if many is not None else np.array([traj.joints_at(float(t)) for t in ts])
    # Every sample is screened at once; only those not clearly inside get the one rule's own check, in order,
    # so the first refusal (and its text) is the one a sample-by-sample check would give.
    for k in _doubtful(kin.fk_batch(Q, tcp_offset_mm), config, envelope, floor_z_mm):
        T = kin.fk(Q[k], tcp_offset_mm)
        check_pose(T, config, envelope, floor_z_mm, what=f"trajectory at t={ts[k]:.2f} s: TCP", realised=True)


#: How far inside every bound (mm) a screened sample must be to skip the exact check: far more than the
#: batched forward kinematics' rounding (~1e-13 mm), far less than anything physical.
_CLEAR_MM = 1e-6


def _doubtful(T: np.ndarray, config: Config, envelope: ToolEnvelope | None, floor_z_mm: float | None
              ) -> np.ndarray:
    """Indices of the TCP poses ``T`` (K x 4 x 4) that are not clearly inside the box and above the floor as
    :func:`check_pose` judges a realised point (NaN is never clear)."""
    lim = config.robot.limits
    ws = lim.workspace_mm
    allowed = bounds.allowance(config, realised=True)
    lo = np.array([ws.x[0], ws.y[0], ws.z[0]], dtype=float) - allowed + _CLEAR_MM
    hi = np.array([ws.x[1], ws.y[1], ws.z[1]], dtype=float) + allowed - _CLEAR_MM
    p = T[:, :3, 3]
    clear = np.all((p >= lo) & (p <= hi), axis=1)
    if envelope is not None and envelope.points_tcp_mm:
        floor = ws.z[0] if floor_z_mm is None else float(floor_z_mm)
        P = np.asarray(envelope.points_tcp_mm, dtype=float)
        low = np.minimum(p[:, 2], np.min(T[:, 2, :3] @ P.T, axis=1) + p[:, 2])
        clear &= low >= floor - allowed + _CLEAR_MM
    return np.flatnonzero(~clear)


def _fence_dt(mode: SafetyMode, config: Config) -> float:
    """Fence sampling step: the TCP moves at most ``FENCE_STEP_MM`` between samples at the speed cap in force."""
    return min(0.02, FENCE_STEP_MM / mode.motion_caps(config).tcp_speed_mm_s)


#: Largest TCP travel between two fence samples of a planned trajectory.
FENCE_STEP_MM = 3.0


def _refusal_from(err: MotionError) -> Refusal:
    return err if isinstance(err, Refusal) else Refusal(err.reason, limit=err.limit, value=err.value,
                                                       limit_value=err.limit_value)


def _check_target(q0: np.ndarray, goal_T: np.ndarray, config: Config, offset: Vec3,
                  envelope: ToolEnvelope | None, floor_z_mm: float | None) -> None:
    """The checks every straight-line goal passes before its path is planned: the box and floor at the goal,
    the single-move distance from the TCP at ``q0``, and an IK solution within the joint limits from ``q0``."""
    check_pose(goal_T, config, envelope, floor_z_mm)
    check_single_move(kin.fk(q0, offset)[:3, 3], goal_T[:3, 3], config)
    res = kin.ik(goal_T, q0, offset)
    if not res.ok:
        xyz = np.round(goal_T[:3, 3], 1).tolist()
        raise Refusal(f"target pose {xyz} mm is unreachable within the joint limits: {res.reason}", limit="ik",
                      value=res.pos_err_mm)


def gate_linear(q_start: Any, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
                tcp_offset_mm: Vec3 | None = None, envelope: ToolEnvelope | None = None,
                floor_z_mm: float | None = None, mode: SafetyMode | None = None,
                swept: Swept | None = None) -> Trajectory:
    """Check a straight-line move and plan it; the returned trajectory is safe to follow.

    Order: target in the box (and envelope above the floor), single-move distance, IK at the target from the
    start configuration, then the full path plan (IK along the path, joint caps), a sampled fence check of
    the planned joints and, when given, ``swept(traj)``: the swept-volume check against the known world
    (:mod:`arrc_bt.safety.collision`), which raises a :class:`Refusal` naming what is in the way.

    Raises:
        Refusal: naming the limit and the value; nothing has moved.
    """
    mode = resolve_mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    goal_T = np.asarray(goal_T, dtype=float)
    try:
        q0 = check_joints(q_start, "start joints")
    except MotionError as err:
        raise _refusal_from(err) from None
    _check_target(q0, goal_T, config, offset, envelope, floor_z_mm)
    try:
        traj = plan_linear(q0, goal_T, config, speed_mm_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(traj, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    if swept is not None:
        swept(traj)
    return traj


def gate_retarget(traj: Trajectory, t: float, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
                  tcp_offset_mm: Vec3 | None = None, envelope: ToolEnvelope | None = None,
                  floor_z_mm: float | None = None, mode: SafetyMode | None = None,
                  swept: Swept | None = None) -> Trajectory:
    """:func:`gate_linear` for a new goal while ``traj`` runs (``t`` seconds in): the same checks, from the
    state at ``t``, and the result (:func:`arrc_bt.motion.retarget`) starts at that instant.

    Raises:
        Refusal: naming the limit and the value; the current trajectory is unchanged.
    """
    mode = resolve_mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    goal_T = np.asarray(goal_T, dtype=float)
    q_now = traj.joints_at(t)
    _check_target(q_now, goal_T, config, offset, envelope, floor_z_mm)
    try:
        new = retarget(traj, t, goal_T, config, speed_mm_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(new, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    if swept is not None:
        swept(new)
    return new


def gate_joint(q_start: Any, q_goal: Any, config: Config, speed_deg_s: float | None = None,
               tcp_offset_mm: Vec3 | None = None, envelope: ToolEnvelope | None = None,
               floor_z_mm: float | None = None, mode: SafetyMode | None = None,
               swept: Swept | None = None) -> Trajectory:
    """Check a joint move (arc-scan view, go home) and plan it.

    The single-move distance is the straight distance between the start and goal TCP positions; the whole
    joint path is checked against the fence by sampling.

    Raises:
        Refusal: naming the limit and the value.
    """
    mode = resolve_mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    try:
        q0 = check_joints(q_start, "start joints")
        q1 = check_joints(q_goal, "goal joints")
    except MotionError as err:
        raise _refusal_from(err) from None
    T1 = kin.fk(q1, offset)
    check_pose(T1, config, envelope, floor_z_mm)
    check_single_move(kin.fk(q0, offset)[:3, 3], T1[:3, 3], config)
    try:
        traj = plan_joint(q0, q1, config, speed_deg_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(traj, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    if swept is not None:
        swept(traj)
    return traj


def gate_release(label: str, com_world: Any, lowest_z_mm: float, supports: Sequence[Support], config: Config,
                 max_drop_mm: float, floor_z_mm: float, tcp_xyz_mm: Any, reach_mm: float = 0.0) -> Landing:
    """Check that an object let go at the TCP would come to rest on something, not fall.

    The support under its centre of mass whose face is not above its lowest point is where it lands
    (:func:`arrc_bt.safety.support.landing`); there must be one, and the drop onto it must be no more than
    ``max_drop_mm`` (a realised height: the boundary rule's tolerance applies).

    Args:
        label: the held object.
        com_world: its centre of mass, base frame (mm).
        lowest_z_mm: the base-frame height of its lowest point.
        supports: the table and the objects around it (the held one excluded), as the world model knows them.
        config: the cell's configuration (the boundary tolerance).
        max_drop_mm: the highest release allowed above the support (the placement clearance's upper bound).
        floor_z_mm: the floor under the table, where an unsupported object ends.
        tcp_xyz_mm: where the TCP is (for the message).
        reach_mm: how far above the lowest point a face may be and still count as under it.

    Raises:
        Refusal: naming the object, where the TCP is, where its centre of mass is and where it would fall.
    """
    from arrc_bt.safety import support as sup

    land = sup.landing(com_world, lowest_z_mm, supports, reach_mm)
    at = f"at TCP [{', '.join(f'{float(v):.1f}' for v in tcp_xyz_mm)}] mm"
    x, y = land.com_xy
    if land.support is None:
        table = next((s.describe() for s in supports if s.kind == "table"), "no table")
        raise Refusal(f"releasing '{label}' {at}: its centre of mass ({x:.1f}, {y:.1f}) mm is over "
                      f"nothing that can hold it ({table}; no container or surface under it): it would fall "
                      f"{lowest_z_mm - floor_z_mm:.0f} mm to the floor (z {floor_z_mm:.0f} mm)",
                      limit="support", value=float(lowest_z_mm), limit_value=float(floor_z_mm))
    if not bounds.inside(land.drop_mm, -math.inf, max_drop_mm, bounds.allowance(config, realised=True)):
        raise Refusal(f"releasing '{label}' {at}: it would drop {land.drop_mm:.0f} mm onto the {land.support.name} "
                      f"({land.support.describe()}): at most {max_drop_mm:g} mm (plan_bounds.place_clearance_mm, "
                      f"the highest a placement releases from)", limit="plan_bounds.place_clearance_mm",
                      value=land.drop_mm, limit_value=max_drop_mm)
    return land
