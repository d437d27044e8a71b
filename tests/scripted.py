"""Scripted actions for tree tests: each kind follows a script of outcomes, tick by tick.

The scripted ports (an in-memory cell that runs the executor's real action scripts without a simulator) are
:mod:`arrc_bt.scripted`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from arrc_bt.lifecycle import Action, Progress
from arrc_bt.plan import Step


class ScriptedAction(Action):
    """Runs ``ticks`` ticks, then ends with ``outcome`` (``"SUCCESS"``, ``"FAILURE"`` or ``"HANG"``)."""

    def __init__(self, name: str, log: list, ticks: int, outcome: str, reason: str = "scripted failure",
                 kind: str = "failed"):
        super().__init__(name)
        self.log, self.ticks, self.outcome, self.why, self.kind = log, ticks, outcome, reason, kind
        self.n = 0

    def on_start(self, now: float) -> None:
        self.n = 0
        self.log.append(("start", self.name, now))

    def on_step(self, now: float) -> Progress:
        self.n += 1
        self.log.append(("step", self.name, now))
        if self.outcome == "HANG" or self.n < self.ticks:
            return Progress.RUNNING
        if self.outcome == "SUCCESS":
            return Progress.SUCCESS
        return self.fail(self.why, self.kind)

    def on_cancel(self, now: float) -> None:
        self.log.append(("cancel", self.name, now))


@dataclass
class ScriptedFactory:
    """Outcomes per kind: ``(ticks, outcome[, failure kind])`` consumed one per start (the last one repeats)."""

    scripts: dict[str, list[tuple[int, str]]] = field(default_factory=dict)
    default: tuple[int, str] = (2, "SUCCESS")
    log: list = field(default_factory=list)
    created: list[str] = field(default_factory=list)
    attempts: dict[str, int] = field(default_factory=dict)

    def __call__(self, kind: str, step: Step | None) -> Action:
        self.created.append(kind)
        return _Replaying(kind, self)


class _Replaying(Action):
    """Looks up its script each time it starts, so Retry's re-starts follow the script too."""

    def __init__(self, kind: str, factory: ScriptedFactory):
        super().__init__(kind)
        self.factory = factory
        self.inner: ScriptedAction | None = None

    def on_start(self, now: float) -> None:
        n = self.factory.attempts.get(self.name, 0)
        self.factory.attempts[self.name] = n + 1
        script = self.factory.scripts.get(self.name, [self.factory.default])
        ticks, outcome, *kind = script[min(n, len(script) - 1)]
        self.inner = ScriptedAction(self.name, self.factory.log, ticks, outcome, kind=kind[0] if kind else "failed")
        self.inner.on_start(now)

    def on_step(self, now: float) -> Progress:
        assert self.inner is not None
        p = self.inner.on_step(now)
        if p == Progress.FAILURE:
            return self.fail(self.inner.reason, self.inner.failure_kind)
        return p

    def on_cancel(self, now: float) -> None:
        if self.inner is not None:
            self.inner.on_cancel(now)
