"""The :class:`arrc_bt.ports.Arm` port over the xArm SDK (``XArmAPI``): the UFactory xArm 850 in servo mode.

:func:`connect_xarm` is the whole start-up, in the order a real cell needs it, refusing at the first thing
that is not right (an :class:`~arrc_bt.hardware.codes.XArmError` naming the call, the code and its meaning):

1. connect within a bounded wait, the SDK quiet and kept off any Unix socket (:mod:`arrc_bt.hardware.sdk`);
2. identity: an xArm 850 (device type 12, 6 axes), as ``config/xarm.yaml`` expects;
3. errors: an uncleared controller error refuses, unless the operator asked for recovery
   (``clear_errors``: clean warning, clean error, enable, ready);
4. fences before any motion: reduced mode with the TCP and joint speed caps and the TCP boundary from
   ``robot.yaml: limits``, fence on; read back and compared, a difference refuses;
5. kinematics: our UF850 model with our TCP offset against the controller's reported TCP pose at the same
   joints, a difference (e.g. a TCP offset set differently on the controller) refuses;
6. unless dry-running: motors enabled, servo mode (1), ready (state 0), and the :class:`ServoStream` started.

Every SDK call's return code is checked; 1 and 2 only say "error/warning present", so the controller's own
code is read and named alongside (:func:`~arrc_bt.hardware.codes.describe_call`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.hardware.codes import XArmError, controller_error_meaning, describe_call
from arrc_bt.hardware.sdk import open_api, sdk_version
from arrc_bt.hardware.settings import XArmSettings, load_xarm_settings
from arrc_bt.hardware.stream import ServoStream

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Fences:
    """The controller-side limits: reduced mode's caps and the TCP boundary.

    ``boundary_mm`` is ``[x_max, x_min, y_max, y_min, z_max, z_min]``, the SDK's order.
    """

    tcp_speed_mm_s: float
    joint_speed_deg_s: float
    boundary_mm: tuple[int, int, int, int, int, int]
    reduced_on: bool = True
    fence_on: bool = True

    @classmethod
    def from_config(cls, config: Config) -> Fences:
        lim = config.limits
        ws = lim.workspace_mm
        box = (ws.x[1], ws.x[0], ws.y[1], ws.y[0], ws.z[1], ws.z[0])
        return cls(lim.max_tcp_speed_mm_s, lim.max_joint_speed_deg_s, tuple(round(v) for v in box))

    def differences(self, other: Fences, settings: XArmSettings) -> list[str]:
        """What ``other`` (read back) has that this (wanted) does not."""
        out = []
        if other.reduced_on != self.reduced_on:
            out.append(f"reduced mode {'on' if other.reduced_on else 'off'} (wanted on)")
        if other.fence_on != self.fence_on:
            out.append(f"fence {'on' if other.fence_on else 'off'} (wanted on)")
        tol = settings.fence_speed_tolerance
        if abs(other.tcp_speed_mm_s - self.tcp_speed_mm_s) > tol:
            out.append(f"TCP speed cap {other.tcp_speed_mm_s:g} mm/s (wanted {self.tcp_speed_mm_s:g})")
        if abs(other.joint_speed_deg_s - self.joint_speed_deg_s) > tol:
            out.append(f"joint speed cap {other.joint_speed_deg_s:g} deg/s (wanted {self.joint_speed_deg_s:g})")
        names = ("x_max", "x_min", "y_max", "y_min", "z_max", "z_min")
        for name, got, want in zip(names, other.boundary_mm, self.boundary_mm):
            if abs(got - want) > settings.fence_boundary_tolerance_mm:
                out.append(f"boundary {name} {got} mm (wanted {want})")
        return out

    def to_json(self) -> dict[str, Any]:
        return {"reduced_mode": self.reduced_on, "fence": self.fence_on, "tcp_speed_mm_s": self.tcp_speed_mm_s,
                "joint_speed_deg_s": self.joint_speed_deg_s, "boundary_mm": list(self.boundary_mm)}


@dataclass
class XArmInfo:
    """What the controller said about itself at connect (for the record and ``arrc doctor``)."""

    ip: str
    version: str
    firmware: tuple[int, int, int]
    robot_sn: str
    device_type: int
    axes: int
    sdk_version: str
    fences: Fences | None = None
    kinematics_error_mm: float | None = None
    kinematics_error_deg: float | None = None
    controller_tcp_offset_mm: list[float] = field(default_factory=list)
    sdk_output: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"ip": self.ip, "version": self.version, "firmware": ".".join(map(str, self.firmware)),
                "robot_sn": self.robot_sn, "device_type": self.device_type, "axes": self.axes,
                "sdk_version": self.sdk_version, "fences": self.fences.to_json() if self.fences else None,
                "kinematics_error_mm": self.kinematics_error_mm, "kinematics_error_deg": self.kinematics_error_deg,
                "controller_tcp_offset_mm": self.controller_tcp_offset_mm}


class XArm:
    """The xArm 850 as an :class:`arrc_bt.ports.Arm`: setpoints streamed in servo mode by a :class:`ServoStream`.

    Build it with :func:`connect_xarm`. ``clear_fault`` recovers from a controller error only when the
    operator allowed it (``clear_errors``); otherwise the fault stays and the arm holds.
    """

    def __init__(self, api: Any, config: Config, settings: XArmSettings, info: XArmInfo, clear_errors: bool,
                 period_s: float):
        self.api, self.config, self.settings, self.info = api, config, settings, info
        self.clear_errors = clear_errors
        self.period = period_s
        self.stream: ServoStream | None = None
        self._frozen: np.ndarray | None = None
        self._closed = False

    # ------------------------------------------------------------------------------------- SDK calls

    def call(self, name: str, *args: Any, ok: tuple[int, ...] = (0,), **kwargs: Any) -> Any:
        """Call ``api.name(*args)`` and raise :class:`XArmError` unless it returned a code in ``ok``.

        Getters return ``(code, value)``; the value is returned.
        """
        ret = getattr(self.api, name)(*args, **kwargs)
        code = ret[0] if isinstance(ret, (tuple, list)) else ret
        if code not in ok:
            raise XArmError(f"xArm at {self.info.ip}: {self.explain(_call_text(name, args), int(code))}",
                            call=name, code=int(code))
        return ret[1] if isinstance(ret, tuple) and len(ret) == 2 else ret

    def explain(self, call: str, code: int) -> str:
        """The call, its code and meaning, plus the controller's error and warning when it has one."""
        error = warn = 0
        if code in (1, 2, 9):
            ret = self.api.get_err_warn_code()
            if ret[0] == 0:
                error, warn = ret[1]
            else:
                error, warn = self.api.error_code, self.api.warn_code
        return describe_call(call, code, error, warn)

    # -------------------------------------------------------------------------------------- the port

    def joint_positions(self) -> np.ndarray:
        if self._frozen is not None:
            return self._frozen.copy()
        if self.stream is not None:
            return self.stream.measured()
        return np.asarray(self.call("get_servo_angle", is_radian=True)[:6], dtype=float)

    def next_tick(self, timeout_s: float) -> float | None:
        """Wait for this tick's setpoint to go out and hold the joint reading the next tick measures with.

        Returns when that reading was taken (``time.monotonic()``), or None (no stream, a fault, a timeout).
        The tree, the monitor and the trace then all see one reading per tick, consistent with the clock
        (:class:`arrc_bt.hardware.clock.ControlClock`).
        """
        if self.stream is None:
            return None
        reading = self.stream.wait_tick(timeout_s)
        if reading is None:
            return None
        self._frozen = reading[0]
        return reading[1]

    def command_joints(self, q: np.ndarray) -> None:
        if self.stream is None:
            raise XArmError("the xArm was connected for a dry run: it takes no setpoints")
        self.stream.command(q)

    def fault(self) -> str | None:
        return self.stream.fault if self.stream is not None else None

    def stop(self) -> None:
        if self.stream is not None:
            self.stream.hold()

    def clear_fault(self) -> None:
        """Recover (clean warning and error, enable, servo mode, ready), only if the operator allowed it."""
        if self.stream is None or self.stream.fault is None:
            return
        if not self.clear_errors:
            log.warning("xArm fault not cleared (recovery needs --clear-errors): %s", self.stream.fault)
            return
        self.stream.pause(True)
        try:
            self._recover()
            self.stream.reset(self.joint_positions_now())
        except XArmError as err:
            log.warning("xArm recovery failed: %s", err)
        finally:
            self.stream.pause(False)

    def joint_positions_now(self) -> np.ndarray:
        return np.asarray(self.call("get_servo_angle", is_radian=True)[:6], dtype=float)

    def emergency_stop(self) -> None:
        """Stop now (state 4). The SDK's ``emergency_stop`` does not re-enable: recovery is the operator's."""
        if self.stream is not None:
            self.stream.set_fault("emergency stop")
        self.api.emergency_stop()

    def tcp_pose(self) -> list[float]:
        """The controller's TCP pose (x, y, z mm; roll, pitch, yaw rad)."""
        return list(self.call("get_position", is_radian=True))

    def close(self) -> None:
        """Stop streaming, stop the arm (state 4) and disconnect. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self.stream is not None:
            self.stream.stop()
        try:
            if self.api.connected:
                self.api.set_state(4)
        finally:
            self.api.disconnect()

    # -------------------------------------------------------------------------------------- start-up

    def _clean(self) -> None:
        """Clean warning and error; the controller must then report none."""
        self.call("clean_error", ok=(0, 1, 2))   # 1/2: "an error/warning was present" when the reply was formed
        self.call("clean_warn", ok=(0, 1, 2))
        error, _ = self.call("get_err_warn_code")
        if error:
            raise XArmError(f"xArm at {self.info.ip}: controller error {error} ({controller_error_meaning(error)}) "
                            "does not clear (clean_error): it needs the operator at the controller",
                            call="clean_error")

    def _recover(self) -> None:
        self._clean()
        self.call("motion_enable", True)
        self._servo_ready()

    def _servo_ready(self) -> None:
        """Servo mode (1) and ready (state 0); the controller must then report state 0-2 and no error."""
        self.call("set_mode", 1)
        self.call("set_state", 0)
        state = self.call("get_state")
        error, _ = self.call("get_err_warn_code")
        deadline = time.monotonic() + self.settings.report_timeout_s
        while self.api.mode != 1 and time.monotonic() < deadline:   # the SDK learns the mode from the reports
            time.sleep(0.02)
        if error or state not in (0, 1, 2):
            raise XArmError(f"xArm at {self.info.ip}: not ready after set_mode(1), set_state(0): state {state}, "
                            f"controller error {error} ({controller_error_meaning(error)})", call="set_state")

    def check_errors(self) -> None:
        error, warn = self.call("get_err_warn_code")
        if error and not self.clear_errors:
            raise XArmError(f"xArm at {self.info.ip} has controller error {error} "
                            f"({controller_error_meaning(error)}); clear it on the controller or run with "
                            "--clear-errors", call="get_err_warn_code")
        if error or warn:
            self._clean()

    def apply_fences(self) -> Fences:
        """Set reduced mode with our caps and boundary, read them back, and refuse on any difference."""
        want = Fences.from_config(self.config)
        self.call("set_reduced_max_tcp_speed", want.tcp_speed_mm_s)
        self.call("set_reduced_max_joint_speed", math.radians(want.joint_speed_deg_s), is_radian=True)
        self.call("set_reduced_tcp_boundary", list(want.boundary_mm))
        self.call("set_fence_mode", True)
        self.call("set_reduced_mode", True)
        got = self.read_fences()
        problems = want.differences(got, self.settings)
        if problems:
            raise XArmError(f"xArm at {self.info.ip}: the controller's fences differ from config/robot.yaml "
                            f"limits after setting them: {'; '.join(problems)}; refusing to run",
                            call="get_reduced_states")
        self.info.fences = got
        return got

    def read_fences(self) -> Fences:
        states = self.call("get_reduced_states", is_radian=False)
        on, boundary, tcp_speed, joint_speed = states[0], states[1], states[2], states[3]
        fence = states[5] if len(states) > 5 else 0
        return Fences(float(tcp_speed), float(joint_speed), tuple(int(v) for v in boundary), bool(on), bool(fence))

    def check_kinematics(self) -> None:
        """Our FK with our TCP offset must give the controller's TCP pose at the same joints."""
        q = self.joint_positions_now()
        pose = self.tcp_pose()
        ours = kin.fk(q, self.config.gripper.tcp_offset_mm)
        theirs = kin.rpy_to_matrix(pose[3:6])
        err_mm = float(np.linalg.norm(ours[:3, 3] - np.asarray(pose[:3])))
        err_deg = kin.rotation_angle_deg(ours[:3, :3], theirs)
        self.info.kinematics_error_mm, self.info.kinematics_error_deg = round(err_mm, 3), round(err_deg, 3)
        self.info.controller_tcp_offset_mm = [round(float(v), 2) for v in self.api.tcp_offset[:3]]
        s = self.settings
        if err_mm > s.kinematics_tolerance_mm or err_deg > s.kinematics_tolerance_deg:
            raise XArmError(
                f"xArm at {self.info.ip}: our UF850 kinematics put the TCP {err_mm:.1f} mm / {err_deg:.2f} deg from "
                f"the controller's pose (tolerance {s.kinematics_tolerance_mm:g} mm / {s.kinematics_tolerance_deg:g} "
                f"deg): config/gripper tcp_offset_mm {list(self.config.gripper.tcp_offset_mm)}, controller TCP "
                f"offset {self.info.controller_tcp_offset_mm}; refusing to run", call="get_position")

    def start_stream(self) -> None:
        self.call("motion_enable", True)
        self._servo_ready()
        q0 = self.joint_positions_now()
        api = self.api

        def send(q: np.ndarray) -> int:
            return int(api.set_servo_angle_j(list(map(float, q)), is_radian=True))

        def read() -> tuple[int, np.ndarray]:
            code, q = api.get_servo_angle(is_radian=True)
            return int(code), np.asarray(q[:6], dtype=float)

        self.stream = ServoStream(send, read, self.period, q0, self.explain, health=self._health,
                                  silent_after_s=self.settings.silent_after_s).start()

    def _health(self) -> str | None:
        arm = self.api._arm
        if not arm.reported:
            return f"xArm at {self.info.ip}: the report stream (port 30002) stopped: the controller's state is unknown"
        if arm.error_code:
            return (f"xArm at {self.info.ip}: controller error {arm.error_code} "
                    f"({controller_error_meaning(arm.error_code)})")
        return None


def connect_xarm(config: Config, ip: str, clear_errors: bool = False, dry_run: bool = False,
                 allow_uds: bool = False, settings: XArmSettings | None = None) -> XArm:
    """Connect to the controller at ``ip`` and bring it up for servo streaming (see the module docstring).

    Args:
        config: the cell configuration (limits, TCP offset, control rate).
        ip: the controller's IPv4 address.
        clear_errors: the operator allows clearing controller errors (at start and after a fault).
        dry_run: connect and check (fences, kinematics) but do not enable the motors or stream.
        allow_uds: let the SDK use ``/tmp/xarmcontroller_uds_*`` if present (it then ignores ``ip``).
        settings: ``config/xarm.yaml`` (read from ``config`` when omitted).

    Raises:
        XArmError: the first thing that is not right, with the call, the code and its meaning.
    """
    settings = settings or load_xarm_settings(config)
    out: list[str] = []
    api = open_api(ip, settings.connect_timeout_s, forbid_uds=settings.forbid_uds and not allow_uds, out=out)
    info = XArmInfo(ip=ip, version=str(api.version), firmware=tuple(api.version_number), robot_sn=str(api.sn),
                    device_type=int(api.device_type), axes=int(api.axis), sdk_version=sdk_version(), sdk_output=out)
    arm = XArm(api, config, settings, info, clear_errors, config.robot.control.period_s)
    try:
        api.set_timeout(settings.command_timeout_s)
        _check_identity(info, settings)
        arm.check_errors()
        arm.apply_fences()
        arm.check_kinematics()
        if not dry_run:
            arm.start_stream()
    except BaseException:
        arm.close()
        raise
    return arm


def _check_identity(info: XArmInfo, settings: XArmSettings) -> None:
    if info.device_type != settings.expected_device_type or info.axes != settings.expected_axes:
        raise XArmError(f"xArm at {info.ip} is device type {info.device_type} with {info.axes} axes "
                        f"({info.version!r}); config/xarm.yaml expects type {settings.expected_device_type} "
                        f"with {settings.expected_axes} (an xArm 850)", call="get_version")


def _call_text(name: str, args: tuple[Any, ...]) -> str:
    return f"{name}({', '.join(repr(a) for a in args)})"
