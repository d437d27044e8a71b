"""APPROACH_OBJECT: go to the hover pose above the grasp, look again, correct if the object moved.

This is the vision gate: the descent that follows uses the estimate confirmed from the hover pose, kept in
the task state as the target's grasp pose.
"""

from __future__ import annotations

from dataclasses import replace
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

#: The evaluation ablation (``arrc eval --condition no-vision-gating``): hover without looking again.
NO_VISION_GATING = "no-vision-gating"


def approach_object(ex: CellExecutor, step: Step) -> Script:
    """Hover above the target, look, and accept the estimate once it holds still (or the tag is hidden)."""
    label, hover, speed = step.target, step.params["hover_mm"], step.params["speed_mm_s"]
    _check_hover(ex, label, hover)
    d = ex.settings
    for attempt in range(d.approach_attempts):
        est = ex.require(label)
        goal = ex.grasp_pose(label, est)
        goal[2, 3] += hover
        yield from ex.travel_above(goal, speed, f"hover {hover:g} mm above {label}")
        if NO_VISION_GATING in ex.context.ablations:      # the evaluation ablation: descend on the scan's estimate
            ex.context.events.emit("approach_ungated", target=label, reason="ablation no-vision-gating")
            _keep(ex, label, est)
            return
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


def _check_hover(ex: CellExecutor, label: str, hover: float) -> None:
    """Refuse a hover below the geometric floor for the jaws as they are now (the validator judged the plan by
    the same floor with the opening its steps leave: :func:`arrc_bt.safety.clearance.hover_floor`)."""
    from arrc_bt.safety.clearance import hover_floor

    jaws = float(ex.cell.gripper.state().width_mm)
    floor = hover_floor(label, ex.spec(label), ex.config.gripper.finger_below_tcp_mm, jaws, ex.settings.jaw_margin_mm)
    problem = floor.problem(hover) if floor is not None else None
    if problem:
        raise ActionFailed(problem, FailureKind.REFUSED)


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


#: The hover's bound is the config range; its floor is geometric, per object and jaw opening (stated here, so
#: ``arrc actions`` and the prompt say it): :mod:`arrc_bt.safety.clearance`.
HOVER_ABOVE_OBJECT = replace(HOVER, bound_key="plan_bounds.approach_hover_mm", doc=(
    "height of the hover pose above the object's grasp point, at least where the gripper clears the object: "
    "the finger tips (gripper.finger_below_tcp_mm below the TCP) above its top (config/objects.yaml), or, "
    "with the jaws opened first wider than the object by executor.jaw_margin_mm, above every part too wide "
    "for them"))

ACTION = ActionDef(
    "APPROACH_OBJECT", "Move above an observed object to its hover pose and re-observe it.",
    common(target=target("object to approach (the paper's 'label' is accepted for it)"), hover_mm=HOVER_ABOVE_OBJECT,
           speed_mm_s=SPEED),
    approach_object, success=_hovering)
