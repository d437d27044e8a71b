"""Conditions mean what they say: asserted on real run records of the twin, not on outcomes.

Each check is shown to hold on the record of its condition and to fail on a record without it, so a check that
cannot fail would fail here. Runs are cut short (``max_ticks``) where the record already shows what matters.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from arrc_bt.actions import prepare
from arrc_bt.actions.approach_object import NO_VISION_GATING
from arrc_bt.compiler import NO_ARC_FALLBACK
from arrc_bt.config import load_config
from arrc_bt.eval import conditions
from arrc_bt.eval.conditions import ConditionError, check_record, parse
from arrc_bt.eval.nominal import NOMINAL_POSES
from arrc_bt.eval.trials import TrialSpec, run_trial
from arrc_bt.pipeline import RunOptions, run_task

pytestmark = pytest.mark.sim

APPROACH_BOX = {"goal": "hover over the box", "steps": [
    {"action": "APPROACH_OBJECT", "params": {"target": "box", "timeout_sec": 30}}]}


@pytest.fixture(scope="module")
def cfg():
    c = load_config()
    prepare(c)
    return c


@pytest.fixture(scope="module")
def records(cfg, tmp_path_factory):
    """Real records: a planned scan with retrieval (baseline), the same without retrieval, arc branch or a camera
    that sees, a scripted approach trial, and nominal-pose approaches with and without vision gating."""
    root = tmp_path_factory.mktemp("records")
    plan = root / "approach_box.json"
    plan.write_text(json.dumps(APPROACH_BOX), encoding="utf-8")

    def run(name, **kw):
        opts = RunOptions(scene="default", record_dir=root / name, **kw)
        run_task(cfg, opts, say=lambda _: None)
        return root / name

    out = {
        "baseline": run("baseline", instruction="find the box", max_ticks=3),
        "ablated": run("ablated", instruction="find the box", rag=False, max_ticks=170,
                       ablations=frozenset({NO_ARC_FALLBACK}), faults=(("camera-dropout", 1.0),)),
        "gated": run("gated", plan_file=plan, ablations=frozenset({NOMINAL_POSES})),
        "ungated": run("ungated", plan_file=plan, ablations=frozenset({NOMINAL_POSES, NO_VISION_GATING})),
    }
    row = run_trial(TrialSpec(task="approach", condition="scripted", scene="default", seed=0, out=str(root / "ev"),
                              max_ticks=3))
    out["scripted"] = root / "ev" / row["record"]
    out["scripted_row"] = row
    return out


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text(encoding="utf-8"))


def _events(folder: Path) -> list[dict]:
    return [json.loads(x) for x in (folder / "events.jsonl").read_text(encoding="utf-8").splitlines() if x]


def test_rag_off_plans_without_retrieval(records):
    assert check_record(parse("rag-off"), records["ablated"]) == []
    assert check_record(parse("rag-off"), records["baseline"])        # the baseline did retrieve
    s = _summary(records["ablated"])
    assert s["rag"] is False and all(not c["retrieved"] for c in s["planning"]["calls"])
    assert check_record(parse("baseline"), records["baseline"]) == []


def test_no_arc_fallback_tree_has_no_arc_branch(records):
    assert check_record(parse("no-arc-fallback"), records["ablated"]) == []
    assert "SCAN_HORIZONTAL" in (records["ablated"] / "snapshots.txt").read_text(encoding="utf-8")
    assert check_record(parse("no-arc-fallback"), records["baseline"]) == ["the tree has an arc scan"]
    assert _summary(records["ablated"])["ablations"] == [NO_ARC_FALLBACK]


def test_camera_dropout_is_injected_and_recorded(records):
    s = _summary(records["ablated"])
    assert s["faults"]["rates"] == {"camera-dropout": 1.0} and s["faults"]["frames_dropped"] >= 1
    looks = [e for e in _events(records["ablated"]) if e["event"] == "observe"]
    assert looks and all(e["labels"] == [] for e in looks)             # every frame dropped: nothing seen
    assert check_record(parse("camera-dropout:1"), records["ablated"]) == []
    assert check_record(parse("camera-dropout:0.5"), records["ablated"])


def test_no_vision_gating_approaches_without_looking(records):
    assert check_record(parse("no-vision-gating"), records["ungated"]) == []
    assert any(e["event"] == "approach_ungated" for e in _events(records["ungated"]))
    assert check_record(parse("no-vision-gating"), records["gated"])  # the gated approach looked again
    assert _summary(records["ungated"])["status"] == "SUCCESS"


def test_scripted_runs_no_planner_and_no_perception(records):
    row = records["scripted_row"]
    assert row["condition_held"] and row["condition_problems"] == []
    s = _summary(records["scripted"])
    assert s["planner"] == "plan-file" and not s["planning"].get("calls")
    assert s["perception"] == "NominalPerception"
    assert check_record(parse("scripted"), records["baseline"])        # a planned, perceiving run is not scripted


def test_scripted_is_not_applicable_where_the_task_has_no_scripted_form(tmp_path):
    row = run_trial(TrialSpec(task="scan", condition="scripted", scene="default", seed=0, out=str(tmp_path)))
    assert row["status"] == "N/A" and row["success"] is None


def test_condition_names_and_rates_are_checked():
    assert parse("camera-dropout:0.2").faults == (("camera-dropout", 0.2),)
    assert parse("gripper-slip").faults == (("gripper-slip", conditions.DEFAULT_FAULT_RATE),)
    assert parse("no-replan").run_options() == {"max_replans": 0}
    assert parse("safety-caps-off").run_options() == {"caps_off": True}
    for bad, what in (("fast-mode", "unknown"), ("arm-fault:2", "outside"), ("arm-fault:x", "not a number"),
                      ("baseline:0.1", "unknown")):
        with pytest.raises(ConditionError, match=what):
            parse(bad)
