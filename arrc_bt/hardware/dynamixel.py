"""The Dynamixel parallel gripper (Protocol 2.0) as a :class:`arrc_bt.ports.Gripper`, over ``dynamixel_sdk``.

What it checks and why:

- **Start-up**: the port opens at a baud rate the SDK accepts; the configured ID answers a ping with the
  configured model's number (a different servo is refused, not driven); a hardware error left latched from
  before refuses the start unless a reboot is asked for; the EEPROM settings (operating mode, the servo's own
  effort ceiling, position limits at the stroke's ends) are written with torque off when they differ and read
  back; then the jaws hold where they are with torque on.
- **Values on the wire**: reads come back unsigned and are converted with the register's signedness; every
  write is checked against the byte-stuffing the Python SDK never does (a Goal Position is nudged by a pulse,
  anything else is refused).
- **Status**: every status packet's error byte is checked; the alert bit means Hardware Error Status is read,
  put in words and reported as the gripper's fault.
- **Protection**: a hardware error, a load above ``servo.overload_load`` for ``servo.overload_s``, or a move
  making no progress with no load for ``servo.stall_s`` opens the jaws at once (:meth:`emergency_open`, which
  reboots a servo whose torque a hardware error turned off). A grasp is detected by load and time: jaws stopped
  short of their goal for ``grasp_monitor.settle_s`` with a load of at least ``grasp_min_load``.
- **Silence**: a transaction without a (valid) reply is retried ``servo.reply_retries`` times (each try waits
  ``servo.reply_timeout_ms``, at least the SDK's own ~36 ms: :func:`port_handler`); then the servo is reported
  lost, with the port, ID and SDK reason.
- **Exit**: :meth:`close` turns torque off and releases the port.

The MX-28(2.0) has no Current Limit and no current-based position mode, and its address 126 is Present Load:
the model table (``config/gripper/servo_models.yaml``) maps the driver's roles to PWM Limit, Goal PWM and
Present Load there, and the driver runs it in plain position mode.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from arrc_bt.config import Config, ConfigError
from arrc_bt.hardware.dynamixel_registers import (
    EEPROM_END,
    MODELS_FILE,
    ServoModel,
    ServoModels,
    load_servo_models,
    needs_stuffing,
    stuffing_free,
    to_signed,
    to_unsigned,
    write_payload,
)
from arrc_bt.ports import GripperState

log = logging.getLogger(__name__)

COMM_SUCCESS, COMM_RX_TIMEOUT, COMM_RX_CORRUPT = 0, -3001, -3002
ERRBIT_ALERT = 0x80
#: The force (SDK units) of an emergency open: the lowest, like the twin's.
EMERGENCY_FORCE = 1.0
#: The registers one state read covers (a single READ of a contiguous block).
STATE_REGISTERS = ("moving", "present_effort", "present_velocity", "present_position")


class GripperError(RuntimeError):
    """The gripper cannot do what was asked; the message is one line naming the port, ID and reason."""


class ServoLost(GripperError):
    """The servo stopped answering (no, or only corrupt, status packets after the retries)."""


@dataclass
class _Watch:
    """What the protection and grasp detection remember between state reads."""

    goal: int = 0
    closing: bool = False
    progress_pos: int = 0
    progress_t: float = 0.0
    over_since: float | None = None
    still_since: float | None = None
    holding: bool = False


def port_handler(path: str, reply_timeout_ms: float = 0.0) -> Any:
    """dynamixel-sdk's ``PortHandler`` on ``path``: one try waits at least ``reply_timeout_ms`` for its reply
    (``servo.reply_timeout_ms``), and its timeout counts only when nothing has arrived.

    - **The wait.** The SDK waits 2 x 16 ms (an FTDI adapter's default latency timer) + 2 ms + the packet's
      transmission time, assuming the host delivers serial data at once. The kernel's tty layer delivers it
      through an ordinary worker thread, and on a loaded host that ran up to 124 ms late (load 14-16 on two
      cores, docs/HARDWARE.md, *The link under load*). A USB adapter's replies take the same path. Three tries
      of 36 ms (the shipped retries) lost a servo that was answering.
    - **The look.** The SDK busy-polls in Python, a read, then a check of its deadline. A thread held off between
      the two (another thread holding the interpreter lock, or the CPU) comes back past the deadline with the
      reply in the buffer: the SDK calls it a timeout, and the retry's ``clearPort`` throws the reply away. So
      past the deadline this port looks once more: bytes waiting are read (once per transaction).
    """
    from dynamixel_sdk import PortHandler

    class _Port(PortHandler):  # type: ignore[misc,valid-type]
        def setPacketTimeout(self, packet_length: int) -> None:
            super().setPacketTimeout(packet_length)
            self.packet_timeout = max(self.packet_timeout, reply_timeout_ms)
            self._looked_again = False

        def setPacketTimeoutMillis(self, msec: float) -> None:
            super().setPacketTimeoutMillis(msec)
            self._looked_again = False

        def isPacketTimeout(self) -> bool:
            if self.getTimeSinceStart() <= self.packet_timeout:
                return False
            if not getattr(self, "_looked_again", True) and self.ser.in_waiting:
                self._looked_again = True        # the reply came while this thread was not polling: read it
                return False
            self.packet_timeout = 0
            return True

    return _Port(path)


class DynamixelGripper:
    """The gripper port over one Dynamixel servo. Build it with :meth:`from_config`.

    Args:
        config: the cell config (``gripper`` section and the gripper caps in ``robot.limits``).
        model: the servo model's table; models: all tables (for hardware-error words).
        port: an open ``dynamixel_sdk.PortHandler``; packet: ``PacketHandler(2.0)``.
        clock: time for the protection timers (wall clock on a real cell).
    """

    def __init__(self, config: Config, model: ServoModel, models: ServoModels, port: Any, packet: Any,
                 clock: Callable[[], float] = time.monotonic):
        self.config, self.model, self._models = config, model, models
        self._cfg = config.gripper
        self._servo = config.gripper.servo
        self._port, self._packet, self._clock = port, packet, clock
        self._fault: str | None = None
        self._lost = False
        self._closed = False
        self._last_error = 0
        self._watch = _Watch()
        self._last = GripperState(width_mm=self._cfg.stroke_mm[1], load=0.0, moving=False)
        self.firmware = 0

    # ---------------------------------------------------------------------------------------------- start

    @classmethod
    def from_config(cls, config: Config, port: str | None = None, clock: Callable[[], float] = time.monotonic,
                    reboot_on_error: bool = False) -> DynamixelGripper:
        """Open the port, find and check the servo, configure it and hold the jaws where they are.

        Args:
            config: the cell config.
            port: the serial device (default ``servo.port`` of the gripper config).
            clock: time for the protection timers.
            reboot_on_error: reboot a servo that reports a hardware error at start instead of refusing.

        Raises:
            ConfigError: the servo model is unknown or a configured value is outside what it accepts.
            GripperError: the SDK is missing, the port does not open, the servo does not answer, is another
                model, reports a hardware error, or refuses a setting.
        """
        models_file = config.root / "gripper" / MODELS_FILE
        models = load_servo_models(models_file)
        model = models.by_name(config.gripper.servo.model, config.root / "gripper" / "gripper_config.yaml")
        _check_against_model(config, model)
        try:
            from dynamixel_sdk import PacketHandler
        except ImportError:
            raise GripperError("dynamixel-sdk is not installed: pip install 'arrc-bt[hardware]'") from None
        path = port or config.gripper.servo.port
        handler = port_handler(path, config.gripper.servo.reply_timeout_ms)
        try:
            opened = handler.openPort()
        except Exception as exc:  # pyserial raises SerialException (an OSError subclass on some versions)
            raise GripperError(f"gripper port {path}: cannot open it ({exc})") from None
        if not opened or not handler.setBaudRate(config.gripper.servo.baudrate):
            handler.closePort()
            raise GripperError(f"gripper port {path}: the SDK refused baud rate {config.gripper.servo.baudrate}")
        gripper = cls(config, model, models, handler, PacketHandler(2.0), clock)
        try:
            gripper._start(reboot_on_error)
        except BaseException:
            gripper._release_port()
            raise
        return gripper

    def _start(self, reboot_on_error: bool) -> None:
        s = self._servo
        number, result, _ = self._packet.ping(self._port, s.id)
        if result != COMM_SUCCESS:
            raise ServoLost(f"gripper port {self._where()}: no Dynamixel answers as ID {s.id} at {s.baudrate} bps "
                            f"({self._packet.getTxRxResult(result)}); check power, wiring, ID and baud rate")
        if number != self.model.model_number:
            raise GripperError(
                f"gripper port {self._where()}: ID {s.id} is {self._models.name_of(number)} (model number "
                f"{number}), but gripper_config.yaml servo.model is {s.model} ({self.model.model_number}); "
                f"refusing to drive it")
        self.firmware = self._read("firmware_version")
        error = self._read("hardware_error_status")
        if error:
            if not reboot_on_error:
                raise GripperError(f"gripper ID {s.id}: hardware error at start: {self._models.describe_error(error)} "
                                   f"(status 0x{error:02x}); fix the cause, then power-cycle or reboot the servo")
            self._reboot()
        self._configure()

    def _configure(self) -> None:
        """EEPROM (torque off, only what differs, read back) then RAM, and hold where the jaws are."""
        s, m = self._servo, self.model
        self._write("torque_enable", 0)
        lo, hi = sorted((s.position_closed, s.position_open))
        for name, value in (("operating_mode", m.gripping_mode), ("effort_limit", s.effort_limit),
                            ("min_position_limit", lo), ("max_position_limit", hi)):
            if self._read(name) != value:
                self._write(name, value)
                got = self._read(name)
                if got != value:
                    raise GripperError(f"gripper ID {s.id}: {name} reads back {got} after writing {value}")
        here = self._read("present_position")
        self._write("goal_effort", self._effort(EMERGENCY_FORCE))
        self._write("profile_velocity", self._profile_velocity(self.config.robot.limits.gripper_max_speed))
        self._write("goal_position", self._stuffing_free_goal(min(max(here, lo), hi)))
        self._write("torque_enable", 1)
        self._watch = _Watch(goal=here, progress_pos=here, progress_t=self._clock())

    # ---------------------------------------------------------------------------------------------- the port

    def command(self, width_mm: float, speed: float, force: float) -> None:
        """Go to ``width_mm`` at ``speed``, squeezing with at most ``force`` (SDK units, within the caps).

        Raises:
            ValueError: a value is not finite, the width is outside the stroke, or speed/force is not in
                (0, cap].
            GripperError: the servo is lost, faulted beyond a reboot, or refused a register.
        """
        lo, hi = self._cfg.stroke_mm
        lim = self.config.robot.limits
        for name, v, cap in (("width_mm", width_mm, None), ("speed", speed, lim.gripper_max_speed),
                             ("force", force, lim.gripper_max_force)):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"gripper command: {name} must be a finite number, got {v!r}")
            if cap is not None and not 0 < v <= cap:
                raise ValueError(f"gripper command: {name} {v} must be in (0, {cap}] (robot.yaml limits)")
        if not lo <= width_mm <= hi:
            raise ValueError(f"gripper command: width_mm {width_mm} is outside the stroke [{lo}, {hi}] mm")
        self._recover_if_needed()
        goal = self._stuffing_free_goal(self._pulse(width_mm))
        self._write("goal_effort", self._effort(force))
        self._write("profile_velocity", self._profile_velocity(speed))
        self._write("goal_position", goal)
        here = self._pulse(self._last.width_mm)
        closing = (goal - here) * (self._servo.position_closed - self._servo.position_open) > 0
        self._watch = _Watch(goal=goal, closing=closing, progress_pos=here, progress_t=self._clock())

    def state(self) -> GripperState:
        """Width, load and motion from one block read; protection runs here (it may open the jaws)."""
        if self._lost:
            return GripperState(self._last.width_mm, 0.0, False, self._fault)
        try:
            values, alert = self._read_block(STATE_REGISTERS)
        except ServoLost as exc:
            self._fault = str(exc)
            return GripperState(self._last.width_mm, 0.0, False, self._fault)
        width = self._width(values["present_position"])
        load = abs(values["present_effort"]) / self._servo.present_effort_per_n / self._cfg.sdk_force_to_n
        self._last = GripperState(width, load, bool(values["moving"]), self._fault)
        if alert:
            self._on_hardware_error()
        else:
            self._protect(values["present_position"], load, bool(values["moving"]))
        return GripperState(width, load, self._last.moving, self._fault)

    def emergency_open(self) -> None:
        """Open at once with the lowest force and full speed; reboots the servo if a hardware error holds it.

        Never raises: on an emergency there is nobody to catch it. A servo that does not answer stays reported
        as the gripper's fault.
        """
        try:
            if self._lost:
                self._ping_again()
            if self._read("hardware_error_status"):
                self._reboot()
                self._configure()
            self._write("goal_effort", self._effort(EMERGENCY_FORCE))
            self._write("profile_velocity", self._profile_velocity(self.config.robot.limits.gripper_max_speed))
            self._write("goal_position", self._stuffing_free_goal(self._servo.position_open))
            self._watch = _Watch(goal=self._servo.position_open, progress_pos=self._pulse(self._last.width_mm),
                                 progress_t=self._clock())
        except GripperError as exc:
            log.error("gripper emergency open failed: %s", exc)
            self._fault = self._fault or str(exc)

    def grasped(self) -> bool:
        """True once the jaws stopped on something: short of the goal, still, loaded (see the module doc)."""
        return self._watch.holding

    def close(self) -> None:
        """Torque off and release the port. Safe to call twice; never raises."""
        if self._closed:
            return
        self._closed = True
        if not self._lost:
            try:
                self._write("torque_enable", 0)
            except GripperError as exc:
                log.warning("gripper: torque off at exit failed: %s", exc)
        self._release_port()

    def info(self) -> dict[str, Any]:
        """What ``arrc doctor`` shows: model, firmware, ID, port, limits in force and any hardware error."""
        s = self._servo
        out: dict[str, Any] = {"model": s.model, "model_number": self.model.model_number, "firmware": self.firmware,
                               "id": s.id, "port": self._where(), "baudrate": s.baudrate,
                               "sdk": _sdk_version()}
        try:
            out.update(operating_mode=self._read("operating_mode"),
                       effort_limit={"register": self.model.roles["effort_limit"], "value": self._read("effort_limit")},
                       position_limits=[self._read("min_position_limit"), self._read("max_position_limit")],
                       hardware_error=self._models.describe_error(self._read("hardware_error_status")))
        except GripperError as exc:
            out["error"] = str(exc)
        return out

    # ---------------------------------------------------------------------------------------------- protection

    def _protect(self, pos: int, load: float, moving: bool) -> None:
        s, w, now = self._servo, self._watch, self._clock()
        if load > s.overload_load:
            w.over_since = now if w.over_since is None else w.over_since
            if now - w.over_since >= s.overload_s:
                self._trip(f"overload: load {load:.0f} above servo.overload_load {s.overload_load:g} for "
                           f"{now - w.over_since:.2f} s")
                return
        else:
            w.over_since = None
        if load < self._cfg.grasp_min_load:
            w.holding, w.still_since = False, None
        if abs(pos - w.progress_pos) > s.position_tolerance:
            w.progress_pos, w.progress_t, w.still_since = pos, now, None
        away = abs(pos - w.goal) > s.position_tolerance
        if not away:
            w.progress_t = now
        elif load >= self._cfg.grasp_min_load:
            w.still_since = now if w.still_since is None or moving else w.still_since
            w.holding = w.closing and now - w.still_since >= self._cfg.grasp_monitor.settle_s
        elif now - w.progress_t >= s.stall_s:
            self._trip(f"stall: jaws at pulse {pos}, goal {w.goal}, no progress and no load for "
                       f"{now - w.progress_t:.1f} s")

    def _trip(self, reason: str) -> None:
        self._fault = f"gripper ID {self._servo.id}: {reason}; jaws opened"
        log.error("%s", self._fault)
        self.emergency_open()

    def _on_hardware_error(self) -> None:
        try:
            error = self._read("hardware_error_status")
        except GripperError as exc:
            self._fault = str(exc)
            return
        self._trip(f"hardware error {self._models.describe_error(error)} (status 0x{error:02x}), servo rebooted")

    def _recover_if_needed(self) -> None:
        """Before a command: find a lost servo again and clear a fault the emergency open dealt with."""
        if self._lost:
            self._ping_again()
        if self._fault is not None:
            error = self._read("hardware_error_status")
            if error:
                raise GripperError(f"gripper ID {self._servo.id}: hardware error "
                                   f"{self._models.describe_error(error)} persists")
            self._fault = None

    def _ping_again(self) -> None:
        number, result, _ = self._packet.ping(self._port, self._servo.id)
        if result != COMM_SUCCESS or number != self.model.model_number:
            raise ServoLost(self._fault or f"gripper ID {self._servo.id} on {self._where()} is not answering")
        self._lost = False

    def _reboot(self) -> None:
        s = self._servo
        result, _ = self._packet.reboot(self._port, s.id)
        deadline = time.monotonic() + s.reboot_timeout_s
        while time.monotonic() < deadline:
            time.sleep(0.02)
            _, result, _ = self._packet.ping(self._port, s.id)
            if result == COMM_SUCCESS:
                return
        raise ServoLost(f"gripper ID {s.id} on {self._where()} did not answer within servo.reboot_timeout_s "
                        f"{s.reboot_timeout_s:g} s after a reboot")

    # ---------------------------------------------------------------------------------------------- registers

    def _read(self, name: str) -> int:
        values, _ = self._read_block((name,))
        return values[name]

    def _read_block(self, names: tuple[str, ...]) -> tuple[dict[str, int], bool]:
        """One READ covering ``names``: their signed/unsigned values and whether the alert bit was set."""
        regs = {n: self.model.register(n) for n in names}
        start = min(a for a, _, _ in regs.values())
        length = max(a + n for a, n, _ in regs.values()) - start
        data = self._transact(f"a read of {', '.join(names)}", self._packet.readTxRx, start, length)
        if len(data) != length:
            raise self._lose(f"a read of {', '.join(names)}", f"{len(data)} bytes instead of {length}")
        values = {}
        for n, (a, size, signed) in regs.items():
            raw = int.from_bytes(bytes(data[a - start:a - start + size]), "little")
            values[n] = to_signed(raw, size) if signed else raw
        return values, bool(self._last_error & ERRBIT_ALERT)

    def _write(self, name: str, value: int) -> None:
        address, size, signed = self.model.register(name)
        raw = to_unsigned(value, size) if signed else value
        if needs_stuffing(write_payload(address, size, raw)):
            raise GripperError(f"gripper ID {self._servo.id}: writing {value} to {name} would need byte stuffing, "
                               f"which dynamixel-sdk does not do")
        if address < EEPROM_END and name != "torque_enable":
            log.info("gripper ID %d: EEPROM %s := %d", self._servo.id, name, value)
        self._transact(f"a write of {value} to {name}", self._packet.writeTxRx, address, size,
                       [(raw >> (8 * i)) & 0xFF for i in range(size)], check_alert=False)

    def _transact(self, what: str, call: Callable[..., Any], *args: Any, check_alert: bool = True) -> Any:
        """Run one SDK transaction with retries; raise on a status error other than the alert bit."""
        sdk = self._packet
        result = COMM_SUCCESS
        for _ in range(self._servo.reply_retries + 1):
            out = call(self._port, self._servo.id, *args)
            data, result, error = (out[0], out[1], out[2]) if len(out) == 3 else (None, out[0], out[1])
            if result == COMM_SUCCESS:
                self._last_error = error
                if error & ~ERRBIT_ALERT:
                    raise GripperError(f"gripper ID {self._servo.id} refused {what}: {sdk.getRxPacketError(error)}")
                return data
            if result not in (COMM_RX_TIMEOUT, COMM_RX_CORRUPT):
                break
        raise self._lose(what, sdk.getTxRxResult(result))

    def _lose(self, what: str, reason: str) -> ServoLost:
        self._lost = True
        budget = max(11 * 10_000 / self._servo.baudrate + 34, self._servo.reply_timeout_ms)
        self._fault = (f"gripper ID {self._servo.id} on {self._where()} stopped answering: {what} failed "
                       f"{self._servo.reply_retries + 1} times ({reason}; each try waits ~{budget:.0f} ms)")
        return ServoLost(self._fault)

    def _release_port(self) -> None:
        try:
            if getattr(self._port, "is_open", False):
                self._port.closePort()
        except Exception as exc:  # closing a vanished device must not hide the error that got us here
            log.warning("gripper: closing %s failed: %s", self._where(), exc)

    def _where(self) -> str:
        return str(getattr(self._port, "port_name", self._servo.port))

    # ---------------------------------------------------------------------------------------------- units

    def _pulse(self, width_mm: float) -> int:
        lo, hi = self._cfg.stroke_mm
        s = self._servo
        return round(s.position_closed + (width_mm - lo) / (hi - lo) * (s.position_open - s.position_closed))

    def _width(self, pulse: int) -> float:
        lo, hi = self._cfg.stroke_mm
        s = self._servo
        return lo + (pulse - s.position_closed) / (s.position_open - s.position_closed) * (hi - lo)

    def _stuffing_free_goal(self, pulse: int) -> int:
        address, size, signed = self.model.register("goal_position")
        return stuffing_free(address, size, pulse, signed, tolerance=max(1, self._servo.position_tolerance // 2))

    def _profile_velocity(self, speed: float) -> int:
        """SDK speed -> jaw mm/s (``sdk_speed_to_mm_s``) -> pulse/s -> Profile Velocity units, rounded down so the
        jaws never run faster than asked (and never 0, which the servo reads as unlimited)."""
        lo, hi = self._cfg.stroke_mm
        mm_per_pulse = (hi - lo) / abs(self._servo.position_open - self._servo.position_closed)
        pulse_per_s_per_unit = self.model.velocity_unit_rpm * self.model.pulses_per_rev / 60.0
        return max(1, math.floor(speed * self._cfg.sdk_speed_to_mm_s / mm_per_pulse / pulse_per_s_per_unit))

    def _effort(self, force: float) -> int:
        """SDK force -> newtons per finger (``sdk_force_to_n``) -> Goal Current/PWM units, under the servo's ceiling."""
        raw = round(force * self._cfg.sdk_force_to_n * self._servo.goal_effort_per_n)
        return max(1, min(raw, self._servo.effort_limit))


def _check_against_model(config: Config, model: ServoModel) -> None:
    s = config.gripper.servo
    lo, hi = model.position_range
    problems = [(f"servo.{key}", f"{getattr(s, key)} is outside the {s.model}'s position range [{lo}, {hi}]")
                for key in ("position_closed", "position_open") if not lo <= getattr(s, key) <= hi]
    if s.effort_limit > model.effort_max:
        problems.append(("servo.effort_limit", f"{s.effort_limit} is above the {s.model}'s maximum "
                                               f"{model.effort_max} ({model.roles['effort_limit']})"))
    if problems:
        raise ConfigError(config.root / "gripper" / "gripper_config.yaml", problems)


def _sdk_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("dynamixel-sdk")
    except PackageNotFoundError:
        return "not installed"
