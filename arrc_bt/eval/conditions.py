"""The evaluation's conditions as data: what each changes in a run, and what its run record must show.

A condition is a set of changes to :class:`arrc_bt.pipeline.RunOptions` (retrieval off, no replans, caps off,
ablation switches, injected faults, the scripted baseline's plan and nominal poses). Each also says how its run
record proves it held (:func:`check_record`), so a comparison between conditions is a comparison of what really
ran, not of labels: every trial row carries the result of that check, and the tests assert it on real records.

Fault conditions take a rate: ``camera-dropout:0.2`` (see ``sim/faults.py`` for what a rate means per fault).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from arrc_bt.actions.approach_object import NO_VISION_GATING
from arrc_bt.compiler import NO_ARC_FALLBACK
from arrc_bt.eval.nominal import NOMINAL_POSES

FAULTS = ("camera-dropout", "gripper-slip", "arm-fault")
DEFAULT_FAULT_RATE = 0.2


class ConditionError(ValueError):
    """An unknown condition or a bad rate (the message names the value and the known conditions)."""


@dataclass(frozen=True)
class Condition:
    """One condition of an evaluation.

    Attributes:
        name: as given to ``--condition`` (fault conditions with their rate, ``camera-dropout:0.2``).
        doc: one line for ``arrc eval --help`` and the report.
        options: RunOptions fields it sets.
        ablations: switches added to ``RunOptions.ablations`` (read by the compiler and the actions).
        faults: injected faults ``(kind, rate)``.
        scripted: runs the task's scripted plan (no planner) on nominal poses (no perception).
        sim_only: refused on a hardware backend.
        plan_only: also meaningful for ``plan-only`` (planning without a cell).
    """

    name: str
    doc: str
    options: dict[str, Any] = field(default_factory=dict)
    ablations: frozenset[str] = frozenset()
    faults: tuple[tuple[str, float], ...] = ()
    scripted: bool = False
    sim_only: bool = False
    plan_only: bool = False

    def run_options(self) -> dict[str, Any]:
        """The RunOptions fields this condition sets (the trial adds the plan file for ``scripted``)."""
        out = dict(self.options)
        if self.ablations:
            out["ablations"] = self.ablations
        if self.faults:
            out["faults"] = self.faults
        return out


_FIXED = {
    "baseline": Condition("baseline", "the system as shipped", plan_only=True),
    "rag-off": Condition("rag-off", "plan without retrieval (generic defaults)", {"rag": False}, plan_only=True),
    "no-vision-gating": Condition("no-vision-gating", "approach without re-observing from the hover pose",
                                  ablations=frozenset({NO_VISION_GATING})),
    "no-arc-fallback": Condition("no-arc-fallback", "scans compiled without the arc branch",
                                 ablations=frozenset({NO_ARC_FALLBACK})),
    "no-replan": Condition("no-replan", "no replanning after a runtime failure", {"max_replans": 0}),
    "safety-caps-off": Condition("safety-caps-off", "rate caps loosened (simulation only): what the caps cost in time",
                                 {"caps_off": True}, sim_only=True),
    "scripted": Condition("scripted", "the task's fixed plan on the scene file's nominal poses: no perception, "
                          "no planner", {"rag": False}, ablations=frozenset({NOMINAL_POSES}), scripted=True),
}


def known() -> list[str]:
    return [*_FIXED, *(f"{f}:RATE" for f in FAULTS)]


def parse(text: str) -> Condition:
    """The condition named ``text`` (``baseline``, ``rag-off``, ..., ``camera-dropout:0.2``).

    Raises:
        ConditionError: unknown name, or a rate that is not a number in [0, 1].
    """
    name, _, rate_text = text.strip().partition(":")
    if name in _FIXED and not rate_text:
        return _FIXED[name]
    if name not in FAULTS:
        raise ConditionError(f"--condition {text!r}: unknown (known: {', '.join(known())})")
    try:
        rate = float(rate_text) if rate_text else DEFAULT_FAULT_RATE
    except ValueError:
        raise ConditionError(f"--condition {text!r}: rate {rate_text!r} is not a number") from None
    if not 0.0 <= rate <= 1.0:
        raise ConditionError(f"--condition {text!r}: rate {rate:g} outside [0, 1]")
    return Condition(f"{name}:{rate:g}", f"{name} injected at rate {rate:g} (sim/faults.py)",
                     faults=((name, rate),), sim_only=True)


# ------------------------------------------------------------------------------ what the record must show


def _events(folder: Path) -> list[dict[str, Any]]:
    path = folder / "events.jsonl"
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _retrieved(summary: dict[str, Any]) -> list[str]:
    return [h for call in summary.get("planning", {}).get("calls", []) for h in call.get("retrieved", [])]


def _observes_during(events: list[dict[str, Any]], action: str) -> tuple[int, int]:
    """(steps of ``action`` run, observe events while one was running)."""
    runs = looks = 0
    inside = False
    for e in events:
        if e.get("event") == "action_start" and e.get("action") == action:
            runs, inside = runs + 1, True
        elif e.get("event") == "action_end" and e.get("action") == action:
            inside = False
        elif inside and e.get("event") == "observe":
            looks += 1
    return runs, looks


def _check_baseline(s: dict, folder: Path, c: Condition) -> list[str]:
    return [] if not s.get("ablations") and s.get("rag") else [f"ablations {s.get('ablations')} rag {s.get('rag')}"]


def _check_rag_off(s: dict, folder: Path, c: Condition) -> list[str]:
    out = [] if s.get("rag") is False else ["summary rag is not false"]
    return out + ([f"retrieved {_retrieved(s)}"] if _retrieved(s) else [])


def _check_no_gating(s: dict, folder: Path, c: Condition) -> list[str]:
    runs, looks = _observes_during(_events(folder), "APPROACH_OBJECT")
    return [f"{looks} observations during {runs} approaches"] if looks else []


def _check_no_arc(s: dict, folder: Path, c: Condition) -> list[str]:
    snaps = folder / "snapshots.txt"
    text = snaps.read_text(encoding="utf-8") if snaps.is_file() else ""
    ran = [e for e in _events(folder) if e.get("action") == "SCAN_ARC"]
    return ["the tree has an arc scan"] if "SCAN_ARC" in text or ran else []


def _check_no_replan(s: dict, folder: Path, c: Condition) -> list[str]:
    ok = s.get("max_replans") == 0 and s.get("replans") == 0 and s.get("plan_versions", 0) <= 1
    return [] if ok else [f"max_replans {s.get('max_replans')}, replans {s.get('replans')}"]


def _check_caps_off(s: dict, folder: Path, c: Condition) -> list[str]:
    return [] if s.get("safety", {}).get("caps_off") is True else ["safety report says caps on"]


def _check_scripted(s: dict, folder: Path, c: Condition) -> list[str]:
    out = []
    if s.get("planner") != "plan-file" or s.get("planning", {}).get("calls"):
        out.append(f"a planner ran ({s.get('planner')}, {len(s.get('planning', {}).get('calls', []))} calls)")
    if s.get("perception") != "NominalPerception":
        out.append(f"perception {s.get('perception')}")
    return out + ([f"retrieved {_retrieved(s)}"] if _retrieved(s) else [])


def _check_faults(s: dict, folder: Path, c: Condition) -> list[str]:
    rates = (s.get("faults") or {}).get("rates", {})
    return [] if rates == dict(c.faults) else [f"injected {rates}, asked for {dict(c.faults)}"]


_CHECKS: dict[str, Callable[[dict, Path, Condition], list[str]]] = {
    "baseline": _check_baseline, "rag-off": _check_rag_off, "no-vision-gating": _check_no_gating,
    "no-arc-fallback": _check_no_arc, "no-replan": _check_no_replan, "safety-caps-off": _check_caps_off,
    "scripted": _check_scripted,
}


def check_record(condition: Condition, folder: Path) -> list[str]:
    """What in the run record at ``folder`` contradicts ``condition`` (empty: it held)."""
    path = folder / "summary.json"
    if not path.is_file():
        return [f"{path}: no summary"]
    summary = json.loads(path.read_text(encoding="utf-8"))
    check = _check_faults if condition.faults else _CHECKS[condition.name]
    return check(summary, folder, condition)
