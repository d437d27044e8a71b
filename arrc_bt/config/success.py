"""``config/success.yaml``: the thresholds success conditions are judged with, and how far a declaration may move them.

A plan may set a condition's threshold (a tolerance, a gap) only inside the range this file gives, so that a
plan cannot grade itself leniently; the file, not the code, is where a reviewer reads both. The vocabulary of
conditions itself (their arguments, kinds and meaning) is :mod:`arrc_bt.success.conditions`, which reads its
numbers from here (:meth:`SuccessSettings.section`).

Library callers that judge without a loaded config get the shipped file's values (:func:`shipped`), read
once, so that there is one source of them.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

from arrc_bt import defaults
from arrc_bt.config.loader import load_dataclass


@dataclass(frozen=True)
class Threshold:
    """One numeric argument of a condition.

    Attributes:
        default: the value judged with when a declaration does not set it; None only where the value comes from
            the plan instead (a hover height from the approach step).
        min: the lowest value a declaration may set (inclusive).
        max: the highest value a declaration may set (inclusive).
    """

    default: float | None
    min: float
    max: float

    def check(self) -> list[tuple[str, str]]:
        if self.min > self.max:
            return [("max", f"min {self.min:g} > max {self.max:g}")]
        if self.default is not None and not self.min <= self.default <= self.max:
            return [("default", f"{self.default:g} is outside its own range [{self.min:g}, {self.max:g}]")]
        return []


def _need_defaults(section: object, *names: str) -> list[tuple[str, str]]:
    return [(f"{n}.default", "must be a number: a declaration may leave this threshold out")
            for n in names if getattr(section, n).default is None]


@dataclass(frozen=True)
class InsideThresholds:
    """``inside``: how far inside the container's inner edges the centre of mass must be."""

    margin_mm: Threshold

    def check(self) -> list[tuple[str, str]]:
        return _need_defaults(self, "margin_mm")


@dataclass(frozen=True)
class RestingOnThresholds:
    """``resting_on`` (and ``placed`` on a surface): the gap to the top face, the tilt, the edge margin."""

    gap_mm: Threshold
    max_tilt_deg: Threshold
    margin_mm: Threshold

    def check(self) -> list[tuple[str, str]]:
        return _need_defaults(self, "gap_mm", "max_tilt_deg", "margin_mm")


@dataclass(frozen=True)
class ToleranceThresholds:
    """A condition with one distance tolerance (``at_pose``, ``seen``, ``at_home``, ``tcp_at``)."""

    tolerance_mm: Threshold

    def check(self) -> list[tuple[str, str]]:
        return _need_defaults(self, "tolerance_mm")


@dataclass(frozen=True)
class HoveringThresholds:
    """``hovering``: the height (default: the plan's approach height), the tolerance and the dwell."""

    height_mm: Threshold
    tolerance_mm: Threshold
    dwell_s: Threshold

    def check(self) -> list[tuple[str, str]]:
        return _need_defaults(self, "tolerance_mm", "dwell_s")


@dataclass(frozen=True)
class HoldingThresholds:
    """``holding``: how far above the table the held object's lowest point must be."""

    min_lift_mm: Threshold

    def check(self) -> list[tuple[str, str]]:
        return _need_defaults(self, "min_lift_mm")


@dataclass(frozen=True)
class SuccessSettings:
    """``config/success.yaml``: per condition, each threshold's default and the range a declaration may set.

    Attributes:
        xyz_mm: (min, max) of every coordinate a declaration names (``at_pose``, ``tcp_at``).
        max_labels: the most objects one ``seen`` condition may list.
        inside, resting_on, at_pose, seen, hovering, holding, at_home, tcp_at: the thresholds of each condition
            (``placed`` takes those of ``inside`` / ``resting_on``; ``released`` has none).
    """

    xyz_mm: tuple[float, float]
    max_labels: int
    inside: InsideThresholds
    resting_on: RestingOnThresholds
    at_pose: ToleranceThresholds
    seen: ToleranceThresholds
    hovering: HoveringThresholds
    holding: HoldingThresholds
    at_home: ToleranceThresholds
    tcp_at: ToleranceThresholds

    def check(self) -> list[tuple[str, str]]:
        problems = []
        if self.xyz_mm[0] >= self.xyz_mm[1]:
            problems.append(("xyz_mm", f"min {self.xyz_mm[0]:g} must be below max {self.xyz_mm[1]:g}"))
        if self.max_labels < 1:
            problems.append(("max_labels", f"must be >= 1, got {self.max_labels}"))
        return problems

    def section(self, condition: str) -> dict[str, Threshold]:
        """The thresholds of one condition section of the file by argument name (empty: none, or not a section)."""
        value = getattr(self, condition, None)
        if not dataclasses.is_dataclass(value):
            return {}
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}


@functools.cache
def shipped() -> SuccessSettings:
    """The values of the shipped ``config/success.yaml``, for callers that judge without a loaded config."""
    return load_dataclass(SuccessSettings, defaults.config_dir() / "success.yaml")
