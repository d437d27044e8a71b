"""The tick loop: the only loop in ARRC-BT.

Each control period the runner (1) lets the safety monitor judge the cell's measured state, (2) ticks the
tree once, (3) keeps a text snapshot when any node's status changed, (4) calls its observers (the trace,
progress lines, a film: whatever watches the run from outside, each a plain callable) and (5) advances the
cell's clock by one period (stepping physics in simulation, sleeping on hardware). It stops
when the root finishes, when a tick budget runs out, or on Ctrl-C, in which case it stops the tree (which
cancels the running action) and calls ``on_interrupt`` so the arm holds still.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeAlias

import py_trees
from py_trees.common import Status

from arrc_bt.compiler import CompiledTask
from arrc_bt.context import TaskContext
from arrc_bt.render import snapshot_text


@dataclass
class Snapshot:
    tick: int
    t: float
    text: str


@dataclass
class RunResult:
    status: str                 # SUCCESS | FAILURE | INTERRUPTED | TICK_LIMIT
    ticks: int
    sim_time_s: float
    wall_time_s: float
    reason: str = ""


#: What watches the run: called with the runner after every tick, in the order given.
Observer: TypeAlias = Callable[["Runner"], None]


class Monitor(Protocol):
    """What the runner needs from the safety monitor: a verdict on each tick (None when all is well)."""

    def update(self, now: float) -> Any: ...


@dataclass
class Runner:
    """Drive a compiled task one control period at a time.

    Args:
        task: the compiled task tree and its context.
        advance: moves the cell's clock forward by ``period_s`` (``Cell.advance``).
        period_s: the control period.
        monitor: the runtime safety monitor; its first violation is stored in the context.
        observers: called after each tick with the runner, in order (the trace, progress lines, a film).
        on_interrupt: called on Ctrl-C after the tree is stopped (hold the arm).
        on_snapshot: called with each new snapshot as it is taken (the run record writes it at once).
    """

    task: CompiledTask
    advance: Callable[[float], None]
    period_s: float
    monitor: Monitor | None = None
    observers: list[Observer] = field(default_factory=list)
    on_interrupt: Callable[[], None] | None = None
    on_snapshot: Callable[[Snapshot], None] | None = None
    snapshots: list[Snapshot] = field(default_factory=list)
    tick_count: int = 0
    _last: dict[Any, Status] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._visitor = py_trees.visitors.SnapshotVisitor()
        self.task.tree.visitors.append(self._visitor)

    @property
    def context(self) -> TaskContext:
        return self.task.context

    @property
    def status(self) -> Status:
        return self.task.root.status

    def tick(self) -> Status:
        """One control period: monitor, tick, snapshot, observers, advance."""
        ctx = self.context
        now = ctx.clock.now()
        if self.monitor is not None and ctx.violation is None:
            violation = self.monitor.update(now)
            if violation is not None:
                ctx.violation = violation
                ctx.events.emit("violation", **_as_fields(violation))
        self.task.tree.tick()
        self.tick_count += 1
        self._snapshot_if_changed(now)
        for observe in self.observers:
            observe(self)
        if self.status in (Status.RUNNING, Status.INVALID):
            self.advance(self.period_s)
        return self.status

    def _snapshot_if_changed(self, now: float) -> None:
        current = {node.id: node.status for node in self.task.root.iterate()}
        if current != self._last:
            snap = Snapshot(self.tick_count, now, snapshot_text(self.task.root, self.tick_count, now,
                                                                self._visitor.visited))
            self.snapshots.append(snap)
            self._last = current
            if self.on_snapshot is not None:
                self.on_snapshot(snap)

    def run(self, max_ticks: int | None = None) -> RunResult:
        """Tick until the task finishes (or ``max_ticks``); Ctrl-C stops the arm and returns INTERRUPTED."""
        wall0, t0 = time.perf_counter(), self.context.clock.now()
        status, reason = "TICK_LIMIT", f"stopped after {max_ticks} ticks"
        try:
            while max_ticks is None or self.tick_count < max_ticks:
                s = self.tick()
                if s in (Status.SUCCESS, Status.FAILURE):
                    status = s.value
                    reason = "" if s == Status.SUCCESS else self.failure_reason()
                    break
        except KeyboardInterrupt:
            self.task.root.stop(Status.INVALID)        # cancels the running action
            if self.on_interrupt is not None:
                self.on_interrupt()
            status, reason = "INTERRUPTED", "interrupted by the operator (Ctrl-C): arm stopped"
            self.context.events.emit("interrupted")
            self._snapshot_if_changed(self.context.clock.now())
        return RunResult(status=status, ticks=self.tick_count, sim_time_s=self.context.clock.now() - t0,
                         wall_time_s=time.perf_counter() - wall0, reason=reason)

    def failure_reason(self) -> str:
        """The first failure that caused the plan to be abandoned, in a person's words."""
        ctx = self.context
        if ctx.violation is not None:
            return f"safety violation: {ctx.violation}"
        fails = [f for f in ctx.failures if f.action not in ("EMERGENCY_RETREAT",)]
        return str(fails[-1]) if fails else "failed"


def _as_fields(violation: Any) -> dict[str, Any]:
    to_json = getattr(violation, "to_json", None)
    if callable(to_json):
        return dict(to_json())
    return {"message": str(violation)}
