"""APPROACH_OBJECT: go to the hover pose above the grasp, look again, correct if the object moved.

This is the vision gate: the descent that follows uses the estimate confirmed from the hover pose, kept in
the task state as the target's grasp pose.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions._params import HOVER, SPEED, target
from arrc_bt.actions.registry import ActionDef, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step
    from arrc_bt.world import ObjectEstimate


def approach_object(ex: CellExecutor, step: Step) -> Script:
    """Hover above the target, look, and accept the estimate once it holds still (or the tag is hidden)."""
    label, hover, speed = step.target, step.params["hover_mm"], step.params["speed_mm_s"]
    d = ex.settings
    for attempt in range(d.approach_attempts):
        est = ex.require(label)
        goal = ex.grasp_pose(label, est)
        goal[2, 3] += hover
        yield from ex.travel_above(goal, speed, f"hover {hover:g} mm above {label}")
        seen = yield from _look(ex, label)
        if not any(o.label == label for o in seen):
            _accept_unconfirmed(ex, label, est)
            return
        after = ex.require(label)
        drift = float(np.linalg.norm(after.position[:2] - est.position[:2]))
        if drift <= d.approach_tolerance_mm:
            _keep(ex, label, after)
            return
        ex.context.events.emit("approach_correction", target=label, drift_mm=round(drift, 2), attempt=attempt + 1)
    raise ActionFailed(f"'{label}' kept moving between observations (> {d.approach_tolerance_mm:g} mm)",
                       FailureKind.FAILED)


def _look(ex: CellExecutor, label: str) -> Any:
    """One look from the hover pose; a moved object is "disputed" until consistent frames confirm the move."""
    d = ex.settings
    seen = yield from ex.observe(d.approach_look_s)
    for _ in range(d.dispute_looks):
        known = ex.world.estimate(label, ex.now())
        if known is None or not known.disputed:
            break
        seen = yield from ex.observe(d.settle_look_s)
    return seen


def _keep(ex: CellExecutor, label: str, est: ObjectEstimate) -> None:
    state = ex.state.target(label)
    state.grasp = ex.grasp_pose(label, est)
    state.pose = ex.object_pose(label, est)


def _accept_unconfirmed(ex: CellExecutor, label: str, est: ObjectEstimate) -> None:
    """Occluded from above (a tag under an overhang, seen only obliquely): descend on the estimate that was
    fresh when the approach began, say so in the record, and note how to draw the object out after the grasp.

    Something overhangs the tag while the grasp point is reachable from above: after the grasp the object is
    drawn out tag-end last (along tag -> grasp point) before it rises; when the two coincide, back along the
    line of sight that did see the tag, which is free space.
    """
    ex.context.events.emit("approach_unconfirmed", target=label, estimate_age_s=round(ex.now() - est.last_seen, 2),
                           reason="target not visible from the hover pose")
    _keep(ex, label, est)
    state = ex.state.target(label)
    assert state.grasp is not None
    out = state.grasp[:2, 3] - est.position[:2]
    if np.linalg.norm(out) < ex.settings.overhang_coincide_mm and state.seen_from is not None:
        out = np.asarray(state.seen_from[:2], dtype=float) - est.position[:2]
    if np.linalg.norm(out) > 1e-6:
        state.overhang = out / np.linalg.norm(out)


def _hovering(step: Step, held: str | None) -> dict[str, Any] | None:
    """The TCP held still hover_mm above the target's grasp point (hovering; the judge's own tolerance)."""
    return {"hovering": {"object": step.target, "height_mm": step.params["hover_mm"]}}


ACTION = ActionDef(
    "APPROACH_OBJECT", "Move above an observed object to its hover pose and re-observe it.",
    common(target=target("object to approach"), hover_mm=HOVER, speed_mm_s=SPEED),
    approach_object, success=_hovering)
