"""The hardware cell: the xArm 850, the Dynamixel gripper and the RealSense camera behind the ports.

:func:`make_xarm_cell` is the ``xarm`` backend of :func:`arrc_bt.backends.make_cell`. It connects the xArm
first (fences and kinematics checked before anything else can move), then the gripper, then the camera,
and closes what it opened if a later part fails. Time is the wall clock; ``advance`` waits for the servo
stream's next send, so the tree ticks in step with the setpoints the controller receives. There is no
ground truth.

Emulation: ``emulate`` starts the twin and the xArm and Dynamixel emulators in a process of their own
(:class:`arrc_bt.hardware.emulated.EmulatorProcess`; loopback and a pty), the RealSense software device in
this one, and points the real SDK adapters at them. ``--gripper-port emulated`` and
``--camera emulated`` use the emulators already running in this process for the given controller address;
where a device emulator is not available the twin's own gripper or camera port stands in, under the twin's
lock, and the cell says so in :attr:`HardwareCell.notes`.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import importlib
import logging
import sys
from collections.abc import Callable
from typing import Any

from arrc_bt.config import Config
from arrc_bt.failures import FailureKind
from arrc_bt.hardware.clock import ControlClock
from arrc_bt.hardware.codes import HardwareError, XArmError
from arrc_bt.hardware.realsense import CameraError
from arrc_bt.hardware.xarm import XArm, connect_xarm
from arrc_bt.lifecycle import ActionFailed
from arrc_bt.ports import Camera, Cell, Frame, Gripper

log = logging.getLogger(__name__)

EMULATED = "emulated"
_EMULATORS = "arrc_bt.sim.emulators"        # named by string: the core imports no simulator module


class Locked:
    """A twin port called under the twin's lock (the twin is stepped by another thread)."""

    def __init__(self, port: Any, lock: Any):
        self._port, self._lock = port, lock

    def __getattr__(self, name: str) -> Any:
        value = getattr(self._port, name)
        if not callable(value):
            return value

        def locked(*args: Any, **kwargs: Any) -> Any:
            with self._lock:
                return value(*args, **kwargs)
        return locked


class HandCamera:
    """A camera whose frames carry the arm's measured joints and the cell's clock (a RealSense knows neither).

    ``expose`` is called before each capture: an emulated camera renders on request (see
    ``arrc_bt.sim.emulators``); a real one streams on its own and needs nothing.

    A camera that delivers no frame (a dropout, a cable pulled: the adapter's :class:`CameraError` after its
    timeout) fails the look that asked for it, with the camera's reason: the step fails like any other
    (``failed``), the tree's failure path holds the arm and retreats, and the run ends with that reason. It is
    not a traceback: a camera going away is the cell's environment, not a bug of ours.
    """

    def __init__(self, camera: Camera, arm: XArm, clock: ControlClock, expose: Callable[[], None] | None = None):
        self.camera, self.arm, self.clock, self.expose = camera, arm, clock, expose
        self.frames = 0

    def capture(self) -> Frame:
        q = self.arm.joint_positions()
        if self.expose is not None:
            self.expose()
        try:
            frame = self.camera.capture()
        except CameraError as exc:
            raise ActionFailed(str(exc), FailureKind.FAILED) from None
        self.frames += 1
        return dataclasses.replace(frame, stamp=self.clock.now(), joints=q)

    def close(self) -> None:
        close = getattr(self.camera, "close", None)
        if callable(close):
            close()


class TickGripper:
    """The gripper read at most once per tick: the monitor, the trace and the action all see that one reading.

    Each ``state()`` of the Dynamixel driver is a bus transaction (about a millisecond, a reply budget of ~36 ms);
    three readers per tick made three of them for one instant of control time. A command, an emergency open or a
    new tick reads afresh.
    """

    def __init__(self, gripper: Gripper, clock: ControlClock):
        self._gripper, self._clock = gripper, clock
        self._state: Any = None
        self._at: float | None = None
        self.reads = 0

    def state(self) -> Any:
        now = self._clock.now()
        if self._at != now or self._state is None:
            self._state, self._at = self._gripper.state(), now
            self.reads += 1
        return self._state

    def command(self, width_mm: float, speed: float, force: float) -> None:
        self._at = None
        self._gripper.command(width_mm, speed, force)

    def emergency_open(self) -> None:
        self._at = None
        self._gripper.emergency_open()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._gripper, name)


class HardwareCell(Cell):
    """The real cell (or the real SDKs on emulators) as a :class:`arrc_bt.ports.Cell`."""

    backend = "xarm"

    def __init__(self, arm: XArm, gripper: Gripper, camera: HandCamera, clock: ControlClock,
                 closers: list[Callable[[], None]], emulators: Any = None, notes: list[str] | None = None):
        super().__init__(arm, gripper, camera, clock)
        self.xarm, self.emulators = arm, emulators
        self.notes = list(notes or [])
        self._closers = closers
        self._closed = False
        self._facts = self._read_facts()

    @property
    def is_hardware(self) -> bool:
        return True

    @property
    def dry_run(self) -> bool:
        return self.xarm.stream is None

    def advance(self, dt: float) -> None:
        """Wait for the servo stream to send this tick's setpoint (or a period without one), then move time on."""
        if self.xarm.next_tick(timeout_s=max(4 * dt, 0.5)) is None:
            self.clock.sleep_to_next(dt)
        self.clock.tick(dt)

    def close(self) -> None:
        """Stop the arm and release the devices (camera, gripper, arm, then owned emulators)."""
        if self._closed:
            return
        self._closed = True
        for close in reversed(self._closers):
            try:
                close()
            except Exception as exc:             # keep closing the rest: the arm must be released
                log.warning("closing the hardware cell: %s", exc)

    def connect_facts(self) -> dict[str, Any]:
        """What the devices said about themselves at connect, for the run's summary (``summary.json: cell``).

        The controller's firmware and SDK version, the fences it read back, our kinematics' error against its
        pose, the servo's model and firmware, the camera's serial and firmware: read once at connect, so a
        device lost mid-run does not take them from the record of that run.
        """
        return copy.deepcopy(self._facts)

    def info(self) -> dict[str, Any]:
        """The connect facts and how far control time lags the wall clock now."""
        return {**self.connect_facts(), "control_lag_s": round(self.clock.lag_s, 3)}

    def _read_facts(self) -> dict[str, Any]:
        out: dict[str, Any] = {"xarm": self.xarm.info.to_json(), "dry_run": self.dry_run, "notes": self.notes}
        for name, port in (("gripper", self.gripper), ("camera", getattr(self.camera, "camera", None))):
            info = getattr(port, "info", None)
            try:
                out[name] = info() if callable(info) else {"port": type(port).__name__}
            except Exception as exc:             # a device that cannot say: the record says so, the run goes on
                out[name] = {"error": f"{type(exc).__name__}: {exc}"}
        return out


def make_xarm_cell(config: Config, robot_ip: str | None = None, gripper_port: str | None = None,
                   camera: str | None = None, dry_run: bool = False, clear_errors: bool = False,
                   emulate: str | bool | None = None, scene: str = "default", seed: int = 0,
                   renderer: str = "auto") -> HardwareCell:
    """Connect the xArm at ``robot_ip``, the gripper on ``gripper_port`` and the camera ``camera``.

    Args:
        config: the cell configuration.
        robot_ip: the controller's IPv4 address (ignored with ``emulate``).
        gripper_port: the Dynamixel serial device, or ``emulated``.
        camera: the RealSense serial number, or ``emulated`` (default: ``camera.yaml: device.serial``).
        dry_run: connect and check everything but enable nothing: no setpoint is accepted.
        clear_errors: the operator allows clearing controller errors.
        emulate: start the twin and the device emulators in this process and use them: ``"lockstep"`` (or
            True: physics advances one period per servo setpoint, repeatable on a busy machine) or
            ``"realtime"`` (physics on the wall clock, as a real arm).
        scene, seed, renderer: the twin's scene when emulating.

    Raises:
        XArmError (a :class:`arrc_bt.backends.BackendError`): a device is missing, refuses, or fails a check.
    """
    closers: list[Callable[[], None]] = []
    notes: list[str] = []
    emulators = None
    camera = camera or config.camera.device.serial
    _quick_thread_switches(closers)
    try:
        if emulate:
            if emulate not in (True, "lockstep", "realtime"):
                raise XArmError(f"emulate {emulate!r}: use 'lockstep' or 'realtime'")
            from arrc_bt.hardware.emulated import EmulatorProcess

            emulators = EmulatorProcess(config, scene=scene, seed=seed, renderer=renderer,
                                        realtime=emulate == "realtime")
            closers.append(emulators.close)
            robot_ip, gripper_port, camera = emulators.robot_ip, EMULATED, EMULATED
            notes += emulators.notes
        if not robot_ip:
            raise XArmError("the xarm cell needs --robot-ip IP (or --emulate)")
        arm = connect_xarm(config, robot_ip, clear_errors=clear_errors, dry_run=dry_run)
        closers.append(arm.close)
        emulators = emulators or _running(robot_ip, gripper_port, camera)
        gripper = _open_gripper(config, gripper_port, emulators, notes, closers)
        cam = _open_camera(config, camera, emulators, notes, closers)
        clock = ControlClock()
        expose = emulators.expose if emulators is not None and camera == EMULATED else None
        return HardwareCell(arm, TickGripper(gripper, clock), HandCamera(cam, arm, clock, expose), clock, closers,
                            emulators, notes)
    except BaseException:
        for close in reversed(closers):
            with contextlib.suppress(Exception):
                close()
        raise


#: Opening the gripper is tried this often when the servo does not answer (its first ping has no retry).
GRIPPER_OPEN_ATTEMPTS = 3

#: The longest a thread waits for the interpreter lock (s). Python's 5 ms default lets the SDK's threads, the
#: servo stream and the tree hand the lock round slowly enough that one read-and-send takes tens of ms.
SWITCH_INTERVAL_S = 0.0005


def _quick_thread_switches(closers: list[Callable[[], None]]) -> None:
    before = sys.getswitchinterval()
    sys.setswitchinterval(min(before, SWITCH_INTERVAL_S))
    closers.insert(0, lambda: sys.setswitchinterval(before))


def _emulators_module() -> Any:
    try:
        return importlib.import_module(_EMULATORS)
    except ImportError as exc:
        raise XArmError(f"the emulators need the simulator (pybullet): {exc}") from None


def _running(robot_ip: str, gripper_port: str | None, camera: str | None) -> Any:
    if EMULATED not in (gripper_port, camera):
        return None
    found = _emulators_module().find(robot_ip)
    if found is None:
        raise XArmError(f"'{EMULATED}' devices exist only in the process running the emulators for {robot_ip}: "
                        "use `arrc run --cell xarm --emulate`, or give --gripper-port PORT and --camera SERIAL")
    return found


def _open_gripper(config: Config, port: str | None, emulators: Any, notes: list[str],
                  closers: list[Callable[[], None]]) -> Gripper:
    if port == EMULATED and emulators.gripper_port:
        port = emulators.gripper_port
    elif port == EMULATED and hasattr(emulators, "twin"):
        notes.append("gripper: the twin's own gripper port (no Dynamixel bus emulator)")
        return Locked(emulators.twin.cell.gripper, emulators.twin.lock)    # type: ignore[return-value]
    if not port:
        raise XArmError("the xarm cell needs --gripper-port PORT (the Dynamixel serial device) or 'emulated'")
    try:
        from arrc_bt.hardware.dynamixel import DynamixelGripper
    except ImportError as exc:
        raise XArmError(f"the Dynamixel gripper adapter is not available: {exc}") from None
    for attempt in range(GRIPPER_OPEN_ATTEMPTS):
        try:
            gripper = DynamixelGripper.from_config(config, port)
            break
        except RuntimeError as exc:              # GripperError: the port, the servo or a setting
            if attempt + 1 == GRIPPER_OPEN_ATTEMPTS or "answers" not in str(exc):
                raise HardwareError(f"gripper on {port}: {exc}") from None
            log.warning("gripper on %s did not answer its first ping; trying again", port)
    closers.append(gripper.close)
    return gripper


def _open_camera(config: Config, camera: str | None, emulators: Any, notes: list[str],
                 closers: list[Callable[[], None]]) -> Camera:
    device = None
    settings = config.camera.device
    if camera == EMULATED:
        device = emulators.camera_device
        if device is None and hasattr(emulators, "twin"):
            notes.append("camera: the twin's own eye-in-hand camera (no RealSense emulator)")
            return Locked(emulators.twin.cell.camera, emulators.twin.lock)  # type: ignore[return-value]
    if not camera:
        raise XArmError("the xarm cell needs --camera SERIAL (the RealSense serial number), 'emulated', or "
                        "camera.yaml device.serial")
    try:
        from arrc_bt.hardware.realsense import RealSenseCamera
    except ImportError as exc:
        raise XArmError(f"the RealSense camera adapter is not available: {exc}") from None
    if device is not None:
        emulators.expose()                       # the warm-up pair the adapter waits for
    try:
        cam = RealSenseCamera.open(config, None if device is not None else camera, device=device, fps=settings.fps,
                                   timeout_s=settings.timeout_s, warmup_s=settings.warmup_s)
    except RuntimeError as exc:                  # CameraError: absent, wrong serial, no frames
        raise HardwareError(f"camera {camera}: {exc}") from None
    closers.append(cam.close)
    return cam
