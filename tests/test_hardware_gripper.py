"""The Dynamixel gripper driver through the real dynamixel_sdk, against a Protocol 2.0 servo on a pty whose plant is
the twin's gripper (sim/emulators/dynamixel_bus.py)."""

import contextlib
import math
import shutil
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import yaml

pytest.importorskip("dynamixel_sdk")

from arrc_bt import kinematics as kin
from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, load_config
from arrc_bt.hardware.dynamixel import DynamixelGripper, GripperError, ServoLost
from arrc_bt.hardware.dynamixel_registers import needs_stuffing, stuffing_free, to_signed, to_unsigned, write_payload
from arrc_bt.sim.cell import make_sim_cell
from arrc_bt.sim.emulators.dynamixel_bus import DynamixelBusEmulator

pytestmark = pytest.mark.sim

CONFIG = load_config()
DT = CONFIG.robot.control.period_s
TCP = CONFIG.gripper.tcp_offset_mm
OPEN = CONFIG.gripper.stroke_mm[1]


@pytest.fixture(scope="module")
def twin():
    cell = make_sim_cell(CONFIG, "default", renderer="tiny")
    yield cell, threading.RLock()
    cell.close()


@pytest.fixture
def bus(twin):
    cell, lock = twin
    emu = DynamixelBusEmulator(cell, lock, CONFIG).start()
    yield emu
    emu.stop()


#: The emulator shares this process (and two cores with the rest of the machine): under heavy load its thread
#: can miss the SDK's ~36 ms reply budget a few times in a row (measured: 0.2 % of reads at load 11). Tests
#: that are not about silence allow more retries; those that are use the shipped two.
PATIENT_RETRIES = 6
PATIENT = replace(CONFIG, gripper=replace(CONFIG.gripper, servo=replace(CONFIG.gripper.servo,
                                                                           reply_retries=PATIENT_RETRIES)))


def gripper_on(cell, emu, config=None, **kw) -> DynamixelGripper:
    return DynamixelGripper.from_config(config or PATIENT, emu.port, clock=cell.clock.now, **kw)


def run(cell, lock, seconds: float, gripper=None, until=None):
    """Step the twin one control period at a time, reading the gripper each period as the runner would."""
    state = None
    for _ in range(max(1, round(seconds / DT))):
        with lock:
            cell.advance(DT)
        if gripper is not None:
            state = gripper.state()
            if until is not None and until(state):
                break
    return state


@contextlib.contextmanager
def block_in_jaws(cell, lock, width_mm: float = 40.0):
    """A static block between the finger pads, so a close squeezes something without moving the arm."""
    h = cell.handles
    with lock:
        pos, orn = pb.getLinkState(h.robot.body_id, h.robot.tcp_link, computeForwardKinematics=True,
                                   physicsClientId=h.client)[4:6]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.008, width_mm / 2000.0, 0.008],
                                        physicsClientId=h.client)
        body = pb.createMultiBody(0, shape, basePosition=pos, baseOrientation=orn, physicsClientId=h.client)
    try:
        yield
    finally:
        with lock:
            pb.removeBody(body, physicsClientId=h.client)


def config_copy(tmp_path: Path, change) -> Path:
    root = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, root)
    path = root / "gripper" / "gripper_config.yaml"
    data = yaml.safe_load(path.read_text())
    data["servo"]["reply_retries"] = PATIENT_RETRIES
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return root


# ------------------------------------------------------------------------------------------------ start-up


def test_start_pings_checks_the_model_and_configures_the_servo(twin, bus):
    cell, _ = twin
    g = gripper_on(cell, bus)
    try:
        info = g.info()
        assert info["model"] == "XL330-M288" and info["model_number"] == 1200 and info["firmware"] == 52
        assert info["operating_mode"] == 5                       # current-based position
        assert info["effort_limit"] == {"register": "current_limit", "value": CONFIG.gripper.servo.effort_limit}
        assert info["position_limits"] == [CONFIG.gripper.servo.position_closed, CONFIG.gripper.servo.position_open]
        assert info["hardware_error"] == "none" and bus.torque_on
        assert bus.register("Current Limit") == CONFIG.gripper.servo.effort_limit
        assert not bus.violations
    finally:
        g.close()


def test_another_model_on_the_bus_is_refused_by_name(twin):
    cell, lock = twin
    with DynamixelBusEmulator(cell, lock, CONFIG, model="MX-64") as emu:
        with pytest.raises(GripperError, match=r"ID 1 is MX-64 \(model number 311\), but gripper_config.yaml "
                                               r"servo.model is XL330-M288 \(1200\); refusing"):
            gripper_on(cell, emu)
        assert not emu.torque_on                                 # nothing was written


def test_no_servo_at_the_id_fails_fast_with_port_id_and_baud(twin):
    cell, lock = twin
    with DynamixelBusEmulator(cell, lock, CONFIG, servo_id=7) as emu:
        t0 = time.monotonic()
        with pytest.raises(ServoLost, match=rf"{emu.port}: no Dynamixel answers as ID 1 at 57600 bps "
                                            r"\(\[TxRxResult\] There is no status packet!\)"):
            gripper_on(cell, emu)
        assert time.monotonic() - t0 < 0.5


def test_a_missing_port_is_one_clear_error():
    with pytest.raises(GripperError, match=r"gripper port /dev/nonexistent-u2d2: cannot open it"):
        DynamixelGripper.from_config(CONFIG, "/dev/nonexistent-u2d2")


def test_values_the_model_cannot_take_are_config_errors(tmp_path):
    root = config_copy(tmp_path, lambda d: d["servo"].update(effort_limit=5000, position_open=5000))
    with pytest.raises(ConfigError, match=r"gripper_config.yaml: servo.position_open: 5000 is outside the "
                                          r"XL330-M288's position range \[0, 4095\]\n.*servo.effort_limit: 5000 "
                                          r"is above the XL330-M288's maximum 1750"):
        DynamixelGripper.from_config(load_config(root), "/dev/null")
    root = config_copy(tmp_path / "b", lambda d: d["servo"].update(model="XL331"))
    with pytest.raises(ConfigError, match=r"servo.model: unknown servo model 'XL331' \(known: XL330-M288, MX-64"):
        DynamixelGripper.from_config(load_config(root), "/dev/null")
    root = config_copy(tmp_path / "c", lambda d: d["servo"].update(baudrate=12345))
    with pytest.raises(ConfigError, match=r"servo.baudrate: 12345 is not a rate dynamixel-sdk accepts"):
        load_config(root)


# ------------------------------------------------------------------------------------------------ motion


def test_open_and_close_move_the_twins_fingers_and_read_back(twin, bus):
    cell, lock = twin
    g = gripper_on(cell, bus)
    try:
        g.command(20.0, 300, 30)
        s = run(cell, lock, 2.0, g, until=lambda s: abs(s.width_mm - 20.0) < 0.5 and not s.moving)
        assert cell.gripper.state().width_mm == pytest.approx(20.0, abs=0.5)
        assert s.width_mm == pytest.approx(cell.gripper.state().width_mm, abs=0.2)   # one pulse = 0.08 mm
        # Goal current = force x sdk_force_to_n x goal_effort_per_n, as the twin's force reads it back.
        assert bus.register("Goal Current", signed=True) == round(30 * 0.4 * 28.0)
        g.command(70.0, 100, 30)
        t0 = cell.clock.now()
        s = run(cell, lock, 3.0, g, until=lambda s: abs(s.width_mm - 70.0) < 0.5 and not s.moving)
        # Profile Velocity carries the speed: 100 SDK units = 50 mm/s of jaw, so 50 mm take about a second.
        assert 0.9 < cell.clock.now() - t0 < 1.4
        assert s.width_mm == pytest.approx(70.0, abs=0.5) and s.fault is None
    finally:
        g.close()


def test_commands_outside_the_stroke_or_caps_are_refused_not_clamped(twin, bus):
    cell, _ = twin
    g = gripper_on(cell, bus)
    try:
        for args, message in [((90.0, 100, 10), r"width_mm 90.0 is outside the stroke \[0.0, 85.0\] mm"),
                              ((40.0, 400, 10), r"speed 400 must be in \(0, 300.0\]"),
                              ((40.0, 100, 0), r"force 0 must be in \(0, 100.0\]"),
                              ((math.nan, 100, 10), r"width_mm must be a finite number")]:
            with pytest.raises(ValueError, match=message):
                g.command(*args)
    finally:
        g.close()


def test_torque_is_off_after_close(twin, bus):
    cell, _ = twin
    g = gripper_on(cell, bus)
    assert bus.torque_on
    g.close()
    assert not bus.torque_on
    g.close()                                                    # twice is fine


# ------------------------------------------------------------------------------------------------ faults


def test_an_injected_hardware_error_is_reported_and_the_jaws_open(twin, bus):
    cell, lock = twin
    g = gripper_on(cell, bus)
    try:
        g.command(30.0, 300, 30)
        run(cell, lock, 1.0, g)
        bus.inject_hardware_error(0x20)                          # overload: the servo drops its torque
        s = g.state()
        assert s.fault is not None and "hardware error overload" in s.fault and "status 0x20" in s.fault
        assert bus.register("Hardware Error Status") == 0 and bus.torque_on      # rebooted and re-enabled
        s = run(cell, lock, 2.0, g, until=lambda s: s.width_mm > OPEN - 1.0)
        assert cell.gripper.state().width_mm > OPEN - 1.0
        g.command(40.0, 300, 30)                                 # the next command clears the reported fault
        assert g.state().fault is None
    finally:
        g.close()


def test_a_latched_hardware_error_refuses_the_start_unless_a_reboot_is_asked(twin, bus):
    cell, _ = twin
    bus.inject_hardware_error(0x04)
    with pytest.raises(GripperError, match=r"hardware error at start: overheating \(status 0x04\)"):
        gripper_on(cell, bus)
    g = gripper_on(cell, bus, reboot_on_error=True)
    try:
        assert g.info()["hardware_error"] == "none" and bus.torque_on
    finally:
        g.close()


def test_a_servo_that_stops_answering_is_a_clear_fault_within_its_timeout(twin, bus):
    cell, _ = twin
    g = gripper_on(cell, bus, config=CONFIG)
    try:
        bus.silence()
        t0 = time.monotonic()
        s = g.state()
        elapsed = time.monotonic() - t0
        assert s.fault.startswith(f"gripper ID 1 on {bus.port} stopped answering: a read of moving, present_effort")
        assert "3 times ([TxRxResult] There is no status packet!" in s.fault
        wait = CONFIG.gripper.servo.reply_timeout_ms / 1000
        assert 3 * wait <= elapsed < 3 * wait + 0.1               # 3 tries of servo.reply_timeout_ms
        with pytest.raises(ServoLost):
            g.command(40.0, 100, 10)
        g.emergency_open()                                       # must not raise on an emergency
        bus.silence(False)
        g.command(40.0, 100, 10)                                 # back on the bus: found again
        assert g.state().fault is None
    finally:
        g.close()


def late_poll(port, stall_s: float) -> None:
    """The next poll of ``port`` after a write finds nothing, then its thread loses the CPU for ``stall_s``: the
    race a loaded host (or another thread holding the interpreter lock) makes, while the reply arrives."""
    read, state = port.readPort, {"armed": True}

    def poll(length):
        if state["armed"]:
            state["armed"] = False
            time.sleep(stall_s)                                  # nothing read: the reply stays in the buffer
            return b""
        return read(length)

    port.readPort = poll


def test_a_reply_that_came_while_the_driver_was_not_polling_is_read_not_thrown_away(twin, bus):
    """dynamixel-sdk reads, then checks its deadline: a thread held off between the two comes back past it with
    the reply waiting, and the SDK calls it a timeout (and its retry's clearPort throws the reply away). The
    driver's port looks again first, so a host's load costs no try; a silent servo still times out."""
    from dynamixel_sdk import PacketHandler, PortHandler

    cell, _ = twin
    stall = CONFIG.gripper.servo.reply_timeout_ms / 1000 + 0.02     # past any try's wait
    sdk, plain = PacketHandler(2.0), PortHandler(bus.port)
    assert plain.openPort() and plain.setBaudRate(CONFIG.gripper.servo.baudrate)
    try:
        late_poll(plain, stall)
        assert sdk.readTxRx(plain, 1, 132, 4)[1] == -3001        # the SDK alone: "no status packet"
    finally:
        plain.closePort()
    once = replace(CONFIG, gripper=replace(CONFIG.gripper, servo=replace(CONFIG.gripper.servo, reply_retries=0)))
    g = gripper_on(cell, bus, config=once)
    try:
        before = bus.packets
        late_poll(g._port, stall)
        s = g.state()
        assert s.fault is None and bus.packets == before + 1     # one try, its reply read
        bus.silence()
        t0 = time.monotonic()
        assert "stopped answering" in g.state().fault           # nothing waiting: a timeout as before
        assert time.monotonic() - t0 < CONFIG.gripper.servo.reply_timeout_ms / 1000 + 0.05
    finally:
        bus.silence(False)
        g.close()


def test_a_servo_whose_replies_the_host_delivers_late_is_still_answering(twin, bus):
    """On a loaded host the kernel's tty worker delivered requests to the emulated servo up to 124 ms after the
    SDK wrote them (a USB adapter's replies take the same path): three tries of the SDK's ~36 ms lost a servo
    that was answering. One try waits ``servo.reply_timeout_ms``; a silent servo is reported after the tries."""
    cell, _ = twin
    handle, late = bus._handle, 0.12

    def late_handle(packet):
        time.sleep(late)                                          # the request reached the servo late
        return handle(packet)

    g = gripper_on(cell, bus, config=CONFIG)                      # the shipped retries and wait
    try:
        bus._handle = late_handle
        t0 = time.monotonic()
        s = g.state()
        assert s.fault is None and late <= time.monotonic() - t0 < CONFIG.gripper.servo.reply_timeout_ms / 1000
        assert s.width_mm == pytest.approx(g.state().width_mm, abs=0.5)
    finally:
        bus._handle = handle
        g.close()


def test_a_corrupt_status_packet_is_retried_transparently(twin, bus):
    cell, _ = twin
    g = gripper_on(cell, bus, config=CONFIG)
    try:
        before = bus.packets
        bus.corrupt_replies(1)
        s = g.state()
        assert s.fault is None and bus.packets == before + 2     # one corrupt reply, one retry
        bus.corrupt_replies(3)                                   # more than the retries: reported, not raised
        s = g.state()
        assert "[TxRxResult] Incorrect status packet!" in s.fault
    finally:
        g.close()


def test_overload_by_load_opens_the_jaws(tmp_path, twin, bus):
    cell, lock = twin
    config = load_config(config_copy(tmp_path, lambda d: d["servo"].update(overload_load=40.0)))
    g = gripper_on(cell, bus, config=config)
    try:
        with block_in_jaws(cell, lock):
            g.command(0.0, 300, 30)
            s = run(cell, lock, 1.0, g)
            assert s.fault is None and s.load == pytest.approx(30.0, abs=3.0)
            g.command(0.0, 300, 60)                              # squeeze harder: load ~60 > 40
            t0 = cell.clock.now()
            s = run(cell, lock, 1.5, g, until=lambda s: s.fault is not None)
            assert "overload: load" in s.fault and "above servo.overload_load 40" in s.fault
            assert config.gripper.servo.overload_s <= cell.clock.now() - t0 < config.gripper.servo.overload_s + 0.3
        run(cell, lock, 1.0, g)
        assert cell.gripper.state().width_mm > OPEN - 1.0
    finally:
        g.close()


def test_a_stall_without_load_opens_the_jaws(twin, bus, monkeypatch):
    cell, lock = twin
    g = gripper_on(cell, bus)
    try:
        g.command(10.0, 300, 30)
        run(cell, lock, 1.0, g)
        frozen = cell.gripper.command
        monkeypatch.setattr(cell.gripper, "command", lambda *a: None)    # a stripped gear: the goal is ignored
        g.command(60.0, 300, 30)
        s = run(cell, lock, CONFIG.gripper.servo.stall_s + 0.5, g, until=lambda s: s.fault is not None)
        assert s.fault is not None and "stall: jaws at pulse" in s.fault and "no progress and no load" in s.fault
        monkeypatch.setattr(cell.gripper, "command", frozen)
    finally:
        g.close()


# ------------------------------------------------------------------------------------------------ wire values


def test_sync_and_bulk_instructions_are_answered_as_the_sdk_sends_them(twin, bus):
    """GroupSyncWrite/Read and GroupBulkWrite/Read of the real SDK against the emulator (one servo on the bus):
    what a write sets, a read returns; a read naming only an absent ID gets no reply."""
    from dynamixel_sdk import GroupBulkRead, GroupBulkWrite, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

    sid, ok = CONFIG.gripper.servo.id, 0
    port, sdk = PortHandler(bus.port), PacketHandler(2.0)
    assert port.openPort() and port.setBaudRate(CONFIG.gripper.servo.baudrate)
    try:
        write = GroupSyncWrite(port, sdk, 116, 4)                          # Goal Position
        assert write.addParam(sid, list((2100).to_bytes(4, "little"))) and write.txPacket() == ok
        read = GroupSyncRead(port, sdk, 116, 4)                            # (no reply to a write: read it back)
        assert read.addParam(sid) and read.txRxPacket() == ok and read.getData(sid, 116, 4) == 2100
        assert bus.register("Goal Position") == 2100
        bulk_write = GroupBulkWrite(port, sdk)                             # Profile Velocity
        assert bulk_write.addParam(sid, 112, 4, list((37).to_bytes(4, "little"))) and bulk_write.txPacket() == ok
        bulk = GroupBulkRead(port, sdk)
        assert bulk.addParam(sid, 112, 4) and bulk.addParam(sid + 1, 132, 4) is True
        assert bulk.txRxPacket() != ok                                     # ID sid+1 is not on the bus
        bulk.removeParam(sid + 1)
        assert bulk.txRxPacket() == ok and bulk.getData(sid, 112, 4) == 37 == bus.register("Profile Velocity")
        absent = GroupSyncRead(port, sdk, 132, 4)
        assert absent.addParam(sid + 1) and absent.txRxPacket() == -3001
    finally:
        port.closePort()


def test_signed_values_are_converted():
    assert to_signed(4294836223, 4) == -131073 and to_signed(65280, 2) == -256 and to_signed(300, 2) == 300
    assert to_unsigned(-256, 2) == 65280 and to_signed(to_unsigned(-7, 4), 4) == -7


def test_the_squeeze_reads_back_as_a_positive_load_from_a_negative_current(twin, bus):
    cell, lock = twin
    g = gripper_on(cell, bus)
    try:
        with block_in_jaws(cell, lock):
            g.command(0.0, 300, 50)
            s = run(cell, lock, 1.5, g)
            assert s.width_mm == pytest.approx(40.0, abs=2.0)
            assert bus.register("Present Current", signed=True) < -100   # closing pulls the pulse count down
            assert s.load == pytest.approx(cell.gripper.state().load, abs=1.0) and s.load > 30
    finally:
        g.close()


def test_stuffing_prone_values_are_avoided_and_the_sdk_would_not_stuff_them(twin, bus):
    from dynamixel_sdk import PacketHandler

    assert needs_stuffing(write_payload(116, 4, to_unsigned(-131073, 4)))      # bytes FF FF FD FF
    safe = stuffing_free(116, 4, -131073, signed=True, tolerance=3)
    assert abs(safe + 131073) == 1 and not needs_stuffing(write_payload(116, 4, to_unsigned(safe, 4)))
    with pytest.raises(ValueError, match="would need byte stuffing"):
        stuffing_free(116, 4, -131073, signed=True, tolerance=0)
    # The SDK's own addStuffing agrees that the chosen packet needs nothing inserted.
    packet = [0xFF, 0xFF, 0xFD, 0x00, 1, 9, 0, *write_payload(116, 4, to_unsigned(safe, 4)), 0, 0]
    assert PacketHandler(2.0).addStuffing(list(packet))[5] == 9
    cell, _ = twin
    g = gripper_on(cell, bus)
    try:
        g.command(0.0, 300, 20)
        g.command(OPEN, 300, 20)
        assert not bus.violations                                # every packet on the bus was well-formed
    finally:
        g.close()


def test_the_emulator_drops_an_unstuffed_packet_as_a_servo_would(twin, bus):
    from dynamixel_sdk import PacketHandler, PortHandler

    port = PortHandler(bus.port)
    port.openPort()
    port.setBaudRate(57600)
    try:
        result, _ = PacketHandler(2.0).write4ByteTxRx(port, 1, 116, -131073)
        assert result == -3001 and len(bus.violations) == 1
    finally:
        port.closePort()


# ------------------------------------------------------------------------------------------------ MX-28


def test_mx28_runs_in_position_mode_with_pwm_limit_and_present_load(tmp_path, twin):
    cell, lock = twin
    root = config_copy(tmp_path, lambda d: d["servo"].update(model="MX-28", effort_limit=600, goal_effort_per_n=5.0,
                                                             present_effort_per_n=4.0))
    config = load_config(root)
    with DynamixelBusEmulator(cell, lock, config) as emu:
        g = gripper_on(cell, emu, config=config)
        try:
            info = g.info()
            assert info["model"] == "MX-28" and info["operating_mode"] == 3
            assert info["effort_limit"] == {"register": "pwm_limit", "value": 600}
            assert emu.register("PWM Limit") == 600
            with block_in_jaws(cell, lock):
                g.command(0.0, 300, 50)
                s = run(cell, lock, 1.5, g)
            assert emu.register("Goal PWM", signed=True) == round(50 * 0.4 * 5.0)
            assert emu.register("Present Load", signed=True) < 0     # address 126 is load, 0.1 % units
            assert s.load == pytest.approx(cell.gripper.state().load, abs=1.5) and s.load > 30
        finally:
            g.close()


# ------------------------------------------------------------------------------------------------ a real grasp


def _joint_move(cell, lock, q1: np.ndarray, seconds: float, gripper) -> None:
    q0 = cell.arm.joint_positions()
    n = round(seconds / DT)
    for i in range(1, n + 1):
        with lock:
            cell.arm.command_joints(q0 + (q1 - q0) * i / n)
        run(cell, lock, DT, gripper)


def _line(cell, lock, goal: np.ndarray, gripper, speed_mm_s: float = 80.0) -> None:
    q = cell.arm.joint_positions()
    start = kin.fk(q, TCP)
    n = max(1, math.ceil(np.linalg.norm(goal[:3, 3] - start[:3, 3]) / (speed_mm_s * DT)))
    for i in range(1, n + 1):
        T = goal.copy()
        T[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * i / n
        q = kin.ik(T, q, TCP).q
        with lock:
            cell.arm.command_joints(q)
        run(cell, lock, DT, gripper)
    run(cell, lock, 10 * DT, gripper)


def test_a_grasp_on_a_real_object_is_detected_and_an_over_squeeze_opens_the_jaws(tmp_path):
    config = load_config(config_copy(tmp_path, lambda d: d["servo"].update(overload_load=75.0)))
    cell, lock = make_sim_cell(config, "default", renderer="tiny"), threading.RLock()
    try:
        with DynamixelBusEmulator(cell, lock, config) as emu:
            g = gripper_on(cell, emu, config=config)
            try:
                gt = cell.ground_truth
                spec = gt.spec("box")
                grasp = gt.object_T("box") @ spec.grasp_in_object()
                above = grasp.copy()
                above[2, 3] += 120.0
                high = grasp.copy()
                high[2, 3] += 220.0
                g.command(min(spec.grasp.width_mm + 30.0, OPEN), 300, 50)
                _joint_move(cell, lock, kin.ik(high, cell.arm.joint_positions(), TCP).q, 3.0, g)
                _line(cell, lock, above, g, 100.0)
                _line(cell, lock, grasp, g)
                assert not g.grasped()
                g.command(0.0, 200, 60)
                s = run(cell, lock, 2.0, g, until=lambda s: g.grasped())
                assert g.grasped() and s.fault is None
                assert s.width_mm == pytest.approx(spec.grasp.width_mm, abs=3.0)
                assert s.load >= CONFIG.gripper.grasp_min_load
                _line(cell, lock, above, g)
                assert gt.held("box") and gt.lifted("box", 80.0) and g.grasped()
                g.command(0.0, 200, 95)                          # squeeze harder than servo.overload_load allows
                s = run(cell, lock, 1.5, g, until=lambda s: s.fault is not None)
                assert s.fault is not None and "overload: load" in s.fault and "above servo.overload_load 75" in s.fault
                run(cell, lock, 1.0, g)
                assert cell.gripper.state().width_mm > OPEN - 1.0 and not gt.held("box")
            finally:
                g.close()
    finally:
        cell.close()
