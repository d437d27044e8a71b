"""The runtime monitor: the measured state judged every control tick, and the run's safety report.

:class:`SafetyMonitor` checks the TCP inside the workspace box (by the boundary rule of
:mod:`arrc_bt.safety.bounds`: the measured TCP may sit ``limits.boundary_tolerance_mm`` past a face), TCP
and joint speeds within the caps (plus ``limits.measurement_tolerance``), gripper load within the force cap,
gripper and arm faults, and the step/plan timeouts the tree asks about. A finding is a :class:`Violation`;
the monitor also keeps the run's safety report (peaks, margins, violations, one entry per episode).

Speeds are distance over a window of readings (``limits.speed_window_s``), not one step between two: a servo
loop that holds for a late tick and then catches up moves the same distance over the window, while one step
alone reads the catch-up as up to ~30 % over the commanded speed.
"""

from __future__ import annotations

import logging
import math
import operator
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.ports import GripperState
from arrc_bt.safety import bounds
from arrc_bt.safety.modes import SafetyMode

log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]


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


class TcpPosition:
    """The TCP's position (mm) from joint angles: :func:`kinematics.fk`'s chain, position only, in plain floats.

    The monitor needs the position every tick; ``kin.fk`` builds eighteen 4x4 numpy products for the whole pose,
    which cost more than the tree's tick. This composes the same joint origins (from ``kin.UF850_JOINTS``) as
    3x3 rotations and translations of Python floats. ``tests/test_safety.py`` holds it equal to ``kin.fk``.
    """

    def __init__(self, tcp_offset_mm: Vec3):
        self.offset = tuple(float(v) for v in tcp_offset_mm)
        origins = ((tuple(tuple(float(v) for v in row) for row in kin.rpy_to_matrix(j.origin_rpy)),
                    tuple(float(v) * 1000.0 for v in j.origin_xyz_m)) for j in kin.UF850_JOINTS)
        # each joint origin's rotation rows a, b, c and translation t, flat (a0, b0, c0, a1, b1, c1, a2, b2, c2,
        # tx, ty, tz): no indexing in the loop
        self._flat = tuple((a[0], b[0], c[0], a[1], b[1], c[1], a[2], b[2], c[2], *t) for (a, b, c), t in origins)

    def __call__(self, q: Any) -> Vec3:
        q = [float(v) for v in q]
        if len(q) != 6 or not math.isfinite(sum(q)):
            kin.fk(q, self.offset)                  # raises the kinematics' own error for a bad reading
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        x = y = z = 0.0
        for qi, (a0, b0, c0, a1, b1, c1, a2, b2, c2, tx, ty, tz) in zip(q, self._flat):
            x, y, z = (r00 * tx + r01 * ty + r02 * tz + x, r10 * tx + r11 * ty + r12 * tz + y,
                       r20 * tx + r21 * ty + r22 * tz + z)
            # R = R @ O: rows of R times the origin's columns (a, b, c are the origin's rows)
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
                r00 * a0 + r01 * b0 + r02 * c0, r00 * a1 + r01 * b1 + r02 * c1,
                r00 * a2 + r01 * b2 + r02 * c2, r10 * a0 + r11 * b0 + r12 * c0,
                r10 * a1 + r11 * b1 + r12 * c1, r10 * a2 + r11 * b2 + r12 * c2,
                r20 * a0 + r21 * b0 + r22 * c0, r20 * a1 + r21 * b1 + r22 * c1,
                r20 * a2 + r21 * b2 + r22 * c2)
            # R = R @ Rz(q): only the first two columns change
            cq, sq = math.cos(qi), math.sin(qi)
            r00, r01 = r00 * cq + r01 * sq, r01 * cq - r00 * sq
            r10, r11 = r10 * cq + r11 * sq, r11 * cq - r10 * sq
            r20, r21 = r20 * cq + r21 * sq, r21 * cq - r20 * sq
        ox, oy, oz = self.offset
        return (r00 * ox + r01 * oy + r02 * oz + x, r10 * ox + r11 * oy + r12 * oz + y,
                r20 * ox + r21 * oy + r22 * oz + z)


class SpeedWindow:
    """TCP and joint speeds as distance over the last ``window_s`` of readings.

    The window starts at the newest reading at least ``window_s`` old (or the oldest one while it fills), so
    it spans at least ``window_s`` once filled: a sustained speed is measured as itself, a late reading's
    catch-up is averaged with the hold before it. Distances are summed step by step (path length, not the
    chord), so a curved path is not measured slower than it ran. ``window_s`` 0 is the single step.
    """

    def __init__(self, window_s: float):
        self.window_s = window_s
        self.steps: deque[tuple[float, float, list[float]]] = deque()   # (start time, TCP mm, joint travel rad)
        self.tcp_mm = 0.0
        self.joints_rad = [0.0] * 6

    def add(self, start: float, now: float, p0: Vec3, p1: Vec3, q0: tuple[float, ...],
            q1: tuple[float, ...]) -> tuple[float, list[float]]:
        """Add the step from the reading at ``start`` to the one at ``now``; the window's TCP speed (mm/s) and
        each joint's speed (rad/s)."""
        d, dq = math.dist(p0, p1), list(map(abs, map(operator.sub, q1, q0)))
        steps = self.steps
        steps.append((start, d, dq))
        self.tcp_mm += d
        self.joints_rad = list(map(operator.add, self.joints_rad, dq))
        while len(steps) > 1 and steps[1][0] <= now - self.window_s:
            _, old_mm, old_rad = steps.popleft()
            self.tcp_mm -= old_mm
            self.joints_rad = list(map(operator.sub, self.joints_rad, old_rad))
        if len(steps) == 1:       # a fresh sum: no rounding carried over from steps long gone
            self.tcp_mm, self.joints_rad = d, dq
        span = now - steps[0][0]
        return max(self.tcp_mm, 0.0) / span, [max(v, 0.0) / span for v in self.joints_rad]


@dataclass
class _Episode:
    violation: Violation
    peak: float
    ticks: int = 1
    last_time: float = 0.0


@dataclass
class SafetyMonitor:
    """The runtime monitor: call :meth:`update` once per control tick with the measured state.

    Speeds are distances over the last ``limits.speed_window_s`` of updates (so call it every tick, at the
    clock's time): a sustained over-speed is flagged within the window plus one period of its onset, sooner the
    larger it is; a late reading's catch-up, which the window averages with the hold before it, is not.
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
        self._tcp = TcpPosition(self.tcp_offset_mm)
        ws = self.config.robot.limits.workspace_mm
        self._box = (tuple(ws.x), tuple(ws.y), tuple(ws.z))
        self._allowed_mm = bounds.allowance(self.config, realised=True)
        self._speeds = SpeedWindow(self.config.robot.limits.speed_window_s)
        self._prev: tuple[float, tuple[float, ...], Vec3] | None = None
        self._active: dict[str, _Episode] = {}
        self._move_start: Vec3 | None = None

    # -- inputs besides the per-tick state
    def begin_move(self, q: Any) -> None:
        """Mark the start of a motion: the TCP's distance from here is checked against the single-move cap."""
        self._move_start = self._tcp(q)

    def end_move(self) -> None:
        self._move_start = None

    def tcp(self, q: Any) -> Vec3:
        """The TCP position (mm) at joints ``q``: the last update's own when ``q`` is that reading.

        The run's trace samples the same reading the monitor judged that tick (no physics step between them),
        so it takes the position from here instead of composing the joint chain again.
        """
        q = tuple(map(float, q))
        prev = self._prev
        return prev[2] if prev is not None and q == prev[1] else self._tcp(q)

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
        q = tuple(map(float, q))
        prev = self._prev
        p = prev[2] if prev is not None and q == prev[1] else self._tcp(q)     # at rest, the same reading
        found = self._faults(now, gripper_state, arm_fault) + self._fence(now, p) + self._rates(now, q, p)
        found += self._gripper_load(now, gripper_state)
        if self._prev is None or now > self._prev[0]:     # a repeated time adds no step: the next one spans it
            self._prev = (now, q, p)
        self.ticks += 1
        self._record(found, now)
        return found[0] if found else None

    @property
    def _tolerance(self) -> float:
        return 1.0 + self.config.robot.limits.measurement_tolerance

    def _faults(self, now: float, gripper_state: GripperState | None, arm_fault: str | None) -> list[Violation]:
        found = []
        if arm_fault:
            found.append(Violation("arm_fault", 1.0, 0.0, now, f"arm fault: {arm_fault}"))
        if gripper_state is not None and gripper_state.fault:
            found.append(Violation("gripper_fault", 1.0, 0.0, now, f"gripper fault: {gripper_state.fault}"))
        return found

    def _fence(self, now: float, p: Vec3) -> list[Violation]:
        """The geometric checks (workspace box, single move): on whatever the safety mode."""
        lim = self.config.robot.limits
        found = []
        (x0, x1), (y0, y1), (z0, z1) = self._box
        x, y, z = p
        margin = min(x - x0, x1 - x, y - y0, y1 - y, z - z0, z1 - z)
        self.min_workspace_margin_mm = min(self.min_workspace_margin_mm, margin)
        if not margin >= -self._allowed_mm:       # only then can the one boundary rule find a breach (or NaN)
            breach = bounds.workspace_breach(p, self.config, realised=True)
            if breach is not None:
                found.append(Violation("workspace", breach.value, breach.bound, now, breach.text("TCP")))
        if self._move_start is not None:
            d = math.dist(p, self._move_start)
            if d > lim.max_single_move_mm * self._tolerance:
                found.append(Violation("single_move", d, lim.max_single_move_mm, now, f"single move {d:.1f} mm "
                                       f"exceeds max_single_move_mm {lim.max_single_move_mm:.1f}"))
        return found

    def _rates(self, now: float, q: tuple[float, ...], p: Vec3) -> list[Violation]:
        """TCP and joint speeds over the window (:class:`SpeedWindow`); peaks and the longest gap."""
        if self._prev is None or now <= self._prev[0]:
            return []
        lim = self.config.robot.limits
        dt = now - self._prev[0]
        if dt > self.max_update_gap_s:
            self.max_update_gap_s = dt
            if dt > lim.check_interval_s:
                log.warning("safety monitor not updated for %.3f s (check_interval_s %.3f)", dt, lim.check_interval_s)
        v_tcp, qd = self._speeds.add(self._prev[0], now, self._prev[2], p, self._prev[1], q)
        v_joint = math.degrees(max(qd))
        self.peak_tcp_speed_mm_s = max(self.peak_tcp_speed_mm_s, v_tcp)
        self.peak_joint_speed_deg_s = max(self.peak_joint_speed_deg_s, v_joint)
        if self.mode.caps_off:
            return []
        found = []
        if v_tcp > lim.max_tcp_speed_mm_s * self._tolerance:
            tol = f"(+{lim.measurement_tolerance:.0%} tolerance)"
            found.append(Violation("tcp_speed", v_tcp, lim.max_tcp_speed_mm_s, now, f"TCP speed {v_tcp:.1f} mm/s "
                                   f"exceeds max_tcp_speed_mm_s {lim.max_tcp_speed_mm_s:.1f} {tol}"))
        if v_joint > lim.max_joint_speed_deg_s * self._tolerance:
            tol = f"(+{lim.measurement_tolerance:.0%} tolerance)"
            j = qd.index(max(qd)) + 1
            found.append(Violation("joint_speed", v_joint, lim.max_joint_speed_deg_s, now, f"J{j} speed "
                                   f"{v_joint:.1f} deg/s exceeds max_joint_speed_deg_s "
                                   f"{lim.max_joint_speed_deg_s:.1f} {tol}"))
        return found

    def _gripper_load(self, now: float, gripper_state: GripperState | None) -> list[Violation]:
        lim = self.config.robot.limits
        if self.mode.caps_off or gripper_state is None or gripper_state.load <= lim.gripper_max_force * self._tolerance:
            return []
        return [Violation("gripper_force", gripper_state.load, lim.gripper_max_force, now,
                          f"gripper load {gripper_state.load:.1f} exceeds gripper_max_force "
                          f"{lim.gripper_max_force:.1f}")]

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
                     "gripper_max_force": lim.gripper_max_force, "measurement_tolerance": lim.measurement_tolerance,
                     "speed_window_s": lim.speed_window_s},
            "caps_off": self.mode.caps_off,
            "ticks": self.ticks,
            "max_update_gap_s": round(float(self.max_update_gap_s), 4),
            "check_interval_s": lim.check_interval_s,
            "violations": [dict(e.violation.to_dict(), peak=float(e.peak), ticks=e.ticks, until=float(e.last_time))
                           for e in self.episodes],
        }
