"""Executor actions: what a leaf of the tree does, as a tick-driven state machine over the ports.

An action is started once, stepped once per control tick until it returns SUCCESS or FAILURE, and may be
cancelled at any tick (a Timeout firing, a safety violation, a preempting branch). Cancelling must leave
the arm holding still: an action that streams setpoints simply stops streaming and holds.

The compiler asks an :class:`ActionFactory` for one action per step (and for the scan variants and the
emergency retreat); tests hand it scripted actions, ``arrc run`` hands it the cell's executor.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from typing import Protocol

from arrc_bt.plan import Step


class Progress(enum.Enum):
    RUNNING = "RUNNING"
    SUCCESS = "SUCCESS"
    FAILURE = "FAILURE"


class Action(ABC):
    """A tick-driven action.

    Subclasses implement :meth:`on_start`, :meth:`on_step` and, when they own motion, :meth:`on_cancel`.
    A failing action calls :meth:`fail` with a reason a person can act on.
    """

    def __init__(self, name: str):
        self.name = name
        self.reason = ""
        self.failure_kind = "failed"

    # The lifecycle the leaf drives; subclasses override the on_* hooks.
    def start(self, now: float) -> None:
        self.reason, self.failure_kind = "", "failed"
        self.on_start(now)

    def step(self, now: float) -> Progress:
        if self.reason:              # on_start already failed
            return Progress.FAILURE
        return self.on_step(now)

    def cancel(self, now: float) -> None:
        self.on_cancel(now)

    def fail(self, reason: str, kind: str = "failed") -> Progress:
        self.reason, self.failure_kind = reason, kind
        return Progress.FAILURE

    def on_start(self, now: float) -> None:  # noqa: B027 - optional hook
        pass

    @abstractmethod
    def on_step(self, now: float) -> Progress: ...

    def on_cancel(self, now: float) -> None:  # noqa: B027 - optional hook
        pass


#: Kinds the compiler asks for besides the plan's own actions.
SCAN_HORIZONTAL = "SCAN_HORIZONTAL"
SCAN_ARC = "SCAN_ARC"
EMERGENCY_RETREAT = "EMERGENCY_RETREAT"


class ActionFactory(Protocol):
    """Makes the action for one step, or for one of the compiler's own kinds.

    Args:
        kind: a plan action (``APPROACH_OBJECT``), ``SCAN_HORIZONTAL``, ``SCAN_ARC`` or ``EMERGENCY_RETREAT``.
        step: the plan step it serves (None for the emergency retreat).
    """

    def __call__(self, kind: str, step: Step | None) -> Action: ...


class Gate(Protocol):
    """Pre-conditions checked before a step starts; the reason when it must not start, else None."""

    def precheck(self, step: Step) -> str | None: ...


class OpenGate:
    """A gate with no pre-conditions (tests; the runtime monitor still applies)."""

    def precheck(self, step: Step) -> str | None:
        return None

