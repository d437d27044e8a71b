"""The boundary rule: what "inside a bound" means, stated once for the validator, the gates and the monitor.

Three layers judge the same workspace box (``limits.workspace_mm``) and the same floor: the plan validator
(:mod:`arrc_bt.plan`, whose schema takes its ranges from :func:`commanded_range`), the safety gates before a
motion (:mod:`arrc_bt.safety.gates`) and the runtime monitor on every tick (:mod:`arrc_bt.safety.monitor`).
If each had its own idea of the edge, a plan could validate and pass its gate, then be stopped as a violation
by the monitor once the arm got there. So there is one rule, here:

- **Bounds are closed.** A point exactly on a face is inside.
- **A commanded point** (a number in a plan, the target a gate is asked to move to) must lie in ``[lo, hi]``
  (up to :data:`ROUNDING_MM`, floating-point rounding of a computed pose, far below anything physical).
- **A realised point** (a sampled point of a planned trajectory, which is forward kinematics of joints that
  inverse kinematics found to 0.05 mm; the measured TCP, which the servo loop settles near its setpoint)
  may lie up to ``limits.boundary_tolerance_mm`` past a face. That tolerance is the one allowance between
  what was commanded and what the arm does; nothing else widens a bound.

So a target on a face validates, passes its gate and is not a violation when the arm arrives; one a hair past
the face fails validation and its gate, and the arm straying more than the tolerance past it is a violation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from arrc_bt.config import Config

#: Floating-point rounding allowed on a commanded point (mm): a pose computed from a face value may land
#: 1e-13 mm past it. Not a tolerance: nothing a plan or an operator writes can use it.
ROUNDING_MM = 1e-6

#: The least ``limits.boundary_tolerance_mm`` may be (mm): a sampled trajectory point sits up to the IK
#: tolerance (0.05 mm) off the exact path, so a smaller allowance would refuse a path ending on a face.
MIN_TOLERANCE_MM = 0.1

AXES = ("x", "y", "z")


def allowance(config: Config, realised: bool) -> float:
    """How far past a face a point may lie: :data:`ROUNDING_MM` if commanded, the config's tolerance if realised."""
    return float(config.robot.limits.boundary_tolerance_mm) if realised else ROUNDING_MM


def excess(value: float, lo: float, hi: float) -> float:
    """How far ``value`` lies outside the closed interval ``[lo, hi]`` (0 inside or on a face)."""
    return max(lo - value, value - hi, 0.0)


def inside(value: float, lo: float, hi: float, allowed: float = ROUNDING_MM) -> bool:
    """The rule for one number: inside ``[lo, hi]``, faces included, up to ``allowed`` past a face."""
    return math.isfinite(value) and excess(value, lo, hi) <= allowed


def commanded_range(lo: float, hi: float) -> tuple[float, float]:
    """The inclusive ``(minimum, maximum)`` a schema states for a commanded number bounded by ``[lo, hi]``.

    JSON Schema's ``minimum``/``maximum`` are inclusive, which is :func:`inside` for a commanded value.
    """
    return float(lo), float(hi)


@dataclass(frozen=True)
class Breach:
    """A point past a face of the workspace box: which axis, the value, the face, which side, by how much."""

    axis: str
    value: float
    bound: float
    side: str          # "below" or "above"
    by_mm: float

    @property
    def key(self) -> str:
        return f"workspace_mm.{self.axis}"

    def text(self, what: str) -> str:
        """``target x 149.9 mm is below workspace x min 150.0 mm`` (enough digits to tell it from the face)."""
        face = "min" if self.side == "below" else "max"
        return (f"{what} {self.axis} {_mm(self.value, self.bound)} mm is {self.side} workspace {self.axis} {face} "
                f"{self.bound:.1f} mm")


def _mm(value: float, bound: float) -> str:
    for digits in (1, 2, 3, 4, 6):
        text = f"{value:.{digits}f}"
        if float(text) != round(bound, digits):
            return text
    return repr(float(value))


def workspace_breach(xyz_mm: Any, config: Config, realised: bool = False) -> Breach | None:
    """The worst face ``xyz_mm`` lies past, beyond what the rule allows, or None when it is inside.

    Args:
        xyz_mm: a TCP position in the base frame (mm).
        config: the cell's configuration (``limits.workspace_mm``, ``limits.boundary_tolerance_mm``).
        realised: True for a sampled or measured point (the tolerance applies), False for a commanded one.
    """
    ws = config.robot.limits.workspace_mm
    allowed = allowance(config, realised)
    worst: Breach | None = None
    for axis, v, (lo, hi) in zip(AXES, xyz_mm, (ws.x, ws.y, ws.z)):
        v = float(v)
        by = excess(v, lo, hi)
        if inside(v, lo, hi, allowed) or (worst is not None and by <= worst.by_mm):
            continue
        worst = Breach(axis, v, lo if v < lo else hi, "below" if v < lo else "above", by if math.isfinite(v)
                       else math.inf)
    return worst


def floor_breach(lowest_z_mm: float, floor_z_mm: float, config: Config, realised: bool = False) -> float | None:
    """How far a lowest point lies below a floor beyond what the rule allows (mm), or None when it is clear."""
    if inside(float(lowest_z_mm), float(floor_z_mm), math.inf, allowance(config, realised)):
        return None
    return float(floor_z_mm) - float(lowest_z_mm)
