"""The hardware cell end to end: the same compiled tree, gates and monitor through the three real SDKs
(xarm-python-sdk over loopback TCP, dynamixel-sdk over a pty, pyrealsense2 on a software device) against
emulators whose physics is the twin, judged by the twin's ground truth.

The twin runs in its own process, in lockstep with the servo stream (one control period of physics per
setpoint), so the outcome does not depend on how busy the machine is; the stream itself runs on the wall
clock. Port 502 on a loopback address needs root (CI runs as root).
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, run_task

ROOT = Path(__file__).resolve().parent.parent
PAPER_PLAN = ROOT / "examples" / "plans" / "screwdriver_to_tray.json"

pytestmark = [
    pytest.mark.sim,
    pytest.mark.realtime,            # run alone by make test: a loaded machine makes late ticks, not our code
    pytest.mark.skipif(os.geteuid() != 0, reason="port 502 on loopback needs root"),
    pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("xarm", "dynamixel_sdk", "pyrealsense2")),
                       reason="the hardware SDKs are not installed (pip install 'arrc-bt[hardware]')"),
]


@pytest.fixture(scope="module")
def config():
    """The shipped config, as a lab runs it: ``servo.reply_retries`` 2. Until the driver's port looked again
    before a timeout (``arrc_bt.hardware.dynamixel.port_handler``), these tests needed 55 on a loaded machine:
    replies that had arrived while the SDK's thread waited for the CPU or the interpreter lock counted as
    timeouts, and at load 11 the shipped 2 lost the gripper 1.5 s into the pick-and-place."""
    return load_config()


def emulated(config, scene="default"):
    from arrc_bt.hardware.emulated import EmulatorProcess

    return EmulatorProcess(config, scene=scene, realtime=False)


def run(config, em, tmp_path, plan, **options):
    opts = RunOptions(backend="xarm", robot_ip=em.robot_ip, gripper_port=em.gripper_port, camera="emulated",
                      plan_file=plan, record_dir=tmp_path / f"run-{time.monotonic_ns()}", **options)
    lines: list[str] = []
    return run_task(config, opts, say=lines.append), lines


def short_plan(tmp_path, wait_s: float = 0.0) -> Path:
    path = tmp_path / "rise.json"
    wait = [{"action": "WAIT", "params": {"duration_sec": wait_s, "timeout_sec": wait_s + 5}}] if wait_s else []
    path.write_text(json.dumps({"goal": "rise and come home", "steps": [
        {"action": "RETREAT_Z", "params": {"distance_mm": 60, "speed_mm_s": 40, "timeout_sec": 10}}, *wait,
        {"action": "GO_HOME", "params": {"joint_speed_deg_s": 20, "timeout_sec": 20}}]}), encoding="utf-8")
    return path


@pytest.mark.parametrize("scene", ["default", "occluded_screwdriver"])
def test_the_papers_pick_and_place_succeeds_through_the_real_sdks(config, tmp_path, scene):
    """The occluded case's sweep ends at -y here (fp32 joints read back), so the arc scan finds the tag from its
    RIGHT view, the shelf's back: RETREAT_Z draws the screwdriver out through its own former volume
    (tests/test_retreat_overhang.py; the LEFT view is the plain twin's shipped run)."""
    em = emulated(config, scene)
    try:
        outcome, _ = run(config, em, tmp_path, PAPER_PLAN)
        assert outcome.success, outcome.reason
        assert em.truth.in_tray("screwdriver", "tray"), em.truth.object_pose("screwdriver")
        assert not em.truth.held("screwdriver")
        summary = outcome.summary
        assert summary["backend"] == "xarm" and summary["ground_truth"] == {}    # the run itself knows no truth
        assert summary["safety"]["violations"] == []
        # shaped control.joint_speed_headroom under the cap, a late reading's catch-up stays under the cap itself
        # (shaped at the cap, J6 read 31.5 deg/s here under load: over it by the whole measurement tolerance)
        assert summary["safety"]["peak_joint_speed_deg_s"] <= config.robot.limits.max_joint_speed_deg_s
        if scene == "occluded_screwdriver":                                      # the arc scan found it
            events = [json.loads(x) for x in (outcome.record_dir / "events.jsonl").read_text().splitlines()]
            assert any(e.get("event") == "action_start" and e.get("action") == "SCAN_ARC" for e in events)
        periods = em.emulators.xarm.setpoint_periods()                           # what the controller received
        assert np.median(periods) == pytest.approx(config.robot.control.period_s, rel=0.15)
        assert em.emulators.bus.violations == []                                 # no unstuffed packet went out
        if scene == "default":
            assert_connect_facts(config, em, outcome)
    finally:
        em.close()


def assert_connect_facts(config, em, outcome) -> None:
    """summary.json names what the devices said at connect, and the published schema admits it."""
    from arrc_bt.record_schema import load_record

    facts = json.loads((outcome.record_dir / "summary.json").read_text())["cell"]
    x = facts["xarm"]
    assert x["ip"] == em.robot_ip and x["firmware"] == "2.6.0" and x["device_type"] == 12
    assert x["sdk_version"][0].isdigit() and x["kinematics_error_mm"] < 1.0
    ws = config.limits.workspace_mm                                   # the fences as the controller read them back
    assert x["fences"]["boundary_mm"] == [ws.x[1], ws.x[0], ws.y[1], ws.y[0], ws.z[1], ws.z[0]]
    assert x["fences"]["tcp_speed_mm_s"] == pytest.approx(config.limits.max_tcp_speed_mm_s, abs=0.01)
    assert facts["gripper"]["model"] == config.gripper.servo.model and facts["gripper"]["firmware"] == 52
    assert facts["gripper"]["port"] == em.gripper_port
    assert facts["camera"]["serial"] == em.emulators.camera.serial and facts["camera"]["firmware"]
    assert load_record(outcome.record_dir, trace_step=100)["summary"]["cell"] == facts


@pytest.fixture(scope="module")
def shared(config):
    em = emulated(config)
    yield em
    em.close()


@pytest.fixture()
def em(shared):
    shared.emulators.xarm.reset()
    shared.twin.home()
    return shared


@pytest.mark.parametrize("fault, said", [
    (lambda em: em.emulators.xarm.inject_error(22, after_setpoints=25), "controller error 22 (self-collision"),
    (lambda em: em.emulators.xarm.inject_error(35, after_setpoints=25), "controller error 35 (safety boundary"),
])
def test_a_controller_error_mid_move_stops_the_arm_with_the_reason_and_a_complete_record(config, em, tmp_path,
                                                                                         fault, said):
    fault(em)
    outcome, _ = run(config, em, tmp_path, short_plan(tmp_path))
    assert not outcome.success
    assert said in outcome.reason and "set_servo_angle_j returned 1" in outcome.reason
    record = outcome.record_dir
    summary = json.loads((record / "summary.json").read_text())
    assert summary["status"] == "FAILURE" and said in summary["reason"]
    events = [json.loads(x)["event"] for x in (record / "events.jsonl").read_text().splitlines()]
    assert "violation" in events and "arm_fault_cleared" in events           # the retreat tried, and was refused
    assert "cannot retreat: the arm fault does not clear" in json.dumps(summary["failures"])
    assert em.emulators.xarm.state == 4                                       # the controller is stopped
    assert (record / "trace.csv").read_text().count("\n") > 25


def when_moving(em, fault) -> None:
    """Inject ``fault`` once the arm has begun to move (after connect and start-up, whatever they took)."""
    import threading

    def watch() -> None:
        deadline = time.monotonic() + 60
        while em.emulators.xarm.moving_setpoints < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        fault()

    threading.Thread(target=watch, daemon=True).start()


def test_a_controller_that_stops_answering_ends_in_a_safe_stop(config, em, tmp_path):
    when_moving(em, em.emulators.xarm.silence)
    try:
        outcome, _ = run(config, em, tmp_path, short_plan(tmp_path))
    finally:
        em.emulators.xarm.silence(False)
    assert not outcome.success and "the controller stopped answering" in outcome.reason
    assert json.loads((outcome.record_dir / "summary.json").read_text())["status"] == "FAILURE"


def test_the_report_stream_stopping_ends_in_a_safe_stop(config, em, tmp_path):
    when_moving(em, em.emulators.xarm.stop_reports)
    try:
        outcome, _ = run(config, em, tmp_path, short_plan(tmp_path, wait_s=10.0))   # the SDK needs ~4 s to notice
    finally:
        em.emulators.xarm.stop_reports(False)
    assert not outcome.success and "report stream (port 30002) stopped" in outcome.reason


def test_a_gripper_that_stops_answering_ends_in_a_safe_stop(config, em, tmp_path):
    when_moving(em, em.emulators.bus.silence)
    try:
        outcome, _ = run(config, em, tmp_path, short_plan(tmp_path))
    finally:
        em.emulators.bus.silence(False)
    assert not outcome.success and "gripper" in outcome.reason and "stopped answering" in outcome.reason
    assert json.loads((outcome.record_dir / "summary.json").read_text())["safety"]["violations"]


def test_a_camera_dropout_fails_the_look_with_the_cameras_reason_and_the_run_exits_1(config, em, tmp_path, capsys):
    from arrc_bt.cli import main
    from arrc_bt.record_schema import load_record

    plan = tmp_path / "scan.json"
    plan.write_text(json.dumps({"goal": "find the screwdriver", "steps": [
        {"action": "SCAN_AREA", "params": {"target": "screwdriver", "strategy": "horizontal", "timeout_sec": 20}}]}),
        encoding="utf-8")
    when_moving(em, em.emulators.camera.drop)                  # frames stop on the way to the first view
    record = tmp_path / "record"
    try:
        code = main(["--config", str(config.root), "run", "--plan", str(plan), "--cell", "xarm", "--robot-ip",
                     em.robot_ip, "--gripper-port", em.gripper_port, "--camera", "emulated", "--record", str(record)])
    finally:
        em.emulators.camera.drop(False)
    assert code == 1
    summary = json.loads((record / "summary.json").read_text())
    assert summary["status"] == "FAILURE"
    said = f"SCAN_HORIZONTAL: camera {em.emulators.camera.serial}: no colour/depth pair within"
    assert said in summary["reason"] and said in capsys.readouterr().out      # the camera's own words
    doc = load_record(record)                                                 # complete, and the schema's
    assert doc["complete"] and summary["safety"]["violations"] == []
    failures = [e for e in doc["events"] if e["event"] == "failure"]
    assert failures and all(e["kind"] == "failed" and "no colour/depth pair" in e["reason"] for e in failures)
    retreat = [e for e in doc["events"] if e.get("action") == "EMERGENCY_RETREAT" and e["event"] == "action_end"]
    assert [e["status"] for e in retreat] == ["SUCCESS"]                      # held, then rose to the safe height
    assert em.emulators.xarm.state == 4                                       # stopped when the cell closed


def test_dry_run_connects_checks_and_renders_but_moves_nothing(config, em, tmp_path):
    q0 = np.asarray(em.twin.request("snapshot")[0])
    outcome, lines = run(config, em, tmp_path, PAPER_PLAN, dry_run=True)
    assert outcome.success and outcome.summary["status"] == "DRY_RUN" and outcome.summary["ticks"] == 0
    assert "nothing moved" in outcome.reason
    assert any("SCAN_HORIZONTAL" in line for line in lines)                   # the tree was rendered
    assert em.emulators.xarm.servoj_times == [] and not em.emulators.xarm.enabled
    assert em.emulators.xarm.reduced["on"] == 1                               # but the fences were checked
    from arrc_bt.record_schema import load_record

    facts = load_record(outcome.record_dir)["summary"]["cell"]                # a DRY_RUN record the schema reads
    assert facts["dry_run"] is True and facts["xarm"]["fences"]["reduced_mode"] is True
    assert np.allclose(em.twin.request("snapshot")[0], q0)


def test_doctor_reports_the_emulated_cell_within_two_seconds(config, em, capsys):
    from arrc_bt.cli import main

    assert main(["--config", str(config.root), "doctor", "--robot-ip", em.robot_ip,
                 "--gripper-port", em.gripper_port, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["elapsed_s"] < 2.0
    assert report["sdk"]["xarm-python-sdk"][0].isdigit() and report["sdk"]["dynamixel-sdk"][0].isdigit()
    x = report["xarm"]
    assert x["firmware"] == "2.6.0" and x["device_type"] == 12 and x["error"] == "0 (no error)"
    assert x["tcp_boundary_mm"] == [650, 150, 300, -300, 500, 50] and x["reduced_tcp_speed_mm_s"] == 150.0
    assert report["gripper"]["model_number"] == 1200 and report["cameras"] == []


def test_bad_hardware_options_are_usage_errors(config, capsys):
    from arrc_bt.cli import main

    assert main(["run", "--plan", str(PAPER_PLAN), "--cell", "xarm", "--robot-ip", "127.0.0.9"]) == 2
    assert "--cell xarm needs --gripper-port, --camera" in capsys.readouterr().err
    assert main(["run", "--plan", str(PAPER_PLAN), "--robot-ip", "127.0.0.9"]) == 2
    assert "add --cell xarm" in capsys.readouterr().err
    assert main(["run", "--plan", str(PAPER_PLAN), "--cell", "xarm", "--robot-ip", "127.0.0.254",
                 "--gripper-port", "/dev/null", "--camera", "x"]) == 2
    assert "cannot reach the xArm controller at 127.0.0.254:502" in capsys.readouterr().err


def test_the_camera_may_come_from_camera_yaml_instead_of_the_command_line(tmp_path, capsys):
    """A lab names its camera once, in ``camera.yaml: device.serial``; ``--camera`` is then optional."""
    from arrc_bt.cli import main

    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    path = folder / "camera.yaml"
    text = path.read_text(encoding="utf-8")
    assert "  serial: null" in text
    path.write_text(text.replace("  serial: null", '  serial: "123456789012"'), encoding="utf-8")
    args = ["run", "--plan", str(PAPER_PLAN), "--cell", "xarm", "--robot-ip", "127.0.0.254", "--gripper-port",
            "/dev/null"]
    assert main(args) == 2
    assert "--cell xarm needs --camera (or camera.yaml: device.serial)" in capsys.readouterr().err
    assert main(["--config", str(folder), *args]) == 2                  # past the options, to the controller
    err = capsys.readouterr().err
    assert "needs" not in err and "cannot reach the xArm controller at 127.0.0.254:502" in err
