"""RETREAT_Z: straight up by a distance, never above the workspace ceiling.

An object grasped from under an overhang (see APPROACH_OBJECT) is first lifted a little and drawn out
along the direction the approach noted, slowly, before it rises.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from arrc_bt.actions._params import SPEED
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.lifecycle import Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def retreat_z(ex: CellExecutor, step: Step) -> Script:
    """Rise straight up (after drawing a held object out from under an overhang)."""
    yield from _extract(ex, step)
    goal = ex.tcp()
    want = goal[2, 3] + step.params["distance_mm"]
    goal[2, 3] = min(want, ex.ceiling_z_mm)
    if want > goal[2, 3]:
        ex.context.events.emit("retreat_capped", wanted_z_mm=round(want, 1), z_mm=round(goal[2, 3], 1))
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"retreat {step.params['distance_mm']:g} mm")


def _extract(ex: CellExecutor, step: Step) -> Script:
    held = ex.held
    if not held or ex.state.target(held).overhang is None:
        return
    out, ex.state.target(held).overhang = ex.state.target(held).overhang, None
    d = ex.settings
    slow = min(step.params["speed_mm_s"], d.overhang_speed_mm_s)
    lift = ex.tcp()
    lift[2, 3] += d.overhang_lift_mm
    yield from ex.move(ex.gated_line(lift, slow), "lift clear of the table")
    slide = ex.tcp()
    slide[:2, 3] += out * d.overhang_extract_mm
    ex.context.events.emit("extract", target=held, direction=[round(float(v), 3) for v in out],
                           distance_mm=d.overhang_extract_mm)
    yield from ex.move(ex.gated_line(slide, slow), f"draw {held} out from under the overhang")


ACTION = ActionDef(
    "RETREAT_Z", "Move straight up by a distance (never above the workspace ceiling).",
    common(distance_mm=Param("number", "how far to rise", "mm", "plan_bounds.retreat_mm",
                             default_key="defaults.retreat_mm", limit="limits.max_single_move_mm"),
           speed_mm_s=SPEED),
    retreat_z)
