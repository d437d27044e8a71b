"""Replan: on a plan failure, ask the planner for a new plan with the failure context and swap it in.

The node decorates the subtree of the current plan. When that subtree fails for a reason replanning can
address (not a safety violation), it calls the replanner with the failure (failed step, reason, attempt),
compiles the new plan with the same compiler and continues with it, up to ``max_replans`` times. When the
budget is spent, or the planner gives up, it fails and the emergency retreat takes over.
"""

from __future__ import annotations

from collections.abc import Callable

import py_trees
from py_trees.common import Status

from arrc_bt.context import TaskContext
from arrc_bt.failures import Failure, FailureKind
from arrc_bt.plan import Plan

Replanner = Callable[[Failure, int], Plan]


class Replan(py_trees.decorators.Decorator):
    """Swap in a new plan on failure, at most ``max_replans`` times.

    Args:
        child: the compiled subtree of the first plan.
        context: the run's context; its last failure is what the replanner sees.
        build: compiles a plan into a subtree (the compiler's own function).
        replanner: ``(failure, attempt) -> Plan``; raises to give up. None disables replanning.
        max_replans: the budget, from config or ``--max-replans``.
    """

    def __init__(self, child: py_trees.behaviour.Behaviour, context: TaskContext,
                 build: Callable[[Plan], py_trees.behaviour.Behaviour], replanner: Replanner | None,
                 max_replans: int):
        super().__init__(name=f"Replan ≤{max_replans}", child=child)
        self.context = context
        self.build = build
        self.replanner = replanner
        self.max_replans = max_replans
        self.replans = 0

    def update(self) -> Status:
        status = self.decorated.status
        if status != Status.FAILURE:
            return status
        if self.context.violation is not None:
            self.feedback_message = "safety violation: no replanning"
            return Status.FAILURE
        if self.replanner is None or self.replans >= self.max_replans:
            self.feedback_message = f"replans exhausted ({self.replans}/{self.max_replans})"
            self.context.events.emit("replans_exhausted", replans=self.replans, max_replans=self.max_replans)
            return Status.FAILURE
        failure = self.context.last_failure or Failure(None, "plan", FailureKind.FAILED, "plan failed",
                                                       self.context.clock.now())
        self.replans += 1
        self.context.events.emit("replan_request", attempt=self.replans, failure=failure.to_json())
        try:
            plan = self.replanner(failure, self.replans)
            subtree = self.build(plan)
        except Exception as exc:  # a planner that gives up or breaks ends the plan, not the run loop
            self.context.fail(None, "planner", FailureKind.PLANNER, str(exc))
            self.feedback_message = f"replanning failed: {exc}"
            return Status.FAILURE
        self.decorated = subtree
        self.children = [subtree]
        subtree.parent = self
        self.context.events.emit("replan", attempt=self.replans, goal=plan.goal, steps=len(plan.steps))
        self.feedback_message = f"replanned ({self.replans}/{self.max_replans})"
        return Status.RUNNING
