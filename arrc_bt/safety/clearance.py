"""The hover floor: the lowest hover above an object's grasp point at which the gripper cannot touch it.

A hover height is not a round number to stay above: it is geometry. At a hover ``h`` above the grasp point
(the TCP, which sits at the pads' centre, ``h`` above where it will grasp), the finger tips reach
``gripper.finger_below_tcp_mm`` further down. The fingers clear the object

- **over its top** when the tips are above its highest point: ``h >= top - grasp height + finger_below``
  (the paper's 30 mm is exactly this for the screwdriver: 40 - 24 + 14);
- **around it** when the jaws are open wide enough to straddle everything the tips reach down to: every
  part of the object that does not fit between the open jaws (its extent across the jaw axis, plus
  ``executor.jaw_margin_mm``, the margin the descent also asks for) must lie below the tips.

The floor is the lower of the two (the second needs a known jaw opening: a plan's earlier OPEN_GRIPPER for
the validator, the measured width for the approach itself), so the validator and the approach judge a hover
by the same numbers, from ``config/gripper/`` and ``config/objects.yaml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from arrc_bt.objects import ObjectSpec, PartSpec

#: Points on a cylinder part's rim used to find its extent across the jaws (exact to 0.2 % of its radius).
_RIM_POINTS = 36


@dataclass(frozen=True)
class HoverFloor:
    """The lowest hover (mm above the grasp point) at which the gripper clears one object, and why."""

    label: str
    floor_mm: float                 # the floor with the jaw opening given (over the top when none is known)
    over_top_mm: float              # the tips clear the object's top from this hover
    straddle_mm: float | None       # with the given jaws open, the tips clear every part too wide for them
    jaw_mm: float | None            # the jaw opening judged with (None: unknown, taken as closed)
    top_above_grasp_mm: float
    finger_below_mm: float
    open_floor_mm: float | None = None    # the floor with the jaws fully open (a hint when they are not known)

    def problem(self, hover_mm: float) -> str | None:
        """Why ``hover_mm`` is too low, or None (the floor is inclusive: a hover on it is allowed)."""
        if hover_mm >= self.floor_mm - 1e-6:
            return None
        over = (f"{self.over_top_mm:g} mm, where the finger tips ({self.finger_below_mm:g} mm below the TCP, "
                f"gripper.finger_below_tcp_mm) clear the {self.label}'s top ({self.top_above_grasp_mm:g} mm above "
                f"its grasp point, config/objects.yaml)")
        if self.jaw_mm is None:
            jaws = "the jaw opening is not known here (no OPEN_GRIPPER earlier in the plan)" + (
                f"; with the jaws opened fully first, {self.open_floor_mm:g} mm" if self.open_floor_mm is not None
                else "")
        elif self.straddle_mm is None:
            jaws = f"the jaws open {self.jaw_mm:g} mm cannot straddle it"
        else:
            jaws = f"with the jaws open {self.jaw_mm:g} mm, {self.straddle_mm:g} mm"
        return f"hover_mm {hover_mm:g} is below {self.floor_mm:g} mm for the {self.label}: at least {over}; {jaws}"


def _rim(part: PartSpec) -> np.ndarray:
    """Points bounding a part in the object frame: a box's corners, a cylinder's two rims."""
    if part.shape != "cylinder":
        return part.corners_mm()
    d, h = part.size_mm
    a = np.linspace(0.0, 2 * math.pi, _RIM_POINTS, endpoint=False)
    ring = np.c_[d / 2 * np.cos(a), d / 2 * np.sin(a)]
    local = np.r_[np.c_[ring, np.full(len(a), -h / 2)], np.c_[ring, np.full(len(a), h / 2)]]
    T = part.transform()
    return local @ T[:3, :3].T + T[:3, 3]


def hover_floor(label: str, spec: ObjectSpec, finger_below_mm: float, jaw_mm: float | None,
                jaw_margin_mm: float, open_mm: float | None = None) -> HoverFloor | None:
    """The hover floor of ``spec`` (None when it has no grasp hint: the approach refuses it anyway).

    Args:
        label: the object's label (for the message).
        spec: its geometry and grasp hint.
        finger_below_mm: how far the finger tips reach past the TCP (``gripper.finger_below_tcp_mm``).
        jaw_mm: the jaw opening during the approach, or None when it is not known (judged as closed).
        jaw_margin_mm: how much wider than a part the jaws must be to pass it (``executor.jaw_margin_mm``).
        open_mm: the jaws' full opening (``gripper.stroke_mm`` max): with ``jaw_mm`` unknown, the floor they
            would give is reported as a hint.
    """
    if spec.grasp is None or spec.tag is None:
        return None
    grasp = spec.grasp_in_object()
    to_grasp = np.linalg.inv(grasp)
    grasp_z = float(grasp[2, 3])
    top = spec.height_mm() - grasp_z
    over_top = max(0.0, top + finger_below_mm)

    def straddle(jaws: float | None) -> float | None:
        """The lowest hover with the jaws open ``jaws`` around the object (None: they cannot straddle it)."""
        if jaws is None or jaws <= jaw_margin_mm:
            return None
        half = (jaws - jaw_margin_mm) / 2.0
        too_wide = []
        for part in spec.all_parts():
            pts = _rim(part)
            across = (pts @ to_grasp[:3, :3].T + to_grasp[:3, 3])[:, 1]      # the jaws close along TCP y
            if float(np.max(np.abs(across))) > half + 1e-6:
                too_wide.append(float(pts[:, 2].max()) - grasp_z)
        return round(max([0.0, *(t + finger_below_mm for t in too_wide)]), 3)

    around = straddle(jaw_mm)
    floor = over_top if around is None else min(over_top, around)
    hint = straddle(open_mm) if jaw_mm is None else None
    return HoverFloor(label, round(floor, 3), round(over_top, 3), around, jaw_mm, round(top, 3), finger_below_mm,
                      None if hint is None else min(hint, round(over_top, 3)))
