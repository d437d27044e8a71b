"""The tick loop: the only loop in ARRC-BT.

Each control period the runner (1) lets the safety monitor judge the cell's measured state, (2) ticks the
tree once, (3) keeps a text snapshot when any node's status changed, (4) calls its observers (the trace,
progress lines, a film: whatever watches the run from outside, each a plain callable) and (5) advances the
cell's clock by one period (stepping physics in simulation, sleeping on hardware). It stops
when the root finishes, when a tick budget runs out, or when it is asked to stop: on Ctrl-C, or through its
:class:`StopRequest` from another thread or a signal handler (a Stop button, SIGTERM). Either way it stops the
tree (which cancels the running action) and calls ``on_interrupt`` so the arm holds still.
"""

from __future__ import annotations

import operator
import threading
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


class StopRequest:
    """A request to stop a run, safe to make from any thread or a signal handler.

    The runner checks it before every tick, so a stop takes effect within one control period; the first reason
    given is the one recorded.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = ""

    def request(self, reason: str) -> None:
        if not self._event.is_set():
            self.reason = reason
            self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()


#: What watches the run: called with the runner after every tick, in the order given.
Observer: TypeAlias = Callable[["Runner"], None]


@dataclass
class Pacer:
    """An observer that holds a simulated run to ``rate`` × the wall clock (1.0: real time).

    The twin otherwise runs as fast as the machine allows, twenty times real time on a laptop: right for tests
    and evaluations, wrong for a person watching the station or reaching for Stop, who should see the arm move as
    the real one would. It sleeps after each tick until the wall clock has caught up with the simulated one. When
    the run falls behind (a planner call, a confirmation, a slow render), it takes the new pace from there
    instead of rushing to catch up.
    """

    rate: float = 1.0
    max_lag_s: float = 0.25
    _anchor: tuple[float, float] | None = None       # (wall, simulated) time the pace counts from

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"pace {self.rate!r}: must be > 0 (simulated seconds per wall-clock second)")

    def __call__(self, runner: Runner) -> None:
        sim, wall = runner.context.clock.now(), time.perf_counter()
        if self._anchor is None:
            self._anchor = (wall, sim)
            return
        ahead = self._anchor[0] + (sim - self._anchor[1]) / self.rate - wall
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -self.max_lag_s:
            self._anchor = (wall, sim)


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
        stop: checked before every tick; once requested, the run ends as INTERRUPTED with its reason.
    """

    task: CompiledTask
    advance: Callable[[float], None]
    period_s: float
    monitor: Monitor | None = None
    observers: list[Observer] = field(default_factory=list)
    on_interrupt: Callable[[], None] | None = None
    on_snapshot: Callable[[Snapshot], None] | None = None
    stop: StopRequest = field(default_factory=StopRequest)
    snapshots: list[Snapshot] = field(default_factory=list)
    tick_count: int = 0
    _last: list[Status] = field(default_factory=list)
    _nodes: list[py_trees.behaviour.Behaviour] | None = None
    _members: set[py_trees.behaviour.Behaviour] = field(default_factory=set)

    def __post_init__(self) -> None:
        self._visitor = _Ticked()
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
        _tick_tree(self.task.tree)
        self.tick_count += 1
        self._snapshot_if_changed(now)
        for observe in self.observers:
            observe(self)
        if self.status in (Status.RUNNING, Status.INVALID):
            self.advance(self.period_s)
        return self.status

    def _snapshot_if_changed(self, now: float) -> None:
        # The flat node list is rebuilt only when a node it lacks was ticked (a replanned subtree): then the
        # tree has changed anyway. Otherwise comparing its statuses is one cheap pass. Nodes are compared by
        # identity (a C-level set test), not by their uuid ids, whose hash is Python code.
        ticked = self._visitor.nodes
        rebuilt = self._nodes is None or not self._members.issuperset(ticked)
        if rebuilt:
            self._nodes = _nodes(self.task.root)
            self._members = set(self._nodes)
        current = list(map(_STATUS, self._nodes))
        if rebuilt or current != self._last:
            visited = {node.id: node.status for node in ticked}
            snap = Snapshot(self.tick_count, now, snapshot_text(self.task.root, self.tick_count, now, visited))
            self.snapshots.append(snap)
            self._last = current
            if self.on_snapshot is not None:
                self.on_snapshot(snap)

    def run(self, max_ticks: int | None = None) -> RunResult:
        """Tick until the task finishes (or ``max_ticks``); Ctrl-C or a stop request stops the arm and returns
        INTERRUPTED."""
        wall0, t0 = time.perf_counter(), self.context.clock.now()
        status, reason = "TICK_LIMIT", f"stopped after {max_ticks} ticks"
        try:
            while max_ticks is None or self.tick_count < max_ticks:
                if self.stop.is_set():
                    status, reason = "INTERRUPTED", self._interrupt(self.stop.reason)
                    break
                s = self.tick()
                if s in (Status.SUCCESS, Status.FAILURE):
                    status = s.value
                    reason = "" if s == Status.SUCCESS else self.failure_reason()
                    break
        except KeyboardInterrupt:
            status, reason = "INTERRUPTED", self._interrupt("interrupted by the operator (Ctrl-C)")
        return RunResult(status=status, ticks=self.tick_count, sim_time_s=self.context.clock.now() - t0,
                         wall_time_s=time.perf_counter() - wall0, reason=reason)

    def _interrupt(self, why: str) -> str:
        self.task.root.stop(Status.INVALID)        # cancels the running action
        if self.on_interrupt is not None:
            self.on_interrupt()
        self.context.events.emit("interrupted", reason=why)
        self._snapshot_if_changed(self.context.clock.now())
        return f"{why}: arm stopped"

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


_STATUS = operator.attrgetter("status")


class _Ticked(py_trees.visitors.VisitorBase):
    """Collects the nodes one tick visited, in order: all the runner's snapshots need (which to mark)."""

    def __init__(self) -> None:
        super().__init__(full=False)
        self.nodes: list[py_trees.behaviour.Behaviour] = []

    def initialise(self) -> None:
        self.nodes = []

    def run(self, behaviour: py_trees.behaviour.Behaviour) -> None:
        self.nodes.append(behaviour)


def _tick_tree(tree: py_trees.trees.BehaviourTree) -> None:
    """``BehaviourTree.tick`` without its walk of the whole tree for "full" visitors when there are none.

    That walk (py_trees' nested ``iterate`` generators, deeper for every guard) cost more than ticking the
    running branch itself; the runner's own visitor only needs the nodes ticked.
    """
    if any(v.full for v in tree.visitors):
        tree.tick()
        return
    for handler in tree.pre_tick_handlers:
        handler(tree)
    for visitor in tree.visitors:
        visitor.initialise()
    visitors = tree.visitors
    for node in tree.root.tick():
        for visitor in visitors:
            node.visit(visitor)
    for visitor in visitors:
        visitor.finalise()
    for handler in tree.post_tick_handlers:
        handler(tree)
    tree.count += 1


def _nodes(root: py_trees.behaviour.Behaviour) -> list[py_trees.behaviour.Behaviour]:
    """Every node, depth first: one flat walk, not py_trees' nested generators."""
    out, stack = [], [root]
    while stack:
        node = stack.pop()
        out.append(node)
        stack.extend(reversed(node.children))
    return out
