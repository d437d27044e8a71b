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
    for text in ("ARRC task", "Plan timeout 900 s", "Replan ≤2", "SafetyGate", "Retry ×1", "Timeout 40 s",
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


def test_an_unknown_backend_is_exit_2_listing_the_known_ones(capsys):
    code, _, err = run(capsys, "run", "--plan", str(EXAMPLES / "screwdriver_to_tray.json"), "--backend", "moon")
    assert code == 2 and "unknown backend 'moon'" in err and "sim" in err


def test_video_needs_a_film_suffix_before_anything_is_built(capsys, tmp_path):
    code, _, err = run(capsys, "run", "--plan", str(EXAMPLES / "screwdriver_to_tray.json"),
                       "--video", str(tmp_path / "run.avi"))
    assert code == 2 and ".mp4" in err and not (tmp_path / "run.avi").exists()


def test_actions_lists_every_plan_action_with_its_bounds(capsys):
    from arrc_bt.actions import REGISTRY

    code, out, _ = run(capsys, "actions")
    assert code == 0
    in_plan = [name for name, defn in REGISTRY.items() if defn.in_plan]
    missing = [name for name in in_plan if f"\n{name}" not in f"\n{out}"]
    assert in_plan and not missing, f"not listed by arrc actions: {missing}"
    assert "plan_bounds." in out and "mm/s" in out


def test_init_copies_the_defaults_and_refuses_a_non_empty_folder(capsys, tmp_path):
    dest = tmp_path / "mine"
    code, out, _ = run(capsys, "init", str(dest))
    assert code == 0
    assert (dest / "config" / "robot.yaml").read_text() == (DEFAULT_CONFIG_DIR / "robot.yaml").read_text()
    assert sorted(p.name for p in (dest / "knowledge").glob("*.md")) == sorted(
        p.name for p in (DEFAULT_CONFIG_DIR.parent / "knowledge").glob("*.md"))
    assert f"--config {dest / 'config'}" in out and f"--knowledge {dest / 'knowledge'}" in out
    mine = dest / "config" / "scenes" / "my_scene.yaml"
    mine.write_text("description: mine\n")
    code, _, err = run(capsys, "init", str(dest))
    assert code == 2 and "not empty" in err and "--force" in err
    (dest / "config" / "robot.yaml").write_text("edited")
    code, _, _ = run(capsys, "init", str(dest), "--force")
    assert code == 0 and (dest / "config" / "robot.yaml").read_text() != "edited" and mine.exists()
    code, out, _ = run(capsys, "--config", str(dest / "config"), "validate", str(EXAMPLES / "screwdriver_to_tray.json"))
    assert code == 0 and "valid plan" in out


def test_a_deleted_plan_bound_is_exit_2_naming_file_key_and_action(capsys, tmp_path):
    cfg = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, cfg)
    robot = cfg / "robot.yaml"
    lines = robot.read_text().splitlines(keepends=True)
    robot.write_text("".join(line for line in lines if not line.lstrip().startswith("grasp_offset_mm:")))
    code, out, err = run(capsys, "--config", str(cfg), "plan", "pick up the screwdriver")
    assert code == 2 and out == "" and "Traceback" not in err
    assert "robot.yaml: plan_bounds.grasp_offset_mm:" in err and "action DESCEND_TO_GRASP, parameter offset_mm" in err


NUDGE = '''
"""NUDGE_Z: a user's action, added from a file next to the config (robot.yaml action_modules)."""

from arrc_bt.actions import ActionDef, Param, common


def nudge_z(ex, step):
    goal = ex.tcp()
    goal[2, 3] += step.params["dz_mm"]
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), "nudge")


ACTION = ActionDef("NUDGE_Z", "Move the TCP straight up or down by a few millimetres.",
                   common(dz_mm=Param("number", "how far", "mm", "plan_bounds.nudge_mm", required=True),
                          speed_mm_s=Param("number", "TCP speed", "mm/s", "plan_bounds.nudge_speed_mm_s",
                                           default=20.0)),
                   nudge_z)
'''


def test_an_action_file_listed_in_the_config_is_validated_and_listed_without_code(capsys, tmp_path):
    from arrc_bt.actions import REGISTRY

    cfg = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, cfg)
    (cfg / "my_actions").mkdir()
    (cfg / "my_actions" / "nudge_z.py").write_text(NUDGE)
    robot = cfg / "robot.yaml"
    text = robot.read_text().replace("plan_bounds:\n", "plan_bounds:\n  nudge_mm: [-40.0, 40.0]\n"
                                     "  nudge_speed_mm_s: [5.0, 60.0]\n", 1)
    robot.write_text(text + "action_modules: [my_actions/nudge_z.py]\n")
    plan = tmp_path / "nudge.json"
    plan.write_text(json.dumps({"goal": "nudge", "steps": [{"action": "NUDGE_Z", "params": {"dz_mm": -20}}]}))
    try:
        code, out, err = run(capsys, "--config", str(cfg), "validate", str(plan))
        assert code == 0 and "valid plan, 1 steps" in out and "NUDGE_Z(dz_mm=-20, speed_mm_s=20)" in out, err
        code, out, _ = run(capsys, "--config", str(cfg), "actions")
        block = out.split("\nNUDGE_Z\n", 1)[1].split("\n\n")[0]
        assert "dz_mm: how far [number, mm, range -40..40 (plan_bounds.nudge_mm), required]" in block
        assert "  risk: speed_mm_s over 80% of limits.max_tcp_speed_mm_s" in block
        assert "  success: No condition of its own." in block
    finally:
        REGISTRY.remove("NUDGE_Z")
    robot.write_text(text.replace("nudge_speed_mm_s: [5.0, 60.0]", "nudge_speed_mm_s: [5.0, 600.0]")
                     + "action_modules: [my_actions/nudge_z.py]\n")
    try:
        code, _, err = run(capsys, "--config", str(cfg), "validate", str(plan))
        assert code == 2 and "robot.yaml: plan_bounds.nudge_speed_mm_s: the bound's upper end 600" in err
        assert "exceeds limits.max_tcp_speed_mm_s 150" in err and "action NUDGE_Z, parameter speed_mm_s" in err
    finally:
        REGISTRY.remove("NUDGE_Z")
