"""Configuration loads strictly: every mistake names the file, the key and the reason."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, PerceptionOptions, WorldOptions, load_config


@pytest.fixture
def cfg_dir(tmp_path: Path) -> Path:
    dst = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, dst)
    return dst


def edit(path: Path, change) -> None:
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data))


def test_shipped_config_loads_with_the_papers_limits():
    cfg = load_config()
    lim = cfg.limits
    assert (lim.max_tcp_speed_mm_s, lim.max_joint_speed_deg_s, lim.max_tcp_acc_mm_s2) == (150, 30, 1000)
    assert (lim.workspace_mm.x, lim.workspace_mm.y, lim.workspace_mm.z) == ((150, 650), (-300, 300), (50, 500))
    assert (lim.gripper_max_speed, lim.gripper_max_force) == (300, 100)
    assert (lim.check_interval_s, lim.max_single_move_mm) == (0.1, 400)
    assert [name for name, _ in cfg.robot.scan.arc.views()] == ["LEFT", "CENTER", "RIGHT"]


def test_config_objects_are_frozen():
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.limits.max_tcp_speed_mm_s = 1000  # type: ignore[misc]


def test_missing_file_names_the_file(cfg_dir: Path):
    (cfg_dir / "camera.yaml").unlink()
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    assert "camera.yaml" in str(err.value) and "file not found" in str(err.value)


def test_unknown_key_is_rejected_with_its_path(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["limits"].update(max_tcp_sped_mm_s=10))
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    assert "robot.yaml: limits.max_tcp_sped_mm_s: unknown key" in str(err.value)


def test_wrong_type_is_rejected(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["limits"].update(max_tcp_speed_mm_s="fast"))
    with pytest.raises(ConfigError, match=r"limits.max_tcp_speed_mm_s: expected a number, got 'fast'"):
        load_config(cfg_dir)


def test_negative_speed_is_impossible(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["limits"].update(max_joint_speed_deg_s=-5))
    with pytest.raises(ConfigError, match=r"limits.max_joint_speed_deg_s: must be > 0, got -5"):
        load_config(cfg_dir)


def test_min_above_max_is_impossible(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["limits"]["workspace_mm"].update(z=[500, 50]))
    with pytest.raises(ConfigError, match=r"limits.workspace_mm.z: min 500.0 > max 50.0"):
        load_config(cfg_dir)


def test_missing_key_is_reported(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["limits"].pop("max_single_move_mm"))
    with pytest.raises(ConfigError, match=r"limits.max_single_move_mm: missing"):
        load_config(cfg_dir)


def test_a_default_cannot_exceed_a_limit(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["defaults"].update(speed_mm_s=400))
    with pytest.raises(ConfigError, match=r"defaults.speed_mm_s: 400.0 exceeds limits.max_tcp_speed_mm_s"):
        load_config(cfg_dir)


def test_yaml_syntax_error_gives_line(cfg_dir: Path):
    (cfg_dir / "robot.yaml").write_text("limits: [unclosed\n")
    with pytest.raises(ConfigError, match=r"robot.yaml: <top>: not valid YAML: line \d+"):
        load_config(cfg_dir)


def test_every_problem_is_listed_at_once(cfg_dir: Path):
    def change(d):
        d["limits"]["max_tcp_speed_mm_s"] = -1
        d["control"]["rate_hz"] = 0
    edit(cfg_dir / "robot.yaml", change)
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    keys = {k for k, _ in err.value.problems}
    assert {"limits.max_tcp_speed_mm_s", "control.rate_hz"} <= keys


def test_an_executor_speed_cannot_exceed_the_cap(cfg_dir: Path):
    edit(cfg_dir / "robot.yaml", lambda d: d["executor"].update(place_lower_speed_mm_s=200))
    with pytest.raises(ConfigError, match=r"executor.place_lower_speed_mm_s: 200.0 exceeds limits.max_tcp_speed"):
        load_config(cfg_dir)


def test_the_go_home_default_joint_speed_cannot_exceed_the_joint_cap(cfg_dir: Path):
    assert load_config(cfg_dir).robot.defaults.joint_speed_deg_s == 24.0
    edit(cfg_dir / "robot.yaml", lambda d: d["defaults"].update(joint_speed_deg_s=45))
    with pytest.raises(ConfigError, match=r"defaults.joint_speed_deg_s: 45.0 exceeds limits.max_joint_speed_deg_s 30"):
        load_config(cfg_dir)


def test_the_travel_rise_threshold_is_its_own_checked_setting(cfg_dir: Path):
    cfg = load_config(cfg_dir)
    assert (cfg.robot.executor.min_rise_mm, cfg.robot.executor.ceiling_margin_mm) == (1.0, 1.0)
    edit(cfg_dir / "robot.yaml", lambda d: d["executor"].update(min_rise_mm=-2))
    with pytest.raises(ConfigError, match=r"robot.yaml: executor.min_rise_mm: must be >= 0, got -2"):
        load_config(cfg_dir)
    edit(cfg_dir / "robot.yaml", lambda d: d["executor"].pop("min_rise_mm"))
    with pytest.raises(ConfigError, match=r"executor.min_rise_mm"):
        load_config(cfg_dir)


def test_action_modules_are_optional_paths_of_python_files(cfg_dir: Path):
    assert load_config(cfg_dir).robot.action_modules == ()
    edit(cfg_dir / "robot.yaml", lambda d: d.update(action_modules=["actions/nudge.py", "mypkg.actions"]))
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    assert err.value.problems == [("action_modules[1]", "'mypkg.actions': expected the path of a .py file, "
                                                        "relative to the config folder (e.g. actions/nudge_z.py)")]


# ------------------------------------------------- perception.yaml, planning.yaml, the grasp monitor's section


def test_shipped_tunables_load_from_their_files():
    cfg = load_config()
    assert (cfg.perception.quad_sigma, cfg.perception.fallback, cfg.perception.hamming_confidence) == (
        0.8, "tag_pose", (1.0, 0.6, 0.3))
    assert (cfg.world.gate_mm, cfg.world.confirm_n, cfg.world.max_age_s) == (12.0, 3, 10.0)
    gm = cfg.gripper.grasp_monitor
    assert (gm.settle_s, gm.stall_s, gm.timeout_s, gm.slip_mm, gm.empty_mm) == (0.3, 1.0, 5.0, 3.0, 2.0)
    assert (gm.width_deadband_mm, gm.slip_load_fraction) == (0.2, 0.5)
    assert (cfg.planning.retrieval.k, cfg.planning.retrieval.templates) == (8, 3)
    assert cfg.planning.offline.generic["scan"] == ("SCAN_AREA", "GO_HOME")


def test_the_perception_and_world_code_defaults_are_the_shipped_values():
    """Library callers building options without a config get what a run loads: a change to one side fails here."""
    cfg = load_config()
    assert PerceptionOptions() == cfg.perception
    assert WorldOptions() == cfg.world


def test_perception_yaml_must_set_every_key(cfg_dir: Path):
    edit(cfg_dir / "perception.yaml", lambda d: (d["perception"].pop("quad_sigma"), d["world"].pop("gate_mm")))
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    assert "perception.yaml: perception.quad_sigma: missing" in str(err.value)
    assert "perception.yaml: world.gate_mm: missing" in str(err.value)


@pytest.mark.parametrize("section, key, value, message", [
    ("perception", "fallback", "guess", r"perception.fallback: must be 'tag_pose' or 'drop', got 'guess'"),
    ("perception", "hamming_confidence", [0.3, 0.6, 1.0], r"perception.hamming_confidence: factors in \[0, 1\], "
                                                          r"not rising"),
    ("perception", "max_hamming", 4, r"perception.max_hamming: must be in \[0, 3\]"),
    ("perception", "quad_sigma", "blurry", r"perception.quad_sigma: expected a number, got 'blurry'"),
    ("world", "min_confidence", 1.5, r"world.min_confidence: must be in \[0, 1\], got 1.5"),
    ("world", "window", 0, r"world.window: must be >= 1, got 0"),
    ("world", "gate_mmm", 3.0, r"world.gate_mmm: unknown key"),
])
def test_a_wrong_perception_or_world_value_names_file_and_key(cfg_dir: Path, section, key, value, message):
    edit(cfg_dir / "perception.yaml", lambda d: d[section].update({key: value}))
    with pytest.raises(ConfigError, match=r"perception.yaml: " + message):
        load_config(cfg_dir)


@pytest.mark.parametrize("change, message", [
    (lambda g: g.update(timeout_s=0.2), r"grasp_monitor.timeout_s: 0.2 must exceed settle_s 0.3"),
    (lambda g: g.update(slip_mm=90.0), r"grasp_monitor.slip_mm: 90.0 is not below the stroke 85 mm"),
    (lambda g: g.update(stall_s=0), r"grasp_monitor.stall_s: must be > 0"),
    (lambda g: g.pop("empty_mm"), r"grasp_monitor.empty_mm: missing"),
])
def test_grasp_monitor_thresholds_are_checked(cfg_dir: Path, change, message):
    edit(cfg_dir / "gripper" / "gripper_config.yaml", lambda d: change(d["grasp_monitor"]))
    with pytest.raises(ConfigError, match=r"gripper_config.yaml: " + message):
        load_config(cfg_dir)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["offline"].update(generic_gripper_timeout_s=500),
     r"offline.generic_gripper_timeout_s: 500.0 is outside robot.yaml plan_bounds.timeout_sec"),
    (lambda d: d["offline"].update(slip_retreat_mm=5),
     r"offline.slip_retreat_mm: 5.0 is outside robot.yaml plan_bounds.retreat_mm"),
    (lambda d: d["offline"].update(timeout_factor=0.5), r"offline.timeout_factor: must be > 1"),
    (lambda d: d["offline"]["generic"].pop("scan"), r"offline.generic: missing tasks \['scan'\]"),
    (lambda d: d["offline"]["generic"].update(dance=["GO_HOME"]), r"offline.generic.dance: unknown task"),
    (lambda d: d["retrieval"].update(k=0), r"retrieval.k: must be > 0, got 0"),
])
def test_planning_values_are_checked_against_the_plan_bounds(cfg_dir: Path, change, message):
    edit(cfg_dir / "planning.yaml", change)
    with pytest.raises(ConfigError, match=r"planning.yaml: " + message):
        load_config(cfg_dir)


def test_a_missing_tunables_file_is_named(cfg_dir: Path):
    (cfg_dir / "perception.yaml").unlink()
    with pytest.raises(ConfigError, match=r"perception.yaml: <top>: file not found"):
        load_config(cfg_dir)


def test_model_client_settings_are_checked(cfg_dir: Path):
    edit(cfg_dir / "planning.yaml", lambda d: (d["openai"].update(temperature=3), d["anthropic"].update(max_tokens=0)))
    with pytest.raises(ConfigError) as err:
        load_config(cfg_dir)
    assert "planning.yaml: openai.temperature: must be in [0, 2], got 3.0" in str(err.value)
    assert "planning.yaml: anthropic.max_tokens: must be > 0, got 0" in str(err.value)


def test_success_thresholds_load_from_their_file():
    cfg = load_config()
    assert (cfg.success.resting_on.gap_mm.default, cfg.success.resting_on.gap_mm.max) == (5.0, 10.0)
    assert cfg.success.hovering.height_mm.default is None and cfg.success.hovering.dwell_s.default == 0.2


@pytest.mark.parametrize("change, message", [
    (lambda d: d["resting_on"]["gap_mm"].update(default=12),
     r"resting_on.gap_mm.default: 12 is outside its own range \[0.5, 10\]"),
    (lambda d: d["at_home"]["tolerance_mm"].update(min=30), r"at_home.tolerance_mm.max: min 30 > max 20"),
    (lambda d: d["tcp_at"]["tolerance_mm"].update(default=None),
     r"tcp_at.tolerance_mm.default: must be a number: a declaration may leave this threshold out"),
    (lambda d: d["seen"].update(tolerence_mm={"default": 1, "min": 0, "max": 2}), r"seen.tolerence_mm: unknown key"),
    (lambda d: d["holding"].pop("min_lift_mm"), r"holding.min_lift_mm: missing"),
    (lambda d: d["inside"]["margin_mm"].pop("default"), r"inside.margin_mm.default: missing"),
    (lambda d: d.update(max_labels=0), r"max_labels: must be >= 1, got 0"),
    (lambda d: d.update(xyz_mm=[2000, -2000]), r"xyz_mm: min 2000 must be below max -2000"),
])
def test_success_thresholds_are_checked(cfg_dir: Path, change, message):
    edit(cfg_dir / "success.yaml", change)
    with pytest.raises(ConfigError, match=r"success.yaml: " + message):
        load_config(cfg_dir)


def test_a_missing_success_file_is_named(cfg_dir: Path):
    (cfg_dir / "success.yaml").unlink()
    with pytest.raises(ConfigError, match=r"success.yaml: <top>: file not found"):
        load_config(cfg_dir)
