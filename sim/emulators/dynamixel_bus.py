"""A Dynamixel Protocol 2.0 bus on a pseudo-terminal whose servo is the twin's gripper.

The real ``dynamixel_sdk`` opens :attr:`DynamixelBusEmulator.port` as if it were a U2D2 and exchanges real
packets with a servo emulated here: header, CRC-16, byte stuffing on replies, status error byte, control table
with EEPROM write-locked while torque is on and read-only present values. The control table's layout is not
ours: it is read from the tables ROBOTIS ships with the SDK (``dynamixel_easy_sdk/control_table/*.model``), so
a wrong address in the driver's own table (``config/gripper/servo_models.yaml``) shows up as a wrong reading.

The servo's plant is the twin's gripper: Goal Position, Profile Velocity and Goal Current (Goal PWM on the
MX-28) become a :meth:`SimGripper.command`, and Present Position / Current (Load) / Moving are read from
its state, always under ``lock`` (the twin's RLock around every PyBullet call). The mapping uses the same
gripper config the driver does (pulses at the stroke's ends, effort units per newton), which is what the
mechanism would be on the bench.

Faults: :meth:`inject_hardware_error` (overload and friends: alert bit on every status, torque off until a
reboot), :meth:`silence` (a servo that stops answering), :meth:`corrupt_replies` (status packets with a bad
CRC). Packets that arrive with an unstuffed ``FF FF FD`` inside are counted in :attr:`violations` and
dropped, as a real servo loses sync on them. Sync and bulk read and write (broadcast) are answered for
this servo's share. Not emulated: fast sync/bulk read, Return Delay Time, baud-rate timing (a pty has none),
Protocol 1.0.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import math
import os
import select
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

INST_PING, INST_READ, INST_WRITE, INST_REBOOT, INST_STATUS = 0x01, 0x02, 0x03, 0x08, 0x55
INST_SYNC_READ, INST_SYNC_WRITE, INST_BULK_READ, INST_BULK_WRITE = 0x82, 0x83, 0x92, 0x93
BROADCAST_ID = 0xFE
ERR_INSTRUCTION, ERR_CRC, ERR_RANGE, ERR_LENGTH, ERR_ACCESS, ERR_ALERT = 2, 3, 4, 5, 7, 0x80
EEPROM_END = 64
#: What the emulated servos answer to a ping and their factory EEPROM (the SDK tables have no defaults).
MODELS: dict[str, dict[str, Any]] = {
    "XL330-M288": {"number": 1200, "firmware": 52, "effort_max": 1750, "current": True},
    "MX-28": {"number": 30, "firmware": 45, "effort_max": 885, "current": False},
    "MX-64": {"number": 311, "firmware": 45, "effort_max": 1941, "current": True},
    "MX-106": {"number": 321, "firmware": 45, "effort_max": 2047, "current": True},
}
#: Rebooting takes the servo off the bus for this long (s).
BOOT_S = 0.05


_GROUP = (INST_SYNC_READ, INST_SYNC_WRITE, INST_BULK_READ, INST_BULK_WRITE)


def crc16(data: bytes | list[int]) -> int:
    """CRC-16 of Protocol 2.0 (polynomial 0x8005, initial 0, not reflected)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def stuff(body: list[int]) -> list[int]:
    """Insert ``FD`` after every ``FF FF FD`` in a packet's instruction and parameters."""
    out: list[int] = []
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:] == [0xFF, 0xFF, 0xFD]:
            out.append(0xFD)
    return out


def vendor_table(model_number: int) -> dict[str, tuple[int, int]]:
    """``name -> (address, size)`` from the control table ROBOTIS ships with the SDK for ``model_number``."""
    spec = importlib.util.find_spec("dynamixel_easy_sdk")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("dynamixel-sdk is not installed (pip install arrc-bt[hardware]); the emulator reads "
                           "its control tables")
    folder = Path(next(iter(spec.submodule_search_locations))) / "control_table"
    names = dict(line.split("\t")[:2] for line in (folder / "dynamixel.model").read_text().splitlines()[1:]
                 if "\t" in line)
    text = (folder / names[str(model_number)]).read_text()
    table: dict[str, tuple[int, int]] = {}
    for line in text.split("[control table]")[1].splitlines()[2:]:
        parts = line.split("\t")
        if len(parts) == 3 and parts[2] not in table:
            table[parts[2]] = (int(parts[0]), int(parts[1]))
    return table


@dataclass
class _Servo:
    """One emulated servo: its control table bytes and the fault state the emulator injects."""

    id: int
    model: str
    table: dict[str, tuple[int, int]]
    memory: bytearray = field(default_factory=lambda: bytearray(1024))
    silent: bool = False
    booting_until: float = 0.0

    def get(self, name: str, signed: bool = False) -> int:
        addr, size = self.table[name]
        return int.from_bytes(self.memory[addr:addr + size], "little", signed=signed)

    def set(self, name: str, value: int) -> None:
        addr, size = self.table[name]
        self.memory[addr:addr + size] = (int(value) & ((1 << 8 * size) - 1)).to_bytes(size, "little")

    def read_only(self, addr: int) -> bool:
        return addr < self.table["ID"][0] or addr in (self.table["Registered Instruction"][0],
                                                      self.table["Hardware Error Status"][0]) \
            or addr >= self.table["Realtime Tick"][0]


class DynamixelBusEmulator:
    """A Protocol 2.0 bus on a pty with one servo, the twin's gripper.

    Args:
        cell: the twin (a ``SimCell``); its ``gripper`` is the plant.
        lock: held around every call into the twin.
        config: the cell config (gripper stroke, servo mapping, caps).
        model: the servo model to emulate (default: ``config.gripper.servo.model``); a different one tests the
            driver's model check.
        servo_id: its bus ID (default: ``config.gripper.servo.id``).
    """

    def __init__(self, cell: Any, lock: Any, config: Any, model: str | None = None, servo_id: int | None = None):
        self._cell, self._lock, self._config = cell, lock, config
        g = config.gripper
        self._servo_cfg = g.servo
        name = model or g.servo.model
        if name not in MODELS:
            raise ValueError(f"the emulator has no servo model {name!r} (it has {', '.join(MODELS)})")
        self._spec = MODELS[name]
        sid = g.servo.id if servo_id is None else servo_id
        self.servo = _Servo(sid, name, vendor_table(self._spec["number"]))
        self._factory_reset()
        self._master, self._slave = os.openpty()
        for fd in (self._master, self._slave):
            tty.setraw(fd)
        self.port = os.ttyname(self._slave)
        self.violations: list[str] = []
        self.packets = 0
        self._corrupt = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._last_pos: tuple[float, float] | None = None

    # ------------------------------------------------------------------------------------------- lifecycle

    def start(self) -> DynamixelBusEmulator:
        """Serve the bus in a daemon thread (fast: < 0.1 ms per transaction on a pty)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="dynamixel-bus", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pty (the SDK then reads nothing: a disconnected bus)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> DynamixelBusEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------------------------------- faults

    def inject_hardware_error(self, bits: int = 0x20) -> None:
        """Raise Hardware Error Status ``bits`` (0x20 overload by default): torque off until a reboot."""
        self.servo.set("Hardware Error Status", self.servo.get("Hardware Error Status") | bits)
        self.servo.set("Torque Enable", 0)
        self._drive()

    def silence(self, silent: bool = True) -> None:
        """Make the servo stop answering (or answer again)."""
        self.servo.silent = silent

    def corrupt_replies(self, count: int = 1) -> None:
        """Send the next ``count`` status packets with a wrong CRC."""
        self._corrupt += count

    @property
    def torque_on(self) -> bool:
        return bool(self.servo.get("Torque Enable"))

    def register(self, name: str, signed: bool = False) -> int:
        """A register's value by its vendor name (e.g. ``"Goal Current"``), for tests."""
        return self.servo.get(name, signed)

    # ------------------------------------------------------------------------------------------- wire

    def _serve(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
                if not ready:
                    continue
                buf += os.read(self._master, 4096)
            except OSError:
                return
            while (packet := self._take_packet(buf)) is not None:
                reply = self._handle(packet)
                if reply:
                    with contextlib.suppress(OSError):
                        os.write(self._master, bytes(reply))

    @staticmethod
    def _take_packet(buf: bytearray) -> bytes | None:
        """Cut the next whole packet (by its declared length) off ``buf``, dropping bytes before a header."""
        start = buf.find(b"\xff\xff\xfd\x00")
        if start < 0:
            del buf[:max(0, len(buf) - 3)]
            return None
        del buf[:start]
        if len(buf) < 7:
            return None
        total = 7 + (buf[5] | buf[6] << 8)
        if len(buf) < total:
            return None
        packet = bytes(buf[:total])
        del buf[:total]
        return packet

    def _handle(self, packet: bytes) -> list[int] | None:
        self.packets += 1
        sid = packet[4]
        s = self.servo
        if sid not in (s.id, BROADCAST_ID) or s.silent or time.monotonic() < s.booting_until:
            return None
        if crc16(packet[:-2]) != (packet[-2] | packet[-1] << 8):
            return self._status(ERR_CRC)
        body = self._unstuff(list(packet[7:-2]))
        if body is None:
            self.violations.append(packet.hex(" "))
            log.warning("PROTOCOL VIOLATION: unstuffed FF FF FD in %s", packet.hex(" "))
            return None
        inst, params = body[0], body[1:]
        if sid == BROADCAST_ID and inst in _GROUP:
            return self._group(inst, params)
        if sid == BROADCAST_ID and inst != INST_PING:
            return None
        if inst == INST_PING:
            return self._status(0, [self._spec["number"] & 0xFF, self._spec["number"] >> 8, self._spec["firmware"]])
        if inst == INST_READ and len(params) == 4:
            return self._read(params[0] | params[1] << 8, params[2] | params[3] << 8)
        if inst == INST_WRITE and len(params) > 2:
            return self._write(params[0] | params[1] << 8, params[2:])
        if inst == INST_REBOOT:
            reply = self._status(0)
            self._reboot()
            return reply
        return self._status(ERR_INSTRUCTION if inst not in (INST_READ, INST_WRITE) else ERR_LENGTH)

    def _group(self, inst: int, params: list[int]) -> list[int] | None:
        """Sync/bulk read and write (broadcast): this servo's share of the packet, if it names it.

        A read is answered with this servo's own status packet (on a bus of several, each in its turn); a
        write has no reply. A packet that does not parse is ignored, as a servo ignores a broadcast it cannot
        read (it may not answer a broadcast with an error).
        """
        sid = self.servo.id
        if inst in (INST_SYNC_READ, INST_SYNC_WRITE):
            if len(params) < 4:
                return None
            addr, length = params[0] | params[1] << 8, params[2] | params[3] << 8
            rest = params[4:]
            if inst == INST_SYNC_READ:
                return self._read(addr, length) if sid in rest else None
            for i in range(0, len(rest) - length, length + 1):
                if rest[i] == sid:
                    self._write(addr, rest[i + 1:i + 1 + length])
            return None
        i = 0
        while i + 5 <= len(params):
            pid, addr, length = params[i], params[i + 1] | params[i + 2] << 8, params[i + 3] | params[i + 4] << 8
            data = params[i + 5:i + 5 + length] if inst == INST_BULK_WRITE else []
            if pid == sid and inst == INST_BULK_READ:
                return self._read(addr, length)
            if pid == sid:
                self._write(addr, data)
                return None
            i += 5 + len(data)
        return None

    @staticmethod
    def _unstuff(body: list[int]) -> list[int] | None:
        """Remove stuffing; None when ``FF FF FD`` appears unstuffed (a real servo would resync there)."""
        out: list[int] = []
        i = 0
        while i < len(body):
            out.append(body[i])
            if out[-3:] == [0xFF, 0xFF, 0xFD]:
                if i + 1 < len(body) and body[i + 1] == 0xFD:
                    i += 1
                else:
                    return None
            i += 1
        return out

    def _status(self, error: int, params: list[int] | None = None) -> list[int]:
        if self.servo.get("Hardware Error Status"):
            error |= ERR_ALERT
        body = stuff([INST_STATUS, error, *(params or [])])
        packet = [0xFF, 0xFF, 0xFD, 0x00, self.servo.id, (len(body) + 2) & 0xFF, (len(body) + 2) >> 8, *body]
        crc = crc16(packet)
        if self._corrupt:
            self._corrupt -= 1
            crc ^= 0x5A5A
        return [*packet, crc & 0xFF, crc >> 8]

    # ------------------------------------------------------------------------------------------- control table

    def _read(self, addr: int, length: int) -> list[int]:
        if addr + length > len(self.servo.memory) or length == 0:
            return self._status(ERR_ACCESS)
        if addr + length > self.servo.table["Realtime Tick"][0]:
            self._sense()
        return self._status(0, list(self.servo.memory[addr:addr + length]))

    def _write(self, addr: int, data: list[int]) -> list[int]:
        s = self.servo
        if any(s.read_only(a) for a in range(addr, addr + len(data))):
            return self._status(ERR_ACCESS)
        if addr < EEPROM_END and s.get("Torque Enable"):
            return self._status(ERR_ACCESS)
        before = bytes(s.memory)
        s.memory[addr:addr + len(data)] = bytes(data)
        problem = self._out_of_range(addr, len(data))
        if problem:
            s.memory[:] = before
            log.info("servo %d: data range error: %s", s.id, problem)
            return self._status(ERR_RANGE)
        if s.get("Hardware Error Status") and s.get("Torque Enable"):
            s.set("Torque Enable", 0)  # a faulted servo keeps its torque off until rebooted
        self._drive()
        return self._status(0)

    def _out_of_range(self, addr: int, length: int) -> str | None:
        """A data range error for a register this write touched (the servo checks values as they arrive)."""
        s = self.servo

        def touched(name: str) -> bool:
            if name not in s.table:
                return False
            a, n = s.table[name]
            return a < addr + length and addr < a + n

        goal = s.get("Goal Position", True)
        lo, hi = s.get("Min Position Limit", True), s.get("Max Position Limit", True)
        if touched("Goal Position") and s.get("Operating Mode") in (3, 5) and not lo <= goal <= hi:
            return f"goal position {goal} outside [{lo}, {hi}]"
        if touched("Goal Current") and abs(s.get("Goal Current", True)) > s.get("Current Limit"):
            return f"goal current {s.get('Goal Current', True)} above the current limit {s.get('Current Limit')}"
        if touched("Goal PWM") and abs(s.get("Goal PWM", True)) > s.get("PWM Limit"):
            return f"goal PWM {s.get('Goal PWM', True)} above the PWM limit {s.get('PWM Limit')}"
        if touched("Current Limit") and s.get("Current Limit") > self._spec["effort_max"]:
            return f"current limit {s.get('Current Limit')} above {self._spec['effort_max']}"
        if touched("PWM Limit") and s.get("PWM Limit") > 885:
            return f"PWM limit {s.get('PWM Limit')} above 885"
        if touched("Operating Mode") and s.get("Operating Mode") == 5 and not self._spec["current"]:
            return "current-based position mode on a servo without current control"
        return None

    def _factory_reset(self, eeprom: bool = True) -> None:
        s, spec = self.servo, self._spec
        if eeprom:
            s.set("Model Number", spec["number"])
            s.set("Firmware Version", spec["firmware"])
            s.set("ID", s.id)
            s.set("Baud Rate", 1)
            s.set("Operating Mode", 3)
            s.set("PWM Limit", 885)
            if spec["current"]:
                s.set("Current Limit", spec["effort_max"])
            s.set("Max Position Limit", 4095)
            s.set("Min Position Limit", 0)
            s.set("Status Return Level", 2)
        s.memory[EEPROM_END:] = bytes(len(s.memory) - EEPROM_END)
        s.set("Status Return Level", 2)
        s.set("Goal PWM", s.get("PWM Limit"))
        if spec["current"]:
            s.set("Goal Current", s.get("Current Limit"))
        with self._lock:
            s.set("Goal Position", self._pulse(self._cell.gripper.state().width_mm))

    def _reboot(self) -> None:
        self._factory_reset(eeprom=False)
        self.servo.booting_until = time.monotonic() + BOOT_S
        self._drive()

    # ------------------------------------------------------------------------------------------- plant

    def _pulse(self, width_mm: float) -> int:
        lo, hi = self._config.gripper.stroke_mm
        c = self._servo_cfg
        return round(c.position_closed + (width_mm - lo) / (hi - lo) * (c.position_open - c.position_closed))

    def _width(self, pulse: int) -> float:
        lo, hi = self._config.gripper.stroke_mm
        c = self._servo_cfg
        return lo + (pulse - c.position_closed) / (c.position_open - c.position_closed) * (hi - lo)

    def _drive(self) -> None:
        """Command the twin's gripper from the goal registers (torque off: limp, at the lowest force)."""
        s, g, lim = self.servo, self._config.gripper, self._config.robot.limits
        lo, hi = g.stroke_mm
        if not s.get("Torque Enable"):
            with self._lock:
                width = self._cell.gripper.state().width_mm
                self._cell.gripper.command(min(max(width, lo), hi), lim.gripper_max_speed, 0.1)
            return
        width = min(max(self._width(s.get("Goal Position", True)), lo), hi)
        pv = s.get("Profile Velocity")
        mm_per_pulse = (hi - lo) / abs(self._servo_cfg.position_open - self._servo_cfg.position_closed)
        table_pv_unit = 0.229 * 4096 / 60.0  # pulse/s per Profile Velocity unit on all emulated models
        speed = lim.gripper_max_speed if pv == 0 else pv * table_pv_unit * mm_per_pulse / g.sdk_speed_to_mm_s
        effort = abs(s.get("Goal Current" if self._spec["current"] and s.get("Operating Mode") == 5 else "Goal PWM",
                           True))
        force = max(effort / self._servo_cfg.goal_effort_per_n / g.sdk_force_to_n, 0.1)
        with self._lock:
            self._cell.gripper.command(width, speed, force)

    def _sense(self) -> None:
        """Present Position, Present Current (or Load), Velocity and Moving from the twin's gripper."""
        s, g = self.servo, self._config.gripper
        with self._lock:
            state = self._cell.gripper.state()
            now = self._cell.clock.now()
        pulse = self._pulse(state.width_mm)
        closing = math.copysign(1.0, self._servo_cfg.position_closed - self._servo_cfg.position_open)
        effort = abs(state.load) * g.sdk_force_to_n * self._servo_cfg.present_effort_per_n * closing
        s.set("Present Position", pulse)
        s.set("Present Current" if self._spec["current"] else "Present Load", round(effort))
        if self._last_pos is not None and now > self._last_pos[0]:
            rev_per_min = (pulse - self._last_pos[1]) / (now - self._last_pos[0]) / 4096 * 60
            s.set("Present Velocity", round(rev_per_min / 0.229))
        self._last_pos = (now, pulse)
        s.set("Moving", int(state.moving))
        s.set("Present Input Voltage", 50)
        s.set("Present Temperature", 31)
