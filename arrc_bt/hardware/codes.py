"""What the xArm's numbers mean, and the error that names the call, the code and its meaning.

Two code spaces are kept apart (``xarm_codes.yaml``, data next to this module): what an SDK call *returns*
(0 ok, 1 "the controller has an error", 3 "no reply", 9 "not ready", ...) and the *controller's* own error
and warning codes (22 self-collision, 35 safety boundary, ...), read with ``get_err_warn_code``. A return
code of 1 says only that an error exists; :func:`describe_call` then adds the controller's code and meaning.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import yaml

from arrc_bt.backends import BackendError

CODES_FILE = Path(__file__).with_name("xarm_codes.yaml")


class HardwareError(BackendError):
    """A device of the real cell is missing, refuses, or fails a check (exit 2: nothing moved)."""


class XArmError(HardwareError):
    """An xArm call failed or the controller refused what the cell needs: the message names the call and code.

    Attributes:
        call: the SDK call, as written (``set_mode(1)``).
        code: the SDK return code, or None when the failure is not a return code (a mismatch, a timeout).
    """

    def __init__(self, message: str, call: str = "", code: int | None = None):
        super().__init__(message)
        self.call, self.code = call, code


@cache
def _table() -> dict[str, dict[int, str]]:
    data = yaml.safe_load(CODES_FILE.read_text(encoding="utf-8"))
    return {section: {int(k): str(v) for k, v in rows.items()} for section, rows in data.items()}


def sdk_code_meaning(code: int) -> str:
    """What an SDK call's return code means."""
    return _table()["sdk_return_codes"].get(int(code), "unknown SDK return code")


def controller_error_meaning(code: int) -> str:
    """What a controller error code means (our words first, then the SDK's own table)."""
    if code == 0:
        return "no error"
    ours = _table()["controller_errors"].get(int(code))
    return ours or _sdk_title("ControllerErrorCodeMap", code) or "unknown controller error"


def controller_warning_meaning(code: int) -> str:
    if code == 0:
        return "no warning"
    ours = _table()["warnings"].get(int(code))
    return ours or _sdk_title("ControllerWarnCodeMap", code) or "unknown controller warning"


def _sdk_title(table: str, code: int) -> str | None:
    try:
        from xarm.core.config import x_code
    except ImportError:
        return None
    entry: Any = getattr(x_code, table, {}).get(int(code))
    return entry.get("en", {}).get("title") if isinstance(entry, dict) else None


def describe_call(call: str, code: int, error: int = 0, warn: int = 0) -> str:
    """``set_mode(1) returned 1 (the controller has an uncleared error): controller error 22 (self-collision ...)``."""
    text = f"{call} returned {code} ({sdk_code_meaning(code)})"
    if error:
        text += f": controller error {error} ({controller_error_meaning(error)})"
    if warn:
        text += f"; controller warning {warn} ({controller_warning_meaning(warn)})"
    return text
