"""Run records: everything a reviewer needs to see what a run did, tick by tick.

A record folder holds ``plan.json`` (every plan version), ``prompt.txt``, ``snapshots.txt`` (the tree at
every tick where a status changed), ``events.jsonl``, ``trace.csv`` (control-rate samples) and
``summary.json``. Files are written as the run goes (events and trace are appended and flushed), so a run
that crashes or is interrupted still leaves a readable record; :meth:`RunRecord.finish` writes the rest.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from arrc_bt.plan import Plan

TRACE_COLUMNS = ["t", "tcp_x_mm", "tcp_y_mm", "tcp_z_mm", *[f"q{i}_deg" for i in range(1, 7)],
                 "gripper_width_mm", "gripper_load", "tcp_speed_mm_s"]


def default_run_dir(root: str | Path = "runs") -> Path:
    """``runs/<UTC timestamp>``: a new folder per run, sortable by time."""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S-%f")[:-3]
    return Path(root) / stamp


class RunRecord:
    """Writes one run's record folder incrementally."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._events = (self.folder / "events.jsonl").open("w", encoding="utf-8")
        self._trace_file = (self.folder / "trace.csv").open("w", encoding="utf-8", newline="")
        self._trace = csv.writer(self._trace_file)
        self._trace.writerow(TRACE_COLUMNS)
        self._snapshots = (self.folder / "snapshots.txt").open("w", encoding="utf-8")
        self.plans: list[dict[str, Any]] = []

    def event(self, event: dict[str, Any]) -> None:
        self._events.write(json.dumps(event, default=str) + "\n")
        self._events.flush()

    def trace(self, row: Sequence[float]) -> None:
        self._trace.writerow([f"{v:.4f}" if isinstance(v, float) else v for v in row])

    def snapshot(self, text: str) -> None:
        self._snapshots.write(text + "\n")
        self._snapshots.flush()

    def prompt(self, text: str) -> None:
        (self.folder / "prompt.txt").write_text(text, encoding="utf-8")

    def plan(self, plan: Plan | dict[str, Any], note: str = "") -> None:
        """Keep every plan version (the first, re-prompted ones, replans) in ``plan.json``."""
        body = plan.to_json() if isinstance(plan, Plan) else plan
        self.plans.append({"version": len(self.plans) + 1, "note": note, "plan": body})
        _write_json(self.folder / "plan.json", {"versions": self.plans})

    def finish(self, summary: dict[str, Any]) -> Path:
        self._trace_file.flush()
        for f in (self._events, self._trace_file, self._snapshots):
            f.close()
        path = self.folder / "summary.json"
        _write_json(path, summary)
        return path


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n", encoding="utf-8")
    tmp.replace(path)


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
