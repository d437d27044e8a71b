"""The vocabulary of success conditions: each condition's arguments, their kinds, and which way is stricter.

This table is the single description of a condition: the plan schema, the declaration checker and the
judges all read it, so a condition is added here and nowhere else. Its numbers (each threshold's default and
the range a declaration may set it within) are data, in ``config/success.yaml``
(:class:`arrc_bt.config.SuccessSettings`); :func:`thresholds` puts the two together.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from arrc_bt.config.success import SuccessSettings, Threshold, shipped


@dataclass(frozen=True)
class Arg:
    """One argument of a condition.

    Attributes:
        kind: ``label`` (an object label), ``labels`` (a list of them), ``xyz`` (three numbers, mm) or
            ``number`` (its default and range in ``config/success.yaml``).
        doc: what it means.
        required: whether a declaration must give it; optional numbers take their default from the settings.
        unit: printed in error messages.
        stricter: for a threshold, which way is stricter, ``"lower"`` (a tolerance) or ``"higher"`` (a margin):
            a plan's declaration may move it only that way from what its steps establish. None: the argument says
            what the condition is about (a label, a position, a hover height), not how leniently it is judged.
    """

    kind: str
    doc: str
    required: bool = True
    unit: str = ""
    stricter: str | None = None


#: Surface names that are not objects of the library but can be placed on.
TABLE = "table"
#: Placeholders a task template may use for labels.
ROLES = ("$target", "$destination", "$held")


def _num(doc: str, stricter: str | None, unit: str = "mm") -> Arg:
    return Arg("number", doc, False, unit, stricter)


def _tolerance(doc: str) -> Arg:
    return _num(doc, "lower")


ARGS: dict[str, dict[str, Arg]] = {
    "inside": {
        "object": Arg("label", "the object that must be inside"),
        "container": Arg("label", "the container (a spec with 'container')"),
        "margin_mm": _num("how far inside the inner edges the centre of mass must be", "higher"),
    },
    "resting_on": {
        "object": Arg("label", "the object that must rest on the surface"),
        "surface": Arg("label", "the object (or 'table') whose top face it rests on"),
        "gap_mm": _tolerance("how far the lowest point may be above or below the top face"),
        "max_tilt_deg": _num("how far the object and the surface may tilt from upright", "lower", "deg"),
        "margin_mm": _num("how far inside the top face's edges the centre of mass must be", "higher"),
    },
    "placed": {
        "object": Arg("label", "the object that was placed"),
        "on": Arg("label", "where: a container (judged as inside) or a surface (judged as resting_on)"),
        "margin_mm": _num("as for inside / resting_on", "higher"),
        "gap_mm": _tolerance("as for resting_on (a surface only)"),
        "max_tilt_deg": _num("as for resting_on (a surface only)", "lower", "deg"),
    },
    "at_pose": {
        "object": Arg("label", "the object"),
        "xyz_mm": Arg("xyz", "where its frame origin must be, robot base frame", unit="mm"),
        "tolerance_mm": _tolerance("how far from xyz_mm it may be"),
    },
    "seen": {
        "objects": Arg("labels", "the objects that must have been observed"),
        "tolerance_mm": _tolerance("how far the estimate may be from the true tag position"),
    },
    "hovering": {
        "object": Arg("label", "the object hovered over"),
        "height_mm": _num("TCP height above the grasp point (default: the plan's approach hover_mm)", None),
        "tolerance_mm": _tolerance("how far from the hover point the TCP may be"),
        "dwell_s": _num("how long the TCP must stay within tolerance (judged on the trace)", "higher", "s"),
    },
    "holding": {
        "object": Arg("label", "the object held"),
        "min_lift_mm": _num("how far above the table its lowest point must be", "higher"),
    },
    "released": {
        "object": Arg("label", "the object let go (default: every object)", required=False),
    },
    "at_home": {
        "tolerance_mm": _tolerance("how far from the home TCP position the TCP may be"),
    },
    "tcp_at": {
        "xyz_mm": Arg("xyz", "TCP position, robot base frame", unit="mm"),
        "tolerance_mm": _tolerance("how far from xyz_mm the TCP may be"),
    },
}

#: conditions judged on the measured TCP alone (a later arm move undoes them when derived from steps)
TCP_CONDITIONS = ("at_home", "tcp_at")

Declaration = Mapping[str, Mapping[str, Any]]


def _placed(settings: SuccessSettings) -> dict[str, Threshold]:
    """``placed`` is judged as ``inside`` or ``resting_on``: a margin must lie in both ranges; the margin's default
    is left to the one it is judged as (None here), the gap and tilt are those of ``resting_on``."""
    inside, rest = settings.section("inside")["margin_mm"], settings.section("resting_on")
    margin = Threshold(None, max(inside.min, rest["margin_mm"].min), min(inside.max, rest["margin_mm"].max))
    return {"margin_mm": margin, "gap_mm": rest["gap_mm"], "max_tilt_deg": rest["max_tilt_deg"]}


def _table(name: str, settings: SuccessSettings) -> dict[str, Threshold]:
    return _placed(settings) if name == "placed" else settings.section(name)


#: settings classes whose sections were found to match :data:`ARGS` (the keys depend on the class, not the values)
_MATCHING: set[type] = set()


def _check_vocabulary(settings: SuccessSettings) -> None:
    """Every condition's thresholds are exactly its numeric arguments; checked once per settings class."""
    if type(settings) in _MATCHING:
        return
    for name, args in ARGS.items():
        table = _table(name, settings)
        numbers = {a for a, arg in args.items() if arg.kind == "number"}
        if set(table) != numbers:
            raise ValueError(f"success settings for {name!r} have thresholds {sorted(table)}, the condition has "
                             f"{sorted(numbers)}")
    _MATCHING.add(type(settings))


def thresholds(name: str, settings: SuccessSettings | None = None) -> dict[str, Threshold]:
    """The numeric arguments of condition ``name`` with their defaults and ranges.

    Args:
        name: a condition of :data:`ARGS`.
        settings: the loaded ``config/success.yaml`` (default: the shipped file's values).

    Raises:
        KeyError: ``name`` is not a condition.
        ValueError: the settings lack a threshold the vocabulary has, or the other way round (a
            :class:`SuccessSettings` out of step with :data:`ARGS` is a programming error).
    """
    if name not in ARGS:
        raise KeyError(name)
    settings = shipped() if settings is None else settings
    _check_vocabulary(settings)
    return _table(name, settings)


def coordinate_bounds(settings: SuccessSettings | None = None) -> tuple[float, float]:
    """(min, max) of every coordinate a declaration names, mm."""
    return tuple((shipped() if settings is None else settings).xyz_mm)  # type: ignore[return-value]


def max_labels(settings: SuccessSettings | None = None) -> int:
    """The most objects one ``seen`` condition may list."""
    return (shipped() if settings is None else settings).max_labels
