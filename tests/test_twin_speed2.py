"""The twin's third pass of pure-speed levers changes no number a run sees (docs/SPEED.md, "The twin and the
cold start"): each fast path is held equal, bit for bit, to the slower computation it replaces.

- ``kinematics.frame_stacks``: many configurations' frames composed as columns, equal to ``frame_stack`` of
  each row (what the planners' peak checks stack), and the single configuration's error for a bad one.
- IK's damped step without the active set's copies when no joint is blocked, its norms without
  ``np.linalg.norm``'s argument handling: the same steps and the same solutions.
- The height map's ray carving by ``np.repeat`` in int32: the same voxels as gathering by ray number in int64.
- The depth buffer's conversion in place: the same metres as the expression on fresh arrays.
- The arm's interpolated target kept once the horizon has passed: a new setpoint is not served the old one.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.height_map import _CARVE_STEP, HeightMap
from arrc_bt.objects import load_objects

CFG = load_config()
RNG_SEED = 20261218


# ------------------------------------------------------------------------------------------- frames


@pytest.mark.parametrize("k", [0, 1, kin._STACKS_MIN - 1, kin._STACKS_MIN, 257])
def test_frame_stacks_equal_frame_stack_row_by_row(k):
    rng = np.random.default_rng(RNG_SEED + k)
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    Q = rng.uniform(lo, hi, (k, 6))
    if k > 2:
        Q[0], Q[1] = lo, hi                     # the limits themselves
    got = kin.frame_stacks(Q)
    want = np.array([kin.frame_stack(q) for q in Q]).reshape(k, 6, 4, 4)
    assert got.shape == (k, 6, 4, 4)
    assert np.array_equal(got, want)


def test_frame_stacks_refuses_a_bad_row_as_frame_stack_does():
    for k in (3, kin._STACKS_MIN + 5):
        Q = np.zeros((k, 6))
        Q[2, 3] = np.nan
        with pytest.raises(ValueError, match="joint angles must be finite"):
            kin.frame_stacks(Q)
    with pytest.raises(ValueError, match="expected K x 6 joint angles, got shape"):
        kin.frame_stacks(np.zeros((6, 7)))           # not read as seven rows of six


# ----------------------------------------------------------------------------------------------- IK


def test_damped_step_equals_the_active_set_step():
    """The fast step is the active set's first pass; with joints on their limits it hands over to it."""
    rng = np.random.default_rng(RNG_SEED)
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    handed_over = 0
    for _ in range(1500):
        J = kin._W @ kin.jacobian(rng.uniform(lo, hi), (0.0, 0.0, 172.0))
        ew = rng.normal(0.0, 1.0, 6) * 10.0 ** rng.uniform(-4, 2)
        q = rng.uniform(lo, hi)
        on_limit = rng.random(6) < 0.3
        q[on_limit] = np.where(rng.random(on_limit.sum()) < 0.5, lo[on_limit], hi[on_limit])
        lam = 10.0 ** rng.uniform(-6, 4)
        fast, slow = kin._constrained_step(J, ew, lam, q, lo, hi), kin._constrained_steps(J, ew, lam, q, lo, hi)
        assert np.array_equal(fast, slow)
        handed_over += bool(np.any(fast == 0.0))
    assert handed_over > 100                     # the frozen-joint path was exercised too


def test_norms_equal_numpy_norms():
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(2000):
        e = rng.normal(0.0, 1.0, 6) * 10.0 ** rng.uniform(-9, 3)
        assert kin._norm(e[:3]) == float(np.linalg.norm(e[:3]))
        assert kin._weighted_norm(e) == float(np.linalg.norm(np.concatenate([e[:3], kin._ROT_WEIGHT_MM * e[3:]])))


def test_ik_solutions_unchanged_by_the_step_levers(monkeypatch):
    """ik() through the fast step and through the active set alone gives the same solutions, bit for bit."""
    rng = np.random.default_rng(RNG_SEED + 2)
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    offset = tuple(CFG.gripper.tcp_offset_mm)
    cases = []
    for _ in range(60):
        q0 = np.clip(rng.uniform(lo, hi) * 0.6, lo, hi)
        cases.append((kin.fk(np.clip(q0 + rng.normal(0.0, 0.05, 6), lo, hi), offset), q0))
    fast = [kin.ik(T, q, offset) for T, q in cases]
    monkeypatch.setattr(kin, "_constrained_step", kin._constrained_steps)
    slow = [kin.ik(T, q, offset) for T, q in cases]
    for a, b in zip(fast, slow):
        assert (a.ok, a.pos_err_mm, a.rot_err_deg, a.reason) == (b.ok, b.pos_err_mm, b.rot_err_deg, b.reason)
        assert np.array_equal(a.q, b.q)
    assert sum(r.ok for r in fast) > 40


# --------------------------------------------------------------------------------------- height map


def _carve_by_ray_index(hm: HeightMap, p: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """The carving as it was: each sample's ray values gathered by its ray number, voxel indices in int64."""
    cell = hm.cell_mm
    corner = np.array([hm.origin_xy[0] - cell / 2, hm.origin_xy[1] - cell / 2, hm._z0])
    e = (np.asarray(eye, dtype=float) - corner) / cell
    top = min(float(hm.nz), (max(hm._seen_top, float(p[:, 2].max())) - hm._z0) / cell + 1.0)
    v = (p - corner) / cell - e
    length = np.linalg.norm(v, axis=1)
    vz = np.where(np.abs(v[:, 2]) < 1e-9, 1e-9, v[:, 2])
    s_a, s_b = (top - e[2]) / vz, -e[2] / vz
    s0 = np.clip(np.minimum(s_a, s_b), 0.0, 1.0)
    s1 = np.clip(np.maximum(s_a, s_b), 0.0, 1.0 - 1.0 / np.maximum(length, 1.0))
    step = _CARVE_STEP / np.maximum(length, 1e-9)
    n = np.where(s1 > s0, np.floor((s1 - s0) / step).astype(int) + 1, 0)
    total = int(n.sum())
    start = (e + s0[:, None] * v).astype(np.float32)
    stride = (step[:, None] * v).astype(np.float32)
    ray = np.repeat(np.arange(len(p)), n)
    k = (np.arange(total) - np.repeat(np.cumsum(n) - n, n)).astype(np.float32)
    nx, ny = hm.shape
    flat = np.zeros(total, dtype=np.int64)
    inside = np.ones(total, dtype=bool)
    for axis, (size, scale) in enumerate(((nx, ny * hm.nz), (ny, hm.nz), (hm.nz, 1))):
        c = start[:, axis][ray] + k * stride[:, axis][ray]
        i = c.astype(np.int32)
        inside &= (c >= 0.0) & (i < size)
        flat += i.astype(np.int64) * scale
    hit = np.zeros(hm._occ.size, dtype=bool)
    hit[flat[inside]] = True
    return np.flatnonzero(hit)


def test_carving_equals_the_gather_by_ray_number():
    lib = load_objects(CFG.objects_file)
    hm = HeightMap.for_table(CFG, lib.table.center_xy_mm, lib.table.size_mm[:2], lib.table.top_z_mm)
    rng = np.random.default_rng(RNG_SEED + 3)
    (x0, y0), size = hm.origin_xy, np.array(hm.shape) * hm.cell_mm
    for trial in range(6):
        m = 4000
        p = np.c_[rng.uniform(x0 - 60.0, x0 + size[0] + 60.0, m), rng.uniform(y0 - 60.0, y0 + size[1] + 60.0, m),
                  hm.table_z + rng.choice([0.0, 1.0], m) * rng.uniform(0.0, 250.0, m)]
        eye = np.array([rng.uniform(x0, x0 + size[0]), rng.uniform(y0, y0 + size[1]), hm.table_z + 350.0 + 50 * trial])
        hm._seen_top = hm._z0 + 40.0 * trial
        want = _carve_by_ray_index(copy.deepcopy(hm), p, eye)
        got = hm._carve(p, eye)
        assert len(want) > 1000
        assert got.dtype == want.dtype and np.array_equal(got, want)


# ------------------------------------------------------------------------------------------ the twin


def test_depth_conversion_in_place_equals_the_expression():
    from arrc_bt.sim.camera import FAR_M, NEAR_M, depth_from_buffer

    rng = np.random.default_rng(RNG_SEED + 4)
    buf = rng.random((48, 64), dtype=np.float32)
    buf[rng.random(buf.shape) < 0.1] = 1.0
    buf[0, :5] = [0.0, 1.0, np.nextafter(np.float32(1.0), np.float32(0.0)), 1e-7, 0.5]
    keep = buf.copy()
    want = (FAR_M * NEAR_M / (FAR_M - (FAR_M - NEAR_M) * np.asarray(buf, dtype=np.float64))).astype(np.float32)
    got = depth_from_buffer(buf)
    assert got.dtype == np.float32 and np.array_equal(got, want)
    assert np.array_equal(buf, keep)                  # the caller's buffer is not the one worked in


def test_a_new_setpoint_is_not_served_the_held_target():
    """Past the horizon the arm's target is kept; the next setpoint interpolates from it afresh."""
    import pybullet as pb

    from arrc_bt.sim.physics import load_physics
    from arrc_bt.sim.ports import PhysicsStepper, SimClock
    from arrc_bt.sim.robot import load_robot

    physics = load_physics(CFG.root)
    c = pb.connect(pb.DIRECT)
    try:
        stepper = PhysicsStepper(c, SimClock(physics_hz=physics.rate_hz), physics.rate_hz)
        robot = load_robot(c, CFG, physics_hz=physics.rate_hz, gains=physics.motors)
        robot.reset_joints(np.radians(CFG.robot.poses.home_joints_deg))
        stepper.before_step(robot.apply_controls)
        arm = robot.arm
        q = np.radians(CFG.robot.poses.home_joints_deg)
        for step in range(3):
            goal = q + 0.004 * (step + 1)
            arm.command_joints(goal)
            stepper.step(round(2 * arm._period * physics.rate_hz))      # well past the horizon: held
            f = 1.0
            expect = [a + (b - a) * f for a, b in zip(arm._from_f, arm._goal_f)]
            assert arm._target() == expect and arm._target() is arm._target()
            assert arm._goal_f == goal.tolist()
            q = goal
        arm.command_joints(q + 0.004)
        half = arm._since / arm._period if arm._period > 0 else 1.0
        assert math.isclose(half, 0.0)
        assert arm._target() == arm._from_f              # at the new command's start: where it was held
        assert arm.fault() is None
    finally:
        pb.disconnect(c)
