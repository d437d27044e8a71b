"""Emulators of the real devices whose physics is the twin: the SDKs talk to them over their real wire protocols.

:func:`start_emulators` brings up the whole emulated cell on one :class:`~arrc_bt.sim.emulators.twin.Twin`:
the xArm controller on a free loopback address (ports 502/30002), the Dynamixel bus on a pseudo-terminal
(in a process of its own: :mod:`~arrc_bt.sim.emulators.bus_process`) and the RealSense software device.
The running sets are registered by the controller's address (:func:`find`), so a hardware cell opened in
the same process with ``--camera emulated`` finds the software device that belongs to the controller it
connected to.

The emulated D435 exposes on request (:meth:`Emulators.expose`, which the hardware cell calls at each look)
rather than streaming at 30 fps: a render holds the twin's lock for 30-140 ms, and a free-running feeder
would hold it most of the time, starving the real-time physics and the servo bus that answer under the same
lock. The frame is rendered on the calling thread (PyBullet's EGL renderer works only on the thread that
created it) and handed to a small exposure thread that injects it into the software device just after the
adapter starts waiting, so its frames still pass through librealsense (software device, pipeline, syncer,
align) with timestamps after the request, as a triggered camera's would.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import importlib
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from arrc_bt.config import Config
from arrc_bt.sim.emulators.twin import Twin
from arrc_bt.sim.emulators.xarm_controller import COMMAND_PORT, REPORT_PORT, XArmControllerEmulator

log = logging.getLogger(__name__)

_RUNNING: dict[str, Emulators] = {}
_ADDRESS_LOCK = threading.Lock()


class EmulatorError(RuntimeError):
    """The emulators cannot start here (e.g. port 502 needs root); the message says what to do."""


@dataclass
class Emulators:
    """One emulated cell: the twin and the device emulators on it.

    Attributes:
        twin: the simulated cell and its lock (its ground truth judges emulated runs).
        xarm: the controller emulator; ``xarm.host`` is the ``--robot-ip`` to give.
        bus: the Dynamixel bus emulator (``bus.port`` is the ``--gripper-port``), or None if not available.
        camera: the RealSense emulator (``camera.device`` is the software device), or None.
    """

    twin: Any                                     # a Twin here, or a RemoteTwin in its own process
    xarm: XArmControllerEmulator
    bus: Any = None
    camera: Any = None
    notes: list[str] = field(default_factory=list)
    exposure: Exposure | None = None

    @property
    def robot_ip(self) -> str:
        return self.xarm.host

    @property
    def gripper_port(self) -> str | None:
        return getattr(self.bus, "port", None)

    @property
    def camera_device(self) -> Any:
        return getattr(self.camera, "device", None)

    def expose(self) -> None:
        """Have the emulated camera expose (render and inject) the next frame pairs, shortly from now."""
        if self.exposure is not None:
            self.exposure.request()

    def close(self) -> None:
        """Stop every emulator and the twin (ground truth stays readable only until then)."""
        _RUNNING.pop(self.xarm.host, None)
        for part in (self.exposure, self.camera, self.bus, self.xarm):
            if part is not None:
                with contextlib.suppress(Exception):
                    part.stop()
        self.twin.close()

    def __enter__(self) -> Emulators:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def find(robot_ip: str) -> Emulators | None:
    """The emulators serving ``robot_ip`` in this process, if any."""
    return _RUNNING.get(robot_ip)


def start_emulators(config: Config, scene: str = "default", seed: int = 0, renderer: str = "auto",
                    host: str | None = None, tcp_offset_mm: Any = None,
                    devices: tuple[str, ...] = ("bus", "camera"),
                    realtime: bool = True, twin: Any = None, **xarm_options: Any) -> Emulators:
    """Build the twin for ``scene``/``seed``, start it in real time, and start the emulators on it.

    Args:
        config: the cell configuration.
        scene, seed, renderer: the twin's scene.
        host: the controller's loopback address (default: the first free one from 127.0.0.2).
        tcp_offset_mm: the TCP offset the emulated controller is set to (default: the config's, as a
            correctly set up controller would have).
        devices: which device emulators to start besides the controller (``bus``: Dynamixel, ``camera``:
            RealSense), when their modules are present.
        realtime: physics in real time; False: in lockstep with the servo setpoints (see ``twin.py``).
        twin: the twin to drive (a :class:`RemoteTwin`); default: a new :class:`Twin` in this process.
        **xarm_options: passed to :class:`XArmControllerEmulator` (``report_hz``, ``fence_readback``, ...).

    Raises:
        EmulatorError: no loopback address can be bound to port 502 (not root), or a device emulator failed.
    """
    twin = twin or Twin(config, scene=scene, seed=seed, renderer=renderer, realtime=realtime)
    emulators: Emulators | None = None
    try:
        offset = config.gripper.tcp_offset_mm if tcp_offset_mm is None else tcp_offset_mm
        xarm = _start_controller(twin, host, offset, xarm_options)
        emulators = Emulators(twin, xarm)
        _start_devices(emulators, config, devices)
    except BaseException:
        if emulators is not None:
            emulators.close()                    # what started, and the twin
        else:
            twin.close()
        raise
    twin.start()
    _RUNNING[xarm.host] = emulators
    return emulators


def _start_controller(twin: Any, host: str | None, offset: Any, options: dict[str, Any]) -> XArmControllerEmulator:
    hosts = [host] if host else [f"127.0.0.{n}" for n in range(2, 255)]
    with _ADDRESS_LOCK:
        for candidate in hosts:
            if candidate in _RUNNING:
                continue
            emu = XArmControllerEmulator(twin.arm, twin.lock, host=candidate, tcp_offset_mm=offset,
                                         catch_up=twin.catch_up, on_setpoint=twin.step_period, **options)
            try:
                return emu.start()
            except OSError as exc:
                if exc.errno in (errno.EACCES, errno.EPERM):
                    raise EmulatorError(
                        f"cannot listen on {candidate}:{COMMAND_PORT}: ports below 1024 need root or "
                        "CAP_NET_BIND_SERVICE (the xArm SDK cannot be given another port)") from None
                if host or exc.errno != errno.EADDRINUSE:
                    raise EmulatorError(f"cannot listen on {candidate}:{COMMAND_PORT}/{REPORT_PORT}: "
                                        f"{exc.strerror}") from None
    raise EmulatorError("no free loopback address 127.0.0.2-254 for port 502")


def _start_devices(emulators: Emulators, config: Config, devices: tuple[str, ...]) -> None:
    twin = emulators.twin
    for attr, module, cls in (("bus", "arrc_bt.sim.emulators.bus_process", "BusProcess"),
                              ("camera", "arrc_bt.sim.emulators.realsense_device", "RealSenseEmulator")):
        if attr not in devices:
            continue
        try:
            factory = getattr(importlib.import_module(module), cls)
        except (ImportError, AttributeError) as exc:
            emulators.notes.append(f"{cls} not available ({exc}); the twin's own port is used instead")
            continue
        if attr == "camera":
            shot = Shot(twin)
            emulators.camera = factory(shot, threading.RLock(), config)
            emulators.exposure = Exposure(emulators.camera, shot).start()
        else:                                    # its own process: it answers whatever holds this one's GIL
            emulators.bus = twin.attach_gripper(functools.partial(factory, config.root))


class Shot:
    """What the camera emulator renders from: the frame the last :meth:`Exposure.request` rendered.

    It stands in for the twin's cell towards the camera emulator (``shot.camera.capture()``), so the
    emulator's own feeder never calls PyBullet from its thread. ``render`` is the twin's camera under its
    lock, in this process or another.
    """

    def __init__(self, twin: Any):
        self.camera = self
        self.intrinsics = twin.intrinsics
        self._render = twin.render
        self.frame: Any = None

    def render(self) -> None:
        self.frame = self._render()

    def capture(self) -> Any:
        return self.frame


class Exposure:
    """Injects the rendered frame into the emulated camera shortly after each request, on its own thread.

    Each request renders one frame on the caller's thread and injects it as ``pairs`` colour/depth pairs,
    the first ``delay_s`` after the request, so that they are stamped after the adapter began waiting (it
    takes no frame exposed before it asked).
    """

    def __init__(self, camera: Any, shot: Shot, pairs: int = 2, delay_s: float = 0.02):
        self.camera, self.shot, self.pairs, self.delay_s = camera, shot, pairs, delay_s
        self._wanted = threading.Event()
        self._run = threading.Event()
        self._thread: threading.Thread | None = None
        self.requests = 0

    def start(self) -> Exposure:
        self._run.set()
        self._thread = threading.Thread(target=self._loop, name="realsense-exposure", daemon=True)
        self._thread.start()
        return self

    def request(self) -> None:
        self.shot.render()
        self.requests += 1
        self._wanted.set()

    def stop(self) -> None:
        self._run.clear()
        self._wanted.set()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
            self._thread = None

    def _loop(self) -> None:
        while self._run.is_set():
            if not self._wanted.wait(0.2):
                continue
            self._wanted.clear()
            time.sleep(self.delay_s)
            for _ in range(self.pairs):
                if not self._run.is_set() or _dropped(self.camera):
                    break
                self.camera.inject_pair()


def _dropped(camera: Any) -> bool:
    """The camera emulator's dropout fault is on (``RealSenseEmulator.drop()``): no exposure then."""
    flag = getattr(camera, "_dropped", None)
    return bool(flag is not None and flag.is_set())


# ------------------------------------------------------------------------------------- the twin elsewhere


class RemoteTwin:
    """A twin served by another process (:func:`arrc_bt.sim.emulators.twin.serve`), as the emulators need it.

    The emulators here answer their SDKs from the last snapshot of the arm and the gripper, never waiting on
    PyBullet; each servo request exchanges the latest setpoint and gripper command for one period of physics
    and a new snapshot (lockstep), so the arm moves one setpoint per period as before. Renders and ground
    truth are requests too.

    Args:
        conn: a ``multiprocessing`` connection to the twin process, after its ready message.
        config: the cell configuration.
        ready: the twin's ready message (intrinsics, first snapshot).
    """

    def __init__(self, conn: Any, config: Config, ready: dict[str, Any]):
        self._conn, self.config = conn, config
        self._io = threading.Lock()
        self.lock = threading.RLock()                # guards the snapshot; never held across a request
        self.intrinsics = ready["intrinsics"]
        self.snapshot = ready["snapshot"]
        self.arm = RemoteArm(self)
        self.gripper = RemoteGripper(self)
        self.ground_truth = RemoteTruth(self)
        self.links: list[Any] = []                   # gripper links (the bus process), as in Twin.attach_gripper
        self._owed = 0                               # control periods not yet stepped (see step_period)
        self.closed = False

    def request(self, op: str, *args: Any, timeout: float = 60.0) -> Any:
        with self._io:
            return self._exchange(op, args, timeout)

    def _exchange(self, op: str, args: tuple[Any, ...], timeout: float = 60.0) -> Any:
        if self.closed:
            raise EmulatorError("the twin process is closed")
        self._conn.send((op, args))
        if not self._conn.poll(timeout):
            raise EmulatorError(f"the twin process did not answer {op!r} within {timeout:g} s")
        status, value = self._conn.recv()
        if status == "error":
            raise value
        return value

    def step_period(self) -> None:
        """One servo request's worth: send the pending setpoint and gripper command, take the new snapshot.

        While another request is in flight (a render takes 30 ms to seconds) the period is owed, not waited
        for: the controller emulator answers the next setpoint at once, as a controller does while a camera
        exposes, and the owed periods are stepped with the next exchange. Renders happen at looks, where the
        arm holds, so the owed periods are holds.
        """
        self._owed += 1
        if not self._io.acquire(blocking=False):
            return
        try:
            for link in self.links:
                link.apply()
            q, command = self.arm.take(), self.gripper.take()
            periods, self._owed = self._owed, 0
            snapshot = self._exchange("servo", (q, command, periods))
        finally:
            self._io.release()
        self._new_snapshot(snapshot)

    def _new_snapshot(self, snapshot: Any) -> None:
        with self.lock:
            self.snapshot = snapshot
        for link in self.links:
            link.refresh()

    def catch_up(self) -> None:
        """Nothing to do: the snapshot is refreshed with every servo request."""

    def render(self) -> Any:
        return self.request("render")

    def home(self) -> None:
        """The arm back at home (see :meth:`Twin.home`), and a fresh snapshot."""
        self.request("home")
        self._new_snapshot(self.request("snapshot"))

    def attach_gripper(self, make: Any) -> Any:
        """``make(gripper, clock)``: a link (``apply()``, ``refresh()``) called around each servo exchange."""
        link = make(self.gripper, self.gripper)
        self.links.append(link)
        return link

    def start(self) -> RemoteTwin:
        return self

    def close(self) -> None:
        if self.closed:
            return
        with contextlib.suppress(Exception):
            self.request("close", timeout=10.0)
        self.closed = True


class RemoteArm:
    """The twin's arm for the controller emulator: joints and fault from the snapshot, setpoints sent on."""

    def __init__(self, twin: RemoteTwin):
        self._twin = twin
        self._pending: Any = None

    def joint_positions(self) -> Any:
        return self._twin.snapshot[0]

    def fault(self) -> str | None:
        return self._twin.snapshot[1]

    def command_joints(self, q: Any) -> None:
        self._pending = q

    def take(self) -> Any:
        q, self._pending = self._pending, None
        return q

    def stop(self) -> None:
        self._pending = None
        self._twin.request("stop")

    def clear_fault(self) -> None:
        self._twin.request("clear_fault")
        self._twin._new_snapshot(self._twin.request("snapshot"))


class RemoteGripper:
    """The twin's gripper for the servo emulator (``gripper.state()``, ``gripper.command()``, ``clock.now()``)."""

    def __init__(self, twin: RemoteTwin):
        self._twin = twin
        self.gripper, self.clock = self, self
        self._pending: Any = None

    def state(self) -> Any:
        return self._twin.snapshot[2]

    def now(self) -> float:
        return float(self._twin.snapshot[3])

    def command(self, width_mm: float, speed: float, force: float) -> None:
        self._pending = (float(width_mm), float(speed), float(force))

    def take(self) -> Any:
        command, self._pending = self._pending, None
        return command


class RemoteTruth:
    """The twin's ground truth (:class:`arrc_bt.ports.GroundTruth`), read from the twin process."""

    def __init__(self, twin: RemoteTwin):
        self._twin = twin

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *args: self._twin.request("truth", name, *args)
