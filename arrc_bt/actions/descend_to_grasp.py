"""DESCEND_TO_GRASP: from the hover pose down the tool axis (straight down unless the grasp is pitched) to the
grasp pose confirmed by the approach."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt.actions._params import SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step


def descend_to_grasp(ex: CellExecutor, step: Step) -> Script:
    """Set the jaws to the pre-grasp opening the object's shape needs for the fingers to pass outside it (refuse
    when the stroke cannot), descend, and mark the target as being grasped.

    A descent the swept-volume check refuses (a neighbour beside the grasp) is not handed to the planner at
    once: the object's other grasps (along it, across it, the other yaw of the symmetric grasp) are tried from
    above, each checked first, and only when none clears is it refused, naming what blocked each
    (``config/manipulation.yaml`` ``recovery``)."""
    label = step.target
    ex.spec(label)
    goal = ex.state.target(label).grasp
    if goal is None:
        goal = ex.grasp_pose(label, ex.require(label))
    goal = goal.copy()
    goal[2, 3] += step.params["offset_mm"]
    yield from open_for(ex, label, goal)
    ex.state.grasping = label                       # what the next CLOSE_GRIPPER will be holding
    try:
        yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"descend to grasp {label}")
    except ActionFailed as err:
        if err.kind != FailureKind.REFUSED:
            raise
        yield from _another_grasp(ex, step, goal, err.reason)


def open_for(ex: CellExecutor, label: str, goal: np.ndarray, narrow: bool = False) -> Script:
    """Set the jaws for the grasp at ``goal``: wider when they are narrower than it needs
    (:func:`arrc_bt.grasping.check`), and, with ``narrow``, to its pre-grasp opening
    (:func:`arrc_bt.grasping.pregrasp_opening_mm`) when they are open wider than that by more than
    ``recovery.narrow_slack_mm``: a recovery, for a descent the full opening cannot make (the fingers then pass
    nearer the object, where the depth map is noisiest, so it is not the default)."""
    from arrc_bt import grasping
    from arrc_bt.manipulation import manipulation

    T_obj = ex.state.target(label).pose
    if T_obj is None:
        T_obj = ex.object_pose(label, ex.require(label))
    grasp = grasping.check(ex.spec(label), np.linalg.inv(T_obj) @ goal, ex.config)
    width = ex.cell.gripper.state().width_mm
    if not grasp.feasible:
        raise ActionFailed(f"cannot grasp '{label}' here: {grasp.why}", FailureKind.REFUSED)
    need = grasp.opening_mm
    open_to = grasping.pregrasp_opening_mm(grasp, ex.config, ex.settings.jaw_margin_mm)
    wide = narrow and width > open_to + manipulation(ex.config).recovery.narrow_slack_mm
    if width >= need - ex.settings.arrival_tolerance_mm and not wide:
        return
    yield from set_jaws(ex, label, open_to, grasp.width_mm, "narrow" if wide else "widen")
    if ex.cell.gripper.state().width_mm < need - ex.settings.jaw_margin_mm:
        raise ActionFailed(f"jaws open {ex.cell.gripper.state().width_mm:.0f} mm, '{label}' needs {need:.0f} mm to "
                           "pass outside it", FailureKind.FAILED)


def set_jaws(ex: CellExecutor, label: str, open_to: float, object_width_mm: float, event: str) -> Script:
    """Move the jaws to ``open_to`` (the gripper command's checks first) and wait until they stop."""
    from arrc_bt.safety import Refusal, check_gripper_command

    width = ex.cell.gripper.state().width_mm
    speed, force = ex.config.robot.defaults.grip_speed_sdk, ex.config.robot.defaults.grip_force_sdk
    try:
        check_gripper_command(open_to, speed, force, ex.config, ex.mode)
    except Refusal as err:
        raise ActionFailed(f"cannot open for '{label}': {err}", FailureKind.REFUSED) from None
    ex.context.events.emit(event, target=label, from_mm=round(width, 1), to_mm=round(open_to, 1),
                           object_width_mm=object_width_mm)
    ex.cell.gripper.command(open_to, speed, force)
    yield
    while ex.cell.gripper.state().moving:
        yield


def _another_grasp(ex: CellExecutor, step: Step, refused: np.ndarray, why: str) -> Script:
    """The refused descent onto ``refused`` recovered by another grasp of the target, or a refusal naming every
    grasp tried and what blocked it."""
    from arrc_bt import grasping
    from arrc_bt.manipulation import manipulation
    from arrc_bt.safety.collision import ToolModel

    label, speed = step.target, step.params["speed_mm_s"]
    target = ex.state.target(label)
    T_obj = target.pose if target.pose is not None else ex.object_pose(label, ex.require(label))
    tried: list[tuple[np.ndarray, str]] = []
    hover = float(np.linalg.norm(ex.tcp()[:3, 3] - refused[:3, 3]))        # along the tool axis
    limit = manipulation(ex.config).recovery.descent_alternatives
    tool_at = functools.lru_cache(maxsize=8)(functools.partial(ToolModel.build, ex.config))
    offset = step.params["offset_mm"]
    same = [(refused, "the chosen grasp, the jaws just wide enough")]
    for goal, source in [*same, *grasp_alternatives(ex, label, T_obj, refused, offset, limit)]:
        blocked = grasp_blocker(ex, label, goal, T_obj, hover, tool_at)
        if blocked is not None:
            tried.append((goal, blocked))
            continue
        try:
            if goal is not refused:
                yield from _rehover(ex, label, T_obj, goal, hover, ex.config.robot.defaults.speed_mm_s)
            yield from open_for(ex, label, goal, narrow=True)
            target.grasp = goal
            yield from ex.move(ex.gated_line(goal, speed), f"descend to grasp {label} ({source})")
        except ActionFailed as err:
            if err.kind != FailureKind.REFUSED:
                raise
            tried.append((goal, err.reason))
            continue
        ex.context.events.emit("grasp_recovered", target=label, grasp=grasping.describe(goal, T_obj, source),
                               tried=grasping.summarise(tried, T_obj))
        return
    others = f"; the {len(tried)} grasps tried instead (jaws just wide enough; along it, higher, the other yaw, " \
        "pitched) " \
        f"do not clear either: {grasping.summarise(tried, T_obj)}" if tried else "; no other grasp to try"
    raise ActionFailed(f"{why}{others}", FailureKind.REFUSED)


def grasp_blocker(ex: CellExecutor, label: str, goal: np.ndarray, T_obj: np.ndarray, hover_mm: float,
                  tool_at: Callable[[float], Any], width_mm: float | None = None) -> str | None:
    """Why the grasp at ``goal`` (base frame) cannot be reached from ``hover_mm`` up its tool axis, or None: its
    hover or grasp point outside the workspace box, no joint solution for it or its hover, or the gripper
    coming down the tool axis with the jaws at ``width_mm`` (None: its pre-grasp opening) would meet a neighbour
    (:func:`arrc_bt.grasping.descent_contact`)."""
    from arrc_bt import grasping
    from arrc_bt import kinematics as kin
    from arrc_bt.safety.bounds import workspace_breach

    above = grasping.backed_off(goal, hover_mm)[:3, 3]
    for what, xyz in (("its hover", above), ("its grasp point", goal[:3, 3])):
        breach = workspace_breach(xyz, ex.config)
        if breach is not None:
            face = "min" if breach.side == "below" else "max"
            return f"{what} is outside the workspace (limits.workspace_mm {breach.axis} {face} {breach.bound:g} mm)"
    if not kin.ik(goal, ex.q(), ex.offset).ok:
        return "no joint solution reaches it within the joint limits"
    hit = grasping.descent_contact(ex.spec(label), goal, T_obj, ex.obstacles(contact={label}), tool_at,
                                   ex.config, ex.settings.jaw_margin_mm, width_mm)
    if hit is not None:
        return f"the {hit.part} would meet {hit.obstacle}"
    return _pitched_path_problem(ex, goal, hover_mm) if grasping.pitch_deg(goal) > 0.5 else None


def _pitched_path_problem(ex: CellExecutor, goal: np.ndarray, hover_mm: float) -> str | None:
    """Why the arm could not take a pitched grasp's last legs (down from the travel height to the hover, then
    down the tool axis to the grasp) or rise straight up from it (the lift, and the emergency retreat, which
    keeps the orientation), or None: a tilted wrist near the base can pass close to a singularity, where the
    joint caps would crawl the move or the wrist race at its cap. Planned as the moves will be (the motion caps,
    the envelope); what the tool would touch is the descent check's."""
    from arrc_bt import grasping
    from arrc_bt import kinematics as kin
    from arrc_bt.motion import MotionError
    from arrc_bt.safety import gate_linear, plan_retreat

    above = grasping.backed_off(goal, hover_mm)
    via = above.copy()
    via[2, 3] = max(above[2, 3], ex.clear_height(np.array([above[:2, 3], above[:2, 3]])))
    speed = ex.config.robot.defaults.speed_mm_s
    for (start, end), what in (((via, above), "down to its hover"), ((above, goal), "its descent")):
        if np.linalg.norm(end[:3, 3] - start[:3, 3]) < ex.settings.min_rise_mm:
            continue
        q = kin.ik(start, ex.q(), ex.offset)
        if not q.ok:
            return "no joint solution reaches its hover within the joint limits"
        try:
            gate_linear(q.q, end, ex.config, speed, ex.offset, envelope=ex.envelope(), floor_z_mm=ex.floor_z_mm,
                        mode=ex.mode)
        except MotionError as err:
            return f"the move {what} would be refused: {err}"
    q = kin.ik(goal, kin.ik(above, ex.q(), ex.offset).q, ex.offset)
    try:
        rise = plan_retreat(q.q, ex.config, ex.offset, mode=ex.mode)
    except MotionError as err:
        return f"no straight rise from it can be planned: {err}"
    if getattr(getattr(rise, "info", None), "binding", None) == "joint_speed":
        return "the straight rise from it would run a joint at its speed cap (the tilted wrist near a singularity)"
    return None


def grasp_alternatives(ex: CellExecutor, label: str, T_obj: np.ndarray, refused: np.ndarray, offset_mm: float = 0.0,
                       limit: int | None = None) -> list[tuple[np.ndarray, str]]:
    """The target's other feasible grasps (base frame) with their source, each with the other yaw of the
    symmetric grasp, the refused one left out: the top-down ones first, then those of each tool pitch in turn
    (``grasping.pitch_deg``); within a pitch, the wrist's turn least, then nearest the object's centre of mass
    (the order of :func:`arrc_bt.grasping.grasps`); at most ``limit`` of each pitch."""
    from arrc_bt import grasping
    from arrc_bt import kinematics as kin

    out: list[tuple[np.ndarray, str]] = []
    pitched = pitch_worth_it(ex, label, T_obj)
    for g in grasping.grasps(ex.spec(label), ex.config, pitched=pitched):
        if not g.feasible:
            continue
        G = T_obj @ g.in_object
        G[2, 3] += offset_mm                          # the plan's grasp offset kept
        flipped = G.copy()
        flipped[:3, :3] = G[:3, :3] @ kin.rot_z(np.pi)
        for option, what in ((G, g.source), (flipped, f"{g.source}, turned half a turn")):
            if any(_same(option, o) for o, _ in out) or _same(option, refused):
                continue
            out.append((option, what))
    out.sort(key=lambda o: (round(grasping.pitch_deg(o[0])),                   # a smaller tilt first
                            round(math.degrees(_turn(o[0], refused)) / 30.0)))  # the wrist turns least
    if limit is None:
        return out
    seen: dict[int, int] = {}
    limited = []
    for option in out:
        tilt = round(grasping.pitch_deg(option[0]))
        seen[tilt] = seen.get(tilt, 0) + 1
        if seen[tilt] <= limit:
            limited.append(option)
    return limited


#: the roles of bystanders the planner can move aside (``offline.move_aside``); a container or fixture stays put
MOVABLE_ROLES = ("object", "clutter")


def pitch_worth_it(ex: CellExecutor, label: str, T_obj: np.ndarray) -> bool:
    """Whether pitched grasps are worth their cost here: beside an overhang the height map has seen (a plate with
    free space under it), or with no tagged neighbour within the tool's reach (the blocker is then the workspace's
    edge or something untagged, which nothing can move). Among tagged neighbours a tilted wrist swings the arm
    through long, slow joint moves, and a bystander in the way is better moved aside by the planner."""
    lo, hi = ex.spec(label).bounds_mm()
    reach = ex.tool_reach_mm() + float(np.linalg.norm(hi[:2] - lo[:2])) / 2
    hm = ex.world.height_map
    if hm is not None and np.isfinite(hm.over_lo).any():
        gx, gy = hm.cell_centres()
        if (np.isfinite(hm.over_lo) & (np.hypot(gx - T_obj[0, 3], gy - T_obj[1, 3]) <= reach)).any():
            return True
    now = ex.now()
    for other in ex.world.labels():
        est = ex.world.estimate(other, now)
        spec = ex.objects.objects.get(other)
        if other == label or est is None or spec is None or spec.tag is None or spec.role not in MOVABLE_ROLES:
            continue
        lo, hi = spec.bounds_mm()
        near = reach + float(np.linalg.norm(hi[:2] - lo[:2])) / 2
        if float(np.hypot(*(ex.object_pose(other, est)[:2, 3] - T_obj[:2, 3]))) <= near:
            return False
    return True


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(a[:3, :3] @ b[:3, :3].T) - 1.0) / 2.0, -1.0, 1.0)))


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.linalg.norm(a[:3, 3] - b[:3, 3]) < 2.0 and _turn(a, b) < np.radians(5.0))


def _rehover(ex: CellExecutor, label: str, T_obj: np.ndarray, goal: np.ndarray, hover_mm: float, speed: float
             ) -> Script:
    """From the hover of a refused grasp to the hover of another: up to where the fingers clear the target and
    its neighbours, level, and down (the target is no obstacle to this step's moves: it means to touch it)."""
    from arrc_bt.grasping import backed_off

    above = backed_off(goal, hover_mm)
    top = T_obj[2, 3] + ex.spec(label).height_mm()
    clear_z = top + ex.config.gripper.finger_below_tcp_mm + ex.settings.travel_clearance_mm
    path = np.array([ex.tcp()[:2, 3], above[:2, 3]])
    travel_z = min(max(ex.tcp()[2, 3], above[2, 3], clear_z, ex.clear_height(path)), ex.ceiling_z_mm)
    up = ex.tcp()
    if travel_z > up[2, 3] + ex.settings.min_rise_mm:
        up[2, 3] = travel_z
        yield from ex.move(ex.gated_line(up, speed), f"rise above {label} for another grasp")
    via = above.copy()
    via[2, 3] = travel_z
    yield from ex.level_move(via, speed, f"over {label} for another grasp")
    yield from ex.move(ex.gated_line(above, speed), f"hover above {label} for another grasp")


def _grasps_target(step: Step, held: str | None) -> str | None:
    """The target, once the CLOSE_GRIPPER that follows holds it."""
    return step.target


ACTION = ActionDef(
    "DESCEND_TO_GRASP", "Descend from the hover pose to the object's grasp pose.",
    common(target=target("object to grasp"),
           offset_mm=Param("number", "grasp height offset from the object's affordance", "mm",
                           "plan_bounds.grasp_offset_mm", default=0.0),
           speed_mm_s=SPEED),
    descend_to_grasp, holds=_grasps_target)
