"""Configuration loads strictly: every mistake names the file, the key and the reason."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml

from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, load_config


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
