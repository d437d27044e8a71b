"""UF850 kinematics: FK against the published geometry and the DH table, Jacobian, IK over the workspace."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config

CFG = load_config()
TCP = CFG.gripper.tcp_offset_mm
HOME = np.radians(CFG.robot.poses.home_joints_deg)
WS = CFG.robot.limits.workspace_mm

angles = st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=6, max_size=6).map(np.array)
box_xyz = st.tuples(st.floats(*WS.x), st.floats(*WS.y), st.floats(*WS.z))


def _rot_err_deg(Ta, Tb):
    return kin.rotation_angle_deg(Ta[:3, :3], Tb[:3, :3])


def test_zero_joints_put_the_flange_at_150_0_238_pointing_down():
    T = kin.fk(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [150.0, 0.0, 238.0], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-9)
    _, rpy = kin.xyz_rpy(T)
    assert abs(abs(rpy[0]) - 180.0) < 1e-6 and abs(rpy[1]) < 1e-6


def test_home_joints_give_the_documented_home_tcp():
    # robot.yaml says home is TCP (300, 0, 350) mm pointing down (joint angles rounded to 0.01 deg).
    T = kin.fk(HOME, TCP)
    np.testing.assert_allclose(T[:3, 3], [300.0, 0.0, 350.0], atol=0.1)
    assert _rot_err_deg(T, kin.down_pose((0, 0, 0))) < 0.05


def test_tcp_offset_is_along_the_flange_axes():
    q = np.array([0.3, -0.2, -1.0, 0.4, 0.5, -0.6])
    F = kin.fk(q)
    T = kin.fk(q, (10.0, -5.0, 172.0))
    np.testing.assert_allclose(T[:3, 3], F[:3, 3] + F[:3, :3] @ [10.0, -5.0, 172.0], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_urdf_table_fk_equals_modified_dh_fk(q):
    np.testing.assert_allclose(kin.fk(q, TCP), kin.fk_mdh(q, TCP), atol=1e-3)


@settings(max_examples=100, deadline=None)
@given(angles)
def test_jacobian_matches_finite_differences(q):
    J = kin.jacobian(q, TCP)
    h = 1e-6
    T0 = kin.fk(q, TCP)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        T1 = kin.fk(q + dq, TCP)
        np.testing.assert_allclose((T1[:3, 3] - T0[:3, 3]) / h, J[:3, i], atol=1e-3)
        w = kin.rotation_log(T1[:3, :3] @ T0[:3, :3].T) / h
        np.testing.assert_allclose(w, J[3:, i], atol=1e-5)


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.floats(-math.pi, math.pi), st.floats(-math.pi / 2, math.pi / 2), st.floats(-math.pi, math.pi)))
def test_rpy_round_trip(rpy):
    R = kin.rpy_to_matrix(rpy)
    np.testing.assert_allclose(kin.rpy_to_matrix(kin.matrix_to_rpy(R)), R, atol=1e-9)
    T = kin.pose((1, 2, 3), np.degrees(rpy))
    xyz, rpy_deg = kin.xyz_rpy(T)
    np.testing.assert_allclose(kin.pose(xyz, rpy_deg), T, atol=1e-9)


def _assert_solution(res, target):
    assert res.ok, res.reason
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    T = kin.fk(res.q, TCP)  # check independently of what the solver reports
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 0.5
    assert _rot_err_deg(T, target) < 0.1


@settings(max_examples=250, deadline=None)
@given(box_xyz, st.floats(-180.0, 180.0))
def test_ik_reaches_down_pointing_poses_anywhere_in_the_workspace_from_home(xyz, yaw):
    target = kin.down_pose(xyz, yaw)
    _assert_solution(kin.ik(target, HOME, TCP), target)


def _reachable_tilted_targets(seed, n, max_tilt_deg=30.0):
    """Targets reachable by construction: FK of random joint angles, kept when the TCP is in the box and
    the tool axis is within ``max_tilt_deg`` of straight down. (A pose sampled directly in the box can be
    truly unreachable, e.g. tilted at the corner next to the base where J3 hits its limit.)"""
    rng = np.random.default_rng(seed)
    lim = kin.JOINT_LIMITS_RAD
    lo, hi = np.maximum(lim[:, 0], -math.pi), np.minimum(lim[:, 1], math.pi)
    out = []
    while len(out) < n:
        T = kin.fk(rng.uniform(lo, hi), TCP)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, -T[2, 2]))))
        if WS.contains(T[:3, 3]) and tilt <= max_tilt_deg:
            out.append(T)
    return out


@pytest.mark.parametrize("seed", [11, 22, 33, 44])
def test_ik_reaches_reachable_tilted_poses_in_the_workspace_from_home(seed):
    # The IK may find another branch than the sampled angles: only the pose matters.
    for target in _reachable_tilted_targets(seed, 60):
        _assert_solution(kin.ik(target, HOME, TCP), target)


@settings(max_examples=150, deadline=None)
@given(box_xyz, st.floats(-180.0, 180.0),
       st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6).map(np.array))
def test_ik_seeded_near_a_solution_stays_on_its_branch(xyz, yaw, delta):
    # Motion streams IK along a path seeded with the previous setpoint: it must not jump branches.
    q0 = kin.ik(kin.down_pose(xyz, yaw), HOME, TCP)
    assert q0.ok, q0.reason
    q1 = np.clip(q0.q + delta, kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1])
    target = kin.fk(q1, TCP)
    res = kin.ik(target, q0.q, TCP)
    _assert_solution(res, target)
    assert np.max(np.abs(res.q - q0.q)) < 0.3


@pytest.mark.parametrize(
    ("xyz", "rpy", "why"),
    [
        ((1500.0, 0.0, 300.0), (180.0, 0.0, 0.0), "out of reach"),
        ((0.0, 0.0, 1400.0), (180.0, 0.0, 0.0), "out of reach"),
        ((-900.0, 700.0, 100.0), (180.0, 0.0, 0.0), "out of reach"),
    ],
)
def test_unreachable_targets_report_failure_with_a_reason(xyz, rpy, why):
    res = kin.ik(kin.pose(xyz, rpy), HOME, TCP)
    assert not res.ok
    assert why in res.reason
    np.testing.assert_array_equal(res.q, HOME)  # the seed, not a bad solution
    assert res.pos_err_mm > 0.5


def test_ik_respects_tightened_joint_limits():
    # With J1 locked near 0 a target at y = 250 (needs J1 ~ 40 deg) cannot be reached exactly.
    lim = kin.JOINT_LIMITS_RAD.copy()
    lim[0] = [-0.01, 0.01]
    res = kin.ik(kin.down_pose((300.0, 250.0, 200.0)), HOME, TCP, limits=lim)
    assert not res.ok
    assert "J1" in res.reason


def test_bad_input_is_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="6 joint angles"):
        kin.fk([0.0, 1.0])
    with pytest.raises(ValueError, match="4x4"):
        kin.ik(np.eye(3), HOME)
