"""Compile time of a 20-step plan, and per-tick overhead of the compiled tree versus a bare py_trees tree.

Run: .venv/bin/python bench/bench_compile.py

The compiled tree wraps each leaf in SafetyGate → Retry → Timeout and adds the replan, plan-timeout and
retreat nodes; the bare tree has the same leaves in a plain memory Sequence. Both tick the same trivial
actions, so the difference is what our guards cost per tick.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import py_trees
from py_trees.common import Status

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from scripted import ScriptedFactory  # noqa: E402

from arrc_bt.behaviours.action import ActionLeaf  # noqa: E402
from arrc_bt.compiler import compile_plan  # noqa: E402
from arrc_bt.config import load_config  # noqa: E402
from arrc_bt.context import TaskContext  # noqa: E402
from arrc_bt.plan import validate  # noqa: E402
from arrc_bt.ports import ManualClock  # noqa: E402

CFG = load_config()
STEPS = 20
TICKS_PER_STEP = 50


def plan_doc() -> dict:
    actions = ["APPROACH_OBJECT", "DESCEND_TO_GRASP", "CLOSE_GRIPPER", "RETREAT_Z", "PLACE_ON"]
    steps = []
    for i in range(STEPS):
        a = actions[i % len(actions)]
        params = {"target": "bottle"} if a in ("APPROACH_OBJECT", "DESCEND_TO_GRASP", "PLACE_ON") else {}
        steps.append({"action": a, "params": {**params, "timeout_sec": 10, "retries": 1}})
    return {"goal": "benchmark", "steps": steps}


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    doc = plan_doc()
    plan = validate(doc, CFG)
    validate_t = timed(lambda: validate(doc, CFG), 50)
    compile_t = timed(lambda: compile_plan(plan, CFG, ScriptedFactory(), TaskContext.create(ManualClock())), 50)

    def run_compiled() -> tuple[float, int]:
        clock = ManualClock()
        ctx = TaskContext.create(clock)
        task = compile_plan(plan, CFG, ScriptedFactory(default=(TICKS_PER_STEP, "SUCCESS")), ctx)
        n, t = 0, time.perf_counter()
        while task.root.status in (Status.RUNNING, Status.INVALID) or n == 0:
            task.tree.tick()
            clock.advance(0.02)
            n += 1
        return time.perf_counter() - t, n

    def run_bare() -> tuple[float, int]:
        clock = ManualClock()
        ctx = TaskContext.create(clock)
        factory = ScriptedFactory(default=(TICKS_PER_STEP, "SUCCESS"))
        leaves = [ActionLeaf(s.action, factory(s.action, s), ctx, s) for s in plan.steps]
        tree = py_trees.trees.BehaviourTree(py_trees.composites.Sequence("bare", memory=True, children=leaves))
        n, t = 0, time.perf_counter()
        while tree.root.status in (Status.RUNNING, Status.INVALID) or n == 0:
            tree.tick()
            clock.advance(0.02)
            n += 1
        return time.perf_counter() - t, n

    compiled = [run_compiled() for _ in range(5)]
    bare = [run_bare() for _ in range(5)]
    per_tick_c = statistics.median(t / n for t, n in compiled) * 1e6
    per_tick_b = statistics.median(t / n for t, n in bare) * 1e6
    print(f"{'measure':<44}{'median':>12}")
    print(f"{'validate a 20-step plan':<44}{statistics.median(validate_t) * 1e3:>10.2f} ms")
    print(f"{'compile a 20-step plan':<44}{statistics.median(compile_t) * 1e3:>10.2f} ms")
    print(f"{'tick, compiled 20-step tree (guards)':<44}{per_tick_c:>10.1f} µs")
    print(f"{'tick, bare py_trees tree (same leaves)':<44}{per_tick_b:>10.1f} µs")
    print(f"{'guard overhead per tick':<44}{per_tick_c - per_tick_b:>10.1f} µs")


if __name__ == "__main__":
    main()
