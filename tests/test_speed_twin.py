"""The twin's fast paths compute what the plain definitions compute (speed itself is measured in bench/).

- Forward kinematics composed in floats and shared between callers of the same joints equals the chain of
  4x4 products it replaced, and what a caller gets is its own to change.
- A straight path's joints from power coefficients equal its cubic Hermite interpolant, per tick and in bulk.
- The arm and gripper controllers, given the joint states their robot read in one call and sending only
  commands that changed, move the arm and jaws exactly as when each reads its own and sends every step.
- The physics-engine settings are read from ``config/physics.yaml`` and a bad value is refused with its file
  and key; objects at rest really sleep, and one whose pose is set from outside physics wakes and falls.
- The Jacobian's columns are the cross products they were; forward kinematics of many joint vectors at once
  agrees with one at a time; the fence check that screens a trajectory's samples at once refuses and allows
  exactly what checking every sample alone did, with the same words.
- The trace takes the TCP the monitor computed for the same reading; trace rows reach the file whole, before
  every event and at the end.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from arrc_bt import kinematics as kin


def _frames_by_products(q: np.ndarray) -> list[np.ndarray]:
    out, T = [], np.eye(4)
    for j, qi in zip(kin.UF850_JOINTS, q):
        origin = np.eye(4)
        origin[:3, :3] = kin.rpy_to_matrix(j.origin_rpy)
        origin[:3, 3] = np.asarray(j.origin_xyz_m) * 1000.0
        Rz = np.eye(4)
        Rz[:3, :3] = kin.rot_z(qi)
        T = T @ origin @ Rz
        out.append(T)
    return out


def test_fk_equals_the_chain_of_joint_transforms_and_callers_own_their_frames():
    rng = np.random.default_rng(7)
    offset = (3.0, -2.0, 172.0)
    for q in rng.uniform(kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1], size=(300, 6)):
        ref = _frames_by_products(q)
        got = kin.frames(q)
        assert max(float(np.abs(a - b).max()) for a, b in zip(got, ref)) < 1e-9
        tool = np.eye(4)
        tool[:3, 3] = offset
        assert np.abs(kin.fk(q, offset) - ref[5] @ tool).max() < 1e-9
        # Asked again for the same joints (served from the shared result): a caller's change to its copy and
        # to the pose it got must not reach anyone else.
        got[5][:3, 3] += 1000.0
        pose = kin.fk(q)
        pose[:3, 3] += 1000.0
        assert np.abs(kin.frames(q)[5] - ref[5]).max() < 1e-9
        assert np.abs(kin.fk(q) - ref[5]).max() < 1e-9
    with pytest.raises(ValueError, match="finite"):
        kin.fk([0.0, 0.0, math.nan, 0.0, 0.0, 0.0])


def test_straight_path_joints_per_tick_equal_the_hermite_interpolant():
    from arrc_bt.motion.path import LinePath

    q0 = np.radians([5.0, -20.0, -60.0, 10.0, 80.0, -15.0])
    offset = (0.0, 0.0, 172.0)
    T0 = kin.fk(q0, offset)
    T1 = T0 @ kin.pose((90.0, -140.0, 60.0), (0.0, 0.0, 25.0))
    path = LinePath(T0, T1, q0, offset, 100.0)
    s = np.concatenate([[-3.0, 0.0], np.random.default_rng(3).uniform(0.0, path.S, 200), [path.S, path.S + 4.0]])
    k = np.minimum((np.clip(s, 0.0, path.S) / path.h).astype(int), len(path.s_grid) - 2)
    u = ((np.clip(s, 0.0, path.S) - path.s_grid[k]) / path.h)[:, None]
    hermite = ((2 * u**3 - 3 * u**2 + 1) * path.q_grid[k] + (u**3 - 2 * u**2 + u) * path.h * path.m_grid[k]
               + (-2 * u**3 + 3 * u**2) * path.q_grid[k + 1] + (u**3 - u**2) * path.h * path.m_grid[k + 1])
    assert np.abs(path.q(s) - hermite).max() < 1e-12
    assert max(float(np.abs(path.q(float(x)) - h).max()) for x, h in zip(s, hermite)) < 1e-12
    assert np.abs(path.q(0.0) - q0).max() < 1e-12
    assert np.abs(kin.fk(path.q(path.S), offset)[:3, 3] - T1[:3, 3]).max() < 0.06


def test_controllers_given_the_states_read_once_command_what_they_would_read_themselves(monkeypatch):
    pb = pytest.importorskip("pybullet")
    from arrc_bt.config import load_config
    from arrc_bt.sim.robot import load_robot

    cfg = load_config()
    sent: dict[int, list] = {}
    real = pb.setJointMotorControlArray

    def record(*args, **kw):
        sent.setdefault(kw["physicsClientId"], []).append((args[1:], kw))
        return real(*args, **kw)

    monkeypatch.setattr(pb, "setJointMotorControlArray", record)
    clients = [pb.connect(pb.DIRECT) for _ in range(2)]
    try:
        robots = [load_robot(c, cfg) for c in clients]
        home = np.radians(cfg.robot.poses.home_joints_deg)
        for robot in robots:
            robot.arm.command_joints(home + np.radians([2.0, -1.0, 1.5, 0.0, 1.0, -2.0]))
            robot.gripper.command(40.0, 1000, 200)
        for _ in range(12):
            robots[0].apply_controls()                      # one read of all eight joints
            robots[1].arm.apply()                           # each port reading its own
            robots[1].gripper.apply()
            for c in clients:
                pb.stepSimulation(physicsClientId=c)
        a, b = ([(args, {k: v for k, v in kw.items() if k != "physicsClientId"}) for args, kw in sent[c]]
                for c in clients)
        assert len(a) > 0 and a == b          # (a command unchanged since the last is not sent, in both)
        assert robots[0].gripper.state() == robots[1].gripper.state()
        assert np.array_equal(robots[0].arm.joint_positions(), robots[1].arm.joint_positions())
    finally:
        for c in clients:
            pb.disconnect(physicsClientId=c)


def test_physics_settings_come_from_the_config_folder_and_bad_values_are_refused(tmp_path):
    pb = pytest.importorskip("pybullet")
    from arrc_bt.config import ConfigError, load_config
    from arrc_bt.sim.cell import make_sim_cell
    from arrc_bt.sim.physics import PYBULLET_SOLVER_ITERATIONS, load_physics

    root = tmp_path / "config"
    shutil.copytree(load_config().root, root)
    cfg, file = load_config(root), root / "physics.yaml"
    file.write_text("solver_iterations: 7\nsleeping: {enabled: true}\n")
    cell = make_sim_cell(cfg, "default", renderer="tiny", with_robot=False)
    try:
        assert pb.getPhysicsEngineParameters(physicsClientId=cell.handles.client)["numSolverIterations"] == 7
    finally:
        cell.close()
    file.write_text("solver_iterations: 10\n")
    assert not load_physics(root).sleeping.enabled                  # sleeping only when the file asks for it
    file.unlink()
    assert load_physics(root).solver_iterations == PYBULLET_SOLVER_ITERATIONS    # no file: PyBullet's defaults
    for text, key, said in (("solver_iterations: 0\n", "solver_iterations", "0 is outside [1, 200]"),
                            ("solver_iterations: ten\n", "solver_iterations", "int"),
                            ("solver_iteration: 10\n", "solver_iteration", "unknown"),
                            ("sleeping: {velocity_threshold: 1.0}\n", "sleeping.velocity_threshold", "outside")):
        file.write_text(text)
        with pytest.raises(ConfigError) as err:
            make_sim_cell(cfg, "default", renderer="tiny", with_robot=False)
        line = str(err.value)
        assert "physics.yaml" in line and f": {key}:" in line and said in line, line


def test_objects_at_rest_sleep_and_one_moved_from_outside_physics_wakes_and_falls():
    pb = pytest.importorskip("pybullet")
    from arrc_bt.config import load_config
    from arrc_bt.sim.cell import make_sim_cell

    cell = make_sim_cell(load_config(), "default", renderer="tiny", with_robot=False)
    try:
        c, gt = cell.handles.client, cell.ground_truth
        bodies = {label: o.body_id for label, o in cell.handles.objects.items()}
        cell.advance(2.5)                              # 2 s still, then asleep: their poses stop changing at all
        before = {k: pb.getBasePositionAndOrientation(b, physicsClientId=c) for k, b in bodies.items()}
        cell.advance(0.5)
        assert before == {k: pb.getBasePositionAndOrientation(b, physicsClientId=c) for k, b in bodies.items()}
        rest = gt.object_pose("box")[0]
        pos, orn = before["box"]
        pb.resetBasePositionAndOrientation(bodies["box"], (pos[0], pos[1], pos[2] + 0.1), orn, physicsClientId=c)
        cell.handles.stepper.step(2)                   # woken before the batch, it falls from its second step
        assert pb.getBasePositionAndOrientation(bodies["box"], physicsClientId=c)[0][2] < pos[2] + 0.1 - 1e-4
        cell.advance(1.0)
        assert abs(gt.object_pose("box")[0][2] - rest[2]) < 1.0
    finally:
        cell.close()


def test_the_jacobian_is_the_cross_product_of_each_axis_with_its_lever():
    rng = np.random.default_rng(11)
    offset = (0.0, 0.0, 172.0)
    for q in rng.uniform(kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1], size=(200, 6)):
        fr = kin.frames(q)
        p = (fr[5] @ kin.pose(offset, (0.0, 0.0, 0.0)))[:3, 3]
        ref = np.vstack([np.column_stack([np.cross(F[:3, 2], p - F[:3, 3]) for F in fr]),
                         np.column_stack([F[:3, 2] for F in fr])])
        assert np.array_equal(kin.jacobian(q, offset), ref)


def test_forward_kinematics_of_many_joint_vectors_at_once_agrees_with_one_at_a_time():
    rng = np.random.default_rng(12)
    Q = rng.uniform(kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1], size=(400, 6))
    offset = (2.0, -1.0, 172.0)
    one = np.array([kin.fk(q, offset) for q in Q])
    assert np.abs(kin.fk_batch(Q, offset) - one).max() < 1e-9
    assert kin.fk_batch(Q[:0], offset).shape == (0, 4, 4)


def _fence_one_by_one(poses, times, config, envelope, floor):
    """The fence check as it was: every sample's pose (``kin.fk`` of its joints) through ``check_pose`` alone."""
    from arrc_bt.safety.gates import check_pose

    for t, T in zip(times, poses):
        check_pose(T, config, envelope, floor, what=f"trajectory at t={t:.2f} s: TCP", realised=True)


def _fence_outcome(check, *args):
    from arrc_bt.safety import Refusal

    try:
        check(*args)
    except Refusal as err:
        return (err.limit, str(err))
    return None


def _edges(lowest: float, highest: float, tol: float) -> list[tuple[float, float]]:
    """(lo, hi) faces around a path's range: cut through it, and exactly at the rule's edge (the extreme sample
    ``tol`` past the face, and a hair either side), where only the exact check can decide."""
    out = []
    for d in (1e-9, -1e-9):
        out += [(lowest + tol + d, math.inf), (-math.inf, highest - tol + d)]
    return [*out, ((lowest + highest) / 2, math.inf)]


def test_the_screened_fence_check_refuses_and_allows_what_checking_each_sample_did():
    from dataclasses import replace

    from arrc_bt.config import load_config
    from arrc_bt.motion import plan_joint, plan_linear
    from arrc_bt.safety.gates import ToolEnvelope, check_trajectory

    cfg = load_config()
    offset = tuple(cfg.gripper.tcp_offset_mm)
    lim = cfg.robot.limits
    ws, tol = lim.workspace_mm, lim.boundary_tolerance_mm
    rng = np.random.default_rng(21)
    home = np.radians(cfg.robot.poses.home_joints_deg)
    moves = []
    for _ in range(2):
        q0 = home + rng.uniform(-0.3, 0.3, 6)
        goal = kin.fk(q0, offset)
        goal[:3, 3] += rng.uniform([-120, -120, -150], [120, 120, 60])
        moves += [plan_linear(q0, goal, cfg, 120.0, offset),
                  plan_joint(q0, q0 + rng.uniform(-0.4, 0.4, 6), cfg, tcp_offset_mm=offset)]
    envelopes = [None, ToolEnvelope.gripper(40.0, held_below_mm=70.0, held_radius_mm=30.0)]
    outcomes = {"allowed": 0, "refused": 0}
    for traj in moves:
        times = np.linspace(0.0, traj.duration, max(2, math.ceil(traj.duration / 0.02) + 1))
        poses = [kin.fk(traj.joints_at(float(t)), offset) for t in times]
        p = np.array([T[:3, 3] for T in poses])
        boxes = [ws]
        for axis in range(3):
            for lo, hi in _edges(p[:, axis].min(), p[:, axis].max(), tol):
                face = getattr(ws, "xyz"[axis])
                box = replace(ws, **{"xyz"[axis]: (max(lo, face[0]), min(hi, face[1]))})
                boxes.append(box)
        for env in envelopes:
            low = min(env.lowest_z(T) if env else T[2, 3] for T in poses)
            for box in boxes:
                c = replace(cfg, robot=replace(cfg.robot, limits=replace(lim, workspace_mm=box)))
                for floor in (None, low + tol + 1e-9, low + tol - 1e-9):
                    want = _fence_outcome(_fence_one_by_one, poses, times, c, env, floor)
                    assert _fence_outcome(check_trajectory, traj, c, offset, env, floor, 0.02) == want
                    outcomes["refused" if want else "allowed"] += 1
    assert min(outcomes.values()) > 40, outcomes          # both decisions were exercised, many times


def test_the_trace_takes_the_tcp_the_monitor_computed_for_the_same_reading():
    from arrc_bt.config import load_config
    from arrc_bt.safety import SafetyMonitor

    cfg = load_config()
    offset = tuple(cfg.gripper.tcp_offset_mm)
    monitor = SafetyMonitor(cfg)
    q = np.radians(cfg.robot.poses.home_joints_deg)
    monitor.update(0.5, q)
    assert monitor.tcp(q) == monitor._prev[2]
    other = q + 0.01
    for joints in (q, other):
        assert np.abs(np.array(monitor.tcp(joints)) - kin.fk(joints, offset)[:3, 3]).max() < 1e-9


def test_trace_rows_reach_the_file_whole_before_each_event_and_at_the_end(tmp_path):
    import csv

    from arrc_bt.record import TRACE_COLUMNS, RunRecord

    rec = RunRecord(tmp_path / "r")
    rows = [[i / 60.0, *([float(i)] * (len(TRACE_COLUMNS) - 1))] for i in range(40)]
    for row in rows[:25]:
        rec.trace(row)
    rec.event({"event": "step_start", "t": 25 / 60.0})
    with (tmp_path / "r" / "trace.csv").open(newline="") as f:
        written = list(csv.reader(f))
    assert written[0] == TRACE_COLUMNS and len(written) == 26
    for row in rows[25:]:
        rec.trace(row)
    rec.finish({"ticks": 40})
    with (tmp_path / "r" / "trace.csv").open(newline="") as f:
        written = list(csv.reader(f))
    assert [float(r[0]) for r in written[1:]] == pytest.approx([r[0] for r in rows], abs=1e-4)
