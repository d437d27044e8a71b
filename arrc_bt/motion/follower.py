"""Following a trajectory tick by tick (:class:`MotionFollower`), and changing course mid-motion.

:func:`retarget` switches to a new straight-line goal from the current state; :func:`brake` stops any
trajectory with a short, capped profile along its own path.
"""

from __future__ import annotations

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.motion.caps import MotionCaps, MotionError, check_speed_request, resolve_caps
from arrc_bt.motion.joint import brake_joint
from arrc_bt.motion.linear import brake_line, plan_linear, shape_line
from arrc_bt.motion.path import LinePath
from arrc_bt.motion.trajectory import (
    CompositeTrajectory,
    HoldTrajectory,
    JointTrajectory,
    LinearTrajectory,
    Shifted,
    Trajectory,
)

Vec3 = tuple[float, float, float]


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
    caps = resolve_caps(config, caps)
    offset = tuple(config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm)
    if isinstance(traj, CompositeTrajectory):
        seg, tl = traj._find(t)
        if seg is traj.last:
            return retarget(seg, tl, goal_T, config, speed_mm_s, offset, caps)
        # Still stopping from an earlier re-target: finish the stop, then go to the newest goal from there.
        i = traj.segments.index(seg)
        head = [Shifted(seg, tl), *traj.segments[i + 1:-1]]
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
    v_req = check_speed_request(speed_mm_s, caps.tcp_speed_mm_s, "max_tcp_speed_mm_s", "mm/s")
    q_now = traj.path.q(s)
    T_now = traj.path.pose(s)
    r_rot = traj.path.r_rot_mm
    L = float(np.linalg.norm(goal_T[:3, 3] - T_now[:3, 3]))
    theta = float(np.linalg.norm(kin.rotation_log(goal_T[:3, :3] @ T_now[:3, :3].T)))
    if max(L, theta * r_rot) > 1e-3:
        new_path = LinePath(T_now, goal_T, q_now, offset, r_rot)
        if np.linalg.norm(new_path.twist - traj.path.twist) < 1e-3 * np.linalg.norm(traj.path.twist):
            try:
                return shape_line(new_path, (0.0, sd, sdd), v_req, caps, requested=speed_mm_s is not None)
            except MotionError:
                pass   # the continued profile would break a joint cap: stop first
    stop = brake_line(traj, t)
    q_stop = stop.joints_at(stop.duration)
    return CompositeTrajectory([stop, plan_linear(q_stop, goal_T, config, speed_mm_s, offset, caps)])


def brake(traj: Trajectory, t: float, config: Config, caps: MotionCaps | None = None) -> Trajectory:
    """A short, capped stop of any trajectory from its state at ``t`` (holds if it is not moving)."""
    if isinstance(traj, LinearTrajectory):
        return brake_line(traj, t)
    if isinstance(traj, JointTrajectory):
        return brake_joint(traj, t, config, caps)
    if isinstance(traj, CompositeTrajectory):
        seg, tl = traj._find(t)
        return brake(seg.seg if isinstance(seg, Shifted) else seg,
                     tl + (seg.t0 if isinstance(seg, Shifted) else 0.0), config, caps)
    return HoldTrajectory(traj.joints_at(t))


_brake_any = brake      # MotionFollower.cancel's ``brake`` flag shadows the name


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
