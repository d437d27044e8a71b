"""Motion shaping: capped, jerk-limited trajectories the executor follows one control tick at a time.

Every motion the arm makes is a :class:`Trajectory` computed here, so the cell's caps
(``config.robot.limits``) hold **by construction**, not by hoping the controller clips them:

- **Cartesian moves** (:func:`plan_linear`) run the TCP on a straight line. ruckig shapes a single degree of
  freedom, the arc length ``s`` along the path, so the TCP speed, acceleration and jerk caps hold along the
  path (a 3-DOF per-axis profile would let a diagonal run sqrt(3) faster than the cap).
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

One concept per module: :mod:`~arrc_bt.motion.caps` (the caps, :class:`MotionError`, input checks),
:mod:`~arrc_bt.motion.trajectory` (what the executor follows), :mod:`~arrc_bt.motion.profile` (1-DOF
profiles and the closed-form bound that checks them), :mod:`~arrc_bt.motion.path` (the straight path and its
IK table), :mod:`~arrc_bt.motion.linear` and :mod:`~arrc_bt.motion.joint` (the two kinds of move),
:mod:`~arrc_bt.motion.follower` (following, re-targeting, braking).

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

from arrc_bt.motion.caps import MotionCaps, MotionError, check_joints
from arrc_bt.motion.follower import MotionFollower, brake, retarget
from arrc_bt.motion.joint import brake_joint, plan_joint
from arrc_bt.motion.linear import plan_linear
from arrc_bt.motion.path import LinePath, jacobian
from arrc_bt.motion.profile import time_optimal_duration
from arrc_bt.motion.trajectory import (
    CompositeTrajectory,
    HoldTrajectory,
    JointTrajectory,
    LinearTrajectory,
    MoveInfo,
    Trajectory,
)

__all__ = [
    "CompositeTrajectory", "HoldTrajectory", "JointTrajectory", "LinePath", "LinearTrajectory", "MotionCaps",
    "MotionError", "MotionFollower", "MoveInfo", "Trajectory",
    "brake", "brake_joint", "check_joints", "jacobian", "plan_joint", "plan_linear", "retarget",
    "time_optimal_duration",
]
