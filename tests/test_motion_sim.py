"""Motion and safety on the PyBullet twin, tick by tick: what the simulated arm really does.

Each test drives the real sim cell (``make_sim_cell``) the way the executor does: one setpoint per control
tick from a :class:`MotionFollower`, ``cell.advance(period)``, and the :class:`SafetyMonitor` on the
measured joints. Speeds are measured from the simulated joints through forward kinematics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.motion import MotionFollower
from arrc_bt.ports import GripperState
from arrc_bt.safety import SafetyMonitor, emergency_response, gate_linear

pytestmark = pytest.mark.sim

CONFIG = load_config()
LIM = CONFIG.robot.limits
OFFSET = CONFIG.gripper.tcp_offset_mm
P = CONFIG.robot.control.period_s
Q_HOME = np.radians(CONFIG.robot.poses.home_joints_deg)


@pytest.fixture(scope="module")
def cell():
    from arrc_bt.sim.cell import make_sim_cell

    c = make_sim_cell(CONFIG, renderer="tiny")
    yield c
    c.close()


def place_arm(cell, xyz, yaw=0.0):
    """Teleport the arm to a pose (scene set-up only) and let it settle."""
    res = kin.ik(kin.down_pose(xyz, yaw), Q_HOME, OFFSET)
    assert res.ok, res.reason
    cell.arm.clear_fault()
    cell.handles.robot.reset_joints(res.q)
    cell.arm.stop()
    cell.advance(0.3)
    return cell.arm.joint_positions()


def tcp(cell):
    return kin.fk(cell.arm.joint_positions(), OFFSET)[:3, 3]


def follow(cell, follower, monitor, ticks, gripper=None, on_tick=None):
    """Run ``ticks`` control ticks; returns (times, measured TCP positions, violations)."""
    ts, ps, vs = [], [], []
    gripper = gripper or cell.gripper
    for k in range(ticks):
        now = cell.clock.now()
        if on_tick is not None:
            on_tick(k, now)
        if follower.active:
            cell.arm.command_joints(follower.setpoint(now + P))
        cell.advance(P)
        v = monitor.update(cell.clock.now(), cell.arm.joint_positions(), gripper.state(), cell.arm.fault())
        ts.append(cell.clock.now())
        ps.append(tcp(cell))
        vs.append(v)
    return np.array(ts), np.array(ps), vs


def speeds(ts, ps):
    return np.linalg.norm(np.diff(ps, axis=0), axis=1) / np.diff(ts)


@pytest.mark.parametrize("start, goal", [
    ((260.0, -140.0, 370.0), (480.0, 110.0, 190.0)),     # long diagonal through x, y and z (378 mm)
    ((620.0, -170.0, 70.0), (620.0, 180.0, 60.0)),       # low and far out, near full reach
    ((300.0, 0.0, 200.0), (155.0, 0.0, 70.0)),           # into the wrist singularity (J5 = 0 at x 150, z 66)
])
def test_measured_tcp_speed_stays_under_the_cap_on_long_moves(cell, start, goal):
    q0 = place_arm(cell, start)
    traj = gate_linear(q0, kin.down_pose(goal), CONFIG)
    f, m = MotionFollower(), SafetyMonitor(CONFIG)
    f.start(traj, cell.clock.now())
    ts, ps, vs = follow(cell, f, m, int(traj.duration / P) + 30)
    v = speeds(ts, ps)
    assert v.max() <= LIM.max_tcp_speed_mm_s * (1 + LIM.measurement_tolerance)
    assert v.max() > 0.5 * LIM.max_tcp_speed_mm_s            # it did move at speed
    a, b = np.asarray(start), np.asarray(goal)
    d = (b - a) / np.linalg.norm(b - a)
    rel = ps - a
    assert np.linalg.norm(rel - np.outer(rel @ d, d), axis=1).max() < 1.0       # measured path stays straight
    assert np.linalg.norm(ps[-1] - b) < 1.0
    assert all(x is None for x in vs), [str(x) for x in vs if x]
    rep = m.report()
    assert rep["peak_tcp_speed_mm_s"] <= LIM.max_tcp_speed_mm_s * (1 + LIM.measurement_tolerance)
    assert rep["peak_joint_speed_deg_s"] <= LIM.max_joint_speed_deg_s * (1 + LIM.measurement_tolerance)


def test_injected_arm_fault_stops_the_arm_and_the_retreat_runs(cell):
    q0 = place_arm(cell, (300.0, -150.0, 120.0))
    traj = gate_linear(q0, kin.down_pose((550.0, 100.0, 120.0)), CONFIG)
    f, m = MotionFollower(), SafetyMonitor(CONFIG)
    f.start(traj, cell.clock.now())
    fault_tick = int(0.5 * traj.duration / P)

    def inject(k, now):
        if k == fault_tick:     # a setpoint jump the controller rejects: the sim arm faults and holds
            q_bad = cell.arm.joint_positions()
            q_bad[0] += 0.3
            cell.arm.command_joints(q_bad)

    _ts, ps, vs = follow(cell, f, m, fault_tick + 1, on_tick=inject)
    v = vs[-1]
    assert v is not None and v.kind == "arm_fault" and "speed limit" in v.message
    f.cancel(cell.clock.now())
    p_fault = ps[-1]
    ts2, ps2, _ = follow(cell, f, m, 15)
    assert np.linalg.norm(ps2[-1] - p_fault) < 3.0        # the arm stopped where the fault caught it
    assert speeds(ts2, ps2)[-5:].max() < 1.0
    # Recover like the xArm (clean_error), then the emergency retreat: straight up, gripper kept closed.
    width_before = cell.gripper.state().width_mm
    cell.arm.clear_fault()
    response = emergency_response(v, cell.arm.joint_positions(), CONFIG)
    assert not response.open_gripper
    start = tcp(cell)
    f.start(response.trajectory, cell.clock.now())
    m2 = SafetyMonitor(CONFIG)
    ts3, ps3, vs3 = follow(cell, f, m2, int(response.trajectory.duration / P) + 30)
    assert all(x is None for x in vs3)
    assert ps3[-1][2] == pytest.approx(CONFIG.robot.poses.safe_height_mm, abs=1.0)
    assert np.allclose(ps3[-1][:2], start[:2], atol=1.0)
    assert speeds(ts3, ps3).max() <= LIM.max_tcp_speed_mm_s * (1 + LIM.measurement_tolerance)
    assert cell.gripper.state().width_mm == pytest.approx(width_before, abs=1.0)


class OverloadingGripper:
    """The sim gripper with an injected overload reading from ``at`` seconds on (a hardware-boundary fault)."""

    def __init__(self, real, clock, at):
        self.real, self.clock, self.at = real, clock, at

    def command(self, width_mm, speed, force):
        self.real.command(width_mm, speed, force)

    def state(self):
        s = self.real.state()
        if self.clock.now() >= self.at:
            return GripperState(s.width_mm, LIM.gripper_max_force * 1.4, s.moving, s.fault)
        return s

    def emergency_open(self):
        self.at = math.inf
        self.real.emergency_open()


def test_gripper_overload_mid_move_opens_the_gripper_and_retreats(cell):
    q0 = place_arm(cell, (350.0, 0.0, 150.0))
    cell.gripper.command(30.0, LIM.gripper_max_speed, 50.0)
    cell.advance(1.0)
    traj = gate_linear(q0, kin.down_pose((500.0, 0.0, 150.0)), CONFIG)
    grip = OverloadingGripper(cell.gripper, cell.clock, at=cell.clock.now() + 0.5 * traj.duration)
    f, m = MotionFollower(), SafetyMonitor(CONFIG)
    f.start(traj, cell.clock.now())
    vs = []
    for _ in range(int(traj.duration / P)):
        _, _, vv = follow(cell, f, m, 1, gripper=grip)
        vs += vv
        if vv[-1] is not None:
            break
    v = vs[-1]
    assert v is not None and v.kind == "gripper_force" and v.gripper_anomaly
    f.cancel(cell.clock.now())
    cell.arm.stop()
    response = emergency_response(v, cell.arm.joint_positions(), CONFIG)
    assert response.open_gripper
    grip.emergency_open()
    f.start(response.trajectory, cell.clock.now())
    follow(cell, f, SafetyMonitor(CONFIG), int(response.trajectory.duration / P) + 30, gripper=grip)
    assert cell.gripper.state().width_mm > 60.0
    assert tcp(cell)[2] == pytest.approx(CONFIG.robot.poses.safe_height_mm, abs=1.0)


def test_cancel_stops_the_simulated_arm_within_one_tick(cell):
    q0 = place_arm(cell, (300.0, -150.0, 250.0))
    traj = gate_linear(q0, kin.down_pose((300.0, 150.0, 250.0)), CONFIG)
    f, m = MotionFollower(), SafetyMonitor(CONFIG)
    f.start(traj, cell.clock.now())
    ts, ps, _ = follow(cell, f, m, int(0.5 * traj.duration / P))
    assert speeds(ts, ps)[-1] > 0.5 * LIM.max_tcp_speed_mm_s          # cruising when cancelled
    held = f.cancel(cell.clock.now())
    ts2, ps2, vs2 = follow(cell, f, m, 6)
    assert np.array_equal(cell.arm.setpoint(), held)
    # The setpoint sent before the cancel is reached during the next tick; after that the arm is still.
    v_after = speeds(np.concatenate([ts[-1:], ts2]), np.vstack([ps[-1:], ps2]))
    assert v_after[1:].max() < 0.05 * LIM.max_tcp_speed_mm_s, v_after
    assert all(x is None for x in vs2)


def test_caps_off_ablation_runs_faster_in_simulation_without_faults(cell):
    from arrc_bt.safety import SafetyMode

    with pytest.warns(UserWarning, match="SAFETY CAPS OFF"):
        mode = SafetyMode.for_cell(cell, caps_off=True)
    q0 = place_arm(cell, (260.0, -140.0, 370.0))
    goal = kin.down_pose((480.0, 110.0, 190.0))
    capped = gate_linear(q0, goal, CONFIG)
    fast = gate_linear(q0, goal, CONFIG, mode=mode)
    assert fast.duration < 0.5 * capped.duration
    f, m = MotionFollower(), SafetyMonitor(CONFIG, mode=mode)
    f.start(fast, cell.clock.now())
    ts, ps, vs = follow(cell, f, m, int(fast.duration / P) + 30)
    assert cell.arm.fault() is None and all(v is None for v in vs)
    assert speeds(ts, ps).max() > 2 * LIM.max_tcp_speed_mm_s          # the caps really were off
    assert np.linalg.norm(ps[-1] - goal[:3, 3]) < 1.0
