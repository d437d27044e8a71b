"""The runner's fast tick path keeps its meaning: a snapshot exactly when some node's status changed.

The runner ticks the tree without py_trees' whole-tree walk and detects changes on a cached flat node list
(rebuilt when a replanned subtree appears). These tests hold it to the plain definition, computed the slow
way after every tick with ``root.iterate()``, through retries, a timeout, a replan and the retreat.
"""

from __future__ import annotations

import pytest
from py_trees.common import Status

from arrc_bt.compiler import compile_plan
from arrc_bt.config import load_config
from arrc_bt.context import TaskContext
from arrc_bt.plan import validate
from arrc_bt.ports import ManualClock
from arrc_bt.runner import Runner
from scripted import ScriptedFactory

CFG = load_config()


def _plan(steps, goal="test"):
    return validate({"goal": goal, "steps": [{"action": a, "params": p} for a, p in steps]}, CFG)


def _changed_ticks(runner: Runner, max_ticks: int = 2000) -> tuple[list[int], str]:
    """Tick to the end; the ticks at which any node's (id, status) differed from the tick before."""
    expected, last = [], None
    while runner.tick_count < max_ticks:
        status = runner.tick()
        now = {n.id: n.status for n in runner.task.root.iterate()}
        if now != last:
            expected.append(runner.tick_count)
            last = now
        if status in (Status.SUCCESS, Status.FAILURE):
            return expected, status.value
    raise AssertionError("the tree did not finish")


CASES = {
    "all succeed": ({}, [("OPEN_GRIPPER", {}), ("APPROACH_OBJECT", {"target": "box"}), ("GO_HOME", {})], None),
    "a retry": ({"OPEN_GRIPPER": [(1, "FAILURE"), (3, "SUCCESS")]},
                [("OPEN_GRIPPER", {"retries": 2}), ("GO_HOME", {})], None),
    "a timeout, then the retreat": ({"WAIT": [(0, "HANG")]},
                                    [("WAIT", {"duration_sec": 5, "timeout_sec": 1.0, "retries": 1})], None),
    "a replan": ({"APPROACH_OBJECT": [(2, "FAILURE")], "GO_HOME": [(4, "SUCCESS")]},
                 [("APPROACH_OBJECT", {"target": "cup", "retries": 0})],
                 lambda failure, attempt: _plan([("GO_HOME", {}), ("OPEN_GRIPPER", {})], "instead")),
}


@pytest.mark.parametrize("case", list(CASES))
def test_snapshots_are_taken_exactly_when_a_status_changes(case):
    scripts, steps, replanner = CASES[case]
    clock = ManualClock()
    task = compile_plan(_plan(steps), CFG, ScriptedFactory(scripts=scripts), TaskContext.create(clock),
                        replanner=replanner, max_replans=1 if replanner else 0)
    runner = Runner(task, clock.advance, 0.1)
    expected, outcome = _changed_ticks(runner)
    assert [s.tick for s in runner.snapshots] == expected
    assert outcome == ("FAILURE" if "retreat" in case else "SUCCESS")
    if replanner:
        assert "Plan v2: instead" in runner.snapshots[-1].text


def test_a_full_visitor_still_sees_every_node_on_every_tick():
    import py_trees

    clock = ManualClock()
    task = compile_plan(_plan([("OPEN_GRIPPER", {}), ("GO_HOME", {})]), CFG, ScriptedFactory(),
                        TaskContext.create(clock))

    class Count(py_trees.visitors.VisitorBase):
        def __init__(self):
            super().__init__(full=True)
            self.seen = 0

        def run(self, behaviour):
            self.seen += 1

    count = Count()
    task.tree.visitors.append(count)
    runner = Runner(task, clock.advance, 0.1)
    result = runner.run(max_ticks=200)
    assert result.status == "SUCCESS"
    assert count.seen >= result.ticks * len(list(task.root.iterate()))
