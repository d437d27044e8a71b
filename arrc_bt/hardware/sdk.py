"""Opening an ``XArmAPI`` without its side effects: a bounded wait, a quiet stdout, no Unix-socket surprise.

Four things the SDK does that a cell cannot live with (xarm-python-sdk 1.18):

- A controller that accepts the TCP connection but never answers keeps ``connect()`` retrying GET_VERSION
  101 times with a 2 s timeout: about 212 s. :func:`probe` asks for the version ourselves first, with our own
  deadline, over the SDK's own framing; the SDK's connect then runs in a worker bounded by the same deadline.
- It prints to stdout (``SDK_VERSION`` at import, ``ROBOT_IP ...`` at connect, "change protocol identifier"
  from its report thread just after): :func:`quiet_stdout` catches those lines for the log.
- If ``/tmp/xarmcontroller_uds_502`` exists it talks to that Unix socket *whatever IP it was given*:
  ``forbid_uds=True`` unless the operator asks otherwise.
- Its socket set-up calls ``socket.setdefaulttimeout(1)`` for the whole process; the previous default is
  restored after connecting, so our other sockets keep theirs.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import socket
import struct
import threading
import time
from collections.abc import Iterator
from typing import Any

from arrc_bt.hardware.codes import XArmError

log = logging.getLogger(__name__)

COMMAND_PORT = 502
UDS_PATH = "/tmp/xarmcontroller_uds_{}"
_IPV4 = re.compile(r"^(?:(?:25[0-5]|2[0-4]\d|1?\d?\d)\.){3}(?:25[0-5]|2[0-4]\d|1?\d?\d)$")


def check_ip(ip: str) -> str:
    """The SDK takes ``localhost`` or a dotted IPv4 address; anything else it would open as a serial device."""
    if ip != "localhost" and not _IPV4.match(ip or ""):
        raise XArmError(f"--robot-ip {ip!r}: give the controller's IPv4 address (e.g. 192.168.1.220); the xArm SDK "
                        "takes nothing else (a host name or IPv6 address would be opened as a serial port)")
    return ip


@contextlib.contextmanager
def quiet_stdout(lines: list[str] | None = None) -> Iterator[None]:
    """Catch what the SDK prints; each line goes to the log (and to ``lines`` when given)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        yield
    for line in buf.getvalue().splitlines():
        if line.strip():
            log.info("xarm-sdk: %s", line)
            if lines is not None:
                lines.append(line)


def sdk_version() -> str:
    with quiet_stdout():
        from xarm.version import __version__
    return str(__version__)


def probe(ip: str, timeout_s: float, port: int = COMMAND_PORT) -> str:
    """Ask the controller at ``ip`` for its version string ourselves, within ``timeout_s``.

    Raises:
        XArmError: nothing listens, or the controller accepts the connection and does not answer in time.
    """
    deadline = time.monotonic() + timeout_s
    request = struct.pack(">HHHB", 1, 2, 1, 1)               # tid 1, protocol 2, length 1, GET_VERSION
    try:
        with socket.create_connection((ip, port), timeout=timeout_s) as s:
            s.settimeout(max(0.05, deadline - time.monotonic()))
            s.sendall(request)
            reply = b""
            while len(reply) < 8 or len(reply) < 6 + struct.unpack(">H", reply[4:6])[0]:
                s.settimeout(max(0.01, deadline - time.monotonic()))
                chunk = s.recv(256)
                if not chunk:
                    raise XArmError(f"xArm controller at {ip}:{port} closed the connection without answering "
                                    "GET_VERSION", call="get_version")
                reply += chunk
    except TimeoutError:
        raise XArmError(f"xArm controller at {ip}:{port} did not answer GET_VERSION within {timeout_s:g} s "
                        "(connected, but silent: is it booting, or held by another client?)",
                        call="get_version", code=3) from None
    except OSError as exc:
        raise XArmError(f"cannot reach the xArm controller at {ip}:{port}: {exc.strerror or exc}",
                        call="connect") from None
    return reply[8:].split(b"\0", 1)[0].decode("ascii", "replace")


def open_api(ip: str, timeout_s: float, forbid_uds: bool = True, out: list[str] | None = None) -> Any:
    """A connected ``XArmAPI`` (radians, rich reports), within ``timeout_s``.

    Raises:
        XArmError: the connection failed or took too long; the SDK's own message is kept.
    """
    check_ip(ip)
    uds = UDS_PATH.format(COMMAND_PORT)
    if os.path.exists(uds):
        if forbid_uds:
            log.warning("%s exists and is ignored (forbid_uds): the SDK would otherwise talk to it instead of %s",
                        uds, ip)
        else:
            log.warning("%s exists: the SDK talks to that Unix socket, not to %s", uds, ip)
    probe(ip, timeout_s)
    default_timeout = socket.getdefaulttimeout()
    result: dict[str, Any] = {}
    try:
        with quiet_stdout(out):
            from xarm.wrapper import XArmAPI

            api = XArmAPI(ip, is_radian=True, do_not_open=True, forbid_uds=forbid_uds, report_type="rich")
            worker = threading.Thread(target=_connect, args=(api, result), name="xarm-connect", daemon=True)
            worker.start()
            worker.join(timeout_s)
            if worker.is_alive() or "error" in result:
                with contextlib.suppress(Exception):
                    api._arm._stream.close()         # unblock a worker still waiting on the socket
                why = result.get("error") or f"no answer within {timeout_s:g} s"
                raise XArmError(f"xArm SDK could not connect to {ip}: {why}", call="connect")
            _wait_for_reports(api, timeout_s)
    finally:
        socket.setdefaulttimeout(default_timeout)    # the SDK set 1 s for the whole process
    return api


def _connect(api: Any, result: dict[str, Any]) -> None:
    try:
        api.connect()
    except Exception as exc:                         # the SDK raises bare Exception
        result["error"] = str(exc)


def _wait_for_reports(api: Any, timeout_s: float) -> None:
    """Until the first report frame is in (the SDK's state, mode and protocol id come from it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        arm = api._arm
        if arm.reported and getattr(arm, "_first_report_over", False):
            return
        time.sleep(0.01)
    with contextlib.suppress(Exception):
        api.disconnect()
    raise XArmError(f"xArm at {api._arm._port}: no report frame on port 30002 within {timeout_s:g} s "
                    "(the SDK needs the report stream for its state and errors)", call="connect")

