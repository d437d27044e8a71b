"""The event log: what happened during a run, stamped with the cell's clock.

Behaviours, the runner and the planner loop all report here (step started/ended, retry, fallback, replan,
violation, ...). The run record writes it to ``events.jsonl``; the CLI's progress display listens to it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from arrc_bt.ports import Clock

Event = dict[str, Any]


class EventLog:
    """An append-only list of events with listeners, stamped by ``clock.now()``."""

    def __init__(self, clock: Clock):
        self.clock = clock
        self.events: list[Event] = []
        self._listeners: list[Callable[[Event], None]] = []

    def subscribe(self, listener: Callable[[Event], None]) -> None:
        self._listeners.append(listener)

    def emit(self, kind: str, /, **fields: Any) -> Event:
        event = {"t": round(self.clock.now(), 6), "event": kind, **fields}
        self.events.append(event)
        for listener in self._listeners:
            listener(event)
        return event

    def of_kind(self, kind: str) -> list[Event]:
        return [e for e in self.events if e["event"] == kind]
