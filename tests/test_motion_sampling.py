"""Whole-move sampling (the fence check's and the planner's) gives exactly the per-instant values.

The gates sample a straight move in one pass (``LinearTrajectory.joints_many``) and the planner reads a profile
twice on the same times (``Profile1D.sample`` keeps its last sampling): pure speed, so each must equal, bit for
bit, what the arm is sent tick by tick (``joints_at``) and what ruckig gives at each instant.
"""

from __future__ import annotations

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.motion import LinearTrajectory, plan_linear
from arrc_bt.motion.profile import ruckig_1d
from arrc_bt.motion.trajectory import sample_times

CONFIG = load_config()
OFFSET = CONFIG.gripper.tcp_offset_mm
Q_HOME = np.radians(CONFIG.robot.poses.home_joints_deg)


@pytest.mark.parametrize(("p0", "p1", "yaw"), [
    ((300.0, -150.0, 250.0), (300.0, 150.0, 250.0), 0.0),      # long, joint caps may bind
    ((420.0, 40.0, 180.0), (418.0, 38.0, 60.0), 35.0),         # a short descent, turned
    ((250.0, 100.0, 300.0), (380.0, -60.0, 120.0), -50.0),     # diagonal with a re-orientation
])
def test_joints_many_is_joints_at_at_every_instant(p0, p1, yaw):
    q0 = kin.ik(kin.down_pose(p0), Q_HOME, OFFSET).q
    traj = plan_linear(q0, kin.down_pose(p1, yaw), CONFIG)
    assert isinstance(traj, LinearTrajectory)
    # Inside, at both ends, and outside the move (clamped), on an irregular grid.
    ts = np.concatenate([[-0.5, 0.0], np.sort(np.random.default_rng(7).uniform(0, traj.duration, 301)),
                         np.linspace(0.0, traj.duration, 97), [traj.duration, traj.duration + 1.0]])
    many = traj.joints_many(ts)
    each = np.array([traj.joints_at(float(t)) for t in ts])
    assert many.shape == (len(ts), 6)
    assert np.array_equal(many, each)


def test_profile_sampling_is_ruckigs_own_and_reused_only_for_the_same_times():
    prof = ruckig_1d(0.0, 0.0, 0.0, 180.0, 120.0, 900.0, 9000.0)
    ts = sample_times(prof.duration)
    s, sd, sdd = prof.sample(ts)
    assert np.array_equal(np.column_stack([s, sd, sdd]), np.array([prof.at(float(t)) for t in ts]))
    again = prof.sample(sample_times(prof.duration))
    assert all(np.array_equal(x, y) for x, y in zip(again, (s, sd, sdd)))
    other = np.linspace(-1.0, prof.duration + 1.0, 50)
    s2, sd2, _ = prof.sample(other)
    assert np.array_equal(s2, [prof.at(float(t))[0] for t in other])
    assert s2[0] == 0.0 and s2[-1] == pytest.approx(180.0) and sd2[-1] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError):
        s[0] = 1.0                       # the kept sampling cannot be changed under the cache


def test_stacked_jacobians_and_tcp_velocities_equal_the_single_ones():
    from arrc_bt.motion.path import jacobian, linear_jacobians, tcp_velocities

    rng = np.random.default_rng(3)
    Q = rng.uniform(kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1], (400, 6))
    Qd = rng.normal(size=(400, 6))
    assert np.array_equal(linear_jacobians(Q, OFFSET), np.array([jacobian(q, OFFSET)[:3] for q in Q]))
    V = tcp_velocities(Q, Qd, OFFSET)
    assert np.array_equal(V, np.array([jacobian(q, OFFSET)[:3] @ qd for q, qd in zip(Q, Qd)]))
    assert np.array_equal(np.linalg.norm(V, axis=1), [np.linalg.norm(v) for v in V])
