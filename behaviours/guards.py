"""Guards: the decorators every step's leaf sits behind, outermost first SafetyGate → Retry → Timeout.

py_trees' own ``Timeout`` and ``Timer`` read the wall clock, which cannot follow simulated time; these
guards take the run's injected clock. A guard that fires does not tick its child again: it stops it
(which cancels the running action) and fails in the same tick.
"""

from __future__ import annotations

from collections.abc import Iterator

import py_trees
from py_trees.common import Status

from arrc_bt.context import TaskContext
from arrc_bt.failures import NOT_RETRIED, FailureKind
from arrc_bt.lifecycle import Gate
from arrc_bt.plan import Step


def _where(step: Step | None) -> tuple[int | None, str]:
    return (None, "plan") if step is None else (step.index, step.action)


class Guard(py_trees.decorators.Decorator):
    """A decorator that may veto its child before the child is ticked.

    Subclasses implement :meth:`veto`; returning a reason fails the guard (stopping a running child)
    without ticking the child in that tick.
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, context: TaskContext,
                 step: Step | None = None):
        super().__init__(name=name, child=child)
        self.context = context
        self.step = step

    def veto(self) -> tuple[FailureKind, str] | None:
        """``(failure kind, reason)`` when the child must not run this tick."""
        return None

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        vetoed = self.veto()
        if vetoed is None:
            yield from self.decorated.tick()
            new_status = self.update()
        else:
            kind, reason = vetoed
            self.feedback_message = reason
            if self.decorated.status == Status.RUNNING:
                self.decorated.stop(Status.INVALID)
            index, action = _where(self.step)
            self.context.fail(index, action, kind, reason)
            new_status = Status.FAILURE
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:
        return self.decorated.status


class Timeout(Guard):
    """Fail and cancel the child once ``duration`` seconds of the context's clock have passed.

    Args:
        duration: seconds from the guard's first tick.
    """

    def __init__(self, child: py_trees.behaviour.Behaviour, context: TaskContext, duration: float,
                 step: Step | None = None, name: str | None = None):
        super().__init__(name or f"Timeout {duration:g} s", child, context, step)
        self.duration = float(duration)
        self.started_at = 0.0

    def initialise(self) -> None:
        self.started_at = self.context.clock.now()

    def veto(self) -> tuple[FailureKind, str] | None:
        elapsed = self.context.clock.now() - self.started_at
        if elapsed >= self.duration - 1e-9:
            self.context.events.emit("timeout", node=self.name, step=_where(self.step)[0],
                                     duration=self.duration)
            return FailureKind.TIMEOUT, f"timed out after {self.duration:g} s"
        return None


class Retry(py_trees.decorators.Retry):
    """py_trees' Retry, counting attempts, reporting each retry, and never retrying what it cannot fix.

    See :data:`arrc_bt.failures.NOT_RETRIED`: those failures go straight up to the Replan node (or the retreat).

    Args:
        retries: extra attempts after the first (``retries=1`` means up to two attempts).
    """

    def __init__(self, child: py_trees.behaviour.Behaviour, context: TaskContext, retries: int,
                 step: Step | None = None):
        super().__init__(name=f"Retry ×{retries}", child=child, num_failures=retries + 1)
        self.context = context
        self.step = step
        self.retries = retries

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        # py_trees' Decorator.tick, less its per-tick debug line and its check that update() returned a Status
        # (it builds list(Status) every tick): this update always returns one.
        if self.status != Status.RUNNING:
            self.initialise()
        yield from self.decorated.tick()
        new_status = self.update()
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:
        status = super().update()
        if self.decorated.status != Status.FAILURE:
            return status
        last = self.context.last_failure
        if (last is not None and last.kind in NOT_RETRIED) or self.context.violation is not None:
            self.feedback_message = f"not retried: {last.kind if last else FailureKind.VIOLATION}"
            return Status.FAILURE
        if status == Status.RUNNING:
            self.context.events.emit("retry", node=self.name, step=_where(self.step)[0],
                                     attempt=self.failures + 1, of=self.num_failures,
                                     reason=last.reason if last else "")
        return status


class SafetyGate(Guard):
    """Check pre-conditions before the step starts and the runtime monitor's verdict on every tick.

    The runner updates the safety monitor once per control tick and stores the first violation in the
    context; this gate turns it into a failure of the step (which skips retries and replanning and ends
    in the emergency retreat).
    """

    def __init__(self, child: py_trees.behaviour.Behaviour, context: TaskContext, gate: Gate, step: Step):
        super().__init__("SafetyGate", child, context, step)
        self.gate = gate
        self._refusal: str | None = None

    def initialise(self) -> None:
        self._refusal = None if self.context.violation is not None else self.gate.precheck(self.step)

    def veto(self) -> tuple[FailureKind, str] | None:
        if self.context.violation is not None:
            return FailureKind.VIOLATION, f"safety violation: {self.context.violation}"
        if self._refusal is not None:
            return FailureKind.REFUSED, self._refusal
        return None
