"""Why a step failed: one vocabulary of failure kinds for the guards, the planners' recovery and the records.

A failure kind decides what happens next, so it is a closed set, not free text: the Retry guard never
retries what a retry cannot fix, the Replan node never replans a safety violation, and the offline planner
picks its recovery (a wider scan, a gentler grasp) from the kind. The reason that goes with it is for people.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any


class FailureKind(str, enum.Enum):
    """What kind of failure ended a step (the value is what records and prompts show)."""

    FAILED = "failed"          # the action could not do it (the reason says why)
    REFUSED = "refused"        # a gate said no before anything moved: the same step would be refused again
    TIMEOUT = "timeout"        # the step's (or the plan's) time ran out
    VIOLATION = "violation"    # the runtime monitor stopped the arm: straight to the emergency retreat
    NOT_FOUND = "not_found"    # a required object was not observed (or only a stale or disputed estimate)
    SLIP = "slip"              # a held object was lost: the plan's next steps no longer make sense
    PLANNER = "planner"        # the planner gave up or failed

    def __str__(self) -> str:
        return self.value

    @classmethod
    def parse(cls, value: str | FailureKind) -> FailureKind:
        """The kind named by ``value``; an unknown name is a programming error and says what is known."""
        try:
            return cls(value)
        except ValueError:
            known = ", ".join(k.value for k in cls)
            raise ValueError(f"unknown failure kind {value!r} (known: {known})") from None


#: Failures a retry cannot help: a refusal would repeat unchanged, a violation must reach the emergency retreat
#: at once, and after a slip the plan's next steps (carry, place) no longer make sense: replan.
NOT_RETRIED = frozenset({FailureKind.REFUSED, FailureKind.VIOLATION, FailureKind.SLIP})


@dataclass(frozen=True)
class Failure:
    """One failure, as the tree saw it.

    Attributes:
        step: 0-based step index; None outside the plan (the retreat, the planner).
        action: the step's action (or ``plan``, ``planner``, ``EMERGENCY_RETREAT``).
        kind: what kind of failure it was.
        reason: a sentence a person and a replanner can act on.
        t: the cell's clock when it happened.
    """

    step: int | None
    action: str
    kind: FailureKind
    reason: str
    t: float

    def to_json(self) -> dict[str, Any]:
        return {"step": self.step, "action": self.action, "kind": self.kind.value, "reason": self.reason, "t": self.t}

    def __str__(self) -> str:
        where = f"step {self.step + 1} {self.action}" if self.step is not None else self.action
        return f"{where}: {self.reason}"
