"""Pick-and-place success over scene families and seeds, in one process, with every failure's reason.

Run: HF_HUB_OFFLINE=1 .venv/bin/python bench/bench_families.py [--families a,b] [--seeds 0-9] [--objects ...]
     [--instruction "pick up the {object} and place it on the tray"] [--jsonl out.jsonl]

Each trial is one ``arrc run`` (offline planner, embedded knowledge store shared by the trials, simulated cell)
of the instruction with ``{object}`` filled in, on ``SCENE`` drawn with ``SEED``. Success is the run's own
verdict (the declared success judged from the simulator's ground truth). Printed: per family the count of
successes, then one line per failure (scene, seed, object, reason), and the safety figures over all runs
(violations must be 0). The shipped ``cluttered`` scene is a family like any other (``--families cluttered``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FAMILIES = "family_tray_anywhere,family_reach_edge,family_shelf_clutter"
DEFAULT_INSTRUCTION = "pick up the {object} and place it on the tray"


def seeds(text: str) -> list[int]:
    """``0-9`` or ``1,4,7`` or a mix."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def trial(config, scene: str, seed: int, instruction: str, record: Path, store: Path) -> dict:
    from arrc_bt.pipeline import RunOptions, run_task

    options = RunOptions(instruction=instruction, scene=scene, seed=seed, record_dir=record, kb_store=store)
    t = time.perf_counter()
    try:
        out = run_task(config, options, say=lambda _line: None)
    except Exception as exc:                       # a fault of ours: counted, reported, never hidden
        return {"scene": scene, "seed": seed, "instruction": instruction, "success": False,
                "reason": f"ERROR {type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - t, "violations": 0}
    s = out.summary
    return {"scene": scene, "seed": seed, "instruction": instruction, "success": out.success,
            "reason": out.reason, "wall_s": round(time.perf_counter() - t, 1), "sim_s": s["sim_time_s"],
            "replans": s["replans"], "violations": len(s["safety"].get("violations", [])),
            "peak_tcp_mm_s": s["safety"].get("peak_tcp_speed_mm_s")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", default=DEFAULT_FAMILIES, help="comma-separated scene names")
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 3,5,8")
    parser.add_argument("--objects", default="screwdriver,bottle,box", help="comma-separated, fill {object}")
    parser.add_argument("--instruction", default=DEFAULT_INSTRUCTION, help="{object} is replaced by each object")
    parser.add_argument("--jsonl", type=Path, help="also write one JSON line per trial here")
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    sys.path.insert(0, str(ROOT))
    from arrc_bt.config import load_config

    config = load_config()
    objects = [o for o in args.objects.split(",") if o] if "{object}" in args.instruction else [""]
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "store"
        for scene in args.families.split(","):
            for seed in seeds(args.seeds):
                for obj in objects:
                    instruction = args.instruction.replace("{object}", obj)
                    row = trial(config, scene, seed, instruction, Path(tmp) / f"{scene}-{seed}-{obj}", store)
                    rows.append(row)
                    mark = "ok  " if row["success"] else "FAIL"
                    print(f"{mark} {scene} seed {seed:>3} {instruction!r}: {row['wall_s']} s"
                          + ("" if row["success"] else f" -- {row['reason']}"), flush=True)
                    if args.jsonl:
                        with args.jsonl.open("a") as fh:
                            fh.write(json.dumps(row) + "\n")
    report(rows)
    return 0


def report(rows: list[dict]) -> None:
    by_scene: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_scene[r["scene"]].append(r)
    print("\nfamily                      success")
    for scene, rs in by_scene.items():
        ok = sum(r["success"] for r in rs)
        print(f"{scene:<28}{ok:>3}/{len(rs):<3} ({100.0 * ok / len(rs):.0f} %)")
    fails = [r for r in rows if not r["success"]]
    if fails:
        print("\nfailures:")
        for r in fails:
            print(f"  {r['scene']} seed {r['seed']} {r['instruction']!r}: {r['reason']}")
    print(f"\nsafety violations over {len(rows)} runs: {sum(r['violations'] for r in rows)}")


if __name__ == "__main__":
    raise SystemExit(main())
