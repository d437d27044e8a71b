"""The xArm adapter through the real xarm-python-sdk against the controller emulator on loopback.

The SDK is not patched: the emulator listens on its own 127.0.0.N on the SDK's fixed ports (502/30002),
which needs root (CI runs as root); elsewhere these tests are skipped with the reason. The twin runs in
lockstep (one control period of physics per setpoint) in this process.
"""

from __future__ import annotations

import os
import socket
import time

import numpy as np
import pytest

from arrc_bt.config import load_config
from arrc_bt.hardware.codes import XArmError, controller_error_meaning, describe_call, sdk_code_meaning
from arrc_bt.hardware.settings import XArmSettings
from arrc_bt.hardware.xarm import Fences, connect_xarm

pytestmark = [pytest.mark.sim, pytest.mark.skipif(os.geteuid() != 0, reason="port 502 on loopback needs root")]

FAST = XArmSettings(connect_timeout_s=1.5, command_timeout_s=0.25, silent_after_s=0.6)


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def emulators(config):
    from arrc_bt.sim.emulators import start_emulators

    em = start_emulators(config, realtime=False, devices=())
    yield em
    em.close()


@pytest.fixture()
def emu(emulators):
    emulators.xarm.reset()
    emulators.xarm.fence_readback.clear()
    emulators.xarm.tcp_offset = [*emulators.twin.config.gripper.tcp_offset_mm, 0.0, 0.0, 0.0]
    return emulators


def connect(config, emu, **kw):
    return connect_xarm(config, emu.robot_ip, settings=kw.pop("settings", FAST), **kw)


def test_connects_quietly_fences_the_controller_and_agrees_on_kinematics(config, emu, capsys):
    before = socket.getdefaulttimeout()
    arm = connect(config, emu)
    try:
        info = arm.info
        assert (info.device_type, info.axes, info.firmware) == (12, 6, (2, 6, 0))
        assert info.fences == Fences.from_config(config)               # read back from the controller
        assert emu.xarm.reduced["on"] == 1 and emu.xarm.reduced["fence"] == 1
        assert emu.xarm.reduced["boundary"] == [650, 150, 300, -300, 500, 50]
        assert info.kinematics_error_mm < 0.1 and info.kinematics_error_deg < 0.01
        assert (emu.xarm.state, emu.xarm.mode, emu.xarm.enabled) == (2, 1, True) or emu.xarm.state == 1
        assert arm.api._arm._forbid_uds is True                        # the /tmp/xarmcontroller_uds_* override
        assert any("ROBOT_IP" in line for line in info.sdk_output)     # what the SDK printed went to the log
    finally:
        arm.close()
    assert socket.getdefaulttimeout() == before                        # the SDK's process-wide 1 s undone
    assert "ROBOT_IP" not in capsys.readouterr().out


def test_setpoints_move_the_twins_arm_at_the_control_rate(config, emu):
    arm = connect(config, emu)
    try:
        q0 = arm.joint_positions()
        target = q0 + np.radians([3.0, 0, 0, 0, 0, 0])
        for i in range(1, 31):                                          # 0.1 deg per period: 6 deg/s
            arm.command_joints(q0 + (target - q0) * i / 30)
            assert arm.next_tick(1.0) is not None
        for _ in range(10):
            arm.next_tick(1.0)
        assert np.allclose(arm.joint_positions(), target, atol=np.radians(0.05))
        assert arm.fault() is None
        periods = emu.xarm.setpoint_periods()
        assert len(periods) >= 35 and np.median(periods) == pytest.approx(config.robot.control.period_s, rel=0.2)
    finally:
        arm.close()
    assert emu.xarm.state == 4                                          # close stops the arm


def test_a_fence_the_controller_does_not_hold_refuses(config, emu):
    emu.xarm.fence_readback.update({"tcp_speed": 100.0})               # a controller that caps it lower
    with pytest.raises(XArmError, match=r"fences differ .*TCP speed cap 100 mm/s \(wanted 150\)"):
        connect(config, emu)
    assert not emu.xarm.enabled                                         # refused before any motion


def test_a_wrong_tcp_offset_on_the_controller_refuses(config, emu):
    emu.xarm.tcp_offset = [0.0, 0.0, 150.0, 0.0, 0.0, 0.0]
    with pytest.raises(XArmError, match=r"22\.0 mm .*controller TCP offset \[0\.0, 0\.0, 150\.0\]; refusing"):
        connect(config, emu)
    assert not emu.xarm.enabled


def test_a_controller_error_at_start_refuses_unless_the_operator_clears_it(config, emu):
    emu.xarm.inject_error(22)
    with pytest.raises(XArmError, match=r"controller error 22 \(self-collision.*--clear-errors"):
        connect(config, emu)
    arm = connect(config, emu, clear_errors=True)
    try:
        assert emu.xarm.error == 0 and arm.fault() is None
    finally:
        arm.close()


def test_a_silent_controller_is_refused_within_the_connect_timeout(config, emu):
    emu.xarm.silence()
    t = time.monotonic()
    with pytest.raises(XArmError, match=r"did not answer GET_VERSION within 1\.5 s"):
        connect(config, emu)
    assert time.monotonic() - t < 3.0                                   # not the SDK's ~212 s


def test_nothing_listening_is_said_at_once(config):
    with pytest.raises(XArmError, match=r"cannot reach the xArm controller at 127\.0\.0\.254:502"):
        connect_xarm(config, "127.0.0.254", settings=FAST)
    with pytest.raises(XArmError, match=r"IPv4 address"):
        connect_xarm(config, "xarm.local", settings=FAST)


@pytest.mark.parametrize("code", [22, 35])
def test_a_controller_error_mid_move_stops_the_stream_with_the_call_code_and_meaning(config, emu, code):
    arm = connect(config, emu)
    try:
        q0 = arm.joint_positions()
        emu.xarm.inject_error(code, after_setpoints=10)
        for i in range(60):
            arm.command_joints(q0 + np.radians([0.1 * i, 0, 0, 0, 0, 0]))
            arm.next_tick(0.5)
            if arm.fault():
                break
        fault = arm.fault()
        assert fault and "set_servo_angle_j" in fault and "returned 1" in fault
        assert f"controller error {code} ({controller_error_meaning(code)})" in fault
        sent = len(emu.xarm.servoj_times)
        time.sleep(0.2)
        assert len(emu.xarm.servoj_times) == sent                       # nothing more is sent after a fault
        assert emu.xarm.state == 4
    finally:
        arm.close()


def test_recovery_only_when_the_operator_allowed_it(config, emu):
    for allowed in (False, True):
        emu.xarm.reset()
        arm = connect(config, emu, clear_errors=allowed)
        try:
            emu.xarm.inject_error(31)
            arm.command_joints(arm.joint_positions())
            deadline = time.monotonic() + 2.0
            while not arm.fault() and time.monotonic() < deadline:
                arm.next_tick(0.5)
            arm.clear_fault()
            assert (arm.fault() is None) is allowed
            assert (emu.xarm.error == 0) is allowed
        finally:
            arm.close()


def test_a_controller_that_stops_answering_faults_after_the_silence_allowance(config, emu):
    arm = connect(config, emu)
    try:
        emu.xarm.silence()
        t = time.monotonic()
        while not arm.fault() and time.monotonic() - t < 5.0:
            arm.next_tick(0.5)
        assert "stopped answering" in (arm.fault() or "") and "returned 3 (no reply" in arm.fault()
        assert time.monotonic() - t < FAST.silent_after_s + 1.5
    finally:
        emu.xarm.silence(False)
        arm.close()


def test_the_report_stream_stopping_is_a_fault(config, emu):
    arm = connect(config, emu)
    try:
        emu.xarm.stop_reports()
        t = time.monotonic()
        while not arm.fault() and time.monotonic() - t < 8.0:
            arm.next_tick(0.5)
        assert "report stream (port 30002) stopped" in (arm.fault() or "")
    finally:
        emu.xarm.stop_reports(False)
        arm.close()


def test_sdk_return_codes_and_controller_codes_are_kept_apart():
    assert sdk_code_meaning(9).startswith("the arm is not ready")
    assert controller_error_meaning(9) != sdk_code_meaning(9)          # 9 means something else to the controller
    text = describe_call("set_mode(1)", 1, error=24)
    assert text == ("set_mode(1) returned 1 (the controller has an uncleared error): controller error 24 "
                    "(speed exceeds the limit)")
    assert describe_call("get_position()", 3) == "get_position() returned 3 (no reply from the controller within " \
                                                 "the timeout)"
