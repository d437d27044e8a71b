"""Motion shaping: caps hold along the path, lines stay straight, moves end at the goal in optimal time.

Every check measures the trajectory the arm would be sent: joint setpoints sampled in time, pushed
through forward kinematics, differentiated numerically. Nothing reads the planner's own bookkeeping
except to decide which bound applies.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.motion import (
    CompositeTrajectory,
    HoldTrajectory,
    LinearTrajectory,
    MotionCaps,
    MotionError,
    MotionFollower,
    plan_joint,
    plan_linear,
    retarget,
    time_optimal_duration,
)

CONFIG = load_config()
LIM = CONFIG.robot.limits
OFFSET = CONFIG.gripper.tcp_offset_mm
Q_HOME = np.radians(CONFIG.robot.poses.home_joints_deg)
CAPS = MotionCaps.from_config(CONFIG)
#: Joint caps far above anything a 150 mm/s TCP move needs: the path-length problem alone decides.
LOOSE_JOINTS = replace(CAPS, joint_speed_rad_s=50.0, joint_acc_rad_s2=1e4, joint_jerk_rad_s3=1e6)
DT = 0.004
#: Each example plans and samples a whole move: shrinking a failure would take minutes, so report it as found.
NO_SHRINK = (Phase.explicit, Phase.reuse, Phase.generate)
WS = LIM.workspace_mm


def sample(traj, dt=DT):
    ts = np.arange(0.0, traj.duration + dt / 2, dt)
    Q = np.array([traj.joints_at(float(t)) for t in ts])
    P = np.array([kin.fk(q, OFFSET)[:3, 3] for q in Q])
    return ts, Q, P


def speeds(P, dt=DT):
    return np.linalg.norm(np.diff(P, axis=0), axis=1) / dt


def accs(P, dt=DT):
    return np.linalg.norm(np.diff(P, 2, axis=0), axis=1) / dt**2


def line_deviation(P, a, b):
    d = (b - a) / max(np.linalg.norm(b - a), 1e-12)
    rel = P - a
    return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)


def start_q(xyz, yaw):
    res = kin.ik(kin.down_pose(xyz, yaw), Q_HOME, OFFSET)
    return res.q if res.ok else None


# ----------------------------------------------------------------------------------- the check figure


def test_field_notes_check_figure_closed_form():
    # docs/CELL.md §3: 300 mm, 150 mm/s, 1000 mm/s², 10 m/s³ -> 2.25 s = L/v + v/a + a/j.
    assert time_optimal_duration(300.0, 150.0, 1000.0, 10000.0) == pytest.approx(2.25, abs=1e-9)
    # Short move that never reaches v: symmetric, and growing with the distance.
    assert time_optimal_duration(10.0, 150.0, 1000.0, 10000.0) < time_optimal_duration(20.0, 150.0, 1000.0, 10000.0)


def test_check_figure_on_the_arm_when_joints_do_not_bind():
    start = kin.down_pose((300.0, -150.0, 250.0))
    q0 = kin.ik(start, Q_HOME, OFFSET).q
    goal = kin.down_pose((300.0, 150.0, 250.0))
    traj = plan_linear(q0, goal, CONFIG, caps=LOOSE_JOINTS)
    L = np.linalg.norm(goal[:3, 3] - kin.fk(q0, OFFSET)[:3, 3])
    assert pytest.approx(300.0, abs=0.1) == L
    # 2.25 s plus at most 0.5 %: the speed margin that keeps the interpolated joints' real TCP speed capped.
    assert 2.25 - 1e-3 <= traj.duration <= 2.25 * 1.005
    _, _, P = sample(traj)
    assert speeds(P).max() <= LIM.max_tcp_speed_mm_s * 1.001


def test_real_joint_caps_slow_the_same_move_and_say_so():
    q0 = kin.ik(kin.down_pose((300.0, -150.0, 250.0)), Q_HOME, OFFSET).q
    traj = plan_linear(q0, kin.down_pose((300.0, 150.0, 250.0)), CONFIG)
    if traj.info.binding.startswith("joint"):
        assert traj.duration > 2.25
    _, Q, _ = sample(traj)
    qd = np.degrees(np.abs(np.diff(Q, axis=0)) / DT)
    assert qd.max() <= LIM.max_joint_speed_deg_s * 1.002


# ------------------------------------------------------------------------------------ properties

workspace_point = st.tuples(
    st.floats(WS.x[0] + 100, WS.x[1] - 20), st.floats(WS.y[0] + 20, WS.y[1] - 20), st.floats(WS.z[0] + 20, WS.z[1] - 50)
)


def check_linear(traj, q0, goal, v_req, caps):
    _ts, Q, P = sample(traj)
    a, b = kin.fk(q0, OFFSET)[:3, 3], goal[:3, 3]
    v = speeds(P)
    assert v.max() <= min(v_req, caps.tcp_speed_mm_s) * 1.002 + 0.05, f"TCP speed {v.max():.2f}"
    assert accs(P).max() <= caps.tcp_acc_mm_s2 * 1.02 + 5.0, f"TCP acc {accs(P).max():.1f}"
    qd = np.abs(np.diff(Q, axis=0)) / DT
    assert qd.max() <= caps.joint_speed_rad_s * 1.002, f"joint speed {math.degrees(qd.max()):.2f} deg/s"
    assert line_deviation(P, a, b).max() < 0.5
    end = kin.fk(traj.joints_at(traj.duration), OFFSET)
    assert np.linalg.norm(end[:3, 3] - b) < 0.1
    assert kin.rotation_angle_deg(end[:3, :3], goal[:3, :3]) < 0.1


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=NO_SHRINK)
@given(workspace_point, workspace_point, st.floats(-60, 60), st.floats(-60, 60),
       st.one_of(st.none(), st.floats(CONFIG.robot.plan_bounds.min_speed_mm_s, LIM.max_tcp_speed_mm_s)))
def test_linear_moves_respect_caps_stay_straight_end_at_goal(p0, p1, yaw0, yaw1, speed):
    assume(np.linalg.norm(np.subtract(p1, p0)) > 1.0)
    assume(np.linalg.norm(np.subtract(p1, p0)) <= LIM.max_single_move_mm)
    q0 = start_q(p0, yaw0)
    assume(q0 is not None)
    goal = kin.down_pose(p1, yaw1)
    try:
        traj = plan_linear(q0, goal, CONFIG, speed_mm_s=speed)
    except MotionError as err:
        assume(err.limit in ("ik", "ik_continuity", "min_speed_mm_s", "singularity", "joint_limits"))
        return
    v_req = LIM.max_tcp_speed_mm_s if speed is None else speed
    check_linear(traj, q0, goal, v_req, CAPS)
    i = traj.info
    # Never faster than the path-length problem allows, and within 2 % of the optimum for the limits used.
    bound = time_optimal_duration(i.path_mm, v_req, LIM.max_tcp_acc_mm_s2, LIM.max_tcp_jerk_mm_s3)
    assert traj.duration >= bound * (1 - 1e-6)
    assert traj.duration <= time_optimal_duration(i.path_mm, i.speed_mm_s, i.acc_mm_s2, i.jerk_mm_s3) * 1.02
    if not i.binding.startswith("joint"):
        assert traj.duration <= bound * 1.02


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=NO_SHRINK)
@given(workspace_point, workspace_point, st.floats(-60, 60), st.floats(-60, 60))
def test_duration_is_the_path_length_optimum_when_joint_caps_do_not_bind(p0, p1, yaw0, yaw1):
    assume(1.0 < np.linalg.norm(np.subtract(p1, p0)) <= LIM.max_single_move_mm)
    q0 = start_q(p0, yaw0)
    assume(q0 is not None)
    goal = kin.down_pose(p1, yaw1)
    try:
        traj = plan_linear(q0, goal, CONFIG, caps=LOOSE_JOINTS)
    except MotionError as err:
        assume(err.limit in ("ik", "ik_continuity", "singularity", "joint_limits"))
        return
    check_linear(traj, q0, goal, LIM.max_tcp_speed_mm_s, LOOSE_JOINTS)
    bound = time_optimal_duration(traj.info.path_mm, LIM.max_tcp_speed_mm_s, LIM.max_tcp_acc_mm_s2,
                                  LIM.max_tcp_jerk_mm_s3)
    assert bound * (1 - 1e-6) <= traj.duration <= bound * 1.02


def test_diagonal_move_is_capped_along_the_path_not_per_axis():
    q0 = kin.ik(kin.down_pose((250.0, -150.0, 400.0)), Q_HOME, OFFSET).q
    goal = kin.down_pose((450.0, 50.0, 200.0))          # 346 mm, equal parts of x, y and z
    traj = plan_linear(q0, goal, CONFIG, caps=LOOSE_JOINTS)
    _, _, P = sample(traj)
    v = speeds(P)
    assert v.max() <= LIM.max_tcp_speed_mm_s * 1.002
    assert v.max() >= LIM.max_tcp_speed_mm_s * 0.98      # and it does use the cap


def test_pure_reorientation_takes_time_and_keeps_the_tcp_still():
    q0 = kin.ik(kin.down_pose((400.0, 0.0, 250.0)), Q_HOME, OFFSET).q
    goal = kin.down_pose((400.0, 0.0, 250.0), yaw_deg=90.0)
    traj = plan_linear(q0, goal, CONFIG)
    assert traj.duration > 1.0
    _, Q, P = sample(traj)
    assert np.linalg.norm(P - P[0], axis=1).max() < 0.5
    assert (np.abs(np.diff(Q, axis=0)) / DT).max() <= CAPS.joint_speed_rad_s * 1.002
    end = kin.fk(traj.joints_at(traj.duration), OFFSET)
    assert kin.rotation_angle_deg(end[:3, :3], goal[:3, :3]) < 0.1


def test_requested_speed_above_cap_is_refused_with_the_limit():
    with pytest.raises(MotionError, match=r"requested speed 200.0 mm/s exceeds max_tcp_speed_mm_s 150.0") as e:
        plan_linear(Q_HOME, kin.down_pose((400.0, 0.0, 300.0)), CONFIG, speed_mm_s=200.0)
    assert e.value.limit == "max_tcp_speed_mm_s"
    with pytest.raises(MotionError, match="max_joint_speed_deg_s"):
        plan_joint(Q_HOME, np.zeros(6), CONFIG, speed_deg_s=45.0)


def test_unreachable_goal_is_refused_before_starting():
    with pytest.raises(MotionError) as e:
        plan_linear(Q_HOME, kin.pose((300.0, 0.0, 450.0), (0.0, 0.0, 0.0)), CONFIG)   # tool pointing up
    assert e.value.limit in ("ik", "ik_continuity", "singularity", "straightness")


def test_start_outside_joint_limits_is_refused():
    q = Q_HOME.copy()
    q[4] = math.radians(130.0)
    with pytest.raises(MotionError, match=r"J5 = 130\.00 deg is outside the joint limits"):
        plan_linear(q, kin.down_pose((400.0, 0.0, 300.0)), CONFIG)


def test_zero_length_move_is_a_hold():
    traj = plan_linear(Q_HOME, kin.fk(Q_HOME, OFFSET), CONFIG)
    assert isinstance(traj, HoldTrajectory) and traj.duration == 0.0


# ------------------------------------------------------------------------------------------ joints


@pytest.mark.parametrize("view", ["LEFT", "CENTER", "RIGHT"])
def test_joint_moves_finish_together_within_joint_and_tcp_caps(view):
    q1 = np.radians(dict(CONFIG.robot.scan.arc.views())[view])
    traj = plan_joint(Q_HOME, q1, CONFIG, speed_deg_s=CONFIG.robot.scan.arc.joint_speed_deg_s)
    _ts, Q, P = sample(traj, dt=0.004)
    dq = q1 - Q_HOME
    moving = np.abs(dq) > 1e-6
    frac = (Q[:, moving] - Q_HOME[moving]) / dq[moving]
    # Phase synchronisation: every joint is the same fraction of the way at every instant.
    assert np.ptp(frac, axis=1).max() < 1e-6
    assert np.allclose(Q[-1], q1, atol=1e-9)
    qd = np.degrees(np.abs(np.diff(Q, axis=0)) / 0.004)
    assert qd.max() <= CONFIG.robot.scan.arc.joint_speed_deg_s * 1.002
    assert speeds(P, 0.004).max() <= LIM.max_tcp_speed_mm_s * 1.002


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=NO_SHRINK)
@given(st.lists(st.floats(-0.7, 0.7), min_size=6, max_size=6), st.lists(st.floats(-0.7, 0.7), min_size=6, max_size=6))
def test_random_joint_moves_respect_joint_and_tcp_caps(d0, d1):
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    q0, q1 = np.clip(Q_HOME + d0, lo, hi), np.clip(Q_HOME + d1, lo, hi)
    assume(np.max(np.abs(q1 - q0)) > 1e-3)
    traj = plan_joint(q0, q1, CONFIG)
    _, Q, P = sample(traj)
    assert np.array_equal(traj.joints_at(traj.duration), q1)
    assert (np.abs(np.diff(Q, axis=0)) / DT).max() <= CAPS.joint_speed_rad_s * 1.002
    assert (np.abs(np.diff(Q, 2, axis=0)) / DT**2).max() <= CAPS.joint_acc_rad_s2 * 1.02
    assert speeds(P).max() <= LIM.max_tcp_speed_mm_s * 1.002


def test_long_joint_move_is_slowed_by_the_tcp_cap():
    q1 = Q_HOME.copy()
    q1[0] = math.radians(60.0)         # J1 swing: the TCP at ~300 mm radius would run at ~157 mm/s at 30 deg/s
    q1[1] += math.radians(15.0)
    traj = plan_joint(Q_HOME, q1, CONFIG)
    _, _, P = sample(traj, dt=0.004)
    assert speeds(P, 0.004).max() <= LIM.max_tcp_speed_mm_s * 1.002


# ----------------------------------------------------------------------------------- re-targeting


def test_retarget_along_the_same_line_continues_without_stopping():
    q0 = kin.ik(kin.down_pose((300.0, -150.0, 250.0)), Q_HOME, OFFSET).q
    traj = plan_linear(q0, kin.down_pose((300.0, 50.0, 250.0)), CONFIG)
    t_switch = 0.8
    _s, sd, _ = traj.path_state(t_switch)
    assert sd > 50.0
    goal = kin.down_pose((300.0, 150.0, 250.0))
    new = retarget(traj, t_switch, goal, CONFIG)
    assert isinstance(new, LinearTrajectory)           # no brake segment
    assert np.allclose(new.joints_at(0.0), traj.joints_at(t_switch), atol=1e-9)
    assert new.path_state(0.0)[1] == pytest.approx(sd, rel=1e-9)
    whole = np.vstack([sample_until(traj, t_switch), sample(new)[2]])
    assert speeds(whole).max() <= LIM.max_tcp_speed_mm_s * 1.002
    assert line_deviation(whole, whole[0], goal[:3, 3]).max() < 0.5
    assert np.linalg.norm(kin.fk(new.joints_at(new.duration), OFFSET)[:3, 3] - goal[:3, 3]) < 0.1


def times_until(t_end):
    """Times before ``t_end`` spaced DT and ending one DT before it, so sampling continues evenly after it."""
    return t_end - DT * np.arange(int(t_end / DT), 0, -1)


def sample_until(traj, t_end):
    return np.array([kin.fk(traj.joints_at(float(t)), OFFSET)[:3, 3] for t in times_until(t_end)])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=NO_SHRINK)
@given(st.floats(0.05, 0.95), workspace_point)
def test_retarget_mid_motion_keeps_caps_and_continuity(frac, p2):
    q0 = kin.ik(kin.down_pose((300.0, -150.0, 250.0)), Q_HOME, OFFSET).q
    traj = plan_linear(q0, kin.down_pose((500.0, 100.0, 300.0)), CONFIG)
    t_switch = frac * traj.duration
    q_switch = traj.joints_at(t_switch)
    p_switch = kin.fk(q_switch, OFFSET)[:3, 3]
    assume(np.linalg.norm(np.subtract(p2, p_switch)) > 5.0)
    goal = kin.down_pose(p2)
    try:
        new = retarget(traj, t_switch, goal, CONFIG)
    except MotionError as err:
        assume(err.limit in ("ik", "ik_continuity", "min_speed_mm_s", "singularity", "joint_limits"))
        return
    assert np.allclose(new.joints_at(0.0), q_switch, atol=1e-9)
    whole = np.vstack([sample_until(traj, t_switch), sample(new)[2]])
    Q = np.array([traj.joints_at(float(t)) for t in times_until(t_switch)]
                 + [new.joints_at(float(t)) for t in np.arange(0.0, new.duration + DT / 2, DT)])
    assert speeds(whole).max() <= LIM.max_tcp_speed_mm_s * 1.002
    assert accs(whole).max() <= LIM.max_tcp_acc_mm_s2 * 1.05 + 5.0
    assert (np.abs(np.diff(Q, axis=0)) / DT).max() <= CAPS.joint_speed_rad_s * 1.003
    assert np.linalg.norm(kin.fk(new.joints_at(new.duration), OFFSET)[:3, 3] - goal[:3, 3]) < 0.1
    if isinstance(new, CompositeTrajectory):
        # The stop happens on the old line, the rest on the new straight line.
        brake, go = new.segments[0], new.segments[-1]
        _, _, Pb = sample(brake)
        assert line_deviation(Pb, kin.fk(q0, OFFSET)[:3, 3], np.array([500.0, 100.0, 300.0])).max() < 0.5
        _, _, Pg = sample(go)
        assert line_deviation(Pg, Pg[0], goal[:3, 3]).max() < 0.5


# ------------------------------------------------------------------------------------------ follower


def test_follower_runs_to_done_and_cancel_holds_within_one_tick():
    traj = plan_linear(Q_HOME, kin.down_pose((450.0, 100.0, 200.0)), CONFIG)
    f = MotionFollower()
    f.start(traj, t0=10.0)
    dt = CONFIG.robot.control.period_s
    t = 10.0
    for _ in range(30):
        f.setpoint(t)
        t += dt
    held = f.setpoint(t)
    f.cancel(t + dt)
    assert f.done(t + dt)
    for k in range(1, 5):
        assert np.array_equal(f.setpoint(t + k * dt), held)
    # A fresh follower runs to the goal.
    f.start(traj, t0=0.0)
    t = 0.0
    while not f.done(t):
        q = f.setpoint(t)
        t += dt
    q = f.setpoint(t)
    assert np.linalg.norm(kin.fk(q, OFFSET)[:3, 3] - [450.0, 100.0, 200.0]) < 0.1


def test_cancel_with_brake_stops_on_the_path_within_the_caps():
    traj = plan_linear(Q_HOME, kin.down_pose((550.0, 0.0, 350.0)), CONFIG)
    f = MotionFollower()
    f.start(traj, 0.0)
    t_cancel = traj.duration / 2
    f.setpoint(t_cancel)
    end_q = f.cancel(t_cancel, brake=True, config=CONFIG)
    stop = f.traj
    assert stop.duration < LIM.max_tcp_speed_mm_s / LIM.max_tcp_acc_mm_s2 * 3
    _, _, P = sample(stop)
    assert speeds(P).max() <= LIM.max_tcp_speed_mm_s * 1.002
    assert line_deviation(P, kin.fk(Q_HOME, OFFSET)[:3, 3], np.array([550.0, 0.0, 350.0])).max() < 0.5
    assert np.allclose(f.setpoint(t_cancel + stop.duration + 1.0), end_q)
    assert speeds(P[-3:]).max() < 0.5


# ------------------------------------------------------------------------------------ singularities


def test_path_through_the_wrist_singularity_is_slowed_to_the_joint_cap():
    # The UF850's wrist singularity (J5 = 0, tool down) sits at TCP (150, 0, 66) mm: inside the box.
    q0 = start_q((300.0, -100.0, 100.0), 0.0)
    goal = kin.down_pose((155.0, 100.0, 60.0))
    traj = plan_linear(q0, goal, CONFIG)
    assert traj.info.binding.startswith("joint")
    assert traj.info.speed_mm_s < 0.5 * LIM.max_tcp_speed_mm_s
    _, Q, P = sample(traj, dt=0.004)
    assert np.degrees(np.abs(Q[:, 4])).min() < 1.0                     # it really passes J5 ~ 0
    assert (np.abs(np.diff(Q, axis=0)) / 0.004).max() <= CAPS.joint_speed_rad_s * 1.002
    assert line_deviation(P, kin.fk(q0, OFFSET)[:3, 3], goal[:3, 3]).max() < 0.5


def test_path_along_the_singular_line_is_refused_before_it_starts():
    q0 = start_q((155.0, -250.0, 60.0), 0.0)
    with pytest.raises(MotionError, match=r"singularity|min_speed_mm_s") as e:
        plan_linear(q0, kin.down_pose((155.0, 250.0, 60.0)), CONFIG)
    assert e.value.limit in ("singularity", "min_speed_mm_s")


def test_the_slowest_speed_a_plan_may_ask_for_is_honoured():
    v_min = CONFIG.robot.plan_bounds.min_speed_mm_s
    traj = plan_linear(Q_HOME, kin.down_pose((320.0, 0.0, 340.0)), CONFIG, speed_mm_s=v_min)
    _, _, P = sample(traj, dt=0.01)
    assert speeds(P, 0.01).max() <= v_min * 1.002
    assert traj.info.binding == "requested"


#: Every public name of the single module this package replaced: imports elsewhere keep working.
FORMER_MOTION_NAMES = (
    "CompositeTrajectory", "HoldTrajectory", "JointTrajectory", "LinePath", "LinearTrajectory", "MotionCaps",
    "MotionError", "MotionFollower", "MoveInfo", "Trajectory", "brake", "brake_joint", "plan_joint", "plan_linear",
    "retarget", "time_optimal_duration",
)


def test_the_motion_package_keeps_every_name_of_the_former_module():
    import arrc_bt.motion as pkg

    assert [n for n in FORMER_MOTION_NAMES if not hasattr(pkg, n) or n not in pkg.__all__] == []
