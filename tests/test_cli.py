"""The ``arrc`` command: exit codes, messages, and the review path (validate, render) a person uses first."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from arrc_bt.cli import main
from arrc_bt.config import DEFAULT_CONFIG_DIR, load_config
from arrc_bt.pipeline import ConfirmGate
from arrc_bt.plan import validate

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "plans"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_validate_accepts_a_good_plan(capsys):
    code, out, _ = run(capsys, "validate", str(EXAMPLES / "screwdriver_to_tray.json"))
    assert code == 0 and "valid plan, 10 steps" in out


def test_validate_lists_every_problem_and_exits_2(capsys):
    code, _, err = run(capsys, "validate", str(EXAMPLES / "invalid_adversarial.json"))
    assert code == 2
    assert "unknown action 'SET_LIMITS'" in err and "unknown key(s) 'limits'" in err and "'code'" in err
    assert "plan_bounds.wait_sec" in err


def test_validate_json_prints_defaults_filled_in(capsys):
    code, out, _ = run(capsys, "validate", "--json", str(EXAMPLES / "place_bottle_on_tray.json"))
    assert code == 0
    doc = json.loads(out)
    assert all("timeout_sec" in s["params"] and "retries" in s["params"] for s in doc["steps"])


def test_render_shows_guards_with_their_parameters(capsys, tmp_path):
    dot = tmp_path / "tree.dot"
    code, out, _ = run(capsys, "render", str(EXAMPLES / "place_bottle_on_tray.json"), "--dot", str(dot))
    assert code == 0
    for text in ("ARRC task", "Plan timeout 600 s", "Replan ≤2", "SafetyGate", "Retry ×1", "Timeout 40 s",
                 "[1] SCAN_HORIZONTAL", "[1] SCAN_ARC", "EmergencyRetreat", "[10] GO_HOME"):
        assert text in out, text
    assert dot.read_text().startswith(("digraph", "strict digraph"))


def test_render_ascii_is_plain(capsys):
    code, out, _ = run(capsys, "render", "--ascii", str(EXAMPLES / "screwdriver_to_tray.json"))
    assert code == 0 and "SafetyGate" in out
    assert "─" not in out and "└" not in out


def test_a_missing_plan_file_is_a_usage_error(capsys):
    code, _, err = run(capsys, "render", "no_such_plan.json")
    assert code == 2 and "no such plan file" in err


def test_run_refuses_a_bad_plan_before_any_setup(capsys):
    code, _, err = run(capsys, "run", "--plan", str(EXAMPLES / "invalid_overspeed.json"))
    assert code == 2 and "limits.max_tcp_speed_mm_s" in err


def test_run_refuses_an_unknown_scene(capsys):
    code, _, err = run(capsys, "run", "do something", "--scene", "moon")
    assert code == 2 and "unknown scene 'moon'" in err and "default" in err


def test_a_bad_config_is_exit_2_with_file_and_key(capsys, tmp_path):
    cfg = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, cfg)
    robot = cfg / "robot.yaml"
    robot.write_text(robot.read_text().replace("max_tcp_speed_mm_s: 150.0", "max_tcp_speed_mm_s: -150.0"))
    code, _, err = run(capsys, "--config", str(cfg), "validate", str(EXAMPLES / "screwdriver_to_tray.json"))
    assert code == 2 and "robot.yaml: limits.max_tcp_speed_mm_s: must be > 0" in err


def test_usage_errors_exit_2():
    proc = subprocess.run([sys.executable, "-m", "arrc_bt.cli", "frobnicate"], capture_output=True, text=True)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr


def test_schema_is_json_without_private_annotations(capsys):
    code, out, _ = run(capsys, "schema")
    assert code == 0 and "x-limit" not in out and json.loads(out)["title"] == "ARRC-BT plan"


class _Open:
    def precheck(self, step):
        return None


@pytest.mark.parametrize(("answer", "allowed"), [("y", True), ("yes", True), ("n", False), ("", False)])
def test_confirm_asks_only_for_risky_steps(answer, allowed):
    cfg = load_config()
    plan = validate({"goal": "t", "steps": [
        {"action": "WAIT", "params": {"duration_sec": 1}},
        {"action": "MOVE_TO_POSE", "params": {"xyz_mm": [400, 0, 300]}}]}, cfg)
    asked = []
    gate = ConfirmGate(_Open(), ask=lambda q: asked.append(q) or answer)
    assert gate.precheck(plan.steps[0]) is None and asked == []
    verdict = gate.precheck(plan.steps[1])
    assert len(asked) == 1 and "absolute target" in asked[0]
    assert (verdict is None) == allowed
    if not allowed:
        assert "declined by the operator" in verdict


def test_run_refuses_a_rate_that_does_not_divide_the_physics_rate(capsys):
    code, _, err = run(capsys, "run", "--plan", str(EXAMPLES / "screwdriver_to_tray.json"), "--rate", "50")
    assert code == 2 and "must divide" in err and "60" in err


def test_the_cli_physics_rate_is_the_simulators():
    from arrc_bt.cli import PHYSICS_HZ
    from arrc_bt.sim.ports import PHYSICS_HZ as SIM_HZ

    assert PHYSICS_HZ == SIM_HZ
