"""Wall time of ``arrc run`` on the default pick-and-place, cold and warm, split by phase.

Run: .venv/bin/python bench/bench_run.py [--repeat N]

Each run is a fresh process (``arrc run "pick up the screwdriver and place it on the tray"``), so the
figures include Python start-up and imports. *Cold* uses an empty knowledge store (the knowledge base is
embedded first); *warm* reuses it. Phases come from the run's ``summary.json``; ``process`` is the wall
time of the whole command. The sim/wall ratio is simulated seconds per wall second during execution.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ARRC = [sys.executable, "-m", "arrc_bt.cli"]
INSTRUCTION = "pick up the screwdriver and place it on the tray"
PHASES = ["startup_s", "planner_setup_s", "retrieval_s", "planning_s", "compile_s", "execution_s"]


def one_run(store: Path, record: Path) -> dict:
    env = dict(os.environ, ARRC_KB_STORE=str(store), HF_HUB_OFFLINE="1")
    t = time.perf_counter()
    proc = subprocess.run([*ARRC, "run", INSTRUCTION, "--record", str(record)], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"arrc run failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    summary = json.loads((record / "summary.json").read_text())
    row = {k: summary["timings_s"].get(k, 0.0) for k in PHASES}
    row["process"] = wall
    row["sim_per_wall"] = summary["sim_time_s"] / max(1e-9, summary["timings_s"]["execution_s"])
    row["sim_time_s"] = summary["sim_time_s"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=2, help="warm runs (default 2)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        cold = one_run(store, Path(tmp) / "cold")
        warm = [one_run(store, Path(tmp) / f"warm{i}") for i in range(args.repeat)]
    print(f"arrc run \"{INSTRUCTION}\" (default scene, offline planner, embedded Chroma)")
    print(f"{'phase':<18}{'cold (s)':>10}{'warm median (s)':>18}")
    for key in [*PHASES, "process"]:
        print(f"{key:<18}{cold[key]:>10.2f}{statistics.median(w[key] for w in warm):>18.2f}")
    for key, label in (("sim_time_s", "sim time (s)"), ("sim_per_wall", "sim/wall in exec")):
        print(f"{label:<18}{cold[key]:>10.2f}{statistics.median(w[key] for w in warm):>18.2f}")


if __name__ == "__main__":
    main()
