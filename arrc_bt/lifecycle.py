"""The action lifecycle: what a leaf of the tree runs, as a tick-driven state machine.

An action is started once, stepped once per control tick until it returns SUCCESS or FAILURE, and may be
cancelled at any tick (a Timeout firing, a safety violation, a preempting branch). Cancelling must leave
the arm holding still: an action that streams setpoints simply stops streaming and holds.

The compiler asks an :class:`ActionFactory` for one action per step (and for the scan variants and the
emergency retreat); tests hand it scripted actions, ``arrc run`` hands it the
:class:`~arrc_bt.executor.CellExecutor`, whose actions run the scripts of the action registry
(:mod:`arrc_bt.actions`) as :class:`ScriptAction`.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, Protocol

from arrc_bt.failures import FailureKind

if TYPE_CHECKING:
    from arrc_bt.plan import Step


class Progress(enum.Enum):
    RUNNING = "RUNNING"
    SUCCESS = "SUCCESS"
    FAILURE = "FAILURE"


class Action(ABC):
    """A tick-driven action.

    Subclasses implement :meth:`on_start`, :meth:`on_step` and, when they own motion, :meth:`on_cancel`.
    A failing action calls :meth:`fail` with a reason a person can act on and its :class:`FailureKind`.
    """

    def __init__(self, name: str):
        self.name = name
        self.reason = ""
        self.failure_kind = FailureKind.FAILED

    # The lifecycle the leaf drives; subclasses override the on_* hooks.
    def start(self, now: float) -> None:
        self.reason, self.failure_kind = "", FailureKind.FAILED
        self.on_start(now)

    def step(self, now: float) -> Progress:
        if self.reason:              # on_start already failed
            return Progress.FAILURE
        return self.on_step(now)

    def cancel(self, now: float) -> None:
        self.on_cancel(now)

    def fail(self, reason: str, kind: FailureKind | str = FailureKind.FAILED) -> Progress:
        self.reason, self.failure_kind = reason, FailureKind.parse(kind)
        return Progress.FAILURE

    def on_start(self, now: float) -> None:  # noqa: B027 - optional hook
        pass

    @abstractmethod
    def on_step(self, now: float) -> Progress: ...

    def on_cancel(self, now: float) -> None:  # noqa: B027 - optional hook
        pass


#: Kinds the compiler asks for besides the plan's own actions (registered in :mod:`arrc_bt.actions`).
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


class _ReviewOnly(Action):
    def on_step(self, now: float) -> Progress:
        return self.fail("compiled for review only: this tree has no cell to act on", FailureKind.REFUSED)


def review_only_factory(kind: str, step: Step | None) -> Action:
    """Actions for a tree that is only read (``arrc render``): ticking one fails at once."""
    return _ReviewOnly(kind)


# ------------------------------------------------------------------------------------------ scripts
#
# Each action of the registry is a short script written as a generator: every ``yield`` ends one control
# tick (RUNNING), returning ends the action (SUCCESS) and raising ``ActionFailed`` fails it with a reason.
# Read top to bottom, a script says what the arm does; the tick-by-tick plumbing lives in ScriptAction and
# CellExecutor.move().


class ActionFailed(Exception):
    """Raised inside an action script: the step fails with ``reason`` and ``kind``."""

    def __init__(self, reason: str, kind: FailureKind | str = FailureKind.FAILED):
        super().__init__(reason)
        self.reason, self.kind = reason, FailureKind.parse(kind)


Script = Generator[None, None, None]


class ScriptAction(Action):
    """An action whose body is a generator script (see the section comment above)."""

    def __init__(self, name: str, script: Callable[[], Script], on_cancel: Callable[[], None]):
        super().__init__(name)
        self._script_fn, self._cancel_fn = script, on_cancel
        self._script: Script | None = None

    def on_start(self, now: float) -> None:
        self._script = self._script_fn()

    def on_step(self, now: float) -> Progress:
        assert self._script is not None
        try:
            next(self._script)
            return Progress.RUNNING
        except StopIteration:
            return Progress.SUCCESS
        except ActionFailed as exc:
            return self.fail(exc.reason, exc.kind)

    def on_cancel(self, now: float) -> None:
        if self._script is not None:
            self._script.close()
        self._cancel_fn()
