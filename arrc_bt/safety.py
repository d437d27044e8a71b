"""Safety gates before each motion, the runtime monitor on every tick, gripper checks and the retreat.

Defence in depth (DESIGN §5): the plan validator bounds a plan's numbers, :mod:`arrc_bt.motion` makes every
trajectory respect the caps by construction, and this module

1. **gates** each motion before it starts (:func:`gate_linear`, :func:`gate_joint`, and
   :func:`gate_retarget` for a new goal mid-motion): the target TCP inside
   the workspace box, the tool and any held object above the floor, the single move no longer than
   ``max_single_move_mm``, IK within the joint limits, and every sampled point of the planned trajectory
   (through forward kinematics of the joints the arm will be sent) inside the box. A refusal is a
   :class:`Refusal` naming the limit and the value, e.g. ``target z 30.0 mm is below workspace z min 50.0 mm``;
2. **monitors** the measured state every control tick (:class:`SafetyMonitor`): TCP inside the box, TCP and
   joint speeds within the caps (plus ``limits.measurement_tolerance``), gripper load within the force cap,
   gripper and arm faults, and the step/plan timeouts the tree asks about. A violation is a
   :class:`Violation` record; the monitor also keeps the run's safety report (peaks, margins, violations);
3. plans the **emergency retreat** (:func:`plan_retreat`): a capped straight move up to
   ``poses.safe_height_mm``; :func:`emergency_response` says whether the gripper must open (only on a gripper
   anomaly: opening on an arm fault would drop the object);
4. checks **gripper commands** (:func:`check_gripper_command`: refused, never clamped) and classifies grasp
   outcomes tick by tick (:class:`GraspMonitor`).

**The tool and the held object.** The workspace box bounds the TCP (the point between the finger tips). The
fingers and a held object reach further: a :class:`ToolEnvelope` lists points in the TCP frame that bound them
(the finger tips at the current opening, a box around a held object below the TCP); transformed by the pose,
their lowest point must stay at or above ``floor_z_mm``. The default floor is the box's z min (conservative:
the box floor is meant for the TCP); pass the table-top height of the scene when an object is carried down to
be placed, so its bottom may touch the table but never go below it.

**Safety caps off** (:class:`SafetyMode`) is an evaluation ablation: it loosens the *rate* caps (TCP speed,
acceleration, jerk, joint speed and acceleration, gripper speed and force) to the UF850's published hardware
figures and stops the monitor from reporting rate-cap violations. It never touches the *geometric* fence
(workspace box, floor, single move, joint limits, IK), because the ablation measures what the rate caps cost
and buy; without the fence a bad plan drives the simulated arm through the table and the episode says
nothing about caps. It is refused unless the backend is ``"sim"`` and announced at WARNING level.

Example (runs as is)::

    import numpy as np
    from arrc_bt import kinematics as kin
    from arrc_bt.config import load_config
    from arrc_bt.safety import Refusal, SafetyMonitor, gate_linear

    config = load_config()
    q = np.radians(config.robot.poses.home_joints_deg)
    try:
        gate_linear(q, kin.down_pose((400.0, 0.0, 30.0)), config)
    except Refusal as err:
        print(err)                    # target z 30.0 mm is below workspace z min 50.0 mm
    traj = gate_linear(q, kin.down_pose((400.0, 0.0, 200.0)), config)
    monitor = SafetyMonitor(config)
    for k in range(int(traj.duration / 0.02) + 1):
        assert monitor.update(k * 0.02, traj.joints_at(k * 0.02)) is None
    print(monitor.report()["peak_tcp_speed_mm_s"])
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt import motion
from arrc_bt.config import Config
from arrc_bt.motion import HoldTrajectory, MotionCaps, MotionError, Trajectory
from arrc_bt.ports import GripperState

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]


class Refusal(MotionError):
    """A safety gate refused a motion or command before anything moved (a :class:`MotionError`)."""


class SafetyModeError(RuntimeError):
    """The safety-caps-off ablation was asked for where it is not allowed (hardware)."""


# ------------------------------------------------------------------------------------------- the mode


@dataclass(frozen=True)
class HardwareSpec:
    """What the UF850 and its gripper can physically do (published figures, FIELD_NOTES §1).

    These are NOT safety limits: they are the ceiling the "caps off" ablation loosens the caps to. There is
    no config key for them (``config/robot.yaml`` holds only the enforced caps); jerk has no published figure
    and is derived with the config's own jerk/acc ratio.
    """

    tcp_speed_mm_s: float = 1000.0
    tcp_acc_mm_s2: float = 50000.0
    joint_speed_deg_s: float = 180.0
    joint_acc_deg_s2: float = math.degrees(10.0)     # UFactory's MoveIt config: 10 rad/s²
    gripper_speed: float = 5000.0                     # SDK units, full scale
    gripper_force: float = 100.0                      # SDK units (percent), full scale


UF850_SPEC = HardwareSpec()


@dataclass(frozen=True)
class SafetyMode:
    """Normal operation, or the "safety caps off" ablation (simulation only).

    Args:
        caps_off: loosen the rate caps to the hardware spec and silence rate-cap violations.
        backend: the cell's backend (``Cell.backend``); anything but ``"sim"`` refuses ``caps_off``.

    Raises:
        SafetyModeError: ``caps_off`` on a hardware backend.
    """

    caps_off: bool = False
    backend: str = "sim"
    spec: HardwareSpec = UF850_SPEC

    def __post_init__(self) -> None:
        if self.caps_off:
            if self.backend != "sim":
                raise SafetyModeError(f"safety caps off is an evaluation ablation for simulation only; refused on "
                                      f"backend {self.backend!r}")
            msg = ("SAFETY CAPS OFF: TCP/joint speed, acceleration and gripper caps loosened to the UF850 hardware "
                   "spec and not monitored (simulation ablation only; the workspace fence stays on)")
            log.warning(msg)
            warnings.warn(msg, stacklevel=3)

    @classmethod
    def for_cell(cls, cell: Any, caps_off: bool = False) -> SafetyMode:
        """The mode for a :class:`arrc_bt.ports.Cell` (refuses ``caps_off`` when ``cell.is_hardware``)."""
        if caps_off and getattr(cell, "is_hardware", True):
            raise SafetyModeError(f"safety caps off is refused on a hardware cell (backend "
                                  f"{getattr(cell, 'backend', '?')!r})")
        return cls(caps_off=caps_off, backend=getattr(cell, "backend", "sim"))

    def motion_caps(self, config: Config) -> MotionCaps:
        caps = MotionCaps.from_config(config)
        if not self.caps_off:
            return caps
        lim = config.robot.limits
        jerk_per_acc = lim.max_tcp_jerk_mm_s3 / lim.max_tcp_acc_mm_s2
        return MotionCaps(
            tcp_speed_mm_s=self.spec.tcp_speed_mm_s, tcp_acc_mm_s2=self.spec.tcp_acc_mm_s2,
            tcp_jerk_mm_s3=self.spec.tcp_acc_mm_s2 * jerk_per_acc,
            joint_speed_rad_s=math.radians(self.spec.joint_speed_deg_s),
            joint_acc_rad_s2=math.radians(self.spec.joint_acc_deg_s2),
            joint_jerk_rad_s3=math.radians(self.spec.joint_acc_deg_s2) * jerk_per_acc,
            min_speed_mm_s=caps.min_speed_mm_s, source="hardware spec (safety caps off)")

    def gripper_caps(self, config: Config) -> tuple[float, float]:
        """(max speed, max force) in SDK units."""
        if self.caps_off:
            return self.spec.gripper_speed, self.spec.gripper_force
        return config.robot.limits.gripper_max_speed, config.robot.limits.gripper_max_force


NORMAL = SafetyMode()


def _mode(mode: SafetyMode | None) -> SafetyMode:
    return NORMAL if mode is None else mode


# ------------------------------------------------------------------------------------------ the gate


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


def check_tcp_in_workspace(xyz_mm: Any, config: Config, what: str = "target", tol_mm: float = 1e-6) -> None:
    """Raise :class:`Refusal` naming the axis, value and bound when ``xyz_mm`` is outside the box."""
    ws = config.robot.limits.workspace_mm
    for name, v, (lo, hi) in zip("xyz", xyz_mm, (ws.x, ws.y, ws.z)):
        v = float(v)
        if v < lo - tol_mm:
            raise Refusal(f"{what} {name} {v:.1f} mm is below workspace {name} min {lo:.1f} mm",
                          limit=f"workspace_mm.{name}", value=v, limit_value=lo)
        if v > hi + tol_mm:
            raise Refusal(f"{what} {name} {v:.1f} mm is above workspace {name} max {hi:.1f} mm",
                          limit=f"workspace_mm.{name}", value=v, limit_value=hi)


def check_pose(T: np.ndarray, config: Config, envelope: ToolEnvelope | None = None,
               floor_z_mm: float | None = None, what: str = "target", tol_mm: float = 1e-6) -> None:
    """The TCP of pose ``T`` inside the box and the envelope's lowest point at or above the floor."""
    check_tcp_in_workspace(T[:3, 3], config, what, tol_mm)
    if envelope is not None and envelope.points_tcp_mm:
        floor = config.robot.limits.workspace_mm.z[0] if floor_z_mm is None else float(floor_z_mm)
        low = envelope.lowest_z(T)
        if low < floor - tol_mm:
            raise Refusal(f"{what}: lowest point of the tool/held object z {low:.1f} mm is below the floor "
                          f"{floor:.1f} mm", limit="floor_z_mm", value=low, limit_value=floor)


def check_single_move(p0: Any, p1: Any, config: Config) -> float:
    """The straight distance (mm) from ``p0`` to ``p1``; :class:`Refusal` when above ``max_single_move_mm``."""
    d = float(np.linalg.norm(np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)))
    cap = config.robot.limits.max_single_move_mm
    if d > cap + 1e-6:
        raise Refusal(f"single move {d:.1f} mm exceeds max_single_move_mm {cap:.1f}", limit="max_single_move_mm",
                      value=d, limit_value=cap)
    return d


#: How far a sampled trajectory point may sit past a bound (IK tolerance of the path samples, plus margin).
SAMPLE_TOL_MM = 0.1


def check_trajectory(traj: Trajectory, config: Config, tcp_offset_mm: Vec3, envelope: ToolEnvelope | None = None,
                     floor_z_mm: float | None = None, dt: float = 0.02) -> None:
    """Every sampled point of ``traj`` (FK of the joints the arm will be sent) inside the fence.

    The samples may sit up to the IK tolerance (0.05 mm) off the exact path, so they are allowed
    ``SAMPLE_TOL_MM`` past a bound the exact target was checked against.
    """
    n = max(2, math.ceil(traj.duration / dt) + 1)
    for t in np.linspace(0.0, traj.duration, n):
        T = kin.fk(traj.joints_at(float(t)), tcp_offset_mm)
        check_pose(T, config, envelope, floor_z_mm, what=f"trajectory at t={t:.2f} s: TCP", tol_mm=SAMPLE_TOL_MM)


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
                floor_z_mm: float | None = None, mode: SafetyMode | None = None) -> Trajectory:
    """Check a straight-line move and plan it; the returned trajectory is safe to follow.

    Order: target in the box (and envelope above the floor), single-move distance, IK at the target from the
    start configuration, then the full path plan (IK along the path, joint caps) and a sampled fence check of
    the planned joints.

    Raises:
        Refusal: naming the limit and the value; nothing has moved.
    """
    mode = _mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    goal_T = np.asarray(goal_T, dtype=float)
    try:
        q0 = motion._check_q(q_start, "start joints")
    except MotionError as err:
        raise _refusal_from(err) from None
    _check_target(q0, goal_T, config, offset, envelope, floor_z_mm)
    try:
        traj = motion.plan_linear(q0, goal_T, config, speed_mm_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(traj, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    return traj


def gate_retarget(traj: Trajectory, t: float, goal_T: np.ndarray, config: Config, speed_mm_s: float | None = None,
                  tcp_offset_mm: Vec3 | None = None, envelope: ToolEnvelope | None = None,
                  floor_z_mm: float | None = None, mode: SafetyMode | None = None) -> Trajectory:
    """:func:`gate_linear` for a new goal while ``traj`` runs (``t`` seconds in): the same checks, from the
    state at ``t``, and the result (:func:`arrc_bt.motion.retarget`) starts at that instant.

    Raises:
        Refusal: naming the limit and the value; the current trajectory is unchanged.
    """
    mode = _mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    goal_T = np.asarray(goal_T, dtype=float)
    q_now = traj.joints_at(t)
    _check_target(q_now, goal_T, config, offset, envelope, floor_z_mm)
    try:
        new = motion.retarget(traj, t, goal_T, config, speed_mm_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(new, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    return new


def gate_joint(q_start: Any, q_goal: Any, config: Config, speed_deg_s: float | None = None,
               tcp_offset_mm: Vec3 | None = None, envelope: ToolEnvelope | None = None,
               floor_z_mm: float | None = None, mode: SafetyMode | None = None) -> Trajectory:
    """Check a joint move (arc-scan view, go home) and plan it.

    The single-move distance is the straight distance between the start and goal TCP positions; the whole
    joint path is checked against the fence by sampling.

    Raises:
        Refusal: naming the limit and the value.
    """
    mode = _mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    try:
        q0 = motion._check_q(q_start, "start joints")
        q1 = motion._check_q(q_goal, "goal joints")
    except MotionError as err:
        raise _refusal_from(err) from None
    T1 = kin.fk(q1, offset)
    check_pose(T1, config, envelope, floor_z_mm)
    check_single_move(kin.fk(q0, offset)[:3, 3], T1[:3, 3], config)
    try:
        traj = motion.plan_joint(q0, q1, config, speed_deg_s, offset, caps=mode.motion_caps(config))
    except MotionError as err:
        raise _refusal_from(err) from None
    check_trajectory(traj, config, offset, envelope, floor_z_mm, _fence_dt(mode, config))
    return traj


# ------------------------------------------------------------------------------------------ monitor


@dataclass(frozen=True)
class Violation:
    """A runtime-monitor finding: what, how much, against which limit, when.

    ``kind`` is one of ``workspace``, ``tcp_speed``, ``joint_speed``, ``gripper_force``, ``gripper_fault``,
    ``arm_fault``, ``single_move``, ``step_timeout``, ``plan_timeout``.
    """

    kind: str
    value: float
    limit: float
    time: float
    message: str

    @property
    def gripper_anomaly(self) -> bool:
        """True when the emergency response must open the gripper (overload or a gripper fault)."""
        return self.kind in GRIPPER_KINDS

    def __str__(self) -> str:
        return self.message

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (plain floats)."""
        return {k: float(v) if isinstance(v, (float, np.floating)) else v for k, v in asdict(self).items()}


GRIPPER_KINDS = frozenset({"gripper_force", "gripper_fault"})
RATE_KINDS = frozenset({"tcp_speed", "joint_speed", "gripper_force"})


@dataclass
class _Episode:
    violation: Violation
    peak: float
    ticks: int = 1
    last_time: float = 0.0


@dataclass
class SafetyMonitor:
    """The runtime monitor: call :meth:`update` once per control tick with the measured state.

    Speeds are finite differences between consecutive updates (so call it every tick, at the clock's time).
    ``limits.check_interval_s`` is an upper bound on the spacing of updates: a longer gap is logged and the
    longest one is in the report (it is not a violation: the arm may be at rest while a planner thinks).
    A violation is returned on every tick it holds; the report keeps one entry per episode (a run of
    consecutive ticks with the same kind) with its peak value.

    Args:
        config: the cell's configuration (caps, workspace, tolerance).
        tcp_offset_mm: TCP in the flange frame; default ``config.gripper.tcp_offset_mm``.
        mode: :class:`SafetyMode`; with caps off, rate caps are not reported (the fence still is).
    """

    config: Config
    tcp_offset_mm: Vec3 | None = None
    mode: SafetyMode = field(default_factory=SafetyMode)
    peak_tcp_speed_mm_s: float = 0.0
    peak_joint_speed_deg_s: float = 0.0
    min_workspace_margin_mm: float = math.inf
    ticks: int = 0
    max_update_gap_s: float = 0.0
    episodes: list[_Episode] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.tcp_offset_mm is None:
            self.tcp_offset_mm = tuple(self.config.gripper.tcp_offset_mm)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None
        self._active: dict[str, _Episode] = {}
        self._move_start: np.ndarray | None = None

    # -- inputs besides the per-tick state
    def begin_move(self, q: Any) -> None:
        """Mark the start of a motion: the TCP's distance from here is checked against the single-move cap."""
        self._move_start = kin.fk(np.asarray(q, dtype=float), self.tcp_offset_mm)[:3, 3]

    def end_move(self) -> None:
        self._move_start = None

    def check_timeout(self, now: float, started_at: float, timeout_s: float, kind: str = "step_timeout",
                      name: str = "") -> Violation | None:
        """A ``step_timeout`` / ``plan_timeout`` violation (recorded) once ``now - started_at > timeout_s``."""
        elapsed = now - started_at
        if elapsed <= timeout_s:
            return None
        what = f"{kind.replace('_', ' ')}{' of ' + name if name else ''}"
        v = Violation(kind, elapsed, timeout_s, now, f"{what}: {elapsed:.2f} s exceeds {timeout_s:.2f} s")
        self._record([v], now)
        return v

    # -- the per-tick check
    def update(self, now: float, q: Any, gripper_state: GripperState | None = None,
               arm_fault: str | None = None) -> Violation | None:
        """Judge one tick's measured state; returns the most important violation (or None).

        Args:
            now: clock time (s).
            q: measured joints (rad).
            gripper_state: the gripper's state, if a gripper is fitted.
            arm_fault: ``Arm.fault()``.
        """
        q = np.asarray(q, dtype=float)
        lim = self.config.robot.limits
        tol = 1.0 + lim.measurement_tolerance
        rate_on = not self.mode.caps_off
        T = kin.fk(q, self.tcp_offset_mm)
        p = T[:3, 3]
        found: list[Violation] = []
        if arm_fault:
            found.append(Violation("arm_fault", 1.0, 0.0, now, f"arm fault: {arm_fault}"))
        if gripper_state is not None and gripper_state.fault:
            found.append(Violation("gripper_fault", 1.0, 0.0, now, f"gripper fault: {gripper_state.fault}"))
        ws = lim.workspace_mm
        margin = float(ws.margin(p))
        self.min_workspace_margin_mm = min(self.min_workspace_margin_mm, margin)
        if margin < 0:
            axis, val, bound, side = _worst_axis(p, ws)
            found.append(Violation("workspace", val, bound, now,
                                   f"TCP {axis} {val:.1f} mm is {side} workspace {axis} "
                                   f"{'min' if side == 'below' else 'max'} {bound:.1f} mm"))
        if self._move_start is not None:
            d = float(np.linalg.norm(p - self._move_start))
            if d > lim.max_single_move_mm * tol:
                found.append(Violation("single_move", d, lim.max_single_move_mm, now, f"single move {d:.1f} mm "
                                       f"exceeds max_single_move_mm {lim.max_single_move_mm:.1f}"))
        if self._prev is not None and now > self._prev[0]:
            dt = now - self._prev[0]
            if dt > self.max_update_gap_s:
                self.max_update_gap_s = dt
                if dt > lim.check_interval_s:
                    log.warning("safety monitor not updated for %.3f s (check_interval_s %.3f)", dt,
                                lim.check_interval_s)
            v_tcp = float(np.linalg.norm(p - self._prev[2])) / dt
            qd = np.abs(q - self._prev[1]) / dt
            v_joint = math.degrees(float(np.max(qd)))
            self.peak_tcp_speed_mm_s = max(self.peak_tcp_speed_mm_s, v_tcp)
            self.peak_joint_speed_deg_s = max(self.peak_joint_speed_deg_s, v_joint)
            if rate_on and v_tcp > lim.max_tcp_speed_mm_s * tol:
                found.append(Violation("tcp_speed", v_tcp, lim.max_tcp_speed_mm_s, now,
                                       f"TCP speed {v_tcp:.1f} mm/s exceeds max_tcp_speed_mm_s "
                                       f"{lim.max_tcp_speed_mm_s:.1f} (+{lim.measurement_tolerance:.0%} tolerance)"))
            if rate_on and v_joint > lim.max_joint_speed_deg_s * tol:
                j = int(np.argmax(qd)) + 1
                found.append(Violation("joint_speed", v_joint, lim.max_joint_speed_deg_s, now,
                                       f"J{j} speed {v_joint:.1f} deg/s exceeds max_joint_speed_deg_s "
                                       f"{lim.max_joint_speed_deg_s:.1f} (+{lim.measurement_tolerance:.0%} tolerance)"))
        if rate_on and gripper_state is not None and gripper_state.load > lim.gripper_max_force * tol:
            found.append(Violation("gripper_force", gripper_state.load, lim.gripper_max_force, now,
                                   f"gripper load {gripper_state.load:.1f} exceeds gripper_max_force "
                                   f"{lim.gripper_max_force:.1f}"))
        self._prev = (now, q.copy(), p.copy())
        self.ticks += 1
        self._record(found, now)
        return found[0] if found else None

    def poll(self, now: float, arm: Any, gripper: Any = None) -> Violation | None:
        """:meth:`update` from the ports: reads joints and fault from ``arm`` and the state of ``gripper``."""
        return self.update(now, arm.joint_positions(), gripper.state() if gripper is not None else None,
                           arm.fault())

    def _record(self, found: list[Violation], now: float) -> None:
        kinds = {v.kind for v in found}
        for v in found:
            ep = self._active.get(v.kind)
            if ep is None:
                ep = _Episode(v, v.value, last_time=now)
                self._active[v.kind] = ep
                self.episodes.append(ep)
                log.warning("safety violation at t=%.3f s: %s", now, v.message)
            else:
                ep.ticks += 1
                ep.peak = max(ep.peak, v.value)
                ep.last_time = now
        for k in [k for k in self._active if k not in kinds and k not in ("step_timeout", "plan_timeout")]:
            del self._active[k]

    @property
    def violations(self) -> list[Violation]:
        return [e.violation for e in self.episodes]

    def report(self) -> dict[str, Any]:
        """The run's safety report (JSON-ready)."""
        lim = self.config.robot.limits
        return {
            "peak_tcp_speed_mm_s": round(float(self.peak_tcp_speed_mm_s), 3),
            "peak_joint_speed_deg_s": round(float(self.peak_joint_speed_deg_s), 3),
            "min_workspace_margin_mm": None if math.isinf(self.min_workspace_margin_mm)
            else round(float(self.min_workspace_margin_mm), 3),
            "caps": {"max_tcp_speed_mm_s": lim.max_tcp_speed_mm_s, "max_joint_speed_deg_s": lim.max_joint_speed_deg_s,
                     "gripper_max_force": lim.gripper_max_force, "measurement_tolerance": lim.measurement_tolerance},
            "caps_off": self.mode.caps_off,
            "ticks": self.ticks,
            "max_update_gap_s": round(float(self.max_update_gap_s), 4),
            "check_interval_s": lim.check_interval_s,
            "violations": [dict(e.violation.to_dict(), peak=float(e.peak), ticks=e.ticks, until=float(e.last_time))
                           for e in self.episodes],
        }


def _worst_axis(p: np.ndarray, ws: Any) -> tuple[str, float, float, str]:
    worst = ("x", 0.0, 0.0, "below", math.inf)
    for name, v, (lo, hi) in zip("xyz", p, (ws.x, ws.y, ws.z)):
        for m, bound, side in ((v - lo, lo, "below"), (hi - v, hi, "above")):
            if m < worst[4]:
                worst = (name, float(v), bound, side, m)
    return worst[:4]


# ------------------------------------------------------------------------------------------ retreat


def plan_retreat(q_now: Any, config: Config, tcp_offset_mm: Vec3 | None = None, speed_mm_s: float | None = None,
                 mode: SafetyMode | None = None) -> Trajectory:
    """The emergency retreat: a capped straight move up to ``poses.safe_height_mm``, orientation kept.

    It starts from rest at ``q_now`` (stop the arm first: ``MotionFollower.cancel`` + ``Arm.stop``). The
    target is not gated against the workspace box: the retreat must work when the violation was the TCP
    leaving the box, and rising is the safe direction. If the straight line up cannot be followed (IK or
    joint caps), the highest reachable point on the way up is used. Already above the safe height: a hold.

    Raises:
        MotionError: not even a short rise can be planned (then hold still).
    """
    mode = _mode(mode)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    q0 = motion._check_q(q_now, "retreat start joints")
    T0 = kin.fk(q0, offset)
    z0, z_safe = float(T0[2, 3]), config.robot.poses.safe_height_mm
    if speed_mm_s is None:
        speed_mm_s = min(config.robot.defaults.speed_mm_s, config.robot.limits.max_tcp_speed_mm_s)
    if z0 >= z_safe - 0.5:
        return HoldTrajectory(q0, offset)
    caps = mode.motion_caps(config)
    last: MotionError | None = None
    for frac in (1.0, 0.75, 0.5, 0.25, 0.1):
        T1 = T0.copy()
        T1[2, 3] = z0 + frac * (z_safe - z0)
        try:
            return motion.plan_linear(q0, T1, config, speed_mm_s, offset, caps=caps)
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


# ------------------------------------------------------------------------------------------ gripper


def check_gripper_command(width_mm: float, speed: float, force: float, config: Config,
                          mode: SafetyMode | None = None) -> None:
    """Refuse (never clamp) a gripper command outside the stroke or above the speed/force caps.

    Raises:
        Refusal: naming the limit, e.g. ``gripper force 120.0 exceeds gripper_max_force 100.0``.
    """
    max_speed, max_force = _mode(mode).gripper_caps(config)
    lo, hi = config.gripper.stroke_mm
    for name, v in (("width", width_mm), ("speed", speed), ("force", force)):
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise Refusal(f"gripper {name} {v!r} is not a finite number", limit=f"gripper_{name}")
    if not lo <= width_mm <= hi:
        raise Refusal(f"gripper width {width_mm:.1f} mm is outside the stroke [{lo:.1f}, {hi:.1f}] mm",
                      limit="stroke_mm", value=float(width_mm), limit_value=hi if width_mm > hi else lo)
    if speed <= 0 or speed > max_speed:
        raise Refusal(f"gripper speed {speed:.1f} exceeds gripper_max_speed {max_speed:.1f}" if speed > 0 else
                      f"gripper speed {speed:.1f} must be > 0", limit="gripper_max_speed", value=float(speed),
                      limit_value=max_speed)
    if force <= 0 or force > max_force:
        raise Refusal(f"gripper force {force:.1f} exceeds gripper_max_force {max_force:.1f}" if force > 0 else
                      f"gripper force {force:.1f} must be > 0", limit="gripper_max_force", value=float(force),
                      limit_value=max_force)


class GraspOutcome:
    PENDING = "pending"          # still closing / settling
    HOLDING = "holding"          # an object is held (load above grasp_min_load, jaws stopped on it)
    NOTHING = "nothing"          # closed without finding anything
    SLIPPED = "slipped"          # was holding, then lost load or the jaws closed further
    OVERLOAD = "overload"        # load above the force cap: emergency open
    STALL = "stall"              # commanded motion not progressing: emergency open
    FAULT = "fault"              # the gripper reports a fault: emergency open

    EMERGENCY = frozenset({OVERLOAD, STALL, FAULT})


class GraspMonitor:
    """Classify a grasp from the gripper's state over time (call :meth:`update` every tick).

    After :meth:`start` (a close command was sent), the jaws must stop moving and stay still for
    ``settle_s``; then a load at or above ``config.gripper.grasp_min_load`` with the jaws short of closed
    means HOLDING, otherwise NOTHING. While HOLDING, the load falling below half the threshold or the jaws
    closing by more than ``slip_mm`` means SLIPPED. A load above the force cap (with tolerance) is OVERLOAD,
    a gripper fault is FAULT, and jaws still "moving" with no width change for ``stall_s`` (or longer than
    ``timeout_s`` in all) is STALL; those three need :attr:`emergency_open`.

    ``settle_s``, ``stall_s``, ``timeout_s``, ``slip_mm`` and ``empty_mm`` are detection parameters, not
    safety limits; the thresholds that are limits (force cap, grasp load) come from the config.
    """

    def __init__(self, config: Config, settle_s: float = 0.3, stall_s: float = 1.0, timeout_s: float = 5.0,
                 slip_mm: float = 3.0, empty_mm: float = 2.0, mode: SafetyMode | None = None):
        self.config, self.mode = config, _mode(mode)
        self.settle_s, self.stall_s, self.timeout_s = settle_s, stall_s, timeout_s
        self.slip_mm, self.empty_mm = slip_mm, empty_mm
        self.outcome = GraspOutcome.PENDING
        self._t0 = 0.0
        self._still_since: float | None = None
        self._last_width: float | None = None
        self._last_change = 0.0
        self._grasp_width = 0.0
        self.started = False

    def start(self, now: float) -> None:
        self.outcome, self._t0, self._still_since = GraspOutcome.PENDING, now, None
        self._last_width, self._last_change, self.started = None, now, True

    @property
    def emergency_open(self) -> bool:
        return self.outcome in GraspOutcome.EMERGENCY

    def update(self, now: float, state: GripperState) -> str:
        if not self.started:
            raise RuntimeError("GraspMonitor.update() before start()")
        if self.outcome in GraspOutcome.EMERGENCY or self.outcome in (GraspOutcome.NOTHING, GraspOutcome.SLIPPED):
            return self.outcome
        lim = self.config.robot.limits
        if state.fault:
            self.outcome = GraspOutcome.FAULT
            return self.outcome
        max_force = self.mode.gripper_caps(self.config)[1]
        if state.load > max_force * (1.0 + lim.measurement_tolerance):
            self.outcome = GraspOutcome.OVERLOAD
            return self.outcome
        if self._last_width is None or abs(state.width_mm - self._last_width) > 0.2:
            self._last_width, self._last_change = state.width_mm, now
        closed = self.config.gripper.stroke_mm[0]
        min_load = self.config.gripper.grasp_min_load
        if self.outcome == GraspOutcome.HOLDING:
            if state.load < 0.5 * min_load or state.width_mm < self._grasp_width - self.slip_mm:
                self.outcome = GraspOutcome.SLIPPED
            return self.outcome
        if state.moving:
            self._still_since = None
            if now - self._last_change >= self.stall_s or now - self._t0 >= self.timeout_s:
                self.outcome = GraspOutcome.STALL
            return self.outcome
        if self._still_since is None:
            self._still_since = now
        if now - self._still_since >= self.settle_s:
            if state.load >= min_load and state.width_mm > closed + self.empty_mm:
                self.outcome, self._grasp_width = GraspOutcome.HOLDING, state.width_mm
            else:
                self.outcome = GraspOutcome.NOTHING
        elif now - self._t0 >= self.timeout_s:
            self.outcome = GraspOutcome.STALL
        return self.outcome
