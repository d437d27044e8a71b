"""The core runs without the simulator: every core module imports, and the review commands answer, with
``arrc_bt.sim`` and PyBullet blocked; only :mod:`arrc_bt.backends` names the simulator, and only by string."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples" / "plans"
BLOCKED = ("arrc_bt.sim", "pybullet")


def core_modules() -> list[str]:
    """Every module of the package except the simulator: ``arrc_bt/**.py`` and ``behaviours/*.py``."""
    names = []
    for path in sorted((ROOT / "arrc_bt").rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names.append(".".join(parts))
    names += [f"arrc_bt.behaviours.{p.stem}" for p in sorted((ROOT / "behaviours").glob("*.py"))
              if p.stem != "__init__"]
    return names


BLOCKER = textwrap.dedent("""
    import importlib.abc, sys

    BLOCKED = {blocked!r}

    class Absent(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if any(name == b or name.startswith(b + ".") for b in BLOCKED):
                raise ImportError(f"{{name}} is blocked (simulator absent)", name=name)
            return None

    sys.meta_path.insert(0, Absent())
""").format(blocked=BLOCKED)


def run_blocked(body: str) -> subprocess.CompletedProcess:
    code = BLOCKER + textwrap.dedent(body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env={**__import__("os").environ, "HF_HUB_OFFLINE": "1"})


def test_the_blocker_really_blocks():
    proc = run_blocked("""
        import arrc_bt.sim.cell
    """)
    assert proc.returncode != 0 and "blocked (simulator absent)" in proc.stderr


def test_every_core_module_imports_with_the_simulator_absent():
    modules = core_modules()
    assert "arrc_bt.pipeline" in modules and "arrc_bt.cli" in modules and "arrc_bt.behaviours.guards" in modules
    proc = run_blocked(f"""
        import importlib, json, sys
        failed = {{}}
        for name in {modules!r}:
            try:
                importlib.import_module(name)
            except Exception as exc:
                failed[name] = f"{{type(exc).__name__}}: {{exc}}"
        loaded = sorted(m for m in sys.modules if m == "pybullet" or m.startswith("arrc_bt.sim"))
        print(json.dumps({{"failed": failed, "loaded": loaded}}))
    """)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["failed"] == {}, report["failed"]
    assert report["loaded"] == []


def test_validate_render_schema_and_actions_run_with_the_simulator_absent():
    plan = EXAMPLES / "screwdriver_to_tray.json"
    proc = run_blocked(f"""
        import sys
        from arrc_bt.cli import main
        codes = [main(["validate", {str(plan)!r}]), main(["render", {str(plan)!r}]), main(["schema"]),
                 main(["actions"])]
        print("CODES", codes)
        print("SIM", sorted(m for m in sys.modules if m == "pybullet" or m.startswith("arrc_bt.sim")))
    """)
    assert proc.returncode == 0, proc.stderr
    assert "CODES [0, 0, 0, 0]" in proc.stdout, proc.stdout + proc.stderr
    assert "valid plan, 10 steps" in proc.stdout and "EmergencyRetreat" in proc.stdout
    assert "SIM []" in proc.stdout


def test_the_twins_commands_say_the_simulator_is_missing_and_exit_2():
    plan = EXAMPLES / "screwdriver_to_tray.json"
    proc = run_blocked(f"""
        from arrc_bt.cli import main
        print("CODES", [main(["scene", "show", "default"]), main(["run", "--plan", {str(plan)!r}])])
    """)
    assert "CODES [2, 2]" in proc.stdout, proc.stdout + proc.stderr
    assert "backend 'sim' cannot load on this machine (it needs pybullet)" in proc.stderr


def test_only_the_backend_table_names_the_simulator():
    """No import of ``arrc_bt.sim`` anywhere in the core, at module level or inside a function."""
    offenders = []
    for path in [*(ROOT / "arrc_bt").rglob("*.py"), *(ROOT / "behaviours").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            if any(n == "pybullet" or n.startswith(("pybullet.", "arrc_bt.sim")) or n == "arrc_bt.sim"
                   for n in names):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []
