"""Compiled trees, ticked one period at a time on a manual clock with scripted actions."""

from __future__ import annotations

import pytest
from py_trees.common import Status

from arrc_bt.compiler import compile_plan
from arrc_bt.config import load_config
from arrc_bt.context import TaskContext
from arrc_bt.plan import validate
from arrc_bt.ports import ManualClock
from arrc_bt.render import tree_text
from arrc_bt.runner import Runner
from scripted import ScriptedFactory

CFG = load_config()
DT = 0.1


def make(steps, factory, replanner=None, max_replans=0, gate=None):
    clock = ManualClock()
    ctx = TaskContext.create(clock)
    p = validate({"goal": "test", "steps": [{"action": a, "params": prm} for a, prm in steps]}, CFG)
    task = compile_plan(p, CFG, factory, ctx, gate=gate, replanner=replanner, max_replans=max_replans)
    return Runner(task, clock.advance, DT), ctx, clock, p


def node(runner: Runner, prefix: str):
    found = [n for n in runner.task.root.iterate() if n.name.startswith(prefix)]
    assert found, f"no node named {prefix!r}"
    return found[-1]


def test_guards_wrap_each_leaf_in_order_with_their_parameters():
    runner, *_ = make([("APPROACH_OBJECT", {"target": "box", "timeout_sec": 8, "retries": 2})], ScriptedFactory())
    text = tree_text(runner.task.root)
    gate, retry, timeout, leaf = (text.index(s) for s in ("SafetyGate", "Retry ×2", "Timeout 8 s", "[1] APPROACH"))
    assert gate < retry < timeout < leaf
    assert "Replan ≤0" in text and "EmergencyRetreat" in text and "Plan timeout" in text


def test_timeout_fires_on_the_clock_within_one_tick_and_cancels_the_action():
    factory = ScriptedFactory(scripts={"WAIT": [(0, "HANG")]})
    runner, ctx, clock, _ = make([("WAIT", {"duration_sec": 5, "timeout_sec": 2.0, "retries": 0})], factory)
    fired_at = None
    while runner.tick() == Status.RUNNING:
        if fired_at is None and ctx.events.of_kind("timeout"):
            fired_at = clock.now()
    assert fired_at is not None and abs(fired_at - 2.0) <= DT + 1e-9
    cancels = [e for e in factory.log if e[0] == "cancel" and e[1] == "WAIT"]
    assert len(cancels) == 1 and abs(cancels[0][2] - 2.0) <= DT + 1e-9
    steps_after_cancel = [e for e in factory.log if e[0] == "step" and e[1] == "WAIT" and e[2] > cancels[0][2]]
    assert steps_after_cancel == []
    assert ctx.failures[0].kind == "timeout" and "timed out after 2 s" in ctx.failures[0].reason


@pytest.mark.parametrize("retries", [0, 1, 3])
def test_retry_runs_exactly_the_configured_attempts(retries):
    factory = ScriptedFactory(scripts={"OPEN_GRIPPER": [(1, "FAILURE")]})
    runner, ctx, *_ = make([("OPEN_GRIPPER", {"retries": retries})], factory)
    result = runner.run(max_ticks=500)
    assert result.status == "FAILURE"
    assert factory.attempts["OPEN_GRIPPER"] == retries + 1
    assert len(ctx.events.of_kind("retry")) == retries


def test_retry_stops_as_soon_as_an_attempt_succeeds():
    factory = ScriptedFactory(scripts={"OPEN_GRIPPER": [(1, "FAILURE"), (1, "SUCCESS")]})
    runner, *_ = make([("OPEN_GRIPPER", {"retries": 3})], factory)
    assert runner.run(max_ticks=500).status == "SUCCESS"
    assert factory.attempts["OPEN_GRIPPER"] == 2


def test_a_refused_step_is_not_retried():
    class Refuse:
        def precheck(self, step):
            return "single move 450 mm exceeds max_single_move_mm 400"

    factory = ScriptedFactory()
    runner, ctx, *_ = make([("RETREAT_Z", {"retries": 3})], factory, gate=Refuse())
    assert runner.run(max_ticks=500).status == "FAILURE"
    assert "RETREAT_Z" not in factory.attempts          # the action never started
    assert ctx.failures[0].kind == "refused" and "max_single_move_mm" in ctx.failures[0].reason
    assert ctx.events.of_kind("retry") == []


def test_a_slip_is_not_retried_but_replanned():
    factory = ScriptedFactory(scripts={"RETREAT_Z": [(2, "FAILURE", "slip")], "GO_HOME": [(1, "SUCCESS")]})
    seen = []

    def replanner(failure, attempt):
        seen.append(failure.kind)
        return validate({"goal": "regrasp", "steps": [{"action": "GO_HOME", "params": {}}]}, CFG)

    runner, ctx, *_ = make([("RETREAT_Z", {"retries": 3})], factory, replanner, 1)
    assert runner.run(max_ticks=500).status == "SUCCESS"
    assert factory.attempts["RETREAT_Z"] == 1 and ctx.events.of_kind("retry") == []
    assert seen == ["slip"]


def test_scan_selector_tries_horizontal_then_arc():
    factory = ScriptedFactory(scripts={"SCAN_HORIZONTAL": [(3, "FAILURE")], "SCAN_ARC": [(4, "SUCCESS")]})
    runner, _ctx, *_ = make([("SCAN_AREA", {"target": "screwdriver", "retries": 0})], factory)
    horizontal_failed_at = arc_succeeded_at = None
    status = Status.RUNNING
    while status == Status.RUNNING:
        status = runner.tick()
        h, a = node(runner, "[1] SCAN_HORIZONTAL"), node(runner, "[1] SCAN_ARC")
        if horizontal_failed_at is None and h.status == Status.FAILURE:
            horizontal_failed_at = runner.tick_count
            assert a.status == Status.RUNNING            # the selector moved on in the same tick
        if arc_succeeded_at is None and a.status == Status.SUCCESS:
            arc_succeeded_at = runner.tick_count
    assert runner.status == Status.SUCCESS
    assert horizontal_failed_at == 3 and arc_succeeded_at == 3 + 4 - 1
    starts = [e[1] for e in factory.log if e[0] == "start"]
    assert starts == ["SCAN_HORIZONTAL", "SCAN_ARC"]


def test_scan_strategy_arc_skips_the_sweep():
    factory = ScriptedFactory()
    runner, *_ = make([("SCAN_AREA", {"strategy": "arc"})], factory)
    assert runner.run(max_ticks=100).status == "SUCCESS"
    assert factory.created == ["SCAN_ARC", "EMERGENCY_RETREAT"]


def test_replan_swaps_in_a_new_plan_with_the_failure_context():
    factory = ScriptedFactory(scripts={"APPROACH_OBJECT": [(2, "FAILURE")], "GO_HOME": [(1, "SUCCESS")]})
    seen = []

    def replanner(failure, attempt):
        seen.append((failure, attempt))
        return validate({"goal": "go home instead", "steps": [{"action": "GO_HOME", "params": {}}]}, CFG)

    runner, _ctx, *_ = make([("APPROACH_OBJECT", {"target": "cup", "retries": 0})], factory, replanner, 2)
    result = runner.run(max_ticks=500)
    assert result.status == "SUCCESS"
    ((failure, attempt),) = seen
    assert attempt == 1 and failure.step == 0 and failure.action == "APPROACH_OBJECT"
    assert failure.reason == "scripted failure"
    assert [p.goal for p in runner.task.plans] == ["test", "go home instead"]
    assert "Plan v2: go home instead" in tree_text(runner.task.root)


def test_replanning_stops_after_max_replans_then_emergency_retreat_runs():
    factory = ScriptedFactory(scripts={"APPROACH_OBJECT": [(1, "FAILURE")]})
    calls = []

    def replanner(failure, attempt):
        calls.append(attempt)
        return validate({"goal": f"again {attempt}", "steps": [
            {"action": "APPROACH_OBJECT", "params": {"target": "cup", "retries": 0}}]}, CFG)

    runner, ctx, *_ = make([("APPROACH_OBJECT", {"target": "cup", "retries": 0})], factory, replanner, 2)
    result = runner.run(max_ticks=500)
    assert result.status == "FAILURE"
    assert calls == [1, 2]
    assert factory.attempts["APPROACH_OBJECT"] == 3
    assert factory.attempts["EMERGENCY_RETREAT"] == 1
    assert node(runner, "Retreat to safe height").status == Status.SUCCESS
    assert ctx.events.of_kind("replans_exhausted")
    assert "APPROACH_OBJECT" in result.reason and "scripted failure" in result.reason


def test_a_planner_that_gives_up_ends_in_the_retreat():
    def replanner(failure, attempt):
        raise RuntimeError("target 'cup' cannot be found")

    factory = ScriptedFactory(scripts={"APPROACH_OBJECT": [(1, "FAILURE")]})
    runner, ctx, *_ = make([("APPROACH_OBJECT", {"target": "cup", "retries": 0})], factory, replanner, 2)
    assert runner.run(max_ticks=500).status == "FAILURE"
    assert factory.attempts["EMERGENCY_RETREAT"] == 1
    assert any("cannot be found" in f.reason for f in ctx.failures)


def test_plan_level_timeout_holds():
    factory = ScriptedFactory(scripts={"WAIT": [(0, "HANG")]})
    clock = ManualClock()
    ctx = TaskContext.create(clock)
    p = validate({"goal": "t", "steps": [{"action": "WAIT", "params": {"duration_sec": 30, "timeout_sec": 100}}]},
                 CFG)
    from arrc_bt.compiler import Compiler
    task = Compiler(CFG, factory, ctx).compile(p, max_replans=0, plan_timeout_s=3.0)
    runner = Runner(task, clock.advance, DT)
    result = runner.run(max_ticks=1000)
    assert result.status == "FAILURE"
    plan_timeouts = [e for e in ctx.events.of_kind("timeout") if e["step"] is None and e["duration"] == 3.0]
    assert len(plan_timeouts) == 1 and abs(plan_timeouts[0]["t"] - 3.0) <= DT + 1e-9
    assert ("cancel", "WAIT", pytest.approx(plan_timeouts[0]["t"])) in factory.log
    assert factory.attempts["EMERGENCY_RETREAT"] == 1


def test_a_safety_violation_skips_retries_and_replanning():
    class Tripwire:
        def __init__(self):
            self.n = 0

        def update(self, now):
            self.n += 1
            return "TCP speed 171 mm/s over cap 150" if self.n == 4 else None

    factory = ScriptedFactory(scripts={"RETREAT_Z": [(0, "HANG")]})
    replans = []
    runner, _ctx, *_ = make([("RETREAT_Z", {"retries": 3})], factory, lambda f, a: replans.append(a), 2)
    runner.monitor = Tripwire()
    result = runner.run(max_ticks=200)
    assert result.status == "FAILURE" and "safety violation" in result.reason
    assert factory.attempts["RETREAT_Z"] == 1 and replans == []
    assert ("cancel", "RETREAT_Z", pytest.approx(0.3)) in factory.log
    assert factory.attempts["EMERGENCY_RETREAT"] == 1


def test_snapshots_are_taken_when_statuses_change():
    runner, *_ = make([("WAIT", {"duration_sec": 1}), ("GO_HOME", {})], ScriptedFactory(default=(3, "SUCCESS")))
    runner.run(max_ticks=100)
    ticks = [s.tick for s in runner.snapshots]
    assert ticks[0] == 1 and ticks == sorted(ticks)
    assert len(ticks) < runner.tick_count               # unchanged ticks are not repeated
    assert runner.snapshots[-1].text.startswith(f"--- tick {runner.tick_count} ")
