"""The published run-record schema against records that real runs in the twin write."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import jsonschema
import pytest

from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, run_task
from arrc_bt.record_schema import RecordError, load_record, schema, schema_version, validate_record

SHORT_PLAN = {"goal": "open, look around the home pose, go home", "steps": [
    {"action": "OPEN_GRIPPER", "params": {"width_mm": 80}},
    {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [320, 0, 280], "speed_mm_s": 120}},
    {"action": "GO_HOME", "params": {"joint_speed_deg_s": 30}},
]}


@pytest.fixture(scope="module")
def record(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A record of a real (short) run in the twin, written by today's record.py."""
    root = tmp_path_factory.mktemp("schema")
    plan = root / "plan.json"
    plan.write_text(json.dumps(SHORT_PLAN), encoding="utf-8")
    out = run_task(load_config(None), RunOptions(plan_file=plan, record_dir=root / "run"), say=lambda _: None)
    assert out.summary["status"] in ("SUCCESS", "FAILURE")
    return root / "run"


def test_the_schema_is_a_valid_versioned_draft_2020_12_schema() -> None:
    s = schema()
    jsonschema.Draft202012Validator.check_schema(s)
    assert s["$schema"].endswith("2020-12/schema")
    assert schema_version().count(".") == 2
    assert s["$id"].endswith(":" + schema_version().split(".")[0])


@pytest.mark.sim
def test_a_real_record_fits_the_schema(record: Path) -> None:
    doc = load_record(record)
    assert doc["complete"] is True
    assert len(doc["trace"]["rows"]) == doc["summary"]["ticks"] > 0          # one trace row per tick
    assert doc["plans"]["versions"][0]["plan"]["steps"][0]["action"] == "OPEN_GRIPPER"
    assert {e["event"] for e in doc["events"]} >= {"plan", "action_start", "action_end"}
    assert doc["snapshots"][0]["tick"] >= 1 and doc["snapshots"][-1]["status"] in ("SUCCESS", "FAILURE")
    assert doc["trace"]["columns"][:4] == ["t", "tcp_x_mm", "tcp_y_mm", "tcp_z_mm"]
    thin = load_record(record, trace_step=10)
    assert len(thin["trace"]["rows"]) < len(doc["trace"]["rows"])
    assert thin["trace"]["rows"][-1] == doc["trace"]["rows"][-1]


@pytest.mark.sim
def test_added_fields_are_allowed_but_a_broken_contract_is_refused(record: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(record, copy)
    summary = json.loads((copy / "summary.json").read_text())
    summary["a_field_added_later"] = {"anything": [1, 2]}
    (copy / "summary.json").write_text(json.dumps(summary))
    assert load_record(copy)["summary"]["a_field_added_later"] == {"anything": [1, 2]}

    summary["status"] = "FINE"
    (copy / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(RecordError, match="summary/status"):
        load_record(copy)


@pytest.mark.sim
def test_a_record_cut_short_is_read_as_incomplete(record: Path, tmp_path: Path) -> None:
    copy = tmp_path / "cut"
    shutil.copytree(record, copy)
    (copy / "summary.json").unlink()
    with (copy / "events.jsonl").open("a") as f:
        f.write('{"t": 9.0, "event": "mo')                      # the last line, cut off by a crash
    doc = load_record(copy)
    assert doc["complete"] is False and "summary" not in doc
    assert doc["events"][-1]["event"] != "mo"


def test_wrong_shapes_are_refused_with_their_place() -> None:
    good = {"schema_version": schema_version(), "complete": False, "plans": {"versions": []}, "events": [],
            "trace": {"columns": ["t", "tcp_x_mm"], "rows": []}, "snapshots": []}
    with pytest.raises(RecordError, match="trace/columns"):
        validate_record(good)
    good["trace"] = {"columns": [], "rows": []}
    good["events"] = [{"t": "soon", "event": "x"}]
    with pytest.raises(RecordError, match="events/0/t"):
        validate_record(good)


def test_a_folder_that_is_not_a_record_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="not a record folder"):
        load_record(tmp_path / "missing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "summary.json").write_text("{not json")
    with pytest.raises(RecordError, match=r"summary\.json: line 1"):
        load_record(tmp_path / "bad")


@pytest.mark.sim
def test_the_incomplete_marker_makes_a_record_incomplete(record: Path, tmp_path: Path) -> None:
    from arrc_bt.record import MARKER

    copy = tmp_path / "marked"
    shutil.copytree(record, copy)
    assert load_record(copy)["complete"] is True
    (copy / MARKER).write_text("still running\n")
    assert load_record(copy)["complete"] is False
