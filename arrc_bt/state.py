"""Typed task state: what the actions of one run hand each other, and what the run records about its plans.

The executor's actions share facts that outlive one step: what the gripper holds and how it sits in the hand,
where each target's grasp was confirmed, from where its tag was seen, which way an object under an overhang
must be drawn out. They live here as dataclasses, not as string keys, so a reader (or a type checker) can see
who writes what. The plan versions and the planning log sit beside them: the compiler appends each plan it
compiles, the planning loop logs each call, and the run's record reads both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from arrc_bt.plan import Plan


@dataclass
class Held:
    """The object in the gripper and how it hangs there.

    Attributes:
        label: the object held.
        below_mm: how far its lowest point hangs below the TCP (what travel heights and the floor check add).
        in_tcp: its frame in the TCP frame (4x4, mm), when its pose was known at the grasp; which of the
            two symmetric yaws it was picked at matters when it is placed.
    """

    label: str
    below_mm: float
    in_tcp: np.ndarray | None = None


@dataclass
class TargetState:
    """What the actions learned about one target object.

    Attributes:
        grasp: the grasp pose (4x4, base frame, mm) confirmed from the hover pose, for the descent.
        pose: the object's frame when the grasp was confirmed (how it sits in the hand once held).
        overhang: unit xy direction to draw it out along after the grasp, when its tag sits under an overhang.
        seen_from: the camera position (base frame, mm) of the latest frame that saw its tag.
    """

    grasp: np.ndarray | None = None
    pose: np.ndarray | None = None
    overhang: np.ndarray | None = None
    seen_from: np.ndarray | None = None


@dataclass
class PlanningLog:
    """The planning calls of a run (written by the planning loop, read by the record's summary).

    Attributes:
        calls: one entry per planner call (its note, attempts, validity, timings).
        first_try_valid: whether the first call's first answer validated; None before any call.
    """

    calls: list[dict[str, Any]] = field(default_factory=list)
    first_try_valid: bool | None = None

    def to_json(self) -> dict[str, Any]:
        if not self.calls and self.first_try_valid is None:
            return {}
        return {"calls": list(self.calls), "first_try_valid": self.first_try_valid}


@dataclass
class TaskState:
    """Everything the behaviours of one run share besides the clock, events, world and failures.

    Attributes:
        held: what the gripper holds, or None.
        grasping: the target of the descent that ran last: what the next CLOSE_GRIPPER will be holding.
        targets: per-target facts (grasp, pose, overhang, seen-from), by label.
        plans: every plan version compiled, in order (``len(plans)`` is the current version).
        planning: the planning log.
    """

    held: Held | None = None
    grasping: str | None = None
    targets: dict[str, TargetState] = field(default_factory=dict)
    plans: list[Plan] = field(default_factory=list)
    planning: PlanningLog = field(default_factory=PlanningLog)

    def target(self, label: str) -> TargetState:
        """The state of ``label``, created empty on first use."""
        return self.targets.setdefault(label, TargetState())

    @property
    def held_label(self) -> str | None:
        return self.held.label if self.held is not None else None

    def release(self) -> None:
        """The gripper let go (opened, or the object slipped)."""
        self.held = None
