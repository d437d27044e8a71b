"""The task context: the state the behaviours of one run share.

py_trees' own blackboard is process-global storage, which would leak state between runs and tests; the
context is an ordinary object handed to the compiler instead. It holds the clock, the event log, the world
model, the latest failure (the context a replanner needs) and any safety violation (which ends the plan
and triggers the emergency retreat instead of a replan).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from arrc_bt.events import EventLog
from arrc_bt.ports import Clock


@dataclass(frozen=True)
class Failure:
    """Why a step failed.

    ``kind`` is one of ``failed`` (the action could not do it), ``refused`` (a safety gate said no before
    anything moved: retrying the same step is pointless), ``timeout``, ``violation`` (the runtime monitor
    stopped the arm), ``not_found`` (a required object was not observed), ``slip`` (a held object was
    lost) or ``planner``.
    """

    step: int | None          # 0-based step index; None outside the plan (retreat, planner)
    action: str
    kind: str
    reason: str
    t: float

    def to_json(self) -> dict[str, Any]:
        return {"step": self.step, "action": self.action, "kind": self.kind, "reason": self.reason, "t": self.t}

    def __str__(self) -> str:
        where = f"step {self.step + 1} {self.action}" if self.step is not None else self.action
        return f"{where}: {self.reason}"


@dataclass
class TaskContext:
    clock: Clock
    events: EventLog
    world: Any = None                                  # arrc_bt.world.WorldModel when perception runs
    failures: list[Failure] = field(default_factory=list)
    violation: Any = None                              # the first runtime-monitor violation, if any
    data: dict[str, Any] = field(default_factory=dict)  # action-to-action state (e.g. the held object)

    @classmethod
    def create(cls, clock: Clock, **kwargs: Any) -> TaskContext:
        return cls(clock=clock, events=EventLog(clock), **kwargs)

    @property
    def last_failure(self) -> Failure | None:
        return self.failures[-1] if self.failures else None

    def fail(self, step: int | None, action: str, kind: str, reason: str) -> Failure:
        failure = Failure(step=step, action=action, kind=kind, reason=reason, t=self.clock.now())
        self.failures.append(failure)
        self.events.emit("failure", step=step, action=action, kind=kind, reason=reason)
        return failure
