"""Run records: everything a reviewer needs to see what a run did, tick by tick.

A record folder holds ``plan.json`` (every plan version), ``prompt.txt``, ``snapshots.txt`` (the tree at
every tick where a status changed), ``events.jsonl``, ``trace.csv`` (control-rate samples) and
``summary.json``.

A record must survive the run that writes it being killed, and must never mix two runs:

* the folder belongs to one run: an existing non-empty folder is refused, and the run claims it by creating
  the marker :data:`MARKER` exclusively (a second run racing for the same folder loses);
* the marker says the record is incomplete until ``summary.json`` lands (written last, atomically), then
  goes; a record with no summary is one whose run did not finish (killed, or still running);
* ``events.jsonl`` and ``snapshots.txt`` grow by whole lines, each flushed as it is written; ``trace.csv``
  (a row every tick) grows by whole lines written together at most :data:`TRACE_FLUSH_S` apart and before each
  event; the JSON files are written to a temporary file and renamed into place, so
  a kill at any moment leaves valid lines and valid JSON.
"""

from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from arrc_bt.plan import Plan

TRACE_COLUMNS = ["t", "tcp_x_mm", "tcp_y_mm", "tcp_z_mm", *[f"q{i}_deg" for i in range(1, 7)],
                 "gripper_width_mm", "gripper_load", "tcp_speed_mm_s"]

_TRACE_ROW = ",".join(["%.4f"] * len(TRACE_COLUMNS))

#: Longest wall time (s) trace rows wait before they are written: a flush per tick cost more than its row.
TRACE_FLUSH_S = 0.25

#: The file that marks a record as incomplete (and claims its folder) until ``summary.json`` is written.
MARKER = "INCOMPLETE"


class RecordError(Exception):
    """A record folder that cannot be used: not empty, in use by another run, not writable."""


def default_run_dir(root: str | Path = "runs") -> Path:
    """``runs/<UTC timestamp>``: a new folder per run, sortable by time."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return Path(root) / stamp


def folder_problem(folder: str | Path) -> str | None:
    """Why ``folder`` cannot hold a new record, or None (it is missing, or an empty folder)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        return f"record folder {folder}: exists and is not a folder"
    if folder.is_dir():
        try:
            entries = sorted(p.name for p in folder.iterdir())
        except OSError as exc:
            return f"record folder {folder}: cannot read the folder: {exc.strerror or exc}"
        if entries:
            shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
            return (f"record folder {folder}: the folder is not empty ({shown}); a record folder belongs to one run: "
                    "give a new or empty folder")
    return None


class RunRecord:
    """Writes one run's record folder incrementally; the folder is claimed for this run alone.

    Raises:
        RecordError: the folder is not empty, another run holds it, or it cannot be created.
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self._claim()
        self._events = (self.folder / "events.jsonl").open("w", encoding="utf-8")
        self._trace_file = (self.folder / "trace.csv").open("w", encoding="utf-8", newline="")
        self._line(self._trace_file, ",".join(TRACE_COLUMNS))
        self._snapshots = (self.folder / "snapshots.txt").open("w", encoding="utf-8")
        self._rows: list[str] = []
        self._rows_since = time.monotonic()
        self.plans: list[dict[str, Any]] = []

    def _claim(self) -> None:
        problem = folder_problem(self.folder)
        if problem is not None:
            raise RecordError(problem)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.folder / MARKER, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            raise RecordError(f"record folder {self.folder}: another run is writing into this folder") from None
        except OSError as exc:
            raise RecordError(f"record folder {self.folder}: cannot create the record: {exc.strerror or exc}") from None
        stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(f"This record is incomplete: the run (pid {os.getpid()}, started {stamp}) has not finished.\n"
                    "summary.json replaces this marker when it does; if it never appears, the run was killed.\n")

    @staticmethod
    def _line(f: Any, text: str) -> None:
        f.write(text + "\n")
        f.flush()

    def event(self, event: dict[str, Any]) -> None:
        self._flush_trace()
        self._line(self._events, json.dumps(event, default=str))

    def trace(self, row: Sequence[float]) -> None:
        if len(row) == len(TRACE_COLUMNS) and all(type(v) is float for v in row):
            self._rows.append(_TRACE_ROW % tuple(row))      # every tick: one format, the same text
        else:
            self._rows.append(",".join(f"{v:.4f}" if isinstance(v, float) else str(v) for v in row))
        if time.monotonic() - self._rows_since >= TRACE_FLUSH_S:
            self._flush_trace()

    def _flush_trace(self) -> None:
        """Write the waiting trace rows as one block of whole lines."""
        if self._rows:
            self._rows.append("")
            self._trace_file.write("\n".join(self._rows))
            self._trace_file.flush()
            self._rows.clear()
        self._rows_since = time.monotonic()

    def snapshot(self, text: str) -> None:
        self._line(self._snapshots, text)

    def prompt(self, text: str) -> None:
        _write_atomic(self.folder / "prompt.txt", text)

    def plan(self, plan: Plan | dict[str, Any], note: str = "") -> None:
        """Keep every plan version (the first, re-prompted ones, replans) in ``plan.json``."""
        body = plan.to_json() if isinstance(plan, Plan) else plan
        self.plans.append({"version": len(self.plans) + 1, "note": note, "plan": body})
        _write_json(self.folder / "plan.json", {"versions": self.plans})

    def finish(self, summary: dict[str, Any]) -> Path:
        """Close the streams, write ``summary.json`` (atomically) and drop the incomplete marker."""
        self._flush_trace()
        for f in (self._events, self._trace_file, self._snapshots):
            f.close()
        path = self.folder / "summary.json"
        _write_json(path, summary)
        (self.folder / MARKER).unlink(missing_ok=True)
        return path


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a kill) sees the old file or the new one, never half."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def _write_json(path: Path, data: Any) -> None:
    _write_atomic(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def _json_default(o: Any) -> Any:
    tolist = getattr(o, "tolist", None)
    if callable(tolist):
        return tolist()
    to_json = getattr(o, "to_json", None)
    if callable(to_json):
        return to_json()
    return str(o)


# ------------------------------------------------------------------------------------------------ replay

_HEADER = re.compile(r"^--- tick (\d+) t=([0-9.]+)s status=(\w+)$", re.M)


def load_snapshots(folder: str | Path) -> list[tuple[int, float, str]]:
    """``(tick, t, text)`` for every snapshot in a record, in order."""
    text = (Path(folder) / "snapshots.txt").read_text(encoding="utf-8")
    marks = list(_HEADER.finditer(text))
    out = []
    for m, nxt in zip(marks, [*marks[1:], None]):
        end = nxt.start() if nxt else len(text)
        out.append((int(m.group(1)), float(m.group(2)), text[m.start():end].rstrip() + "\n"))
    return out


def snapshot_at(folder: str | Path, tick: int | None = None) -> str:
    """The tree as it stood at ``tick`` (the last snapshot at or before it); the final one by default.

    Raises:
        ValueError: when the record has no snapshot at or before ``tick``.
    """
    snaps = load_snapshots(folder)
    if not snaps:
        raise ValueError(f"{folder}: snapshots.txt holds no snapshot")
    if tick is None:
        return snaps[-1][2]
    before = [s for s in snaps if s[0] <= tick]
    if not before:
        raise ValueError(f"{folder}: no snapshot at or before tick {tick} (first is tick {snaps[0][0]})")
    return before[-1][2]


def record_notes(folder: str | Path, tick: int | None = None) -> list[str]:
    """What a reader of ``folder`` must be told besides the snapshot: an incomplete record, a tick past its end."""
    folder = Path(folder)
    notes = []
    summary = None
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        notes.append(f"{folder}: this record is incomplete (no summary.json): its run was killed or is still "
                     "running, so nodes shown RUNNING may never have finished")
    if tick is not None:
        last = summary.get("ticks") if isinstance(summary, dict) else None
        if not isinstance(last, int):
            snaps = load_snapshots(folder) if (folder / "snapshots.txt").is_file() else []
            last = snaps[-1][0] if snaps else None
        if last is not None and tick > last:
            notes.append(f"--tick {tick} is past the end of this record (its last tick is {last}); "
                         "showing the tree as it stood at the end")
    return notes
