"""Compile time of a 20-step plan, and per-tick overhead of the compiled tree versus a bare py_trees tree.

Run: .venv/bin/python bench/bench_compile.py

The compiled tree wraps each leaf in SafetyGate → Retry → Timeout and adds the replan, plan-timeout and
retreat nodes; the bare tree has the same leaves in a plain memory Sequence. Both tick the same trivial
actions, so the difference is what our guards cost per tick.
"""

from __future__ import annotations

import statistics
import time

import py_trees
from py_trees.common import Status

from arrc_bt.behaviours.action import ActionLeaf
from arrc_bt.compiler import compile_plan
from arrc_bt.config import load_config
from arrc_bt.context import TaskContext
from arrc_bt.lifecycle import Action, Progress
from arrc_bt.plan import validate
from arrc_bt.ports import ManualClock

CFG = load_config()


class Steps(Action):
    """Succeeds after ``n`` ticks: the cheapest possible leaf, so the tree's own cost is what is measured."""

    def __init__(self, kind: str, n: int):
        super().__init__(kind)
        self.n, self.i = n, 0

    def on_start(self, now: float) -> None:
        self.i = 0

    def on_step(self, now: float) -> Progress:
        self.i += 1
        return Progress.SUCCESS if self.i >= self.n else Progress.RUNNING


def factory(n: int = 2):
    return lambda kind, step: Steps(kind, n)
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
    compile_t = timed(lambda: compile_plan(plan, CFG, factory(), TaskContext.create(ManualClock())), 50)

    def run_compiled() -> tuple[float, int]:
        clock = ManualClock()
        ctx = TaskContext.create(clock)
        task = compile_plan(plan, CFG, factory(TICKS_PER_STEP), ctx)
        n, t = 0, time.perf_counter()
        while task.root.status in (Status.RUNNING, Status.INVALID) or n == 0:
            task.tree.tick()
            clock.advance(0.02)
            n += 1
        return time.perf_counter() - t, n

    def run_bare() -> tuple[float, int]:
        clock = ManualClock()
        ctx = TaskContext.create(clock)
        make = factory(TICKS_PER_STEP)
        leaves = [ActionLeaf(s.action, make(s.action, s), ctx, s) for s in plan.steps]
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
