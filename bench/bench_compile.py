"""Compile time of a plan, and the per-tick cost of the compiled tree against the same tree built from
py_trees' own decorators.

Run: .venv/bin/python bench/bench_compile.py [--json FILE]

The compiled tree wraps each leaf in SafetyGate → Retry → Timeout and adds the replan, plan-timeout and
retreat nodes. The anchor has the same shape from py_trees' stock parts: ``EternalGuard`` (the violation
check) → ``Retry`` → ``Timeout`` per step, ``Timeout`` → ``PassThrough`` (where Replan sits) above the
sequence, and the same retreat branch; so both trees have the same nodes and tick the same trivial leaves,
and the ratio is what our guards cost beyond py_trees' own. The two are timed in alternation, so a busy
machine slows both alike.

The runner figure is one control period's work of the tick loop, for the longest plan the validator admits
(``defaults.max_plan_steps``): the tree's tick and the snapshot-change detection, against 1 % of the control
period; then the same with the safety monitor's check of the measured state added (an arm in motion, so
every reading is new; physics excluded). Both as wall time and as this thread's CPU time per tick.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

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
ROUNDS = 7
ACTIONS = ["APPROACH_OBJECT", "DESCEND_TO_GRASP", "CLOSE_GRIPPER", "RETREAT_Z", "PLACE_ON"]


def plan_doc(steps: int = STEPS) -> dict:
    """A plan of ``steps`` steps, each with a retry; their timeouts share the plan timeout, so the longest plan
    the validator admits is ``defaults.max_plan_steps`` of these."""
    timeout = min(10.0, CFG.robot.defaults.plan_timeout_s / (2 * steps))
    out = []
    for i in range(steps):
        a = ACTIONS[i % len(ACTIONS)]
        params = {"target": "bottle"} if a in ("APPROACH_OBJECT", "DESCEND_TO_GRASP", "PLACE_ON") else {}
        out.append({"action": a, "params": {**params, "timeout_sec": timeout, "retries": 1}})
    return {"goal": "benchmark", "steps": out}


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def anchor_tree(plan, ctx: TaskContext) -> py_trees.trees.BehaviourTree:
    """The compiled tree's shape from py_trees' own decorators (the fair anchor)."""
    dec = py_trees.decorators
    make = factory(TICKS_PER_STEP)

    def guarded(step) -> py_trees.behaviour.Behaviour:
        leaf = ActionLeaf(step.action, make(step.action, step), ctx, step)
        node = dec.Retry("retry", dec.Timeout("timeout", leaf, duration=step.timeout_sec), step.retries + 1)
        return dec.EternalGuard("gate", node, condition=lambda: ctx.violation is None)

    seq = py_trees.composites.Sequence("plan", memory=True, children=[guarded(s) for s in plan.steps])
    timed_plan = dec.Timeout("plan timeout", dec.PassThrough("replan", seq), duration=600.0)
    retreat = py_trees.composites.Sequence("retreat", memory=True, children=[
        dec.Timeout("retreat timeout", ActionLeaf("retreat", make("EMERGENCY_RETREAT", None), ctx), duration=60.0),
        py_trees.behaviours.Failure(name="Task failed")])
    return py_trees.trees.BehaviourTree(py_trees.composites.Selector("task", memory=True,
                                                                     children=[timed_plan, retreat]))


def compiled_tree(plan, ctx: TaskContext) -> py_trees.trees.BehaviourTree:
    return compile_plan(plan, CFG, factory(TICKS_PER_STEP), ctx).tree


def per_tick(build, plan) -> float:
    """Seconds per tick of a tree built by ``build``, ticked to the end on a manual clock."""
    clock = ManualClock()
    tree = build(plan, TaskContext.create(clock))
    n, t = 0, time.perf_counter()
    while tree.root.status in (Status.RUNNING, Status.INVALID) or n == 0:
        tree.tick()
        clock.advance(0.02)
        n += 1
    elapsed = time.perf_counter() - t
    if tree.root.status != Status.SUCCESS:
        raise SystemExit(f"{build.__name__}: the tree ended {tree.root.status}, not SUCCESS")
    return elapsed / n


class _Polled:
    """The runner's monitor adapter over the real safety monitor, fed an arm in motion: each joint swings
    0.05 rad about home at 0.5 Hz (well inside the caps), so every reading is new and costs its kinematics."""

    def __init__(self):
        from arrc_bt.safety import SafetyMonitor

        self.monitor = SafetyMonitor(CFG)
        home = [math.radians(v) for v in CFG.robot.poses.home_joints_deg]
        period = 1.0 / CFG.robot.control.rate_hz
        self.readings = [tuple(h + 0.05 * math.sin(math.pi * k * period + j) for j, h in enumerate(home))
                         for k in range(int(CFG.robot.control.rate_hz * 2))]
        self.k = 0

    def update(self, now: float):
        self.k += 1
        return self.monitor.update(now, self.readings[self.k % len(self.readings)])


def runner_tick(plan, monitor: bool) -> tuple[float, float]:
    """Seconds per control period of the runner (monitor, tick, snapshot detection) on a manual clock: wall
    and this thread's CPU (which a busy machine inflates far less)."""
    from arrc_bt.runner import Runner

    clock = ManualClock()
    task = compile_plan(plan, CFG, factory(TICKS_PER_STEP), TaskContext.create(clock))
    runner = Runner(task, clock.advance, 1.0 / CFG.robot.control.rate_hz, monitor=_Polled() if monitor else None)
    t, cpu = time.perf_counter(), time.thread_time()
    result = runner.run(max_ticks=100000)
    cpu, t = time.thread_time() - cpu, time.perf_counter() - t
    if result.status != "SUCCESS":
        raise SystemExit(f"runner: the tree ended {result.status} ({result.reason})")
    return t / result.ticks, cpu / result.ticks


def _medians(runs: list[tuple[float, float]]) -> tuple[float, float]:
    return statistics.median(w for w, _ in runs), statistics.median(c for _, c in runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON (bench/report.py reads it)")
    args = ap.parse_args()
    doc = plan_doc()
    plan = validate(doc, CFG)
    longest = validate(plan_doc(CFG.robot.defaults.max_plan_steps), CFG)
    validate_t = timed(lambda: validate(doc, CFG), 30)
    compile_t = timed(lambda: compile_plan(plan, CFG, factory(), TaskContext.create(ManualClock())), 30)
    compiled, anchor, ratios = [], [], []
    for _ in range(ROUNDS):               # alternate, so load on the machine lands on both alike
        c, a = per_tick(compiled_tree, plan), per_tick(anchor_tree, plan)
        compiled.append(c)
        anchor.append(a)
        ratios.append(c / a)
    run_t, run_t_cpu = _medians([runner_tick(longest, monitor=False) for _ in range(5)])
    run_m, run_m_cpu = _medians([runner_tick(longest, monitor=True) for _ in range(5)])
    period = 1.0 / CFG.robot.control.rate_hz
    fig = {
        "validate_ms": statistics.median(validate_t) * 1e3, "compile_ms": statistics.median(compile_t) * 1e3,
        "tick_compiled_us": statistics.median(compiled) * 1e6, "tick_anchor_us": statistics.median(anchor) * 1e6,
        "tick_ratio": statistics.median(ratios), "steps": STEPS,
        "runner_tick_us": run_t * 1e6, "longest_steps": len(longest.steps), "period_ms": period * 1e3,
        "runner_share": run_t / period, "runner_monitor_us": run_m * 1e6, "runner_monitor_share": run_m / period,
        "runner_tick_cpu_us": run_t_cpu * 1e6, "runner_share_cpu": run_t_cpu / period,
        "runner_monitor_cpu_us": run_m_cpu * 1e6, "runner_monitor_share_cpu": run_m_cpu / period,
    }
    print(f"{'measure':<62}{'median':>14}")
    print(f"{f'validate a {STEPS}-step plan':<62}{fig['validate_ms']:>11.2f} ms")
    print(f"{f'compile a {STEPS}-step plan':<62}{fig['compile_ms']:>11.2f} ms")
    print(f"{f'tick, compiled {STEPS}-step tree (our guards)':<62}{fig['tick_compiled_us']:>11.1f} µs")
    print(f"{'tick, same tree from py_trees Timeout/Retry/EternalGuard':<62}{fig['tick_anchor_us']:>11.1f} µs")
    print(f"{'ratio compiled / anchor (target <= 1.2)':<62}{fig['tick_ratio']:>12.2f}x")
    print(f"{f'runner period, {len(longest.steps)}-step plan (tick + snapshot detection)':<62}"
          f"{fig['runner_tick_us']:>11.1f} µs  (CPU {fig['runner_tick_cpu_us']:.1f} µs)")
    share = f"  share of the {fig['period_ms']:.1f} ms control period (target <= 1 %)"
    print(f"{share:<62}{fig['runner_share'] * 100:>11.2f} %  (CPU {fig['runner_share_cpu'] * 100:.2f} %)")
    print(f"{'  with the safety monitor, the arm moving':<62}{fig['runner_monitor_us']:>11.1f} µs"
          f"  ({fig['runner_monitor_share'] * 100:.2f} %; CPU {fig['runner_monitor_cpu_us']:.1f} µs = "
          f"{fig['runner_monitor_share_cpu'] * 100:.2f} %)")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1))


if __name__ == "__main__":
    main()
