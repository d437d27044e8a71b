"""``arrc doctor``: what is connected, which firmware and SDK versions, and the limits in force on the controller.

Each check is bounded so the whole report comes within about two seconds: the xArm is asked for its version
by our own probe first (a silent controller costs the probe's timeout, not the SDK's 212 s), then read
through the SDK (identity, errors, reduced-mode fences, TCP offset) and left untouched; the gripper is only
pinged and read (model, firmware), never configured; cameras are listed without starting a pipeline.
"""

from __future__ import annotations

import contextlib
import importlib
import time
from typing import Any

from arrc_bt.config import Config
from arrc_bt.hardware.codes import HardwareError, controller_error_meaning, controller_warning_meaning
from arrc_bt.hardware.sdk import open_api, quiet_stdout

#: The bound on each device check (s).
CHECK_TIMEOUT_S = 1.0

SDKS = (("xarm-python-sdk", "xarm.version", "__version__"), ("dynamixel-sdk", "dynamixel_sdk", "__version__"),
        ("pyrealsense2", "pyrealsense2", "__version__"))


def sdk_versions() -> dict[str, str]:
    """Each vendor SDK's version, or why it does not import."""
    out = {}
    for name, module, attr in SDKS:
        try:
            with quiet_stdout():
                mod = importlib.import_module(module)
            out[name] = str(getattr(mod, attr, None) or _dist_version(name))
        except Exception as exc:                 # a missing SDK or system library: say so, do not fail
            out[name] = f"not available ({type(exc).__name__}: {exc})"
    return out


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "installed (version unknown)"


def check_xarm(ip: str) -> dict[str, Any]:
    """Identity, firmware, errors, the reduced-mode fences and TCP offset, read and left as they are."""
    api = open_api(ip, CHECK_TIMEOUT_S)
    try:
        code, (error, warn) = api.get_err_warn_code()
        code_r, reduced = api.get_reduced_states(is_radian=False)
        return {
            "ip": ip, "version": api.version, "firmware": ".".join(map(str, api.version_number)),
            "robot_sn": api.sn, "device_type": api.device_type, "axes": api.axis, "state": api.state,
            "mode": api.mode,
            "error": f"{error} ({controller_error_meaning(error)})" if code == 0 else f"unread (code {code})",
            "warning": f"{warn} ({controller_warning_meaning(warn)})" if code == 0 else "unread",
            "reduced_mode": bool(reduced[0]) if code_r == 0 else None,
            "tcp_boundary_mm": list(reduced[1]) if code_r == 0 else None,
            "reduced_tcp_speed_mm_s": reduced[2] if code_r == 0 else None,
            "reduced_joint_speed_deg_s": reduced[3] if code_r == 0 else None,
            "fence": bool(reduced[5]) if code_r == 0 and len(reduced) > 5 else None,
            "tcp_offset_mm": [round(float(v), 2) for v in api.tcp_offset[:3]],
        }
    finally:
        with contextlib.suppress(Exception):
            api._arm._stream.close()             # no graceful 1.1 s disconnect: doctor only reads
            api._arm._stream_report.close()


def check_gripper(config: Config, port: str) -> dict[str, Any]:
    """Ping the configured servo and read its model and firmware (no write)."""
    from dynamixel_sdk import COMM_SUCCESS, PacketHandler

    from arrc_bt.hardware.dynamixel import port_handler

    servo = config.gripper.servo
    handler = port_handler(port, servo.reply_timeout_ms)     # the driver's reply wait (one try: within the 2 s)
    if not handler.openPort():
        raise HardwareError(f"gripper port {port}: cannot open")
    try:
        if not handler.setBaudRate(servo.baudrate):
            raise HardwareError(f"gripper port {port}: baud rate {servo.baudrate} refused")
        packet = PacketHandler(2.0)
        model, result, error = packet.ping(handler, servo.id)
        if result != COMM_SUCCESS:
            raise HardwareError(f"gripper port {port}: ID {servo.id} does not answer ({packet.getTxRxResult(result)})")
        firmware, _, _ = packet.read1ByteTxRx(handler, servo.id, 6)
        return {"port": port, "id": servo.id, "model_number": model, "firmware": firmware,
                "configured_model": servo.model, "baudrate": servo.baudrate, "error_status": error}
    finally:
        handler.closePort()


def check_cameras() -> list[dict[str, str]]:
    from arrc_bt.hardware.realsense import probe

    return probe()


def limits(config: Config) -> dict[str, Any]:
    lim = config.limits
    ws = lim.workspace_mm
    return {"max_tcp_speed_mm_s": lim.max_tcp_speed_mm_s, "max_joint_speed_deg_s": lim.max_joint_speed_deg_s,
            "workspace_mm": {"x": list(ws.x), "y": list(ws.y), "z": list(ws.z)},
            "tcp_offset_mm": list(config.gripper.tcp_offset_mm)}


def run_doctor(config: Config, robot_ip: str | None = None, gripper_port: str | None = None) -> dict[str, Any]:
    """The whole report: each part's result, or the one-line reason it could not be read."""
    t0 = time.perf_counter()
    report: dict[str, Any] = {"sdk": sdk_versions(), "config_limits": limits(config)}
    for name, check, arg in (("xarm", check_xarm, robot_ip), ("gripper", lambda p: check_gripper(config, p),
                                                                gripper_port)):
        if not arg:
            report[name] = "not checked (give --robot-ip / --gripper-port)"
            continue
        try:
            report[name] = check(arg)
        except Exception as exc:                 # one device missing must not hide the others
            report[name] = f"not available: {exc}"
    try:
        report["cameras"] = check_cameras()
    except Exception as exc:
        report["cameras"] = f"not available: {exc}"
    report["elapsed_s"] = round(time.perf_counter() - t0, 3)
    return report


def format_report(report: dict[str, Any]) -> str:
    lines = ["SDKs: " + ", ".join(f"{k} {v}" for k, v in report["sdk"].items())]
    lim = report["config_limits"]
    lines.append(f"config limits: TCP {lim['max_tcp_speed_mm_s']:g} mm/s, joints {lim['max_joint_speed_deg_s']:g} "
                 f"deg/s, workspace {lim['workspace_mm']}, TCP offset {lim['tcp_offset_mm']} mm")
    x = report["xarm"]
    if isinstance(x, dict):
        lines.append(f"xArm {x['ip']}: firmware {x['firmware']} ({x['version']}), SN {x['robot_sn']}, device type "
                     f"{x['device_type']}, {x['axes']} axes, state {x['state']}, mode {x['mode']}, error {x['error']}, "
                     f"warning {x['warning']}")
        lines.append(f"  limits on the controller: reduced mode {'on' if x['reduced_mode'] else 'off'}, fence "
                     f"{'on' if x['fence'] else 'off'}, TCP {x['reduced_tcp_speed_mm_s']} mm/s, joints "
                     f"{x['reduced_joint_speed_deg_s']} deg/s, boundary {x['tcp_boundary_mm']} mm "
                     f"[x_max, x_min, y_max, y_min, z_max, z_min], TCP offset {x['tcp_offset_mm']} mm")
    else:
        lines.append(f"xArm: {x}")
    g = report["gripper"]
    lines.append(f"gripper {g['port']}: ID {g['id']}, model number {g['model_number']} (configured "
                 f"{g['configured_model']}), firmware {g['firmware']}, {g['baudrate']} bps"
                 if isinstance(g, dict) else f"gripper: {g}")
    cams = report["cameras"]
    if isinstance(cams, list):
        lines.append("cameras: " + (", ".join(f"{c['name']} SN {c['serial_number']} fw {c['firmware_version']}"
                                              for c in cams) or "none connected"))
    else:
        lines.append(f"cameras: {cams}")
    lines.append(f"({report['elapsed_s']:.2f} s)")
    return "\n".join(lines)
