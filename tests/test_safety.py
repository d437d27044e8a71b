"""Safety gates, the runtime monitor, the retreat, gripper checks and the caps-off ablation switch."""

from __future__ import annotations

import logging
import math
import re
import shutil
from dataclasses import replace

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import ConfigError, load_config
from arrc_bt.motion import HoldTrajectory, MotionError, plan_linear
from arrc_bt.ports import GripperState, ManualClock, PortCell
from arrc_bt.safety import (
    GraspMonitor,
    GraspOutcome,
    Refusal,
    SafetyMode,
    SafetyModeError,
    SafetyMonitor,
    ToolEnvelope,
    Violation,
    check_gripper_command,
    emergency_response,
    gate_joint,
    gate_linear,
    plan_retreat,
)

CONFIG = load_config()
LIM = CONFIG.robot.limits
OFFSET = CONFIG.gripper.tcp_offset_mm
Q_HOME = np.radians(CONFIG.robot.poses.home_joints_deg)
DT = CONFIG.robot.control.period_s


def q_at(xyz, yaw=0.0, seed=Q_HOME):
    res = kin.ik(kin.down_pose(xyz, yaw), seed, OFFSET)
    assert res.ok, res.reason
    return res.q


# ------------------------------------------------------------------------------------------- gates


def test_target_below_the_floor_is_refused_naming_axis_value_and_limit():
    with pytest.raises(Refusal, match=r"^target z 30\.0 mm is below workspace z min 50\.0 mm$") as e:
        gate_linear(Q_HOME, kin.down_pose((400.0, 0.0, 30.0)), CONFIG)
    assert (e.value.limit, e.value.value, e.value.limit_value) == ("workspace_mm.z", 30.0, 50.0)


def test_target_beyond_x_max_is_refused():
    with pytest.raises(Refusal, match=r"target x 660\.0 mm is above workspace x max 650\.0 mm"):
        gate_linear(q_at((500.0, 0.0, 300.0)), kin.down_pose((660.0, 0.0, 300.0)), CONFIG)


def test_450_mm_single_move_is_refused():
    q0 = q_at((200.0, -200.0, 200.0))
    goal = kin.down_pose((200.0 + 450.0 / math.sqrt(2), -200.0 + 450.0 / math.sqrt(2), 200.0))
    with pytest.raises(Refusal, match=r"^single move 450\.0 mm exceeds max_single_move_mm 400\.0$") as e:
        gate_linear(q0, goal, CONFIG)
    assert e.value.limit == "max_single_move_mm"


def test_unreachable_pose_inside_the_box_is_refused():
    up = kin.pose((300.0, 0.0, 450.0), (0.0, 0.0, 0.0))      # tool pointing up: inside the box, not reachable
    with pytest.raises(Refusal, match=r"target pose \[300\.0, 0\.0, 450\.0\] mm is unreachable") as e:
        gate_linear(Q_HOME, up, CONFIG)
    assert e.value.limit == "ik"


def test_held_object_below_the_floor_is_refused_and_the_table_top_is_a_valid_floor():
    q0 = q_at((400.0, 0.0, 200.0))
    goal = kin.down_pose((400.0, 0.0, 70.0))
    held = ToolEnvelope.gripper(width_mm=30.0, held_below_mm=40.0, held_radius_mm=15.0)
    with pytest.raises(Refusal, match=r"lowest point of the tool/held object z 30\.0 mm is below the floor 50\.0"):
        gate_linear(q0, goal, CONFIG, envelope=held)
    traj = gate_linear(q0, goal, CONFIG, envelope=held, floor_z_mm=30.0)      # placing on a table at z 30
    assert traj.duration > 0
    gate_linear(q0, goal, CONFIG, envelope=ToolEnvelope.gripper(width_mm=30.0))   # empty fingers: fine


def test_tilted_tool_fingers_count():
    # A 45° tilted tool at TCP z 60 lowers one finger tip of an 80 mm opening by 40 sin 45° = 28 mm.
    T = kin.pose((400.0, 0.0, 60.0), (180.0, 45.0, 0.0))
    env = ToolEnvelope.gripper(width_mm=80.0)
    assert env.lowest_z(T) == pytest.approx(60.0 - 40.0 * math.sin(math.radians(45.0)), abs=1e-6)


def test_joint_move_whose_path_leaves_the_box_is_refused():
    r = 648.0 / math.cos(math.radians(12.0))       # both ends at x = 648, the arc between swings out to x ~ 662
    q_a = q_at((648.0, r * math.sin(math.radians(12.0)), 200.0), yaw=12.0)
    q_b = q_a.copy()
    q_b[0] -= math.radians(24.0)
    assert kin.fk(q_b, OFFSET)[0, 3] == pytest.approx(648.0, abs=0.5)
    with pytest.raises(Refusal, match=r"trajectory at t=.* s: TCP x 6[56]\d\.\d mm is above workspace x max 650\.0"):
        gate_joint(q_a, q_b, CONFIG)


def test_gate_accepts_a_normal_move_and_returns_the_trajectory():
    traj = gate_linear(Q_HOME, kin.down_pose((450.0, 120.0, 150.0)), CONFIG, speed_mm_s=80.0)
    end = kin.fk(traj.joints_at(traj.duration), OFFSET)[:3, 3]
    assert np.linalg.norm(end - [450.0, 120.0, 150.0]) < 0.1
    for view, q in CONFIG.robot.scan.arc.views():
        try:
            gate_joint(Q_HOME, np.radians(q), CONFIG, speed_deg_s=CONFIG.robot.scan.arc.joint_speed_deg_s)
        except Refusal as err:       # a scan view outside the fence must be reported, not silently moved to
            pytest.fail(f"arc view {view} refused: {err}")


# ------------------------------------------------------------------------------------------ monitor


def run_monitor(monitor, traj, t0=0.0, **kw):
    out = []
    for k in range(int(traj.duration / DT) + 2):
        t = t0 + k * DT
        out.append(monitor.update(t, traj.joints_at(t - t0), **kw))
    return out


def test_monitor_passes_a_capped_move_and_reports_peaks_and_margin():
    traj = plan_linear(Q_HOME, kin.down_pose((500.0, 150.0, 120.0)), CONFIG)
    m = SafetyMonitor(CONFIG)
    assert all(v is None for v in run_monitor(m, traj, gripper_state=GripperState(40.0, 0.0, False)))
    rep = m.report()
    assert 0.9 * LIM.max_tcp_speed_mm_s < rep["peak_tcp_speed_mm_s"] <= LIM.max_tcp_speed_mm_s * 1.001
    assert 0 < rep["peak_joint_speed_deg_s"] <= LIM.max_joint_speed_deg_s * 1.001
    assert rep["min_workspace_margin_mm"] == pytest.approx(70.0, abs=0.5)       # z 120 vs z min 50
    assert rep["violations"] == [] and rep["caps_off"] is False


def test_monitor_flags_overspeed_of_tcp_and_joints():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 250.0))
    assert m.update(0.0, q) is None
    step = 2.0 * LIM.max_tcp_speed_mm_s * DT        # twice the cap's distance in one tick
    q2 = q_at((400.0, step, 250.0), seed=q)
    v = m.update(DT, q2)
    assert isinstance(v, Violation) and v.kind == "tcp_speed"
    assert v.value == pytest.approx(300.0, rel=0.01) and v.limit == LIM.max_tcp_speed_mm_s
    assert re.search(r"TCP speed (29[7-9]|30[0-3])\.\d mm/s exceeds max_tcp_speed_mm_s 150\.0", v.message)
    rest = int(LIM.speed_window_s / DT) + 2                          # still for longer than the window
    for k in range(2, 2 + rest):
        assert m.update(k * DT, q2) is None
    onset, q3, first, v = (1 + rest) * DT, q2.copy(), None, None
    for k in range(2 + rest, 2 + rest + 2 * rest):                   # J6 at twice the cap, the TCP stays put
        q3 = q3.copy()
        q3[5] += math.radians(2.0 * LIM.max_joint_speed_deg_s * DT)
        v = m.update(k * DT, q3)
        first = first if first is not None or v is None else k * DT
    assert first is not None and first - onset <= LIM.speed_window_s + DT      # caught within the window
    assert v.kind == "joint_speed" and "J6 speed 60.0 deg/s" in v.message       # a full window: the speed itself
    eps = [(e["kind"], e["message"][:2]) for e in m.report()["violations"]]
    assert eps == [("tcp_speed", "TC"), ("joint_speed", "J1"), ("joint_speed", "J6")]   # J1 swung for the jump


def servo_stream(speed_mm_s, late=(), ticks=40):
    """Readings of a TCP moving along y at ``speed_mm_s``, as a servo loop reports them: after each late tick
    in ``late`` the arm has covered only 70 % of a step, and it catches the lag up on the next one (that step
    reads 30 % over the speed: what the emulated cell showed)."""
    y, out, q = 0.0, [], q_at((400.0, -100.0, 250.0))
    for k in range(ticks):
        y += speed_mm_s * DT * (0.7 if k in late else 1.3 if k - 1 in late else 1.0)
        q = q_at((400.0, -100.0 + y, 250.0), seed=q)
        out.append((k * DT, q))
    return out


def test_a_late_readings_catch_up_is_not_a_violation_but_a_sustained_overspeed_is():
    single_step = replace(CONFIG, robot=replace(CONFIG.robot, limits=replace(LIM, speed_window_s=0.0)))
    catch_ups = servo_stream(0.95 * LIM.max_tcp_speed_mm_s, late=(8, 17, 23, 31))
    m, old = SafetyMonitor(CONFIG), SafetyMonitor(single_step)
    assert [m.update(t, q) for t, q in catch_ups] == [None] * len(catch_ups)
    assert m.report()["peak_tcp_speed_mm_s"] <= LIM.max_tcp_speed_mm_s * (1 + LIM.measurement_tolerance)
    assert {v.kind for t, q in catch_ups if (v := old.update(t, q))} == {"tcp_speed"}   # one step would call it one
    m = SafetyMonitor(CONFIG)
    flagged = [t for t, q in servo_stream(1.2 * LIM.max_tcp_speed_mm_s, ticks=12) if m.update(t, q)]
    assert flagged and flagged[0] <= DT        # over 1.2x from the first step: flagged at once, and on every tick
    assert flagged == [k * DT for k in range(1, 12)]


def test_the_monitors_tcp_position_is_the_kinematics_fk():
    from arrc_bt.safety.monitor import TcpPosition

    rng = np.random.default_rng(7)
    lo, hi = kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1]
    tcp = TcpPosition(OFFSET)
    for q in rng.uniform(lo, hi, size=(300, 6)):
        assert np.allclose(tcp(q), kin.fk(q, OFFSET)[:3, 3], atol=1e-9, rtol=0)
    with pytest.raises(ValueError, match="finite"):
        tcp([0.0, 0.0, math.nan, 0.0, 0.0, 0.0])


def test_the_speed_window_is_checked_against_the_check_interval(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(CONFIG.root, folder)
    text = (folder / "robot.yaml").read_text(encoding="utf-8")
    assert "  speed_window_s: 0.1\n" in text
    (folder / "robot.yaml").write_text(text.replace("  speed_window_s: 0.1\n", "  speed_window_s: 0.5\n"))
    with pytest.raises(ConfigError, match=r"limits.speed_window_s: must be in \[0, check_interval_s 0.1\] s, got 0.5"):
        load_config(folder)


def test_speed_within_the_measurement_tolerance_is_not_a_violation():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 250.0))
    m.update(0.0, q)
    step = LIM.max_tcp_speed_mm_s * (1 + LIM.measurement_tolerance / 2) * DT
    assert m.update(DT, q_at((400.0, step, 250.0), seed=q)) is None


def test_monitor_flags_arm_fault_gripper_overload_and_fault():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 250.0))
    v = m.update(0.0, q, arm_fault="joint 2 collision current")
    assert v.kind == "arm_fault" and "joint 2 collision current" in v.message and not v.gripper_anomaly
    v = m.update(DT, q, GripperState(20.0, LIM.gripper_max_force * 1.2, False))
    assert v.kind == "gripper_force" and v.gripper_anomaly and v.limit == LIM.gripper_max_force
    v = m.update(2 * DT, q, GripperState(20.0, 10.0, False, fault="overload error"))
    assert v.kind == "gripper_fault" and v.gripper_anomaly
    assert m.update(3 * DT, q, GripperState(20.0, 10.0, False)) is None
    assert [e["kind"] for e in m.report()["violations"]] == ["arm_fault", "gripper_force", "gripper_fault"]


def test_monitor_flags_leaving_the_workspace():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 60.0))
    assert m.update(0.0, q) is None
    q_low = q_at((400.0, 0.0, 45.0), seed=q)
    v = m.update(1.0, q_low)
    assert v.kind == "workspace" and "TCP z 45.0 mm is below workspace z min 50.0 mm" in v.message
    assert m.report()["min_workspace_margin_mm"] == pytest.approx(-5.0, abs=0.05)


def test_repeated_violation_is_one_episode_with_its_peak():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 60.0))
    for k, z in enumerate([45.0, 44.0, 46.0]):
        m.update(k * 1.0, q_at((400.0, 0.0, z), seed=q))
    m.update(3.0, q)
    m.update(4.0, q_at((400.0, 0.0, 48.0), seed=q))
    eps = m.report()["violations"]
    assert [(e["kind"], e["ticks"]) for e in eps] == [("workspace", 3), ("workspace", 1)]


def test_single_move_and_timeouts():
    m = SafetyMonitor(CONFIG)
    q0 = q_at((200.0, -250.0, 100.0))
    m.begin_move(q0)
    v = m.update(0.0, q_at((600.0, 250.0, 100.0), seed=q0))        # 640 mm from the move's start
    assert any(e["kind"] == "single_move" for e in m.report()["violations"])
    assert v is not None
    assert m.check_timeout(10.0, started_at=0.0, timeout_s=30.0) is None
    v = m.check_timeout(31.0, started_at=0.0, timeout_s=30.0, name="step 3 APPROACH_OBJECT")
    assert v.kind == "step_timeout" and "31.00 s exceeds 30.00 s" in v.message
    v = m.check_timeout(601.0, 0.0, 600.0, kind="plan_timeout")
    assert v.kind == "plan_timeout"


# ------------------------------------------------------------------------------------------ retreat


def test_retreat_rises_straight_up_to_safe_height_within_caps():
    q = q_at((450.0, -100.0, 80.0), yaw=30.0)
    traj = plan_retreat(q, CONFIG)
    T0, T1 = kin.fk(q, OFFSET), kin.fk(traj.joints_at(traj.duration), OFFSET)
    assert T1[2, 3] == pytest.approx(CONFIG.robot.poses.safe_height_mm, abs=0.1)
    assert np.allclose(T1[:2, 3], T0[:2, 3], atol=0.1)
    assert kin.rotation_angle_deg(T1[:3, :3], T0[:3, :3]) < 0.1
    m = SafetyMonitor(CONFIG)
    assert all(v is None for v in run_monitor(m, traj))
    assert m.report()["peak_tcp_speed_mm_s"] <= CONFIG.robot.safety.retreat_speed_mm_s * 1.001


def test_retreat_speed_comes_from_the_config_and_may_not_exceed_the_cap(tmp_path):
    slow = replace(CONFIG, robot=replace(CONFIG.robot, safety=replace(CONFIG.robot.safety, retreat_speed_mm_s=40.0)))
    q = q_at((450.0, -100.0, 80.0))
    fast, gentle = plan_retreat(q, CONFIG), plan_retreat(q, slow)
    m = SafetyMonitor(slow)
    run_monitor(m, gentle)
    assert 39.0 < m.report()["peak_tcp_speed_mm_s"] <= 40.0 * 1.001 and gentle.duration > 1.5 * fast.duration
    folder = shutil.copytree(CONFIG.root, tmp_path / "config")
    robot = folder / "robot.yaml"
    robot.write_text(robot.read_text().replace("retreat_speed_mm_s: 100.0", "retreat_speed_mm_s: 400.0"))
    with pytest.raises(ConfigError, match=r"safety\.retreat_speed_mm_s.*400\.0 exceeds limits\.max_tcp_speed_mm_s"):
        load_config(folder)


def test_retreat_from_above_safe_height_holds():
    assert isinstance(plan_retreat(q_at((400.0, 0.0, 400.0)), CONFIG), HoldTrajectory)


def test_emergency_response_opens_the_gripper_only_on_gripper_anomalies():
    q = q_at((400.0, 0.0, 100.0))
    arm = Violation("arm_fault", 1.0, 0.0, 0.0, "arm fault: x")
    grip = Violation("gripper_force", 130.0, 100.0, 0.0, "gripper load 130.0 exceeds gripper_max_force 100.0")
    ra, rg = emergency_response(arm, q, CONFIG), emergency_response(grip, q, CONFIG)
    assert not ra.open_gripper and rg.open_gripper
    assert kin.fk(ra.trajectory.joints_at(ra.trajectory.duration), OFFSET)[2, 3] == pytest.approx(300.0, abs=0.1)


# ------------------------------------------------------------------------------------------ gripper


def test_gripper_commands_above_caps_are_refused_not_clamped():
    check_gripper_command(40.0, LIM.gripper_max_speed, LIM.gripper_max_force, CONFIG)
    with pytest.raises(Refusal, match=r"gripper force 120\.0 exceeds gripper_max_force 100\.0") as e:
        check_gripper_command(40.0, 100.0, 120.0, CONFIG)
    assert e.value.limit == "gripper_max_force"
    with pytest.raises(Refusal, match=r"gripper speed 301\.0 exceeds gripper_max_speed 300\.0"):
        check_gripper_command(40.0, 301.0, 50.0, CONFIG)
    with pytest.raises(Refusal, match=r"gripper width 90\.0 mm is outside the stroke \[0\.0, 85\.0\] mm"):
        check_gripper_command(90.0, 100.0, 50.0, CONFIG)
    with pytest.raises(Refusal, match="must be > 0"):
        check_gripper_command(40.0, 100.0, 0.0, CONFIG)


def feed(gm, states, t0=0.0):
    out = None
    for k, s in enumerate(states):
        out = gm.update(t0 + k * DT, s)
    return out


def closing(w0, w1, n, load=0.0):
    return [GripperState(w0 + (w1 - w0) * k / n, load, True) for k in range(n)]


def test_grasp_on_an_object_is_holding_then_slip_is_detected():
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    assert feed(gm, closing(80.0, 30.0, 20)) == GraspOutcome.PENDING
    assert feed(gm, [GripperState(30.0, 20.0, False)] * 20, t0=0.4) == GraspOutcome.HOLDING
    assert gm.update(1.0, GripperState(30.0, 18.0, False)) == GraspOutcome.HOLDING
    assert gm.update(1.1, GripperState(30.0, 1.0, False)) == GraspOutcome.SLIPPED
    assert not gm.emergency_open


def test_the_slip_load_fraction_comes_from_the_gripper_config():
    """A load of 2 (grasp_min_load 5) is a slip at the shipped fraction 0.5, not at 0.3."""
    gm_cfg = CONFIG.gripper.grasp_monitor
    lax = replace(CONFIG, gripper=replace(CONFIG.gripper, grasp_monitor=replace(gm_cfg, slip_load_fraction=0.3)))
    verdicts = []
    for cfg in (CONFIG, lax):
        gm = GraspMonitor.from_config(cfg)
        gm.start(0.0)
        feed(gm, [GripperState(30.0, 20.0, False)] * 30)
        verdicts.append(gm.update(1.0, GripperState(30.0, 2.0, False)))
    assert verdicts == [GraspOutcome.SLIPPED, GraspOutcome.HOLDING]


def test_grasp_closing_on_nothing():
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    feed(gm, closing(80.0, 0.0, 40))
    assert feed(gm, [GripperState(0.0, 0.5, False)] * 20, t0=0.8) == GraspOutcome.NOTHING


def test_grasp_monitor_thresholds_come_from_the_gripper_config():
    """A longer settle time in the config keeps the verdict pending where the shipped one has decided."""
    gm_cfg = CONFIG.gripper.grasp_monitor
    patient = replace(CONFIG, gripper=replace(CONFIG.gripper, grasp_monitor=replace(gm_cfg, settle_s=1.0)))
    a, b = GraspMonitor.from_config(CONFIG), GraspMonitor.from_config(patient)
    assert a.settings is gm_cfg and b.settings.settle_s == 1.0
    for gm in (a, b):
        gm.start(0.0)
    held = [GripperState(30.0, 20.0, False)] * int(0.5 / DT)
    assert feed(a, held) == GraspOutcome.HOLDING and feed(b, held) == GraspOutcome.PENDING


def test_grasp_overload_stall_and_fault_need_an_emergency_open():
    gm = GraspMonitor.from_config(CONFIG)
    gm.start(0.0)
    assert gm.update(0.0, GripperState(30.0, LIM.gripper_max_force * 1.3, False)) == GraspOutcome.OVERLOAD
    assert gm.emergency_open
    gm.start(0.0)
    n = int(1.5 / DT)
    assert feed(gm, [GripperState(50.0, 1.0, True)] * n) == GraspOutcome.STALL     # "moving", never moves
    assert gm.emergency_open
    gm.start(0.0)
    assert gm.update(0.0, GripperState(50.0, 0.0, False, fault="overheat")) == GraspOutcome.FAULT


# ------------------------------------------------------------------------------------------ caps off


def test_caps_off_is_refused_on_hardware():
    with pytest.raises(SafetyModeError, match="refused on backend 'xarm'"):
        SafetyMode(caps_off=True, backend="xarm")
    hw = PortCell(arm=None, gripper=None, camera=None, clock=ManualClock(), advance=lambda dt: None, backend="xarm")
    with pytest.raises(SafetyModeError, match="hardware"):
        SafetyMode.for_cell(hw, caps_off=True)
    assert SafetyMode.for_cell(hw).caps_off is False


def test_caps_off_follows_the_cells_hardware_flag_not_its_name():
    scripted = PortCell(arm=None, gripper=None, camera=None, clock=ManualClock(), advance=lambda dt: None,
                        backend="scripted", hardware=False)
    with pytest.warns(UserWarning, match="SAFETY CAPS OFF"):
        assert SafetyMode.for_cell(scripted, caps_off=True).hardware is False
    with pytest.raises(SafetyModeError, match="refused on backend 'sim'"):
        SafetyMode(caps_off=True, backend="sim", hardware=True)
    assert SafetyMode(backend="xarm").hardware is True and SafetyMode().hardware is False


def test_caps_off_is_loud_loosens_rate_caps_and_keeps_the_fence(caplog):
    with caplog.at_level(logging.WARNING), pytest.warns(UserWarning, match="SAFETY CAPS OFF"):
        mode = SafetyMode(caps_off=True, backend="sim")
    assert any("SAFETY CAPS OFF" in r.message and r.levelno == logging.WARNING for r in caplog.records)
    goal = kin.down_pose((450.0, 0.0, 250.0))
    with pytest.raises(MotionError, match="exceeds max_tcp_speed_mm_s"):
        gate_linear(Q_HOME, goal, CONFIG, speed_mm_s=400.0)
    fast = gate_linear(Q_HOME, goal, CONFIG, speed_mm_s=400.0, mode=mode)
    slow = gate_linear(Q_HOME, goal, CONFIG)
    assert fast.duration < slow.duration
    with pytest.raises(Refusal, match="below workspace z min"):
        gate_linear(Q_HOME, kin.down_pose((400.0, 0.0, 30.0)), CONFIG, mode=mode)
    check_gripper_command(40.0, 1000.0, 100.0, CONFIG, mode=mode)
    m = SafetyMonitor(CONFIG, mode=mode)
    q = q_at((400.0, 0.0, 60.0))
    m.update(0.0, q)
    assert m.update(DT, q_at((400.0, 0.0, 45.0), seed=q)).kind == "workspace"     # 750 mm/s: only the fence
    assert [e["kind"] for e in m.report()["violations"]] == ["workspace"]
    assert m.report()["caps_off"] is True


def test_module_examples_run():
    import textwrap

    from arrc_bt import motion, safety

    for mod in (motion, safety):
        code = textwrap.dedent(mod.__doc__.split("::", 1)[1])
        exec(compile(code, f"{mod.__name__} docstring", "exec"), {})


def test_report_records_the_longest_gap_between_updates():
    m = SafetyMonitor(CONFIG)
    q = q_at((400.0, 0.0, 250.0))
    m.update(0.0, q)
    m.update(DT, q)
    m.update(DT + 0.5, q)
    rep = m.report()
    assert rep["max_update_gap_s"] == pytest.approx(0.5) and rep["check_interval_s"] == LIM.check_interval_s


def test_gated_retarget_checks_the_new_goal_and_continues_from_the_current_state():
    from arrc_bt.safety import gate_retarget

    traj = gate_linear(Q_HOME, kin.down_pose((450.0, 100.0, 250.0)), CONFIG)
    t = 0.5 * traj.duration
    with pytest.raises(Refusal, match=r"target z 20\.0 mm is below workspace z min 50\.0 mm"):
        gate_retarget(traj, t, kin.down_pose((450.0, 100.0, 20.0)), CONFIG)
    new = gate_retarget(traj, t, kin.down_pose((400.0, -50.0, 150.0)), CONFIG)
    assert np.allclose(new.joints_at(0.0), traj.joints_at(t), atol=1e-9)
    end = kin.fk(new.joints_at(new.duration), OFFSET)[:3, 3]
    assert np.linalg.norm(end - [400.0, -50.0, 150.0]) < 0.1


#: Every public name of the single module this package replaced: imports elsewhere keep working.
FORMER_SAFETY_NAMES = (
    "EmergencyResponse", "FENCE_STEP_MM", "GRIPPER_KINDS", "GraspMonitor", "GraspOutcome", "HardwareSpec", "NORMAL",
    "RATE_KINDS", "Refusal", "SAMPLE_TOL_MM", "SafetyMode", "SafetyModeError", "SafetyMonitor", "ToolEnvelope",
    "UF850_SPEC", "Violation", "check_gripper_command", "check_pose", "check_single_move", "check_tcp_in_workspace",
    "check_trajectory", "emergency_response", "gate_joint", "gate_linear", "gate_retarget", "plan_retreat",
)


def test_the_safety_package_keeps_every_name_of_the_former_module():
    import arrc_bt.safety as pkg

    assert [n for n in FORMER_SAFETY_NAMES if not hasattr(pkg, n) or n not in pkg.__all__] == []
