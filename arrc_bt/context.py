"""The task context: the state the behaviours of one run share.

py_trees' own blackboard is process-global storage, which would leak state between runs and tests; the
context is an ordinary object handed to the compiler instead. It holds the clock, the event log, the world
model, the failures so far (the latest is what a replanner needs), any safety violation (which ends the
plan and triggers the emergency retreat instead of a replan) and the typed task state
(:class:`~arrc_bt.state.TaskState`: what is held, per-target facts, plan versions, the planning log).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from arrc_bt.events import EventLog
from arrc_bt.failures import Failure, FailureKind
from arrc_bt.ports import Clock
from arrc_bt.state import TaskState

if TYPE_CHECKING:
    from arrc_bt.safety import Violation
    from arrc_bt.world import WorldModel

@dataclass
class TaskContext:
    clock: Clock
    events: EventLog
    world: WorldModel | None = None                    # set when perception runs
    failures: list[Failure] = field(default_factory=list)
    violation: Violation | None = None                 # the first runtime-monitor violation, if any
    state: TaskState = field(default_factory=TaskState)
    ablations: frozenset[str] = frozenset()            # evaluation switches (arrc_bt.eval.conditions), read-only

    @classmethod
    def create(cls, clock: Clock, **kwargs: Any) -> TaskContext:
        return cls(clock=clock, events=EventLog(clock), **kwargs)

    @property
    def last_failure(self) -> Failure | None:
        return self.failures[-1] if self.failures else None

    def fail(self, step: int | None, action: str, kind: FailureKind | str, reason: str) -> Failure:
        """Record a failure; ``kind`` must name a :class:`FailureKind` (a string is parsed, and refused if unknown)."""
        kind = FailureKind.parse(kind)
        failure = Failure(step=step, action=action, kind=kind, reason=reason, t=self.clock.now())
        self.failures.append(failure)
        self.events.emit("failure", step=step, action=action, kind=kind.value, reason=reason)
        return failure
