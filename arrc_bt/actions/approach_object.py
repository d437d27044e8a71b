"""APPROACH_OBJECT: go to the hover pose above the grasp, look again, correct if the object moved.

This is the vision gate: the descent that follows uses the estimate confirmed from the hover pose, kept in
the task state as the target's grasp pose.
"""

from __future__ import annotations

from collections.abc import Generator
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
    """Hover above the target, look, and accept the estimate once it holds still (or the tag is hidden).

    The hover is ``hover_mm`` back up the grasp's tool axis: straight above a top-down grasp, leaning out with a
    pitched one (:mod:`arrc_bt.grasping`), so the descent that follows runs along the tool axis."""
    from arrc_bt import grasping

    label, hover, speed = step.target, step.params["hover_mm"], step.params["speed_mm_s"]
    _check_hover(ex, label, hover)
    d = ex.settings
    for attempt in range(d.approach_attempts):
        est = ex.require(label)
        goal = yield from _choose_grasp(ex, label, est, hover)
        height = hover_clearing(ex, label, goal, hover)
        goal = grasping.backed_off(goal, height)              # up the tool axis: straight up unless pitched
        what = f"hover {hover:g} mm above {label}" if height == hover else \
            f"hover {height:.0f} mm above {label} (raised from {hover:g} mm)"
        yield from ex.travel_above(goal, speed, what)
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
            grasp = ex.grasp_pose(label, after)
            shift = float(np.linalg.norm(grasp[:2, 3] - goal[:2, 3]))
            if shift <= d.approach_tolerance_mm or attempt == d.approach_attempts - 1:
                _keep(ex, label, after, grasp)
                return
            # the look from the hover mapped a neighbour the scan did not: the grasp moved, so hover over it
            ex.context.events.emit("approach_regrasp", target=label, shift_mm=round(shift, 1), attempt=attempt + 1)
            continue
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


def _narrow_jaws(ex: CellExecutor, label: str) -> Script:
    """Close the jaws to the pre-grasp opening of the object's best grasp when they are open wider (the plan's
    OPEN_GRIPPER opens the whole stroke): the grasp chosen next, the hover and the descent are then judged, and
    made, with fingers that reach no farther than the grasp needs. The descent widens them for a grasp that
    needs more (:func:`arrc_bt.actions.descend_to_grasp.open_for`)."""
    from arrc_bt import grasping
    from arrc_bt.actions.descend_to_grasp import set_jaws
    from arrc_bt.manipulation import manipulation

    grasp = grasping.check(ex.spec(label), ex.grasp_in_object(label), ex.config)
    open_to = grasping.pregrasp_opening_mm(grasp, ex.config, ex.settings.jaw_margin_mm)
    if ex.cell.gripper.state().width_mm > open_to + manipulation(ex.config).recovery.narrow_slack_mm:
        yield from set_jaws(ex, label, open_to, grasp.width_mm, "narrow")


def _choose_grasp(ex: CellExecutor, label: str, est: ObjectEstimate, hover_mm: float
                  ) -> Generator[None, None, np.ndarray]:
    """The grasp to hover over, recovering before anything moves when the executor's cannot be made.

    The executor's grasp (:meth:`~arrc_bt.executor.CellExecutor.grasp_pose`: the yaw whose look reads the tag,
    among those whose descent clears) is kept when it can be reached and its descent, jaws as they are, clears.
    Otherwise, in turn: the jaws closed to the pre-grasp opening (:func:`_narrow_jaws`) and the executor's choice
    again; then the first of the object's other grasps (along it, higher, turned) that can, kept as the grasp of
    this object (``ex.grasp_choice``) so the look from the hover re-aims the same grasp. When none can, a refusal
    before anything moves, naming what blocks each grasp (grouped)."""
    import functools

    from arrc_bt.actions.descend_to_grasp import grasp_alternatives, grasp_blocker
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.collision import ToolModel

    tool_at = functools.lru_cache(maxsize=8)(functools.partial(ToolModel.build, ex.config))
    goal = ex.grasp_pose(label, est)
    T_obj = ex.object_pose(label, est)
    width = float(ex.cell.gripper.state().width_mm)
    first = grasp_blocker(ex, label, goal, T_obj, hover_mm, tool_at, width)
    if first is None:
        return goal
    yield from _narrow_jaws(ex, label)
    if float(ex.cell.gripper.state().width_mm) < width - 1.0:
        goal = ex.grasp_pose(label, est)                          # chosen again, judged at the narrower jaws
        if grasp_blocker(ex, label, goal, T_obj, hover_mm, tool_at) is None:
            return goal
    from arrc_bt import grasping

    limit = manipulation(ex.config).recovery.descent_alternatives
    tried = [(goal, grasp_blocker(ex, label, goal, T_obj, hover_mm, tool_at) or first)]
    for other, source in grasp_alternatives(ex, label, T_obj, goal, limit=limit):
        blocked = grasp_blocker(ex, label, other, T_obj, hover_mm, tool_at)
        if blocked is None:
            ex.grasp_choice[label] = np.linalg.inv(T_obj) @ other
            ex.context.events.emit("grasp_alternative", target=label, source=source, instead_because=first,
                                   yaw_deg=round(float(np.degrees(np.arctan2(other[1, 0], other[0, 0]))), 1))
            chosen = ex.grasp_pose(label, est)        # the choice or its other yaw, the look's preference
            return chosen if grasp_blocker(ex, label, chosen, T_obj, hover_mm, tool_at) is None else other
        tried.append((other, blocked))
    every = grasping.common_obstacle(tried)
    headline = f"every grasp, top-down and pitched, would meet {every}: no grasp clears it" if every else \
        "no grasp can be made"
    under = _covered(ex, label, T_obj)
    if under is not None and every:
        headline = f"'{label}' is {under} {every}: no grasp, top-down or pitched, clears it"
    raise ActionFailed(f"approach to '{label}' refused before moving: {headline} (jaws just wide enough; along it, "
                       f"higher, the other yaw, pitched): {grasping.summarise(tried, T_obj)}", FailureKind.REFUSED)


def _covered(ex: CellExecutor, label: str, T_obj: np.ndarray) -> str | None:
    """How much of the object's footprint the height map shows something above its top, as the refusal says it
    (``65 % under``; ``wholly under``), or None when under half: a shelf's plate over a box leaves no way down
    for the fingers beside it, whatever the tool's pitch."""
    hm = ex.world.height_map
    if hm is None:
        return None
    spec = ex.spec(label)
    lo, hi = spec.bounds_mm()
    centre = T_obj @ np.r_[(lo[:2] + hi[:2]) / 2.0, 0.0, 1.0]
    yaw = float(np.degrees(np.arctan2(T_obj[1, 0], T_obj[0, 0])))
    mask = hm.box_mask(centre[:2], (hi[:2] - lo[:2]) / 2.0, yaw)
    if not mask.any():
        return None
    above = np.nan_to_num(hm.top[mask], nan=-np.inf) > T_obj[2, 3] + hi[2] + hm.settings.table_band_mm
    share = float(above.mean())
    if share < 0.5:
        return None
    return "wholly under" if share > 0.97 else f"{share:.0%} under"


def hover_clearing(ex: CellExecutor, label: str, goal: np.ndarray, hover_mm: float) -> float:
    """The hover height above ``goal`` to go to: ``hover_mm``, unless the gripper there (jaws as they are) would
    touch a neighbour; then high enough for the tool's lowest point to pass ``recovery.hover_clearance_mm`` above
    the tallest thing under its footprint (:meth:`~arrc_bt.safety.collision.Obstacles.top_under`), within the
    ceiling. The target is left out (the hover floor, :func:`_check_hover`, is its own)."""
    from arrc_bt.grasping import backed_off
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.collision import tool_contact

    world, tool = ex.obstacles(contact={label}), ex.tool()
    at = backed_off(goal, hover_mm)
    hit = tool_contact(at[None], tool, world)
    if hit is None:
        return hover_mm
    foot = (tool.points @ at[:3, :3].T + at[:3, 3])[:, :2]
    top, what = world.top_under(foot, world.settings.margin_mm)
    lowest = -float((tool.points @ goal[:3, :3].T)[:, 2].min())   # how far the tool reaches below the TCP
    rise = top + manipulation(ex.config).recovery.hover_clearance_mm + lowest - goal[2, 3]
    need = rise / max(0.3, -float(goal[2, 2]))                     # along the tool axis (a pitched one leans)
    if goal[2, 3] + rise > ex.ceiling_z_mm:
        raise ActionFailed(f"hover {hover_mm:g} mm above '{label}' would put the {hit.part} into {hit.obstacle}; "
                           f"clearing {what} (top z {top:.0f} mm) needs the TCP at z {goal[2, 3] + rise:.0f} mm, "
                           f"above the ceiling {ex.ceiling_z_mm:.0f} mm (workspace z max less "
                           "executor.ceiling_margin_mm)", FailureKind.REFUSED)
    ex.context.events.emit("hover_raised", target=label, from_mm=hover_mm, to_mm=round(need, 1),
                           blocked_by=hit.obstacle, part=hit.part, top_z_mm=round(top, 1))
    return float(need)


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


def _keep(ex: CellExecutor, label: str, est: ObjectEstimate, grasp: np.ndarray | None = None) -> None:
    state = ex.state.target(label)
    state.grasp = ex.grasp_pose(label, est) if grasp is None else grasp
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
