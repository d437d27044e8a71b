"""An xArm controller on loopback that speaks the xArm SDK's TCP protocol, whose arm is the twin's UF850.

The real ``xarm-python-sdk`` connects to it as to a controller: the private Modbus-TCP command channel on port
502 and the 'rich' report stream on 30002. Neither port can be given to ``XArmAPI`` (it takes an IPv4 address
only), so each emulator listens on its own loopback address (127.0.0.2, 127.0.0.3, ...; all of 127/8 is
loopback on Linux) with the default ports, which needs root or CAP_NET_BIND_SERVICE for 502. Ports are
parameters for anything that is not the SDK (our own probe, tests of the framing).

Wire format (what the SDK sends and expects; checked against xarm-python-sdk 1.18):

- request ``tid u16be | pid u16be | len u16be | reg u8 | params`` with ``len = 1 + len(params)``;
  reply ``tid | pid (echoed) | len = 2 + len(payload) | reg | status | payload``. Heartbeats (pid 1, reg 0)
  get no reply. Status bits: 0x40 error present, 0x20 warning, 0x10 not ready to move.
- floats little-endian fp32; framing, u16 and s16 fields big-endian; SET_LIMIT_XYZ int32 little-endian.
- a report frame: ``u32be length`` then fields at fixed offsets (``_report``); every frame the same length.

The controller model: it starts stopped (state 4) with the motors off; MOTION_EN enables; SET_MODE takes
effect on SET_STATE(0) (state 2, ready); servo-joint setpoints (reg 29) are followed only in mode 1 while
ready and error-free. Reduced mode with fence on enforces the TCP boundary: a setpoint outside it raises
controller error 35 and is not followed. A fault of the twin's arm (joint limit, overspeed, collision)
becomes controller error 23, 24 or 31. An error stops the arm (state 4) until CLEAN_ERR, MOTION_EN and
SET_STATE(0).

Faults to inject: :meth:`inject_error` (now, or after N more setpoints: mid-move), :meth:`silence` (stops
answering but keeps the connection), :meth:`stop_reports` (the report stream goes quiet), and a wrong
TCP offset or a tampered fence read-back (constructor arguments) for the adapter's start-up checks.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin

log = logging.getLogger(__name__)

COMMAND_PORT, REPORT_PORT = 502, 30002
#: "axis,device_type,robot_sn,control_box_sn,version" (at most 39 characters: the SDK cuts at 40). 6/12 = xArm 850.
VERSION = "6,12,XS8500000001,AC1300000001,v2.6.0"
REPORT_SIZE = 587

#: Twin arm fault messages (``sim/ports.py``) → the controller error a real xArm raises for the same thing.
FAULT_CODES = (("joint limit", 23), ("speed limit", 24), ("collision", 31), ("invalid", 12))

READY_STATES = (0, 1, 2)


class XArmControllerEmulator:
    """A loopback xArm controller over a twin's arm.

    Args:
        arm: the twin's arm (``joint_positions``, ``command_joints``, ``fault``, ``stop``, ``clear_fault``).
        lock: the twin's lock, held around every call into ``arm``.
        catch_up: called before each request is served (``Twin.catch_up``: physics up to the wall clock).
        on_setpoint: called after each servo setpoint request is answered, taken or not (``Twin.step_period``
            in lockstep: the stream of setpoints is the twin's clock).
        host: loopback address to listen on (one per emulator).
        command_port, report_port: 502 and 30002 for the SDK; anything for other clients.
        tcp_offset_mm: the TCP offset this controller is set to (its get_position uses it).
        report_hz: report frames per second (the rich stream runs at about 5 Hz on a real controller).
        fence_readback: values the controller reports instead of what it was set to (``tcp_speed``,
            ``joint_speed_rad``, ``boundary``): a controller that clamps or ignores a setting.
        version: the GET_VERSION string.
        clock: the wall clock of the setpoint timestamps (``time.monotonic``).
    """

    def __init__(self, arm: Any, lock: Any, host: str = "127.0.0.2", command_port: int = COMMAND_PORT,
                 report_port: int = REPORT_PORT, tcp_offset_mm: Sequence[float] = (0.0, 0.0, 0.0),
                 report_hz: float = 10.0, fence_readback: dict[str, Any] | None = None, version: str = VERSION,
                 clock: Callable[[], float] = time.monotonic, catch_up: Callable[[], None] = lambda: None,
                 on_setpoint: Callable[[], None] = lambda: None):
        if len(version) > 39:
            raise ValueError(f"version string {version!r} is {len(version)} characters; the SDK reads at most 39")
        self.arm, self.lock, self.host = arm, lock, host
        self.command_port, self.report_port = command_port, report_port
        self.tcp_offset = [float(v) for v in tcp_offset_mm] + [0.0, 0.0, 0.0]
        self.report_period = 1.0 / float(report_hz)
        self.fence_readback = dict(fence_readback or {})
        self.version, self.clock, self.catch_up, self.on_setpoint = version, clock, catch_up, on_setpoint
        self.state, self.mode, self.pending_mode = 4, 0, 0
        self.enabled = False
        self.error = self.warn = 0
        self.cmdnum = 0
        self.reduced = {"on": 0, "tcp_speed": 0.0, "joint_speed_rad": 0.0, "boundary": [0] * 6,
                        "joint_range": [0.0] * 14, "fence": 0, "rebound": 0}
        self.servoj_times: list[float] = []          # when each servo-joint setpoint arrived (clock)
        self.moving_setpoints = 0                    # setpoints that differed from the one before
        self._last_q: np.ndarray | None = None
        self.requests: dict[int, int] = {}           # register -> count
        self._error_after: tuple[int, int] | None = None
        self._silent = threading.Event()
        self._reports_off = threading.Event()
        self._run = threading.Event()
        self._threads: list[threading.Thread] = []
        self._servers: list[socket.socket] = []
        self._clients: list[socket.socket] = []
        self._state_lock = threading.RLock()
        self._last_move = 0.0

    # ------------------------------------------------------------------------------------------ lifecycle

    def start(self) -> XArmControllerEmulator:
        """Listen on both ports and start serving. Raises OSError when an address cannot be bound."""
        self._run.set()
        for port, handler in ((self.command_port, self._serve_commands), (self.report_port, self._serve_reports)):
            srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                srv.bind((self.host, port))
            except OSError:
                srv.close()
                self.stop()
                raise
            srv.listen(4)
            srv.settimeout(0.2)                      # explicit: the SDK sets a process-wide default of 1 s
            self._servers.append(srv)
            self._spawn(self._accept_loop, srv, handler, name=f"xarm-emu-{port}")
        return self

    def stop(self) -> None:
        """Close every socket and stop the threads."""
        self._run.clear()
        for s in self._servers + self._clients:
            with contextlib.suppress(OSError):
                s.close()
        for t in self._threads:
            t.join(timeout=1.5)
        self._servers, self._clients, self._threads = [], [], []

    def __enter__(self) -> XArmControllerEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def address(self) -> str:
        return self.host

    # -------------------------------------------------------------------------------------- fault injection

    def inject_error(self, code: int, after_setpoints: int = 0) -> None:
        """Raise controller error ``code`` now, or mid-move: once ``after_setpoints`` more setpoints that move
        the arm (differ from the one before) have arrived."""
        with self._state_lock:
            if after_setpoints > 0:
                self._error_after = (self.moving_setpoints + after_setpoints, code)
            else:
                self._raise(code)

    def silence(self, on: bool = True) -> None:
        """Stop (or resume) answering commands; the connection stays open, as with a hung controller."""
        if on:
            self._silent.set()
        else:
            self._silent.clear()

    def stop_reports(self, on: bool = True) -> None:
        """Stop (or resume) sending report frames; the report socket stays open."""
        if on:
            self._reports_off.set()
        else:
            self._reports_off.clear()

    def reset(self) -> None:
        """Back to power-on: stopped, motors off, no error or fault injected, reports on, statistics cleared."""
        with self._state_lock:
            self.state, self.mode, self.pending_mode, self.enabled = 4, 0, 0, False
            self.error = self.warn = 0
            self._error_after, self._last_q, self.moving_setpoints = None, None, 0
            self.servoj_times.clear()
            with self.lock:
                self.arm.clear_fault()
        self._silent.clear()
        self._reports_off.clear()

    def setpoint_periods(self) -> np.ndarray:
        """Seconds between consecutive servo setpoints received."""
        return np.diff(np.asarray(self.servoj_times, dtype=float))

    # -------------------------------------------------------------------------------------------- serving

    def _spawn(self, fn: Callable[..., None], *args: Any, name: str) -> None:
        t = threading.Thread(target=fn, args=args, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def _accept_loop(self, srv: socket.socket, handler: Callable[[socket.socket], None]) -> None:
        while self._run.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(0.2)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients.append(conn)
            self._spawn(handler, conn, name=f"{threading.current_thread().name}-client")

    def _serve_commands(self, conn: socket.socket) -> None:
        buf = b""
        while self._run.is_set():
            try:
                data = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            buf += data
            while len(buf) >= 6:
                length = struct.unpack(">H", buf[4:6])[0]
                if len(buf) < 6 + length:
                    break
                frame, buf = buf[:6 + length], buf[6 + length:]
                reply = self._handle(frame)
                if reply is not None and not self._silent.is_set():
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return
                if frame[6] == 29:                   # after the reply, as a controller's arm moves after it
                    self.on_setpoint()

    def _serve_reports(self, conn: socket.socket) -> None:
        next_t = time.monotonic()
        while self._run.is_set():
            if not self._reports_off.is_set():
                try:
                    conn.sendall(self._report())
                except OSError:
                    return
            next_t += self.report_period
            time.sleep(max(0.0, next_t - time.monotonic()))

    # ----------------------------------------------------------------------------------------- the model

    def _handle(self, frame: bytes) -> bytes | None:
        tid, pid, _length = struct.unpack(">HHH", frame[:6])
        reg, params = frame[6], frame[7:]
        if pid == 1 and reg == 0:                    # heartbeat: no reply
            return None
        self.catch_up()
        with self._state_lock:
            self.requests[reg] = self.requests.get(reg, 0) + 1
            self._sync_arm_fault()
            handler = _HANDLERS.get(reg)
            payload = handler(self, params) if handler is not None else b""
            status = self._status(reg, handler is None)
        return struct.pack(">HHHBB", tid, pid, 2 + len(payload), reg, status) + payload

    def _status(self, reg: int, unknown: bool) -> int:
        status = 0x08 if unknown else 0
        if self.error:
            status |= 0x40
        if self.warn:
            status |= 0x20
        if not (self.enabled and self.state in READY_STATES):
            status |= 0x10
        return status

    def _raise(self, code: int) -> None:
        if self.error == 0:
            log.info("xArm emulator %s: controller error %d", self.host, code)
        self.error = int(code)
        self.state = 4
        with self.lock:
            self.arm.stop()

    def _sync_arm_fault(self) -> None:
        """A fault of the twin's arm becomes the controller error a real xArm raises for it."""
        if self.error:
            return
        with self.lock:
            fault = self.arm.fault()
        if fault:
            code = next((c for key, c in FAULT_CODES if fault.startswith(key)), 12)
            self._raise(code)
        elif self.state == 1 and self.clock() - self._last_move > 0.2:
            self.state = 2

    def joints(self) -> np.ndarray:
        with self.lock:
            return np.asarray(self.arm.joint_positions(), dtype=float)

    def tcp_pose(self, q: np.ndarray | None = None) -> list[float]:
        """The TCP pose (x, y, z mm; roll, pitch, yaw rad) from the joints and this controller's TCP offset."""
        T = kin.fk(self.joints() if q is None else q, self.tcp_offset[:3])
        return [*map(float, T[:3, 3]), *map(float, kin.matrix_to_rpy(T[:3, :3]))]

    def _outside_fence(self, q: np.ndarray) -> bool:
        r = self.reduced
        if not (r["on"] and r["fence"]):
            return False
        x, y, z = self.tcp_pose(q)[:3]
        x_max, x_min, y_max, y_min, z_max, z_min = r["boundary"]
        return not (x_min <= x <= x_max and y_min <= y <= y_max and z_min <= z <= z_max)

    def _servoj(self, params: bytes) -> bytes:
        """A servo-joint setpoint: followed in mode 1 when ready; each request is one period of the twin's time
        (``on_setpoint``, called once the reply is out: the sender's timing does not wait for physics)."""
        self._take_setpoint(np.array(struct.unpack("<10f", params[:40])[:6], dtype=float))
        return b""

    def _take_setpoint(self, q: np.ndarray) -> None:
        now = self.clock()
        if self.error or not self.enabled or self.mode != 1 or self.state not in READY_STATES:
            return
        self.servoj_times.append(now)
        if self._last_q is not None and float(np.max(np.abs(q - self._last_q))) > 1e-7:
            self.moving_setpoints += 1
        self._last_q = q
        if self._error_after is not None and self.moving_setpoints >= self._error_after[0]:
            code, self._error_after = self._error_after[1], None
            self._raise(code)
            return
        if self._outside_fence(q):
            self._raise(35)                          # "Safety Boundary Limit"
            return
        with self.lock:
            self.arm.command_joints(q)
        self.state, self._last_move = 1, now
        self.cmdnum += 1

    def _set_state(self, params: bytes) -> bytes:
        s = params[0]
        if s == 0 and self.enabled and not self.error:
            self.mode, self.state = self.pending_mode, 2
            with self.lock:
                self.arm.stop()
        elif s in (3, 4):
            self.state = s
            with self.lock:
                self.arm.stop()
        return b""

    def _motion_enable(self, params: bytes) -> bytes:
        self.enabled = bool(params[1])
        if not self.enabled:
            self.state = 4
        return b""

    def _clean_error(self, params: bytes) -> bytes:
        self.error = 0
        with self.lock:
            self.arm.clear_fault()
        return b""

    def _reduced_states(self, params: bytes) -> bytes:
        r = {**self.reduced, **self.fence_readback}
        return (bytes([r["on"]]) + struct.pack(">6h", *r["boundary"])
                + struct.pack("<2f", r["tcp_speed"], r["joint_speed_rad"]) + struct.pack("<14f", *r["joint_range"])
                + bytes([r["fence"], r["rebound"]]))

    def _report(self) -> bytes:
        with self._state_lock:
            self._sync_arm_fault()
            q = self.joints()
            frame = bytearray(REPORT_SIZE)
            struct.pack_into(">I", frame, 0, REPORT_SIZE)
            frame[4] = (self.state & 0x0F) | (self.mode << 4)
            struct.pack_into(">H", frame, 5, self.cmdnum & 0xFFFF)
            struct.pack_into("<7f", frame, 7, *q, 0.0)
            struct.pack_into("<6f", frame, 35, *self.tcp_pose(q))
            bits = 0xFF if self.enabled else 0x00
            frame[87], frame[88] = bits, bits        # brakes released, motors enabled
            frame[89], frame[90] = self.error, self.warn
            struct.pack_into("<6f", frame, 91, *self.tcp_offset)
            frame[131], frame[132] = 3, 3            # collision / teach sensitivity (must be 0..5)
            struct.pack_into("<3f", frame, 133, 0.0, 0.0, -1.0)
            frame[145], frame[146] = 12, 6           # device type 12 (850), 6 axes
            r = {**self.reduced, **self.fence_readback}
            frame[494] = (r["on"] & 1) | ((r["fence"] & 1) << 1)
            frame[495] = r["on"]
            struct.pack_into(">6h", frame, 496, *r["boundary"])
            struct.pack_into("<2f", frame, 508, r["tcp_speed"], r["joint_speed_rad"])
            struct.pack_into("<14f", frame, 516, *r["joint_range"])
            frame[572], frame[573] = r["fence"], r["rebound"]
            return bytes(frame)


def _ascii(text: str) -> bytes:
    return text.encode("ascii")[:39].ljust(40, b"\0")


def _reply(fn: Callable[[XArmControllerEmulator], bytes]) -> Callable[[XArmControllerEmulator, bytes], bytes]:
    return lambda self, params: fn(self)


def _set(attr: str, fn: Callable[[bytes], Any]) -> Callable[[XArmControllerEmulator, bytes], bytes]:
    def handler(self: XArmControllerEmulator, params: bytes) -> bytes:
        setattr(self, attr, fn(params))
        return b""
    return handler


def _set_tcp_offset(self: XArmControllerEmulator, params: bytes) -> bytes:
    values = struct.unpack("<6f", params[:24])
    self.tcp_offset = [*values[:3], *values[3:]]
    return b""


def _reduced(key: str, fmt: str) -> Callable[[XArmControllerEmulator, bytes], bytes]:
    def handler(self: XArmControllerEmulator, params: bytes) -> bytes:
        values = struct.unpack(fmt, params[:struct.calcsize(fmt)])
        self.reduced[key] = list(values) if len(values) > 1 else values[0]
        return b""
    return handler


def _set_limits(self: XArmControllerEmulator, params: bytes) -> bytes:
    self.reduced["boundary"] = list(struct.unpack("<6i", params[:24]))
    return b""


def _handlers() -> dict[int, Callable[[XArmControllerEmulator, bytes], bytes]]:
    E = XArmControllerEmulator
    sn = f"{VERSION.split(',')[2]}\0{VERSION.split(',')[3]}\0"
    return {
        1: _reply(lambda s: _ascii(s.version)),
        2: _reply(lambda s: sn.encode("ascii").ljust(40, b"\0")),
        11: E._motion_enable,
        12: E._set_state,
        13: _reply(lambda s: bytes([s.state])),
        14: _reply(lambda s: struct.pack(">H", s.cmdnum & 0xFFFF)),
        15: _reply(lambda s: bytes([s.error, s.warn])),
        16: E._clean_error,
        17: _set("warn", lambda p: 0),
        19: _set("pending_mode", lambda p: p[0]),
        29: E._servoj,
        35: _set_tcp_offset,
        41: _reply(lambda s: struct.pack("<6f", *s.tcp_pose())),
        42: _reply(lambda s: struct.pack("<7f", *s.joints(), 0.0)),
        47: _reduced("tcp_speed", "<f"),
        48: _reduced("joint_speed_rad", "<f"),
        49: _reply(lambda s: bytes([s.reduced["on"]])),
        50: _reduced("on", "<B"),
        52: _set_limits,
        53: E._reduced_states,
        58: _reduced("joint_range", "<14f"),
        59: _reduced("fence", "<B"),
        60: _reduced("rebound", "<B"),
        254: _reply(lambda s: b""),
    }


_HANDLERS = _handlers()

