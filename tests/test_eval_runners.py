"""The same seeds give the same rows serially, with worker processes and as Ray tasks; a killed eval resumes;
the report and the comparison rebuild from results.jsonl alone."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from arrc_bt.eval import report, runners, trials
from arrc_bt.eval.trials import TrialSpec, comparable

pytestmark = pytest.mark.sim

# A task of our own (the --tasks mechanism): the scripted form of a short look at one object, cut to 1.5 s of sim
# time so that a trial costs seconds. It still builds the twin, ticks a compiled tree and is judged from ground truth.
TINY_TASKS = """
glance:
  description: open the gripper and hover over one object (scripted only)
  instruction: "hover over the {target}"
  scene: default
  targets: object
  measures: [approach]
  scripted:
    - {action: OPEN_GRIPPER, params: {timeout_sec: 10}}
    - {action: APPROACH_OBJECT, params: {target: $target, timeout_sec: 30}}
"""


def _specs(out: Path, tasks_file: Path) -> list[TrialSpec]:
    sim = [TrialSpec(task="glance", condition="scripted", scene="default", seed=s, out=str(out),
                     tasks_file=str(tasks_file), max_ticks=90) for s in (0, 1)]
    plans = [TrialSpec(task="plan-only", condition="rag-off", scene="default", seed=i, out=str(out)) for i in (0, 82)]
    return sim + plans


def _by_key(out: Path) -> dict[str, dict]:
    return {r["key"]: comparable(r) for r in runners.read_rows(out)}


def test_serial_workers_and_ray_give_identical_rows(tmp_path):
    pytest.importorskip("ray")
    tasks_file = tmp_path / "tasks.yaml"
    tasks_file.write_text(TINY_TASKS, encoding="utf-8")
    results = {}
    for name, kw in (("serial", {}), ("workers", {"workers": 2}), ("ray", {"workers": 2, "ray_address": None})):
        out = tmp_path / name
        rows = runners.run_all(_specs(out, tasks_file), out, **kw)
        assert len(rows) == 4
        results[name] = _by_key(out)
    serial = results["serial"]
    glance = serial["glance|scripted|default|0"]
    assert glance["ticks"] == 90 and glance["stage_sim_s"]["OPEN_GRIPPER"] > 0 and glance["condition_held"]
    assert serial["plan-only|rag-off|default|82"]["expected"]["refuse"] is True
    for row in runners.read_rows(tmp_path / "serial"):           # measured again from its record: the same row
        assert comparable(trials.remeasure(row, tmp_path / "serial")) == comparable(row)
    assert results["workers"] == serial
    assert results["ray"] == serial
    report.build(tmp_path / "ray")
    text = (tmp_path / "ray" / "report.md").read_text(encoding="utf-8")
    assert "## Trials: glance, scripted" in text and "| **rate** |" in text


def test_ray_is_not_imported_without_ray(tmp_path):
    code = ("import sys; from arrc_bt.eval import runners, report, trials, commands; "
            "from arrc_bt.cli import build_parser; build_parser(); print('ray' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _eval_cmd(out: Path, trials: int) -> list[str]:
    return [sys.executable, "-m", "arrc_bt.cli", "eval", "--task", "plan-only", "--condition", "rag-off",
            "--trials", str(trials), "--out", str(out), "--no-progress"]


def test_a_killed_eval_resumes_from_results(tmp_path):
    out, trials = tmp_path / "killed", 24
    proc = subprocess.Popen(_eval_cmd(out, trials), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    results = out / runners.RESULTS
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not results.is_file() or len(results.read_text().splitlines()) < 3):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    before = len(runners.read_rows(out))
    assert 3 <= before < trials, "the eval must be killed part-way"
    with results.open("a", encoding="utf-8") as fh:
        fh.write('{"key": "plan-only|rag-off|def')            # what a kill mid-write leaves
    again = subprocess.run(_eval_cmd(out, trials), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert f"{before} already done" in again.stdout
    rows = runners.read_rows(out)
    keys = [r["key"] for r in rows]
    assert len(keys) == len(set(keys)) == trials

    straight = tmp_path / "straight"
    runners.run_all([TrialSpec(task="plan-only", condition="rag-off", scene="default", seed=i, out=str(straight))
                     for i in range(trials)], straight)
    assert _by_key(out) == _by_key(straight)

    # The report and the comparison rebuild from results.jsonl alone.
    paths = report.build(out)
    assert {p.name for p in paths} >= {"summary.json", "report.md", "success.png", "stage_time.png"}
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    correct = sum(r["correct"] for r in rows)
    assert summary["plan_only"]["rag-off"]["correct"]["successes"] == correct
    assert "## Plan-only" in (out / "report.md").read_text(encoding="utf-8")
    text = report.compare(out, straight)
    assert "| plan-only | rag-off |" in text and f"| {trials} | 0 | 0 | 1 |" in text

    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n## Measured\n\n{report.README_BEGIN}\nold\n{report.README_END}\n\nafter\n")
    report.build(out, readme=readme)
    new = readme.read_text(encoding="utf-8")
    assert "old" not in new and f"| rag-off | {trials} |" in new and new.endswith("after\n")


def test_rerun_commands_name_the_config_folder_as_given_never_this_machines_path(tmp_path, monkeypatch):
    from arrc_bt.cli import build_parser
    from arrc_bt.config import load_config
    from arrc_bt.eval.commands import _specs as eval_specs

    monkeypatch.delenv("ARRC_CONFIG", raising=False)
    cfg = load_config(None)
    out = str(tmp_path / "e")
    args = build_parser().parse_args(["eval", "--task", "plan-only", "--trials", "1", "--out", out])
    specs, _ = eval_specs(args, cfg)
    assert specs and all(s.config_dir is None for s in specs)
    assert all("--config" not in s.command() for s in specs)

    args = build_parser().parse_args(["--config", "mycell/config", "eval", "--task", "plan-only", "--trials", "1",
                                      "--out", out])
    specs, _ = eval_specs(args, cfg)
    assert all(s.command().startswith("arrc --config mycell/config eval") for s in specs)
