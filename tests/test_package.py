"""The wheel is a complete install: built offline, installed into a fresh environment with no checkout in
sight, it validates a plan and runs a task from an empty folder with the config and knowledge it carries.

The fresh environment gets its dependencies (numpy, PyBullet, torch, ...) from the development venv through
a ``.pth`` line naming that venv's site-packages; the checkout itself is never on its path (the editable
install's own ``.pth`` is not processed from there), so every ``arrc_bt`` file it uses comes from the wheel.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
#: What the wheel is built from, and where each top-level folder lands inside it.
MAPPED = {"arrc_bt": "arrc_bt", "behaviours": "arrc_bt/behaviours", "sim": "arrc_bt/sim",
          "config": "arrc_bt/_defaults/config", "knowledge": "arrc_bt/_defaults/knowledge"}
DATA_SUFFIXES = (".yaml", ".yml", ".json", ".md", ".txt")


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Build the wheel offline from a copy of the sources (so the build leaves nothing in the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for folder in MAPPED:
        shutil.copytree(ROOT / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    proc = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                 "-w", str(tmp / "dist"), str(src)], tmp, dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    (built,) = (tmp / "dist").glob("arrc_bt-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> dict:
    """A fresh venv with only the wheel installed; its dependencies borrowed from the dev venv."""
    tmp = tmp_path_factory.mktemp("venv")
    env_dir = tmp / "env"
    venv.create(env_dir, with_pip=False, symlinks=True)
    python = env_dir / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp,
                     dict(os.environ)).stdout.strip())
    dev_site = Path(sysconfig.get_paths()["purelib"]).resolve()
    assert not (dev_site / "arrc_bt").exists()       # the borrowed path holds dependencies only, no arrc_bt
    (site / "arrc_dev_dependencies.pth").write_text(f"{dev_site}\n", encoding="utf-8")
    proc = _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index",
                 str(wheel)], tmp, dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ARRC_CONFIG", "ARRC_KNOWLEDGE",
                                                             "VIRTUAL_ENV")}
    env.update(HF_HUB_OFFLINE="1", TRANSFORMERS_OFFLINE="1", PATH=f"{env_dir / 'bin'}:{env.get('PATH', '')}")
    empty = tmp / "empty"
    empty.mkdir()
    return {"python": python, "arrc": env_dir / "bin" / "arrc", "site": site.resolve(), "env": env, "cwd": empty}


def test_the_wheel_holds_every_module_and_every_default_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = []
    for folder, target in MAPPED.items():
        wanted = DATA_SUFFIXES if folder in ("config", "knowledge") else (".py",)
        for path in (ROOT / folder).rglob("*"):
            rel = f"{target}/{path.relative_to(ROOT / folder).as_posix()}"
            if path.is_file() and path.suffix in wanted and "__pycache__" not in path.parts and rel not in names:
                missing.append(rel)
    assert missing == [], "not in the wheel (add the package or data glob to pyproject.toml): " + ", ".join(missing)
    assert "arrc_bt/py.typed" in names


def test_the_installed_package_uses_its_own_files_not_the_checkout(installed):
    proc = _run([str(installed["python"]), "-c",
                 "import json, arrc_bt, arrc_bt.defaults as d, arrc_bt.sim.cell, arrc_bt.behaviours;"
                 "print(json.dumps([arrc_bt.__file__, arrc_bt.sim.cell.__file__, arrc_bt.behaviours.__file__,"
                 " str(d.config_dir()), str(d.knowledge_dir())]))"],
                installed["cwd"], installed["env"])
    assert proc.returncode == 0, proc.stderr
    for path in json.loads(proc.stdout):
        assert Path(path).resolve().is_relative_to(installed["site"]), path


def test_validate_from_an_empty_folder(installed):
    plan = installed["cwd"] / "plan.json"
    shutil.copy(ROOT / "examples" / "plans" / "screwdriver_to_tray.json", plan)
    proc = _run([str(installed["arrc"]), "validate", plan.name], installed["cwd"], installed["env"])
    assert proc.returncode == 0, proc.stderr
    assert "valid plan, 10 steps" in proc.stdout
    plan.unlink()


def test_a_short_run_from_an_empty_folder_uses_the_shipped_config_and_knowledge(installed):
    record = installed["cwd"].parent / "record"
    proc = _run([str(installed["arrc"]), "run", "pick up the screwdriver and place it on the tray",
                 "--max-ticks", "40", "--record", str(record), "--renderer", "tiny"],
                installed["cwd"], installed["env"])
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    summary = json.loads((record / "summary.json").read_text())
    assert summary["status"] == "TICK_LIMIT" and summary["ticks"] == 40
    assert Path(summary["config_dir"]).resolve() == installed["site"] / "arrc_bt" / "_defaults" / "config"
    assert Path(summary["knowledge_dir"]).resolve() == installed["site"] / "arrc_bt" / "_defaults" / "knowledge"
    assert "retrieved: " in proc.stdout                        # the shipped knowledge was indexed and searched
    assert list(installed["cwd"].iterdir()) == []               # nothing written where it ran


def test_init_copies_the_installed_defaults_out(installed):
    dest = installed["cwd"].parent / "mine"
    proc = _run([str(installed["arrc"]), "init", str(dest)], installed["cwd"], installed["env"])
    assert proc.returncode == 0, proc.stderr
    shipped = installed["site"] / "arrc_bt" / "_defaults" / "config" / "robot.yaml"
    assert (dest / "config" / "robot.yaml").read_text() == shipped.read_text()
    assert (dest / "knowledge" / "lexicon.yaml").is_file()
