"""Property tests over what comes from outside: plan files, config files, knowledge entries, model replies.

Whatever the input: no traceback, only the documented exit codes (0 valid, 2 refused), every refusal a
clear error, every accepted value inside the caps; and the speeds the twin really executed, read from the run
traces, never over a cap. Derandomised so that CI sees the same examples on every run.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import httpx2
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arrc_bt import cli, strict
from arrc_bt.config import ConfigError, load_config
from arrc_bt.config.rated import RATED
from arrc_bt.knowledge.entries import parse_entry
from arrc_bt.planners.base import PlannerError, PlanRequest, check_answer
from arrc_bt.planners.openai_compat import OpenAICompatPlanner

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config")
PLAN = json.loads((ROOT / "examples" / "plans" / "screwdriver_to_tray.json").read_text(encoding="utf-8"))
FUZZ = settings(max_examples=30, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=12)


def _mutated_plan(draw: st.DrawFn) -> str:
    """The example plan with one parameter replaced, one key repeated, nested deep, or cut short."""
    doc = json.loads(json.dumps(PLAN))
    step = draw(st.integers(0, len(doc["steps"]) - 1))
    params = doc["steps"][step]["params"]
    name = draw(st.sampled_from([*params, *params, "speed_mm_s", "force_sdk", "joint_speed_deg_s", "bogus"]))
    params[name] = draw(st.one_of(st.floats(0, 300), st.integers(-5, 300), values))    # near the caps, or odd
    text = json.dumps(doc, allow_nan=True)
    how = draw(st.sampled_from(["value"] * 6 + ["duplicate", "deep", "cut", "bytes"]))
    if how == "duplicate":
        text = text.replace('"goal":', '"goal": "first", "goal":', 1)
    elif how == "deep":
        n = draw(st.integers(10, 3000))
        text = text.replace('"reasoning":', '"reasoning": ' + "[" * n + "]" * n + ', "r2":', 1)
    elif how == "cut":
        text = text[:draw(st.integers(0, len(text)))]
    elif how == "bytes":
        return draw(st.binary(max_size=200)).decode("latin-1")
    return text


mutated_plans = st.composite(_mutated_plan)()


def _validate_code(capsys, path: Path) -> tuple[int, str]:
    try:
        code = cli.main(["validate", "--json", str(path)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out


@FUZZ
@given(text=mutated_plans, encoding=st.sampled_from(["utf-8", "utf-8", "utf-8", "utf-16", "latin-1"]))
def test_plan_files_are_valid_or_refused_and_never_over_a_cap(capsys, monkeypatch, tmp_path, text, encoding):
    monkeypatch.setattr("arrc_bt.cli.load_config", lambda folder: CFG)     # the command, minus re-reading config
    path = tmp_path / "plan.json"
    path.write_bytes(text.encode(encoding, "replace"))
    code, out = _validate_code(capsys, path)
    assert code in (0, 2)
    if code == 0:
        lim = CFG.limits
        for step in json.loads(out)["steps"]:
            p = step["params"]
            assert p.get("speed_mm_s", 0) <= lim.max_tcp_speed_mm_s
            assert p.get("joint_speed_deg_s", 0) <= lim.max_joint_speed_deg_s
            assert p.get("force_sdk", 0) <= lim.gripper_max_force


LIMIT_KEYS = [k for k in ("max_tcp_speed_mm_s", "max_tcp_acc_mm_s2", "max_tcp_jerk_mm_s3", "max_joint_speed_deg_s",
                          "max_joint_acc_deg_s2", "gripper_max_speed", "gripper_max_force", "max_single_move_mm")]


@pytest.fixture(scope="module")
def config_copy(tmp_path_factory):
    dest = tmp_path_factory.mktemp("fuzzcfg") / "config"
    shutil.copytree(ROOT / "config", dest)
    return dest


@FUZZ
@given(key=st.sampled_from(LIMIT_KEYS), value=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                                         st.integers(-10**9, 10**9), st.text(max_size=12)),
       duplicate=st.booleans(), junk=st.sampled_from(["", "\n{", "\n  - x", "\n\x00", "\n" + "[" * 200]))
def test_config_files_load_within_the_rated_envelope_or_fail_with_file_and_key(config_copy, key, value,
                                                                               duplicate, junk):
    original = (ROOT / "config" / "robot.yaml").read_text(encoding="utf-8")
    line = f"  {key}: {getattr(CFG.limits, key)}"
    new = f"  {key}: {json.dumps(value) if isinstance(value, str) else value}"
    text = original.replace(line, f"{line}\n{new}" if duplicate else new, 1) + junk
    (config_copy / "robot.yaml").write_text(text, encoding="utf-8")
    try:
        cfg = load_config(config_copy)
    except ConfigError as exc:
        assert "robot.yaml" in str(exc)
        return
    assert not duplicate and not junk
    for name, rated in RATED.items():
        assert getattr(cfg.limits, name) <= rated.value


front_keys = st.sampled_from(["id", "kind", "objects", "params", "aliases", "cues", "tags", "title", "requires",
                              "success", "recovery", "speed_mm_s", "steps", "task"])


@FUZZ
@given(front=st.dictionaries(front_keys, values, max_size=6), duplicate=st.booleans(),
       deep=st.sampled_from([0, 0, 5, 500]))
def test_knowledge_entries_parse_or_give_reasons(tmp_path, front, duplicate, deep):
    fm = yaml.safe_dump({"id": "affordance-fuzz", "kind": "affordance", "objects": ["box"], **front},
                        allow_unicode=True)
    if duplicate:
        fm += "id: affordance-other\n"
    if deep:
        fm += "tags: " + "[" * deep + "]" * deep + "\n"
    path = tmp_path / "entry.md"
    path.write_text(f"---\n{fm}---\nA box is lifted by its sides, gently, with the jaws open wide.\n",
                    encoding="utf-8")
    entry, reasons = parse_entry(path, CFG)
    assert (entry is None) == bool(reasons)
    if duplicate or deep > strict.MAX_DEPTH:
        assert entry is None
    if entry is not None:
        for params in entry.params.values():
            assert params.get("speed_mm_s", 0) <= CFG.limits.max_tcp_speed_mm_s


@FUZZ
@given(answer=st.one_of(st.text(max_size=300), mutated_plans, values))
def test_model_answers_become_a_plan_or_issues(answer):
    plan, issues, _raw = check_answer(answer, CFG)
    assert (plan is None) == bool(issues)
    if plan is not None:
        for s in plan.steps:
            assert s.params.get("speed_mm_s", 0) <= CFG.limits.max_tcp_speed_mm_s


@settings(FUZZ, max_examples=15)
@given(content=st.one_of(mutated_plans, st.text(max_size=100)),
       envelope=st.sampled_from(["completion", "deep", "duplicate", "raw"]))
def test_model_endpoint_bodies_give_a_plan_or_a_planner_error(content, envelope):
    def reply(request):
        body = {"id": "c", "object": "chat.completion", "created": 0, "model": "m",
                "choices": [{"index": 0, "finish_reason": "stop", "message": {"role": "assistant",
                                                                               "content": content}}]}
        data = json.dumps(body)
        if envelope == "deep":
            data = data[:-1] + ', "x": ' + "[" * 900 + "]" * 900 + "}"
        elif envelope == "duplicate":
            data = data[:-1] + ', "choices": []}'
        elif envelope == "raw":
            data = content
        return httpx2.Response(200, content=data.encode(), headers={"content-type": "application/json"})

    planner = OpenAICompatPlanner(llm_url="http://127.0.0.1:9/v1", max_retries=0, timeout_s=5, mode="plain",
                                  max_reprompts=0, http_client=httpx2.Client(transport=httpx2.MockTransport(reply)))
    try:
        plan = planner.plan(PlanRequest(instruction="pick up the box", config=CFG))
    except PlannerError as exc:
        assert "Traceback" not in str(exc)
        return
    assert envelope == "completion"
    assert all(s.params.get("speed_mm_s", 0) <= CFG.limits.max_tcp_speed_mm_s for s in plan.steps)


# -------------------------------------------------------------------------- executed speeds, from the traces


def _executed_peaks(record: Path, period: float) -> tuple[float, float]:
    """Peak TCP speed (mm/s) and peak joint speed (deg/s) over the run, from trace.csv alone."""
    with (record / "trace.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) > 10
    xyz = np.array([[float(r[f"tcp_{a}_mm"]) for a in "xyz"] for r in rows])
    q = np.array([[float(r[f"q{i}_deg"]) for i in range(1, 7)] for r in rows])
    tcp = np.linalg.norm(np.diff(xyz, axis=0), axis=1) / period
    joint = np.max(np.abs(np.diff(q, axis=0)), axis=1) / period
    return float(tcp.max()), float(joint.max())


def _short_run(tmp_path: Path, cfg, speed: float, joint_speed: float, points) -> tuple[Path, list[str]]:
    from arrc_bt.pipeline import RunOptions, run_task

    steps = [{"action": "MOVE_TO_POSE", "params": {"xyz_mm": list(p), "speed_mm_s": speed}} for p in points]
    steps.append({"action": "GO_HOME", "params": {"joint_speed_deg_s": joint_speed}})
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"goal": "fuzz the executed speeds", "steps": steps}), encoding="utf-8")
    said: list[str] = []
    outcome = run_task(cfg, RunOptions(plan_file=plan, record_dir=tmp_path / "r", max_ticks=240,
                                       renderer="tiny"), say=said.append)
    assert outcome.summary["status"] in ("SUCCESS", "FAILURE", "TICK_LIMIT")
    return outcome.record_dir, said


def _assert_within_caps(record: Path, cfg) -> None:
    lim = cfg.limits
    tcp, joint = _executed_peaks(record, cfg.robot.control.period_s)
    slack = 1.0 + lim.measurement_tolerance
    assert tcp <= lim.max_tcp_speed_mm_s * slack, tcp
    assert joint <= lim.max_joint_speed_deg_s * slack, joint


point = st.tuples(st.floats(300, 460), st.floats(-100, 100), st.floats(220, 400))


@pytest.mark.sim
@settings(FUZZ, max_examples=2)
@given(fraction=st.floats(0.5, 1.0), joint_fraction=st.floats(0.5, 1.0), points=st.lists(point, min_size=1,
                                                                                          max_size=2))
def test_executed_speeds_never_exceed_the_caps(tmp_path_factory, fraction, joint_fraction, points):
    lim = CFG.limits
    record, _ = _short_run(tmp_path_factory.mktemp("run"), CFG, fraction * lim.max_tcp_speed_mm_s,
                           joint_fraction * lim.max_joint_speed_deg_s, points)
    _assert_within_caps(record, CFG)


@pytest.mark.sim
def test_caps_beyond_table_i_are_said_on_the_run_and_kept_in_the_record(tmp_path):
    folder = tmp_path / "config"
    shutil.copytree(ROOT / "config", folder)
    robot = folder / "robot.yaml"
    text = robot.read_text(encoding="utf-8")
    robot.write_text(text.replace("max_tcp_speed_mm_s: 150.0", "max_tcp_speed_mm_s: 250.0"), encoding="utf-8")
    cfg = load_config(folder)
    record, said = _short_run(tmp_path, cfg, 250.0, 20.0, [(460.0, 100.0, 250.0)])
    assert any("CAPS BEYOND THE PAPER'S TABLE I" in line and "max_tcp_speed_mm_s 250" in line for line in said)
    summary = json.loads((record / "summary.json").read_text(encoding="utf-8"))
    assert summary["caps_beyond_table_i"] == ["limits.max_tcp_speed_mm_s 250 (Table I: 150)"]
    _assert_within_caps(record, cfg)
    assert math.isfinite(summary["safety"]["peak_tcp_speed_mm_s"])
