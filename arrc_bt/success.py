"""What success means for a task, declared as data and judged against the world.

INTERFACE STUB (filled in by the success work package; the names and signatures below are the contract).

A declaration is a list of conditions, each a one-key mapping ``{condition: {argument: value}}``:

    success:
      - placed: {object: $target, on: $destination}

Conditions (arguments; lengths in mm):

- ``inside``: {object, container}: the object rests inside the container's open volume, not held.
- ``resting_on``: {object, surface}: the object rests on top of the surface object, not held.
- ``placed``: {object, on}: ``inside`` when ``on`` is a container (its spec has ``container``), else ``resting_on``.
- ``at_pose``: {object, xyz_mm, tolerance_mm}: the object's frame origin is within tolerance of xyz_mm.
- ``seen``: {objects: [labels]}: every listed object has a world-model estimate near its true tag position.
- ``hovering``: {object, height_mm, tolerance_mm}: the TCP is height_mm above the object's grasp point.
- ``holding``: {object}: the gripper holds the object off the table.

Task templates in ``knowledge/`` declare ``success`` in their front matter with ``$target`` / ``$destination``
placeholders; the offline planner instantiates it into the plan's optional top-level ``success`` key. A plan
without one gets it derived from its steps: every action declares the condition it establishes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: condition name -> its argument names (all required)
CONDITIONS: dict[str, tuple[str, ...]] = {
    "inside": ("object", "container"),
    "resting_on": ("object", "surface"),
    "placed": ("object", "on"),
    "at_pose": ("object", "xyz_mm", "tolerance_mm"),
    "seen": ("objects",),
    "hovering": ("object", "height_mm", "tolerance_mm"),
    "holding": ("object",),
}

Declaration = Mapping[str, Mapping[str, Any]]


def declaration_schema() -> dict[str, Any]:
    """JSON Schema of one item of a plan's ``success`` list (labels only, bounded numbers)."""
    raise NotImplementedError


def check_declaration(raw: Any, allow_roles: bool = False) -> list[str]:
    """Problems with a ``success`` declaration (a list of conditions); ``$target``/``$destination`` allowed
    as labels when ``allow_roles`` (task templates). Empty when it is well formed."""
    raise NotImplementedError


def instantiate(declarations: Sequence[Declaration], roles: Mapping[str, str | None]) -> list[dict[str, Any]]:
    """Replace ``$target``/``$destination`` by labels (``roles = {"target": ..., "destination": ...}``)."""
    raise NotImplementedError


def derive(plan: Any) -> list[dict[str, Any]]:
    """The declaration implied by a plan's steps, from each action's declared success condition."""
    raise NotImplementedError


@dataclass(frozen=True)
class JudgeInputs:
    """What a judge may look at. ``truth`` is the simulator's ground truth (None on hardware)."""

    truth: Any
    objects: Any            # arrc_bt.objects.ObjectLibrary
    world: Any              # arrc_bt.world.WorldModel
    tcp: Any                # measured TCP pose, 4x4 mm
    now: float


@dataclass(frozen=True)
class Verdict:
    """One condition judged: ``ok`` is None when it cannot be judged (no ground truth on this backend)."""

    condition: str                                   # e.g. "'screwdriver' inside 'tray'"
    ok: bool | None
    measured: dict[str, Any] = field(default_factory=dict)
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"condition": self.condition, "ok": self.ok, "measured": self.measured, "reason": self.reason}


@dataclass(frozen=True)
class TaskVerdict:
    ok: bool | None
    verdicts: tuple[Verdict, ...]
    source: str                                      # "plan" (declared) or "derived" (from the steps)

    def text(self) -> str:
        raise NotImplementedError

    def to_json(self) -> dict[str, Any]:
        raise NotImplementedError


def judge(declarations: Sequence[Declaration], inputs: JudgeInputs, source: str = "plan") -> TaskVerdict:
    """Judge every condition; the task succeeds when all hold."""
    raise NotImplementedError
