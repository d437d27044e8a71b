"""The numbered examples in examples/ run as they are (ruckig's smoke-test habit): each must exit 0 and print
what its docstring promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

#: example -> lines its output must contain
EXPECT = {
    "01_validate_and_render.py": ["refused, 2 problem(s):",
                                  "400 is above the maximum 150.0 (limits.max_tcp_speed_mm_s)",
                                  "-^- SafetyGate", "[1] SCAN_HORIZONTAL", "Retreat to safe height"],
    "02_tick_on_scripted_ports.py": ["run 1", "SUCCESS after", "FAILURE after",
                                     "not_found  step 1 SCAN_ARC: 'bottle' not seen by the arc scan"],
    "03_add_an_action.py": ["NUDGE_Z\n  Move the TCP straight up or down", "valid: NUDGE_Z(dz_mm=-25, speed_mm_s=20)",
                            "55 is above the maximum 40.0 (plan_bounds.nudge_mm)"],
    "04_run_in_the_twin.py": ["SUCCESS: 'screwdriver' inside 'tray'", "violations 0", "summary.json"],
}


def test_every_example_is_listed():
    assert sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py")) == sorted(EXPECT)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.sim) if "twin" in n else n for n in EXPECT])
def test_example_runs(name, tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for line in EXPECT[name]:
        assert line in proc.stdout, f"{name}: {line!r} not in output:\n{proc.stdout}"
