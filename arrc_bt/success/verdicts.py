"""What a judgement looks at and what it returns: :class:`JudgeInputs`, :class:`Verdict`, :class:`TaskVerdict`.

Kept apart from the judges so that callers (the pipeline, reports) handle verdicts without the geometry,
and so that every judge builds its verdict the same way (:func:`_verdict`: failed criteria first, numbers
rounded to 0.1 in ``measured``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from arrc_bt.config.success import SuccessSettings


@dataclass(frozen=True)
class JudgeInputs:
    """What a judge may look at. ``truth`` is the simulator's ground truth (None on hardware).

    Attributes:
        truth: ``labels()``, ``spec(label)``, ``object_T(label)`` (4x4 mm), ``contacts(label)`` (names, incl.
            ``"robot"`` and ``"table"``), ``tag_world_pose(label)``; None when nobody knows the truth.
        objects: the object library (specs and the table) (:class:`arrc_bt.objects.ObjectLibrary`).
        world: the world model (:class:`arrc_bt.world.WorldModel`), for ``seen``.
        tcp: the measured TCP pose at the end, 4x4 mm.
        now: clock time of the judgement (s).
        tcp_trace: ``(t_s, xyz_mm)`` samples of the measured TCP over the run (``xyz`` may be a 4x4 pose),
            for ``hovering``; empty: only the final ``tcp`` is judged.
        home_tcp: the TCP pose at the home configuration (4x4 mm), for ``at_home``.
        aimed: the grasp (object frame, 4x4 mm) the executor last aimed at per object, only where the object's
            shape admits it; ``hovering`` judges the hover over that grasp (an object has many graspable points,
            and the executor may take another when the declared one's descent is blocked), else the declared one.
        settings: ``config/success.yaml`` as loaded (``config.success``): the thresholds a condition is judged
            with when its declaration does not set them, and the ranges it may set them within. None: the
            shipped file's values.
    """

    truth: Any
    objects: Any
    world: Any
    tcp: Any
    now: float
    tcp_trace: Sequence[tuple[float, Any]] = ()
    home_tcp: Any = None
    settings: SuccessSettings | None = None
    aimed: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """One condition judged: ``ok`` is None when it cannot be judged (no ground truth on this backend).

    ``reason`` says in words what was measured (and, when ``ok`` is False, what failed first); ``measured``
    holds the numbers (mm, degrees, seconds) and the thresholds they were held against (``limits``).
    """

    condition: str                                   # e.g. "'screwdriver' inside 'tray'"
    ok: bool | None
    measured: dict[str, Any] = field(default_factory=dict)
    reason: str = ""
    name: str = ""                                   # the condition judged, e.g. "inside"
    declared: str = ""                               # the condition declared, e.g. "placed"
    origin: str = ""                                 # "plan" (declared) or "derived" (from the steps)

    def text(self, note: str = "") -> str:
        """One line: the condition (with ``note`` after it in parentheses) and what was measured."""
        condition = f"{self.condition} ({note})" if note else self.condition
        if self.ok is None:
            return f"{condition} not judged: {self.reason}"
        return f"{condition}{'' if self.ok else ' FAILED'}: {self.reason}"

    def to_json(self) -> dict[str, Any]:
        return {"condition": self.condition, "name": self.name, "declared": self.declared or self.name,
                "from": self.origin or "plan", "ok": self.ok, "measured": self.measured, "reason": self.reason}


@dataclass(frozen=True)
class TaskVerdict:
    """Every condition judged. ``ok``: True when all hold, False when one fails, None when nothing failed but
    something could not be judged (or nothing was declared or derived).

    ``source`` says where the conditions came from: ``"plan"`` (all declared), ``"derived"`` (all from the
    steps) or ``"plan+derived"`` (the plan's declaration and what its steps establish besides, each verdict's
    ``origin`` saying which).
    """

    ok: bool | None
    verdicts: tuple[Verdict, ...]
    source: str

    def text(self) -> str:
        """One line for the CLI, e.g. "'screwdriver' resting on 'box': centre 4.1 mm inside the top face, ...".

        When the plan declared some conditions and its steps added others, the added ones are marked
        "(from the steps)"; when all come from the steps, the line says so once at its end.
        """
        if not self.verdicts:
            return "nothing to judge: no success condition declared or derived"
        if self.source == "derived":
            return "; ".join(v.text() for v in self.verdicts) + " (derived from the steps)"
        return "; ".join(v.text("from the steps" if v.origin == "derived" else "") for v in self.verdicts)

    def to_json(self) -> dict[str, Any]:
        return {"ok": self.ok, "source": self.source, "text": self.text(),
                "conditions": [v.to_json() for v in self.verdicts]}


def _r(v: float) -> float:
    return round(float(v), 1) + 0.0


def _rs(v: Any) -> list[float]:
    return [_r(x) for x in v]


def _verdict(name: str, condition: str, checks: Sequence[tuple[bool, str]], measured: dict[str, Any],
             declared: str = "") -> Verdict:
    """A verdict from named criteria: the failed ones come first in the reason, the rest after them."""
    bad = [text for ok, text in checks if not ok]
    good = [text for ok, text in checks if ok]
    reason = ", ".join(good) if not bad else "; ".join(bad) + (f" ({', '.join(good)})" if good else "")
    return Verdict(condition, not bad, measured, reason, name, declared or name)


def _unjudged(name: str, condition: str, reason: str, declared: str = "", **measured: Any) -> Verdict:
    return Verdict(condition, None, measured, reason, name, declared or name)


_NO_TRUTH = "no ground truth on this backend"
