"""Wall time of ``arrc run`` on the default pick-and-place: process start to the first tick, the whole demo,
and the twin's speed during execution, each beside its anchor.

Run: .venv/bin/python bench/bench_run.py [--repeat N] [--json FILE]

Each run is a fresh process (``arrc run "pick up the screwdriver and place it on the tray"``, the command
``make demo`` runs), so the figures include Python start-up and every import. *First tick* is measured from
the process launch to the moment the progress line of tick 1 is printed (unbuffered output). The anchor
is the same command embedding with sentence-transformers (``ARRC_EMBEDDING=reference``: torch imported, as
before the ONNX path); the two are run in alternation on the same warm store, so load on the machine lands
on both. *In process* is the same command with the retrieval worker off (``ARRC_RETRIEVAL_WORKER=0``: the store
opened in the run's own process after the cell is built, as before the worker), run in the same alternation;
it shows what overlapping retrieval with the cell's start buys, which needs a core the machine can spare.
*Cold* is a fresh store (the 48 entries embedded first; the ONNX export itself is cached per user).
Phases come from each run's ``summary.json``; the sim/wall ratio is simulated seconds per wall second of
execution, sim/CPU the same per CPU second the execution stage cost the run's process (all its threads: what
the twin would give on a machine to itself). CPU seconds (user + system of the child) are printed too: on a
busy machine they show what the run itself costs; *first_tick_cpu* is the run's own process up to tick 1 (read
from ``/proc`` when its line appears; the retrieval worker, a child of it, is not included).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ARRC = [sys.executable, "-m", "arrc_bt.cli"]
INSTRUCTION = "pick up the screwdriver and place it on the tray"
PHASES = ["startup_s", "planner_setup_s", "retrieval_s", "planning_s", "compile_s", "execution_s", "execution_cpu_s"]
FIRST_TICK = re.compile(r"\btick\s+1\b")


def _proc_cpu(pid: int) -> float:
    """User + system CPU seconds of a running process (all its threads; not its children), or nan off Linux."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return math.nan


def _child_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def one_run(store: Path, record: Path, reference: bool = False, worker: bool = True) -> dict:
    env = dict(os.environ, ARRC_KB_STORE=str(store), HF_HUB_OFFLINE="1", PYTHONUNBUFFERED="1")
    if reference:
        env["ARRC_EMBEDDING"] = "reference"
    if not worker:
        env["ARRC_RETRIEVAL_WORKER"] = "0"
    cpu0, t = _child_cpu(), time.perf_counter()
    first = first_cpu = None
    out: list[str] = []
    with subprocess.Popen([*ARRC, "run", INSTRUCTION, "--record", str(record)], cwd=ROOT, env=env, text=True,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            if first is None and FIRST_TICK.search(line):
                first = time.perf_counter() - t
                first_cpu = _proc_cpu(proc.pid)
            out.append(line)
    wall = time.perf_counter() - t
    if proc.returncode != 0 or first is None:
        raise SystemExit(f"arrc run failed ({proc.returncode}):\n{''.join(out)[-3000:]}")
    summary = json.loads((record / "summary.json").read_text())
    row = {k: summary["timings_s"].get(k, 0.0) for k in PHASES}
    row.update(process=wall, first_tick=first, first_tick_cpu=first_cpu, cpu=_child_cpu() - cpu0,
               sim_time_s=summary["sim_time_s"],
               sim_per_wall=summary["sim_time_s"] / max(1e-9, summary["timings_s"]["execution_s"]),
               sim_per_cpu=summary["sim_time_s"] / row["execution_cpu_s"] if row["execution_cpu_s"] > 0 else math.nan)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="warm runs of each kind (default 2)")
    parser.add_argument("--json", metavar="FILE", help="also write the figures as JSON (bench/report.py reads it)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        cold = one_run(store, Path(tmp) / "cold")
        onnx, ref, inproc = [], [], []
        for i in range(args.repeat):
            onnx.append(one_run(store, Path(tmp) / f"onnx{i}"))
            ref.append(one_run(store, Path(tmp) / f"ref{i}", reference=True))
            inproc.append(one_run(store, Path(tmp) / f"inproc{i}", worker=False))
    med = {name: {k: statistics.median(r[k] for r in rows) for k in rows[0]}
           for name, rows in (("onnx", onnx), ("reference", ref), ("in_process", inproc))}
    print(f"arrc run \"{INSTRUCTION}\" (default scene, offline planner, embedded Chroma; "
          f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.1f})")
    print(f"{'':<18}{'warm, ONNX':>12}{'anchor: torch':>15}{'in process':>12}{'cold store':>12}"
          "   (seconds, medians)")
    rows = [(key, key) for key in ["first_tick", "first_tick_cpu", *PHASES, "process", "cpu"]]
    rows += [("sim time (s)", "sim_time_s"), ("sim/wall in exec", "sim_per_wall"), ("sim/CPU in exec", "sim_per_cpu")]
    for label, key in rows:
        print(f"{label:<18}{med['onnx'][key]:>12.2f}{med['reference'][key]:>15.2f}{med['in_process'][key]:>12.2f}"
              f"{cold[key]:>12.2f}")
    print("targets: first tick <= 3 s, whole demo <= 9 s, the twin >= 15x real time")
    if args.json:
        Path(args.json).write_text(json.dumps({"onnx": med["onnx"], "reference": med["reference"],
                                               "in_process": med["in_process"], "cold": cold,
                                               "load": os.getloadavg()[0]}, indent=1))


if __name__ == "__main__":
    main()
