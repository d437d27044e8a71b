"""The run record as one validated document, read through its published JSON Schema.

``arrc_bt/run_record.schema.json`` (shipped in the wheel) is the contract other tools read records by: the
station's replay reads records only through :func:`load_record`, so a record it can show is one the schema
accepts, and a schema change shows up in its tests. The document gathers the folder's files
(``summary.json``, ``plan.json``, ``events.jsonl``, ``trace.csv``, ``snapshots.txt``, the optional
``world.jsonl``) under one object; the version it was validated against is in ``schema_version``.
"""

from __future__ import annotations

import csv
import functools
import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

SCHEMA_FILE = "run_record.schema.json"


class RecordError(ValueError):
    """A record folder that cannot be read, or that the schema refuses; the message names the file and place."""


@functools.cache
def schema() -> dict[str, Any]:
    """The published schema (from the installed package, so a wheel carries the same one)."""
    text = resources.files("arrc_bt").joinpath(SCHEMA_FILE).read_text(encoding="utf-8")
    return json.loads(text)


def schema_version() -> str:
    return str(schema()["x-version"])


@functools.cache
def _validator() -> Any:
    import jsonschema

    cls = jsonschema.validators.validator_for(schema())
    cls.check_schema(schema())
    return cls(schema())


def validate_record(doc: dict[str, Any]) -> None:
    """Raise :class:`RecordError` with the first problem's location when ``doc`` does not fit the schema."""
    errors = sorted(_validator().iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.absolute_path) or "(top)"
        raise RecordError(f"run record: {where}: {err.message[:300]}")


def load_record(folder: str | Path, *, trace_step: int = 1) -> dict[str, Any]:
    """Read a record folder into the schema's document and validate it.

    Args:
        folder: the record folder.
        trace_step: keep every n-th trace row (the last row is always kept): a replay's plots need a few
            thousand points, not every control period of a long run.

    Raises:
        RecordError: a missing or unreadable file, or a document the schema refuses.
    """
    root = Path(folder)
    if not root.is_dir():
        raise RecordError(f"{root}: not a record folder")
    from arrc_bt.record import MARKER

    summary = _json(root / "summary.json", required=False)
    doc: dict[str, Any] = {
        "schema_version": schema_version(),
        "complete": summary is not None and not (root / MARKER).exists(),
        "plans": _json(root / "plan.json", required=False) or {"versions": []},
        "events": _jsonl(root / "events.jsonl"),
        "trace": _trace(root / "trace.csv", max(1, int(trace_step))),
        "snapshots": _snapshots(root / "snapshots.txt"),
        "videos": sorted(p.name for p in root.iterdir() if p.suffix in (".mp4", ".webm") and p.is_file()),
    }
    if summary is not None:
        doc["summary"] = summary
    prompt = root / "prompt.txt"
    if prompt.is_file():
        doc["prompt"] = prompt.read_text(encoding="utf-8", errors="replace")
    if (root / "world.jsonl").is_file():
        doc["world"] = _jsonl(root / "world.jsonl")
    validate_record(doc)
    return doc


def _json(path: Path, required: bool = True) -> Any:
    if not path.is_file():
        if required:
            raise RecordError(f"{path}: missing")
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise RecordError(f"{path}: line {err.lineno}: not JSON ({err.msg})") from None


def _jsonl(path: Path) -> list[dict[str, Any]]:
    """Every complete line; a last line cut off by a crash is skipped (the file is appended as the run goes)."""
    if not path.is_file():
        return []
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    out = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise RecordError(f"{path}: line {n}: not JSON") from None
    return out


def _trace(path: Path, step: int) -> dict[str, Any]:
    if not path.is_file():
        return {"columns": [], "rows": []}
    with path.open(encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        columns = next(reader, [])
        rows = []
        for n, row in enumerate(reader, 2):
            if len(row) != len(columns):
                continue                 # a row cut off by a crash
            try:
                values = [float(v) for v in row]
            except ValueError:
                raise RecordError(f"{path}: line {n}: a value is not a number") from None
            if all(math.isfinite(v) for v in values):
                rows.append(values)
    if rows and step > 1:
        rows = rows[::step] + ([rows[-1]] if (len(rows) - 1) % step else [])
    return {"columns": columns, "rows": rows}


def _snapshots(path: Path) -> list[dict[str, Any]]:
    if not path.is_file():
        return []
    from arrc_bt.record import load_snapshots

    out = []
    for tick, t, text in load_snapshots(path.parent):
        status = text.split("status=", 1)[1].split("\n", 1)[0].strip()
        out.append({"tick": tick, "t": t, "status": status, "text": text})
    return out
