"""The Dynamixel bus emulator in a process of its own, fed the twin's gripper state.

A servo answers its bus within microseconds whatever the rest of the cell does. An emulated bus thread
that shares a process with the SDKs, the servo stream and the tree answers only when it gets that
process's interpreter lock, and on a loaded two-core machine it went unanswered for 0.3-0.8 s (longer
than the SDK's reply budget times its retries) while a look's tag detection or a librealsense call held
the lock. The twin's process is no better (PyBullet holds the lock while it steps and renders). So the
bus gets a process of its own: a :class:`DynamixelBusEmulator` there answers the SDK on the pty from a
mirror of the gripper, and two pipes link it to the process that owns the twin's gripper:

- *data*: the owner pushes ``(state, sim time)`` after each batch of physics (:meth:`BusProcess.refresh`)
  and takes the latest command the servo's registers made (:meth:`BusProcess.apply`) before the next (the
  twin calls both: ``Twin.attach_gripper``, ``RemoteTwin.attach_gripper``);
- *control*: fault injection and inspection for tests (``silence``, ``inject_hardware_error``,
  ``corrupt_replies``, ``register``, ``torque_on``, ``violations``, ``packets``).

The servo thus sees the plant one period late at most, like a servo sampling its sensors, and the pty's
replies depend only on this small process getting the CPU.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import subprocess
import sys
import tempfile
import threading
from multiprocessing.connection import Client, Listener
from pathlib import Path
from typing import Any

START_TIMEOUT_S = 60.0
CALL_TIMEOUT_S = 10.0


class BusProcessError(RuntimeError):
    """The bus process did not start or stopped answering its control pipe (the message says which)."""


class BusProcess:
    """A :class:`DynamixelBusEmulator` in a child process, driving ``gripper`` from this one.

    Args:
        config_root: the config folder the child loads (the same the driver reads).
        gripper: the twin's gripper as this process sees it (``state()``, ``command(width, speed, force)``).
        clock: the twin's clock (``now()``).
        model, servo_id: as for :class:`DynamixelBusEmulator`.

    Attributes:
        port: the pty the SDK opens (``--gripper-port``).
    """

    def __init__(self, config_root: str | Path, gripper: Any, clock: Any, model: str | None = None,
                 servo_id: int | None = None):
        self._gripper, self._clock = gripper, clock
        self._dir = tempfile.mkdtemp(prefix="arrc-bus-")
        address, key = str(Path(self._dir) / "sock"), secrets.token_bytes(16)
        listener = Listener(address, family="AF_UNIX", authkey=key)
        args = json.dumps({"address": address, "config": str(config_root), "model": model, "servo_id": servo_id})
        code = "import sys; from arrc_bt.sim.emulators.bus_process import serve_at; serve_at(sys.argv[1])"
        self.proc = subprocess.Popen([sys.executable, "-c", code, args], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, env={**os.environ, "ARRC_BUS_KEY": key.hex()})
        try:
            listener._listener._socket.settimeout(START_TIMEOUT_S)
            self._data = listener.accept()
            self._control = listener.accept()
        except OSError as exc:
            self._kill()
            raise BusProcessError(f"the Dynamixel bus process did not connect back: {exc}") from None
        finally:
            listener.close()
        self._calls, self._sending = threading.Lock(), threading.Lock()
        self._closed = False
        try:
            self._data.send((gripper.state(), float(clock.now())))
            self.port = str(self._call("start"))
        except BaseException:
            self.stop()
            raise

    # ----------------------------------------------------------------------------- the twin's side

    def apply(self) -> None:
        """Before physics: hand the servo's latest command (if any) to the twin's gripper."""
        latest = None
        with contextlib.suppress(EOFError, OSError):
            while self._data.poll():
                latest = self._data.recv()
        if latest is not None:
            self._gripper.command(*latest)

    def refresh(self) -> None:
        """After physics: send the gripper's state and the time to the servo."""
        if not self._closed:
            with self._sending, contextlib.suppress(OSError, ValueError):
                self._data.send((self._gripper.state(), float(self._clock.now())))

    # ----------------------------------------------------------------------------- faults and inspection

    def silence(self, silent: bool = True) -> None:
        self._call("silence", silent)

    def inject_hardware_error(self, bits: int = 0x20) -> None:
        self._call("inject_hardware_error", bits)

    def corrupt_replies(self, count: int = 1) -> None:
        self._call("corrupt_replies", count)

    def register(self, name: str, signed: bool = False) -> int:
        return int(self._call("register", name, signed))

    @property
    def torque_on(self) -> bool:
        return bool(self._call("torque_on"))

    @property
    def violations(self) -> list[str]:
        return list(self._call("violations"))

    @property
    def packets(self) -> int:
        return int(self._call("packets"))

    def stop(self) -> None:
        """Stop the emulator and its process. Safe to call twice."""
        if self._closed:
            return
        with contextlib.suppress(Exception):
            self._call("stop")
        self._closed = True
        for conn in (self._data, self._control):
            with contextlib.suppress(OSError):
                conn.close()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._kill()
        with contextlib.suppress(OSError):
            os.remove(Path(self._dir) / "sock")
        with contextlib.suppress(OSError):
            os.rmdir(self._dir)

    def _call(self, op: str, *args: Any) -> Any:
        with self._calls:
            if self._closed:
                raise BusProcessError("the Dynamixel bus process is stopped")
            self._control.send((op, args))
            if not self._control.poll(CALL_TIMEOUT_S):
                raise BusProcessError(f"the Dynamixel bus process did not answer {op!r} within {CALL_TIMEOUT_S:g} s")
            status, value = self._control.recv()
        if status == "error":
            raise BusProcessError(f"the Dynamixel bus process: {op}: {value}")
        return value

    def _kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5.0)


# ------------------------------------------------------------------------------------------ the child


class _Mirror:
    """The gripper as the child's servo sees it: the last state pushed, commands sent straight back."""

    def __init__(self, data: Any, state: Any, now: float):
        self.gripper, self.clock = self, self
        self._data, self._state, self._now = data, state, now
        self._guard = threading.Lock()

    def state(self) -> Any:
        with self._guard:
            return self._state

    def now(self) -> float:
        with self._guard:
            return self._now

    def command(self, width_mm: float, speed: float, force: float) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._data.send((float(width_mm), float(speed), float(force)))

    def receive(self) -> None:
        """Take state updates until the owner goes away."""
        while True:
            try:
                state, now = self._data.recv()
            except (EOFError, OSError):
                return
            with self._guard:
                self._state, self._now = state, now


def serve_at(args_json: str) -> None:
    """The child's entry (``python -c``): connect back, build the emulator on a mirror, serve until told to stop."""
    args = json.loads(args_json)
    key = bytes.fromhex(os.environ.pop("ARRC_BUS_KEY"))
    data = Client(args["address"], family="AF_UNIX", authkey=key)
    control = Client(args["address"], family="AF_UNIX", authkey=key)
    sys.setswitchinterval(0.0005)
    _answer_first()
    state, now = data.recv()
    mirror = _Mirror(data, state, now)
    threading.Thread(target=mirror.receive, name="bus-state", daemon=True).start()
    _serve_control(control, mirror, args)


#: The real-time priority the bus process asks for (SCHED_RR, 1-99): above every ordinary process, far below
#: the kernel's own real-time threads.
RT_PRIORITY = 10


def _answer_first() -> None:
    """Run this process (and the threads it starts) before ordinary ones, where allowed (root, CAP_SYS_NICE).

    A servo answers within microseconds whatever the host is doing; on a loaded two-core machine an ordinary
    process waited up to ~0.2 s for the CPU, longer than the SDK's reply budget times its retries. This
    process sleeps on the pty almost all the time and does microseconds of work per packet, so giving it the
    CPU first costs the others nothing they would notice. Without the right it stays an ordinary process.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(RT_PRIORITY))
    except (AttributeError, PermissionError, OSError):
        with contextlib.suppress(OSError):
            os.nice(-10)


def _serve_control(control: Any, mirror: _Mirror, args: dict[str, Any]) -> None:
    from arrc_bt.config import load_config
    from arrc_bt.sim.emulators.dynamixel_bus import DynamixelBusEmulator

    bus: Any = None
    ops: dict[str, Any] = {
        "silence": lambda on: bus.silence(on),
        "inject_hardware_error": lambda bits: bus.inject_hardware_error(bits),
        "corrupt_replies": lambda n: bus.corrupt_replies(n),
        "register": lambda name, signed: bus.register(name, signed),
        "torque_on": lambda: bus.torque_on,
        "violations": lambda: list(bus.violations),
        "packets": lambda: bus.packets,
    }
    try:
        while True:
            try:
                op, params = control.recv()
            except (EOFError, OSError):
                return
            try:
                if op == "start":
                    bus = DynamixelBusEmulator(mirror, threading.RLock(), load_config(args["config"]),
                                               model=args["model"], servo_id=args["servo_id"]).start()
                    value: Any = bus.port
                elif op == "stop":
                    control.send(("ok", None))
                    return
                else:
                    value = ops[op](*params)
                control.send(("ok", value))
            except Exception as exc:
                control.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        if bus is not None:
            bus.stop()
