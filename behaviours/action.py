"""The action leaf: runs one executor action inside the tree.

The leaf maps the py_trees lifecycle onto the action's: ``initialise`` starts it, ``update`` steps it once
per tick, and ``terminate(INVALID)`` (preemption by a Timeout, a safety gate or a parent) cancels it, so an
interrupted motion really stops. A failure is reported to the task context with the action's reason.

Example:
    >>> leaf = ActionLeaf("3 APPROACH_OBJECT(target=bottle)", action, context, step)   # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Iterator

import py_trees
from py_trees.common import Status

from arrc_bt.context import TaskContext
from arrc_bt.lifecycle import Action, Progress
from arrc_bt.plan import Step

_STATUS = {Progress.RUNNING: Status.RUNNING, Progress.SUCCESS: Status.SUCCESS, Progress.FAILURE: Status.FAILURE}


class ActionLeaf(py_trees.behaviour.Behaviour):
    """A leaf that drives one :class:`~arrc_bt.lifecycle.Action`.

    Args:
        name: the node name shown in trees and snapshots.
        action: the tick-driven action to run.
        context: the run's shared context (clock, events, failures).
        step: the plan step this leaf serves, or None for the compiler's own actions.
    """

    def __init__(self, name: str, action: Action, context: TaskContext, step: Step | None = None):
        super().__init__(name=name)
        self.action = action
        self.context = context
        self.step = step
        self.started_at: float | None = None

    @property
    def _step_index(self) -> int | None:
        return None if self.step is None else self.step.index

    def initialise(self) -> None:
        now = self.context.clock.now()
        self.started_at = now
        self.context.events.emit("action_start", node=self.name, step=self._step_index, action=self.action.name)
        try:
            self.action.start(now)
        except Exception as exc:  # an executor bug must fail the step, not kill the tick loop
            self.action.fail(f"{type(exc).__name__}: {exc}")

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        # py_trees' Behaviour.tick, less its per-tick debug line and its check that update() returned a Status
        # (it builds list(Status) every tick): update() below always returns one.
        if self.status != Status.RUNNING:
            self.initialise()
        new_status = self.update()
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:
        try:
            progress = self.action.step(self.context.clock.now())
        except Exception as exc:
            progress = self.action.fail(f"{type(exc).__name__}: {exc}")
        status = _STATUS[progress]
        if status == Status.FAILURE:
            self.feedback_message = self.action.reason
        return status

    def terminate(self, new_status: Status) -> None:
        now = self.context.clock.now()
        if new_status == Status.INVALID and self.status == Status.RUNNING:
            self.action.cancel(now)
            self.context.events.emit("action_cancel", node=self.name, step=self._step_index, action=self.action.name)
            return
        if new_status == Status.SUCCESS:
            self.context.events.emit("action_end", node=self.name, step=self._step_index, action=self.action.name,
                                     status="SUCCESS", duration=round(now - (self.started_at or now), 6))
        elif new_status == Status.FAILURE:
            self.context.fail(self._step_index, self.action.name, self.action.failure_kind,
                              self.action.reason or "failed")
            self.context.events.emit("action_end", node=self.name, step=self._step_index, action=self.action.name,
                                     status="FAILURE", duration=round(now - (self.started_at or now), 6))
