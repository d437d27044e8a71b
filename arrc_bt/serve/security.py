"""Who may use the station, which files it serves, and what never leaves it.

- **Binding**: loopback by default; any other address needs a token (:func:`check_bind`), because the page can
  move an arm.
- **Requests**: with a token, every API call and websocket must carry it (header ``X-ARRC-Token``, the
  ``arrc_token`` cookie the page gets from ``/?token=…``, or ``?token=``); the ``Host`` of a loopback station
  must be a loopback name (a web page elsewhere cannot reach it by DNS rebinding), and a websocket must come
  from the station's own origin.
- **Records**: only folders directly inside the runs folder, by a plain name (:func:`record_folder`).
- **Secrets**: every response and websocket message passes :class:`Redactor`, which blanks the values of
  environment variables that look like credentials (API keys, tokens, passwords) and the station's token.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import os
import re
from pathlib import Path
from typing import Any

TOKEN_HEADER = "x-arrc-token"
TOKEN_COOKIE = "arrc_token"
_SECRET_NAMES = re.compile(r"(KEY|TOKEN|SECRET|PASSWORD|PASSWD|CREDENTIAL)", re.I)
_RECORD_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1", "[::1]")


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and any loopback address (127.0.0.0/8, ::1)."""
    if host.strip("[]").lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(host: str, token: str | None) -> str | None:
    """Why the station may not bind ``host`` with ``token`` (None: it may)."""
    if token is not None and len(token) < 8:
        return f"--token: at least 8 characters (got {len(token)})"
    if not is_loopback(host) and not token:
        return (f"--host {host}: binding beyond loopback lets anyone who reaches this machine move the arm; "
                "give --token T (at least 8 characters) and open the page as http://HOST:PORT/?token=T")
    return None


def token_ok(given: str | None, token: str | None) -> bool:
    if not token:
        return True
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def host_ok(host_header: str | None, bound_loopback: bool) -> bool:
    """A loopback station answers only to loopback names in ``Host`` (DNS rebinding)."""
    if not bound_loopback:
        return True
    if not host_header:
        return False
    name = host_header.rsplit(":", 1)[0] if not host_header.startswith("[") else host_header.split("]")[0] + "]"
    return name.lower() in LOOPBACK_NAMES or is_loopback(name)


def origin_ok(origin: str | None, host_header: str | None) -> bool:
    """A websocket from a browser must come from the page the station served (same host and port)."""
    if origin is None:
        return True                          # not a browser (a script on this machine, the tests)
    from urllib.parse import urlparse

    return bool(host_header) and urlparse(origin).netloc.lower() == (host_header or "").lower()


def record_folder(runs: Path, name: str) -> Path:
    """The record folder ``name`` directly inside ``runs``.

    Raises:
        PermissionError: a name with a path in it, or one that resolves outside ``runs``.
        FileNotFoundError: no such record.
    """
    if not _RECORD_NAME.match(name) or name in (".", ".."):
        raise PermissionError(f"record {name!r}: only a record's folder name is accepted (no paths)")
    root = runs.resolve()
    folder = (root / name).resolve()
    if folder.parent != root:
        raise PermissionError(f"record {name!r}: outside the runs folder")
    if not folder.is_dir():
        raise FileNotFoundError(f"record {name!r}: no such record in {runs}")
    return folder


class Redactor:
    """Blanks credentials in anything the station sends (see the module docstring)."""

    def __init__(self, extra: tuple[str, ...] = (), environ: dict[str, str] | None = None):
        env = os.environ if environ is None else environ
        values = {v for k, v in env.items() if _SECRET_NAMES.search(k) and len(v) >= 6}
        values.update(v for v in extra if v)
        self._secrets = sorted(values, key=len, reverse=True)

    def text(self, s: str) -> str:
        for secret in self._secrets:
            if secret in s:
                s = s.replace(secret, "[redacted]")
        return s

    def dumps(self, obj: Any) -> str:
        """JSON of ``obj`` with every secret blanked (non-finite numbers become null: a browser cannot read NaN)."""
        return self.text(json.dumps(_finite(obj), default=str, allow_nan=False))


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    tolist = getattr(obj, "tolist", None)
    return _finite(tolist()) if callable(tolist) else obj
