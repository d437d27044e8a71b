"""04: run a reviewed plan in the PyBullet twin and read what the record says.

``run_task`` is what ``arrc run`` does: build the cell through the backend factory, validate the plan, compile
it, tick it at the control rate with the safety monitor watching every tick, judge the task by its declared
success condition (ground truth in the twin) and write the run record. A plan file is run exactly as written:
no planner, no retrieval.

    .venv/bin/python examples/04_run_in_the_twin.py [RECORD_DIR]
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from arrc_bt.config import load_config
from arrc_bt.pipeline import RunOptions, run_task

PLAN = Path(__file__).resolve().parent / "plans" / "screwdriver_to_tray.json"


def main(record: Path) -> int:
    config = load_config()
    options = RunOptions(plan_file=PLAN, scene="default", record_dir=record)
    outcome = run_task(config, options, say=lambda line: None)      # quiet: we read the record instead
    summary = json.loads((record / "summary.json").read_text())
    check = summary["check"]
    print(f"{'SUCCESS' if outcome.success else 'FAILED'}: {outcome.reason}")
    print(f"  judged by: {check['source']} condition, {check['conditions'][0]['condition']}")
    print(f"  measured: {json.dumps(check['conditions'][0]['measured'])}")
    safety = summary["safety"]
    print(f"  peak TCP speed {safety['peak_tcp_speed_mm_s']:.1f} mm/s (cap {safety['caps']['max_tcp_speed_mm_s']:g}),"
          f" violations {len(safety['violations'])}, {summary['ticks']} ticks, {summary['sim_time_s']:.1f} s simulated")
    print(f"  record: {sorted(p.name for p in record.iterdir())}")
    return 0 if outcome.success else 1


if __name__ == "__main__":
    if len(sys.argv) > 1:
        sys.exit(main(Path(sys.argv[1])))
    with tempfile.TemporaryDirectory() as tmp:
        sys.exit(main(Path(tmp)))
