"""Replay of a run record, read only through the published schema (:func:`arrc_bt.record_schema.load_record`).

The page gets one document: the timeline (each snapshot's tick and time, and which nodes changed there), the
tree at each snapshot, the trace for the plots (thinned to a few thousand rows), the events, the world model
over time (the station's ``world.jsonl``; for records without it, the final world model, each object shown from
the first look that saw it), the videos, and the node coverage: which nodes ran, which failed, which were
never reached.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from arrc_bt.record import MARKER
from arrc_bt.record_schema import load_record
from arrc_bt.serve.trees import Node, parse_snapshot, paths

MAX_TRACE_ROWS = 3000


def list_records(runs: Path, limit: int = 200) -> list[dict[str, Any]]:
    """The record folders directly inside ``runs``, newest first, with their outcome when finished."""
    import json

    if not runs.is_dir():
        return []
    out = []
    folders = sorted((p for p in runs.iterdir() if p.is_dir() and (p / "events.jsonl").is_file()),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    for folder in folders[:limit]:
        row: dict[str, Any] = {"name": folder.name,
                               "complete": (folder / "summary.json").is_file() and not (folder / MARKER).exists()}
        if row["complete"]:
            try:
                s = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
                row.update(status=s.get("status"), instruction=s.get("instruction"), ticks=s.get("ticks"))
            except (OSError, ValueError):
                row["status"] = "unreadable"
        out.append(row)
    return out


def replay(folder: Path) -> dict[str, Any]:
    """The page's replay document of one record folder (see the module docstring).

    Raises:
        arrc_bt.record_schema.RecordError: the record is unreadable or does not fit the schema.
    """
    rows = _count_rows(folder / "trace.csv")
    doc = load_record(folder, trace_step=max(1, -(-rows // MAX_TRACE_ROWS)))
    trees = [parse_snapshot(s["text"]) for s in doc["snapshots"]]
    summary = doc.get("summary")
    return {
        "name": folder.name, "schema_version": doc["schema_version"], "complete": doc["complete"],
        "summary": summary, "plans": doc["plans"]["versions"], "prompt": doc.get("prompt", ""),
        "timeline": timeline(doc["snapshots"], trees), "trees": trees, "coverage": coverage(trees),
        "trace": doc["trace"], "events": doc["events"], "world": world_over_time(doc),
        "videos": doc["videos"],
    }


def timeline(snapshots: list[dict[str, Any]], trees: list[Node]) -> list[dict[str, Any]]:
    """One entry per snapshot: tick, time, root status and the nodes whose status changed there."""
    out, before = [], {}
    for snap, tree in zip(snapshots, trees):
        now = {p: (n["name"], n["status"]) for p, n in paths(tree)}
        changed = [{"path": p, "name": name, "status": status} for p, (name, status) in now.items()
                   if before.get(p) != (name, status) and (before or status != "INVALID")]
        out.append({"tick": snap["tick"], "t": snap["t"], "status": snap["status"], "changed": changed})
        before = now
    return out


def coverage(trees: list[Node]) -> dict[str, Any]:
    """Per node (by path and name, across every snapshot): ``failed`` if it ever failed, ``ran`` if it ever
    ran or succeeded, else ``never`` (never reached)."""
    seen: dict[tuple[str, str], set[str]] = {}
    kinds: dict[tuple[str, str], str] = {}
    for tree in trees:
        for p, n in paths(tree):
            seen.setdefault((p, n["name"]), set()).add(n["status"])
            kinds[(p, n["name"])] = n["kind"]
    nodes = []
    for (p, name), statuses in seen.items():
        verdict = "failed" if "FAILURE" in statuses else "ran" if statuses & {"RUNNING", "SUCCESS"} else "never"
        nodes.append({"path": p, "name": name, "kind": kinds[(p, name)], "coverage": verdict})
    leaves = [n for n in nodes if n["kind"] == "leaf"]
    count = {k: sum(1 for n in leaves if n["coverage"] == k) for k in ("ran", "failed", "never")}
    return {"nodes": nodes, "leaves": count}


def world_over_time(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """World samples ``{"t", "rows"}``: recorded ones, or the final world model, each object from its first look."""
    if doc.get("world"):
        return doc["world"]
    final = (doc.get("summary") or {}).get("world") or []
    first: dict[str, float] = {}
    for e in doc["events"]:
        if e["event"] == "observe":
            for label in e.get("labels", []):
                first.setdefault(label, e["t"])
    samples = []
    for t in sorted(set(first.values())):
        rows = [dict(r, note="final estimate") for r in final if first.get(r["label"], 1e18) <= t]
        samples.append({"t": t, "rows": rows})
    return samples


def _count_rows(path: Path) -> int:
    if not path.is_file():
        return 0
    size = os.path.getsize(path)
    return max(1, size // 110)          # a trace row is ~110 bytes: close enough to choose a thinning step
