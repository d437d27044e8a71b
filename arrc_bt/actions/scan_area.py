"""SCAN_AREA and its two variants: a horizontal sweep, then an arc scan if the target is still unseen.

The compiler builds SCAN_AREA as a fallback of its variants (each guarded on its own, so one variant's
timeout does not eat the other's time): ``SCAN_HORIZONTAL`` looks straight down from a fixed height, and
objects under an overhang or beside a tall neighbour can hide their tags from it; ``SCAN_ARC`` looks
obliquely from the LEFT, CENTER and RIGHT joint configurations (all from ``config/robot.yaml`` ``scan``).
SCAN_AREA itself has no script: only its variants run.

A scan looks for everything the plan still needs, not only its own target: the objects the current plan's
later steps approach, grasp or place onto (a tray at the far edge of the table is found while looking for
the screwdriver). The sweep goes on past its configured waypoints, adding top-down views where the
coverage map (:mod:`arrc_bt.coverage`) says the reachable table has not been seen, until every needed
object is seen or the table is covered (by this scan's own looks: each scan starts a fresh map, except the
arc scan, which goes on from its own step's sweep). The map knows line of sight (what the height map has seen
standing between camera and cell), so the cells under a shelf's plate are *hidden* from the sweep; after its
fixed views the arc scan adds search views while something needed is unseen: oblique ones aimed at the hidden
areas from all round (under the plate from its open side), top-down ones when none adds anything, each
IK-solved, reached in gated joint legs and bounded in number and by the step's time. Every move to a view is
split into legs within the single-move limit, wherever the arm starts; a view the gate refuses to reach is
skipped (with something in the hand, after one try from the clear height). A target the scan read that
went stale while it looked on for the plan's other objects is looked at again from where it was read; an
object that may lie on its side (fallen from the grasp, its tag facing sideways) is looked for from beyond
each end of what lies there with its length before any other search view. The record's ``scan_coverage``
event says what was covered and what stayed hidden where (and which needed tags were read but not taken);
``scan_search_view`` why each search view was taken.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.actions._params import SPEED, target
from arrc_bt.actions.registry import ActionDef, Param, common
from arrc_bt.coverage import _groups
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import SCAN_ARC, SCAN_HORIZONTAL, ActionFailed, Script

if TYPE_CHECKING:
    from arrc_bt.coverage import CoverageMap
    from arrc_bt.executor import CellExecutor
    from arrc_bt.plan import Step

#: strategy -> the variant kinds tried, in order
VARIANTS = {"horizontal": (SCAN_HORIZONTAL,), "arc": (SCAN_ARC,), "auto": (SCAN_HORIZONTAL, SCAN_ARC)}

#: samples per joint-space move when splitting it into legs (the TCP path of a joint move is not straight)
_JOINT_SAMPLES = 60
#: Two sweep ends nearer to each other's distance than this are equally near (the configured order wins).
_SAME_DISTANCE_MM = 1.0

#: A search view this near one already taken (or found unreachable) would take much the same look (mm, degrees).
_SAME_VIEW_MM = 60.0
_SAME_VIEW_DEG = 15.0

#: The best-scoring search views IK-solved before the search gives up on reaching one (each costs ~30 ms).
_MAX_SOLVES = 12
#: A search view is taken only if it ends this long before the step's timeout (s) ...
_TIME_MARGIN_S = 1.0
#: ... counting a joint move's ramps up and down and the settling as this long (s).
_RAMP_S = 1.5

View = tuple[str, Callable[[], Script]]
#: Catalogue roles a scan with no target (a survey) searches for: what can be moved, and where it can go.
SURVEYED_ROLES = ("object", "clutter", "container")


def scan_horizontal(ex: CellExecutor, step: Step) -> Script:
    """Sweep the configured waypoints at a fixed height, looking down, then add views until what the plan
    needs is seen or the reachable table is covered."""
    scan = ex.config.robot.scan.horizontal
    speed = min(step.params["speed_mm_s"], scan.speed_mm_s)
    yaw = math.degrees(math.atan2(ex.tcp()[1, 0], ex.tcp()[0, 0]))
    waypoints = sweep_order(scan.waypoints_xy_mm, ex.tcp()[:2, 3])
    views: list[View] = [(f"sweep waypoint {i + 1}", _line_to(ex, kin.down_pose((x, y, scan.height_mm), yaw), speed,
                                                               f"sweep waypoint {i + 1}"))
                         for i, (x, y) in enumerate(waypoints)]
    yield from look_around(ex, step, views, scan.dwell_s, "horizontal sweep",
                           extra=_coverage_views(ex, scan.height_mm, yaw, speed))


def sweep_order(waypoints: Sequence[Sequence[float]], here_xy: Sequence[float]) -> list[Sequence[float]]:
    """The sweep's waypoints in the order to visit them: a second sweep starts from the end it is at.

    From a pose midway between the ends (home) both are equally far, and the configured order holds: joints
    read back in fp32 (a real controller) must not flip the sweep, and with it everything that follows.
    """
    order = list(waypoints)
    if math.dist(order[-1], here_xy) < math.dist(order[0], here_xy) - _SAME_DISTANCE_MM:
        order.reverse()
    return order


def scan_arc(ex: CellExecutor, step: Step) -> Script:
    """Look obliquely from the LEFT, CENTER and RIGHT configurations; stop once what the plan needs is seen.

    The views are visited nearest first from wherever the arm is (after a sweep that may be the far end of
    the table), each reached in joint-space legs no longer than the single-move limit allows.
    """
    arc = ex.config.robot.scan.arc
    views, here = list(arc.views()), ex.tcp()[:3, 3]
    order = []
    while views:
        nearest = min(views, key=lambda v: float(np.linalg.norm(kin.fk(np.radians(v[1]), ex.offset)[:3, 3] - here)))
        views.remove(nearest)
        order.append(nearest)
        here = kin.fk(np.radians(nearest[1]), ex.offset)[:3, 3]
    moves: list[View] = [(f"arc view {name}", _joints_to(ex, np.radians(joints_deg), arc.joint_speed_deg_s,
                                                         f"arc view {name}"))
                         for name, joints_deg in order]
    deadline = ex.now() + step.timeout_sec - _TIME_MARGIN_S      # this variant's own time, from its first tick
    yield from look_around(ex, step, moves, arc.dwell_s, "arc scan",
                           extra=_search_views(ex, step, arc.joint_speed_deg_s, arc.dwell_s, deadline),
                           until_complete=False)


def look_around(ex: CellExecutor, step: Step, views: list[View], dwell_s: float, what: str,
                extra: Iterator[View] | None = None, until_complete: bool = True) -> Script:
    """Move to each view in turn and look, until everything the plan needs is seen (then ``extra`` views,
    while they last); a failure if the step's target never is.

    ``until_complete``: the extra views stop once the map says the table is covered (the sweep); without it
    they go on while something needed is unseen and a view adds coverage (the arc scan's search under
    overhangs: the map counts the cells under a plate seen from above as filled). A view the safety gate
    refuses to reach is skipped (with something in the hand, after one rise to the clear height first).
    """
    needed = needed_labels(ex, step)
    owner = (id(ex.state.plans[-1]) if ex.state.plans else None, step.index)
    same_step = not until_complete and ex.coverage is not None and getattr(ex.coverage, "owner", None) == owner
    cover = coverage(ex, needed, fresh=not same_step)      # the arc after its step's sweep goes on from it
    cover.owner = owner
    ex.begin_scan()
    taken, refused = 0, []
    yield from _open_to_look(ex)

    read_from = None                                # the joints of the last look that read the target
    unfused: dict[str, Any] = {}                    # needed tags read whose observations the world did not take

    def found(label: str) -> bool:
        """The target must be freshly seen (the approach acts on it: a target this scan read that has gone
        stale is looked at again at the end); the others known (placing looks again)."""
        if label == step.target:
            return ex.seen(label) or read_from is not None
        return ex.world.estimate(label, ex.now()) is not None

    for name, go in _chain(views, extra):
        reason = yield from _reach(ex, name, go)
        if reason is not None:
            refused.append(name)
            ex.context.events.emit("scan_view_refused", scan=what, view=name, reason=reason)
            continue
        observations = yield from ex.observe(dwell_s)
        _note_unfused(ex, needed, observations, unfused)
        cover.mark(ex.tcp() @ ex.tcp_cam)
        taken += 1
        if step.target and ex.seen(step.target) and any(o.label == step.target for o in observations):
            read_from = ex.q().copy()
        if needed and all(found(label) for label in needed):
            break
        if taken >= len(views) and cover.complete and (until_complete or not needed):
            break                                   # nothing left to look at (a survey: the whole table seen)
        if taken >= len(views) and needed and not until_complete:
            coverage(ex, [label for label in needed if not found(label)])   # search on at the missing ones' heights
    if step.target and read_from is not None and not ex.seen(step.target):
        taken += yield from _look_again(ex, step.target, read_from, dwell_s, what, refused)
    missing = [label for label in needed if not (ex.seen(label) if label == step.target else found(label))]
    ex.context.events.emit("scan_coverage", scan=what, looks=taken, needed=needed, missing=missing,
                           refused_views=refused, **({"read_not_taken": unfused} if unfused else {}), **cover.to_json())
    ex.context.events.emit("height_map", scan=what, **ex.height_map().summary())
    if not ex.seen(step.target):                    # no target: any tagged object
        label = f"'{step.target}'" if step.target else "any tagged object"
        skipped = f"; {len(refused)} views refused" if refused else ""
        read = unfused.get(step.target)
        unusable = f"; its tag was read at {read['at_mm']} mm but not taken: {read['why']}" if read else ""
        raise ActionFailed(f"{label} not seen by the {what} ({taken} views, {100 * cover.fraction:.0f} % of the "
                           f"reachable table covered{cover.hidden_note()}{skipped}{unusable})",
                           FailureKind.NOT_FOUND)


def _look_again(ex: CellExecutor, label: str, q: np.ndarray, dwell_s: float, what: str, refused: list[str]
                ) -> Generator[None, None, int]:
    """Go back to the last view that read ``label`` and look again; the number of looks taken (0 or 1).

    The target must be fresh when the scan ends (the approach acts on it), but the scan goes on for the
    plan's other objects: in ``family_reach_edge`` seed 201 the sweep read the screwdriver at its 6th view
    and the bottle only at its 9th, 12 s later, by when the screwdriver's estimate was stale (10 s) and the
    step failed with the tag read twice."""
    name = f"back to the view that read '{label}'"
    reason = yield from _reach(ex, name, _joints_to(ex, q, ex.config.robot.scan.arc.joint_speed_deg_s, name))
    if reason is not None:
        refused.append(name)
        ex.context.events.emit("scan_view_refused", scan=what, view=name, reason=reason)
        return 0
    yield from ex.observe(dwell_s)
    ex.coverage.mark(ex.tcp() @ ex.tcp_cam)
    ex.context.events.emit("scan_look_again", scan=what, target=label, seen=ex.seen(label))
    return 1


def _note_unfused(ex: CellExecutor, needed: list[str], observations: Sequence[Any], out: dict[str, Any]) -> None:
    """Remember each needed tag read whose observation left the world model without a usable estimate (a
    bottle lying on its side reads its cap tag edge-on, at a confidence the world does not fuse): a
    not-found failure then says the tag was read and why it was not taken, not only where was looked."""
    for o in observations:
        if o.label not in needed or ex.fresh(o.label) is not None:
            out.pop(o.label, None)                  # taken now
            continue
        est = ex.world.estimate(o.label, ex.now())
        minimum = ex.world.options.min_confidence
        why = (est.reason if est is not None and est.reason else
               f"confidence {o.confidence:.2f} < min_confidence {minimum}" if o.confidence < minimum else
               "not fused by the world model")
        out[o.label] = {"at_mm": [round(float(v)) for v in o.position_mm], "why": why}


def _reach(ex: CellExecutor, name: str, go: Callable[[], Script]) -> Generator[None, None, str | None]:
    """Move to a view; the gate's refusal as a reason (None: reached). With something in the hand a refused
    move is tried once more from the clear height straight above (a joint move low over the table can sweep
    the load through what stands there)."""
    try:
        yield from go()
        return None
    except ActionFailed as err:
        if err.kind is not FailureKind.REFUSED:
            raise
        reason = err.reason
    if ex.state.held is None:
        return reason
    here = ex.tcp()
    up = here.copy()
    up[2, 3] = max(here[2, 3], ex.clear_height(np.array([here[:2, 3]])))
    try:
        if up[2, 3] > here[2, 3] + ex.settings.min_rise_mm:
            yield from ex.move(ex.gated_line(up, ex.config.robot.scan.horizontal.speed_mm_s),
                               f"{name}: rise to {up[2, 3]:.0f} mm")
        yield from go()
        return None
    except ActionFailed as err:
        if err.kind is not FailureKind.REFUSED:
            raise
        return err.reason


def _open_to_look(ex: CellExecutor) -> Script:
    """With nothing held, open the jaws fully before looking: the fingers hang at the edge of the eye-in-hand
    camera's image and the coverage map counts the image as unobstructed. A release now opens just wide
    enough, so a scan after one would otherwise look with the fingers nearer each other than every scan did
    when releases opened to the full stroke."""
    from arrc_bt.safety import Refusal, check_gripper_command

    full = float(ex.config.gripper.max_width_mm)
    if ex.state.held is not None or ex.cell.gripper.state().width_mm >= full - 1.0:
        return
    speed, force = ex.config.robot.defaults.grip_speed_sdk, ex.config.robot.defaults.grip_force_sdk
    try:
        check_gripper_command(full, speed, force, ex.config, ex.mode)
    except Refusal:
        return                                     # looking with the jaws as they are is still looking
    ex.cell.gripper.command(full, speed, force)
    yield
    while ex.cell.gripper.state().moving:
        yield


def _chain(views: list[View], extra: Iterator[View] | None) -> Iterator[View]:
    yield from views
    if extra is not None:
        yield from extra


def needed_labels(ex: CellExecutor, step: Step) -> list[str]:
    """The objects the scan must find: its target, then every object the current plan's later steps act on
    (approach, grasp, place onto) that has a tag and is not in the hand."""
    labels = [step.target] if step.target else []
    plan = ex.state.plans[-1] if ex.state.plans else None
    later = plan.steps[step.index + 1:] if plan is not None and step.index < len(plan.steps) else ()
    for s in later:
        label = s.target
        if label and label not in labels and label != ex.held and label in ex.objects \
                and ex.objects[label].tag is not None:
            labels.append(label)
    return labels


def coverage(ex: CellExecutor, labels: list[str] = (), fresh: bool = False) -> CoverageMap:
    """The run's coverage map, searching at the tag height of each of ``labels`` that has a tag (standing as
    the object library has them); with ``fresh``, a new one (what this search has looked at only).

    Each scan starts a fresh map (:func:`look_around`; the arc scan after its own step's sweep goes on from the
    sweep's: nothing has moved in between): what an earlier scan covered says nothing about where
    an object is now, and its views are not this scan's. The sweep's views are taken at the wrist yaw the arm
    has, so after a placement (wrist at -116 degrees) they cover another part of the table than at the start:
    none of the second search's views covered a box at the table's far corner (639, 186) mm that the first
    search's had read, yet the carried-over map said 100 % covered, so no view was added and the box was
    "not found".

    With none (a survey: "what is on the table?") it searches at the lowest and the highest tag height of the
    library's graspable objects: a view that covers both layers covers the heights between them, so whatever
    tagged object stands anywhere on the reachable table is in some view.
    """
    from arrc_bt.coverage import CoverageMap
    from arrc_bt.manipulation import manipulation

    t = ex.objects.table
    if ex.coverage is None or fresh:
        ex.coverage = CoverageMap.for_table(ex.config, tuple(t.center_xy_mm), tuple(t.size_mm[:2]))
        m = manipulation(ex.config)
        ex.coverage.sight = ex.height_map()
        ex.coverage.allow_mm = m.collision.margin_mm + m.height_map.table_band_mm
    tagged = [ex.objects[label] for label in labels if label in ex.objects and ex.objects[label].tag is not None]
    if not labels:
        tagged = [spec for spec in ex.objects.objects.values() if spec.tag is not None and spec.role in SURVEYED_ROLES]
    tops = sorted(t.top_z_mm + float(spec.tag_in_object()[2, 3]) for spec in tagged)
    heights = ([tops[0], tops[-1]] if not labels else tops) if tops else [t.top_z_mm]
    ex.coverage.focus(heights)
    return ex.coverage


def _coverage_views(ex: CellExecutor, height_mm: float, yaw_deg: float, speed: float) -> Iterator[View]:
    """Top-down views at the sweep height, each the reachable one that covers most of what is still unseen."""
    from arrc_bt.manipulation import manipulation

    s = manipulation(ex.config).coverage
    ws = ex.config.limits.workspace_mm
    xs = np.linspace(ws.x[0] + s.edge_pad_mm, ws.x[1] - s.edge_pad_mm, 6)
    ys = np.linspace(ws.y[0] + s.edge_pad_mm, ws.y[1] - s.edge_pad_mm, 7)
    poses = [kin.down_pose((float(x), float(y), height_mm), yaw_deg) for x in xs for y in ys]
    for n in range(s.extra_views):
        cover = ex.coverage
        reachable = [T for T in poses if kin.ik(T, ex.q(), ex.offset).ok]
        here = ex.tcp()[:3, 3]
        best = cover.best_view([T @ ex.tcp_cam for T in reachable],
                               [float(np.linalg.norm(T[:3, 3] - here)) for T in reachable])
        if best is None:
            return
        goal = reachable[best]
        poses = [T for T in poses if T is not goal]
        name = f"coverage view {n + 1} ({goal[0, 3]:.0f}, {goal[1, 3]:.0f})"
        yield name, _line_to(ex, goal, speed, name)


def _search_views(ex: CellExecutor, step: Step, joint_speed_deg_s: float, dwell_s: float, deadline: float
                  ) -> Iterator[View]:
    """After the arc's fixed views: the reachable view adding the most cells not yet seen per distance: oblique
    ones aimed at each hidden area (:func:`oblique_views`), counting the hidden cells they would see, or when
    none would see any, these and top-down ones at the sweep height, counting every cell; at most
    ``coverage.max_extra_views``; stops when none would add ``coverage.min_new_cells``, or the next would not
    be reached and looked from before ``deadline`` (the step's timeout: a scan that ends saying what it could
    not see is worth more to the planner than one cut off). Counting what a view would add, a surface seen only
    from above counts thin: the view under a plate is worth trying. A view whose legs would leave the workspace
    is not reachable.

    First, though, a needed object may lie on its side (a bottle that slipped from the grasp): its tag then faces
    sideways, along its length, where no view from above reads it. Each end of something the height map shows
    lying with that object's length, unexplained by what is known, is looked at from beyond it
    (:func:`lying_ends`), before any other search view."""
    from arrc_bt.manipulation import manipulation

    s = manipulation(ex.config).coverage
    tried: list[np.ndarray] = []
    start = ex.coverage.views
    ends_done: list[np.ndarray] = []
    for n in range(2 * s.max_extra_views):          # a view the gate refuses is not a look: the next is tried
        cover = ex.coverage
        if cover.views - start >= s.max_extra_views:
            return
        here = ex.tcp()[:3, 3]
        end = _view_of_an_end(ex, step, here, tried, ends_done)
        if end is not None:
            (T, why), q = end
            x, y, z = T[:3, 3]
            name = f"search view {n + 1} ({x:.0f}, {y:.0f}, {z:.0f})"
            ex.context.events.emit("scan_search_view", view=name, kind=why, expected_cells=0,
                                   hidden_cells=int(cover.hidden.sum()),
                                   uncovered_cells=int((~cover.seen & cover.active).sum()))
            yield name, _joints_to(ex, q, joint_speed_deg_s, name)
            continue
        candidates = [(T, why) for T, why in _search_candidates(ex) if not any(_alike(T, u) for u in tried)]
        cams = [T @ ex.tcp_cam for T, _why in candidates]
        oblique = np.array([why != "top-down" for _T, why in candidates], dtype=bool)
        # an oblique view is for what no look could see; only if none adds any, top-down views (the sweep's)
        gains = np.zeros(len(cams))
        gains[oblique] = cover.gains([c for c, o in zip(cams, oblique) if o], True, cover.hidden)
        if not (gains >= max(1, s.min_new_cells)).any():
            gains = cover.gains(cams, choosing=True)
        cost = 1.0 + np.array([float(np.linalg.norm(T[:3, 3] - here)) for T, _why in candidates]) / 250.0
        goal = None
        for i in np.argsort(-gains / np.maximum(cost, 1e-9), kind="stable")[:_MAX_SOLVES]:
            if gains[i] < max(1, s.min_new_cells):
                break
            q = _solve(ex, candidates[i][0])
            tried.append(candidates[i][0])
            if q is not None and _legs_inside(ex, q):
                goal = (candidates[i], q, int(gains[i]))
                break
        if goal is None:
            return
        (T, why), q, gain = goal
        needs = _joint_move_s(ex.q(), q, joint_speed_deg_s) + dwell_s
        if ex.now() + needs > deadline:
            ex.context.events.emit("scan_search_stopped", reason=f"the next view needs ~{needs:.0f} s, "
                                   f"{max(0.0, deadline - ex.now()):.0f} s of the step's time left")
            return
        x, y, z = T[:3, 3]
        name = f"search view {n + 1} ({x:.0f}, {y:.0f}, {z:.0f})"
        ex.context.events.emit("scan_search_view", view=name, kind=why, expected_cells=gain,
                               hidden_cells=int(cover.hidden.sum()),
                               uncovered_cells=int((~cover.seen & cover.active).sum()))
        yield name, _joints_to(ex, q, joint_speed_deg_s, name)


def _view_of_an_end(ex: CellExecutor, step: Step, here: np.ndarray, tried: list[np.ndarray],
                    done: list[np.ndarray]) -> tuple[tuple[np.ndarray, str], np.ndarray] | None:
    """The nearest reachable view of the end of something lying that may be a missing object's tag, or None;
    the end is then done (one look each)."""
    from arrc_bt.manipulation import manipulation

    s = manipulation(ex.config).coverage
    missing = [label for label in needed_labels(ex, step) if ex.fresh(label) is None]
    T_cam_tcp = np.linalg.inv(ex.tcp_cam)
    ws = ex.config.limits.workspace_mm
    for aim, outward, label in lying_ends(ex, missing):
        if any(np.linalg.norm(aim - d) < _SAME_VIEW_MM for d in done):
            continue
        done.append(aim)
        views = [T_cam @ T_cam_tcp for dist in s.oblique_distances_mm
                 for T_cam in oblique_views(aim, s.oblique_elevations_deg, dist, s.oblique_azimuth_step_deg)
                 if float(np.dot(_unit_xy(T_cam[:3, 3] - aim), outward)) >= 0.5]      # within 60 degrees of beyond it
        views = [T for T in views if all(lo <= v <= hi for v, (lo, hi) in zip(T[:3, 3], (ws.x, ws.y, ws.z)))
                 and not any(_alike(T, u) for u in tried)]
        for T in sorted(views, key=lambda T: float(np.linalg.norm(T[:3, 3] - here)))[:_MAX_SOLVES]:
            q = _solve(ex, T)
            tried.append(T)
            if q is not None and _legs_inside(ex, q):
                return (T, f"oblique at an end of something lying at ({aim[0]:.0f}, {aim[1]:.0f}) mm: "
                           f"'{label}' on its side?"), q
    return None


def _unit_xy(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return np.array([v[0], v[1]]) / n if n > 1e-9 else np.zeros(2)


def lying_ends(ex: CellExecutor, labels: Sequence[str]) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Where the tag of each of ``labels`` may be if it lies on its side: the ends (aim point, outward xy
    direction) of each group of cells the height map knows standing above the table, away from every object
    the world model knows, with the object's shape lying down: its length along the long axis within a third
    of the object's height, its width about the object's width, its top below one and a half widths; aimed at
    half its top. Only objects at least twice as tall as they are wide (a bottle, not a box or a tray) are
    looked for lying: a search view spent on every box-sized thing in a cluttered scene is one not spent under
    the shelf."""
    hm = ex.height_map()
    occ = hm.occupied()
    if not len(occ):
        return []
    keep = np.ones(len(occ), dtype=bool)
    for known in ex.world.labels():
        est = ex.world.estimate(known, ex.now())
        if est is not None and known in ex.objects and known not in labels:
            r = ex.objects[known].footprint_radius_mm() + hm.cell_mm
            keep &= np.hypot(*(occ[:, :2] - est.position_mm[:2]).T) > r
    cells = occ[keep]
    out = []
    for group in _groups(np.arange(len(cells)), cells[:, :2]):
        pts = cells[group]
        if len(pts) < 3:
            continue
        centre = pts[:, :2].mean(axis=0)
        axis = np.linalg.svd(pts[:, :2] - centre, full_matrices=False)[2][0]
        along = (pts[:, :2] - centre) @ axis
        across = (pts[:, :2] - centre) @ np.array([-axis[1], axis[0]])
        length = float(along.max() - along.min()) + hm.cell_mm
        width = float(across.max() - across.min()) + hm.cell_mm
        top = float(pts[:, 2].max()) - hm.table_z
        for label in (x for x in labels if x in ex.objects):
            spec = ex.objects[label]
            tall, wide = spec.height_mm(), 2 * spec.footprint_radius_mm()
            if spec.tag is None or tall < 2 * wide or abs(length - tall) > tall / 3 \
                    or abs(width - wide) > wide / 2 + hm.cell_mm or top > 1.5 * wide:
                continue                            # cannot lie on its side (a tray, a box), or not its shape
            for sign, reach in ((1.0, along.max()), (-1.0, along.min())):
                aim = np.array([*(centre + axis * reach), hm.table_z + top / 2])
                out.append((aim, sign * axis, label))
    return out


def _legs_inside(ex: CellExecutor, q_goal: np.ndarray) -> bool:
    """Every leg of the joint move to ``q_goal`` ends with the TCP inside the workspace (the gate's check)."""
    ws = ex.config.limits.workspace_mm
    limit = ex.settings.single_move_leg_factor * ex.config.limits.max_single_move_mm
    legs = joint_legs(ex.q(), q_goal, ex.offset, limit)
    return all(all(lo <= v <= hi for v, (lo, hi) in zip(kin.fk(q, ex.offset)[:3, 3], (ws.x, ws.y, ws.z)))
               for q in legs)


def _joint_move_s(q0: np.ndarray, q1: np.ndarray, speed_deg_s: float) -> float:
    """About how long a joint move takes: the farthest joint at ``speed_deg_s`` plus the ramps
    (``_RAMP_S``)."""
    return float(np.degrees(np.max(np.abs(np.asarray(q1) - np.asarray(q0))))) / speed_deg_s + _RAMP_S


def _alike(T: np.ndarray, U: np.ndarray) -> bool:
    """Two TCP poses that would take much the same look (within ``_SAME_VIEW_MM`` and ``_SAME_VIEW_DEG``)."""
    return float(np.linalg.norm(T[:3, 3] - U[:3, 3])) < _SAME_VIEW_MM and \
        kin.rotation_angle_deg(T[:3, :3], U[:3, :3]) < _SAME_VIEW_DEG


def _search_candidates(ex: CellExecutor) -> list[tuple[np.ndarray, str]]:
    """TCP poses to look from, each with what it is: oblique views of each hidden area, then the top-down grid at
    the sweep height; those whose TCP is inside the workspace."""
    from arrc_bt.manipulation import manipulation

    s = manipulation(ex.config).coverage
    ws = ex.config.limits.workspace_mm
    T_cam_tcp = np.linalg.inv(ex.tcp_cam)
    out = []
    for area in ex.coverage.hidden_areas():
        if area["cells"] < max(1, s.min_new_cells):
            continue
        aim = np.array([*area["xy_mm"], area["z_mm"]], dtype=float)
        why = f"oblique at the hidden area ({aim[0]:.0f}, {aim[1]:.0f}) mm"
        out += [(T_cam @ T_cam_tcp, why) for d in s.oblique_distances_mm
                for T_cam in oblique_views(aim, s.oblique_elevations_deg, d, s.oblique_azimuth_step_deg)]
    h = ex.config.robot.scan.horizontal.height_mm
    yaw = math.degrees(math.atan2(ex.tcp()[1, 0], ex.tcp()[0, 0]))
    out += [(kin.down_pose((float(x), float(y), h), yaw), "top-down")
            for x in np.linspace(ws.x[0] + s.edge_pad_mm, ws.x[1] - s.edge_pad_mm, 6)
            for y in np.linspace(ws.y[0] + s.edge_pad_mm, ws.y[1] - s.edge_pad_mm, 7)]
    return [(T, why) for T, why in out if all(lo <= v <= hi for v, (lo, hi) in zip(T[:3, 3], (ws.x, ws.y, ws.z)))]


def oblique_views(aim: np.ndarray, elevations_deg: Sequence[float], distance_mm: float,
                  azimuth_step_deg: float) -> list[np.ndarray]:
    """Camera poses (optical frame, base frame) looking at ``aim`` from ``distance_mm`` away, from every
    ``azimuth_step_deg`` round it at each elevation above the table; image rows level (as the arc views')."""
    out = []
    for elevation in elevations_deg:
        e = math.radians(elevation)
        for azimuth in np.arange(0.0, 360.0, azimuth_step_deg):
            a = math.radians(float(azimuth))
            eye = aim + distance_mm * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
            z = (aim - eye) / np.linalg.norm(aim - eye)
            x = np.cross(z, [0.0, 0.0, 1.0])
            x /= np.linalg.norm(x)
            T = np.eye(4)
            T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
            out.append(T)
    return out


def _solve(ex: CellExecutor, T_tcp: np.ndarray) -> np.ndarray | None:
    """Joints reaching ``T_tcp`` (IK from the arm's joints, else from each arc view's), or None."""
    seeds = [ex.q(), *(np.radians(q) for _name, q in ex.config.robot.scan.arc.views())]
    for seed in seeds:
        r = kin.ik(T_tcp, seed, ex.offset)
        if r.ok:
            return r.q
    return None


def _line_to(ex: CellExecutor, goal: np.ndarray, speed: float, what: str) -> Callable[[], Script]:
    """A straight move to ``goal`` in legs within the single-move limit (planned when it starts)."""
    return lambda: ex.level_move(goal, speed, what)


def _joints_to(ex: CellExecutor, q_goal: np.ndarray, speed_deg_s: float, what: str) -> Callable[[], Script]:
    """A joint-space move to ``q_goal`` in legs whose TCP stays within the single-move limit of each leg's start."""

    def go() -> Script:
        legs = joint_legs(ex.q(), q_goal, ex.offset,
                          ex.settings.single_move_leg_factor * ex.config.limits.max_single_move_mm)
        for i, q in enumerate(legs):
            label = what if len(legs) == 1 else f"{what} ({i + 1}/{len(legs)})"
            yield from ex.move(ex.gated_joint(q, speed_deg_s), label)

    return go


def joint_legs(q0: np.ndarray, q1: np.ndarray, offset: Any, limit_mm: float) -> list[np.ndarray]:
    """Intermediate joint targets along q0 -> q1 such that, within each leg, the TCP never gets farther than
    ``limit_mm`` from where the leg started (the runtime monitor's single-move check along the path)."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    samples = [q0 + (q1 - q0) * t for t in np.linspace(0.0, 1.0, _JOINT_SAMPLES + 1)]
    tcps = [kin.fk(q, offset)[:3, 3] for q in samples]
    legs, start = [], 0
    for i in range(1, len(samples)):
        if np.linalg.norm(tcps[i] - tcps[start]) > limit_mm and i - 1 > start:
            legs.append(samples[i - 1])
            start = i - 1
    legs.append(samples[-1])
    return legs


def variants(step: Step) -> tuple[str, ...]:
    """The scan kinds the step's strategy tries, in order."""
    return VARIANTS[step.params.get("strategy", "auto")]


def _seen(step: Step, held: str | None) -> dict[str, Any] | None:
    """The target's tag seen where it truly is (seen), when the step names a target."""
    return {"seen": {"objects": [step.target]}} if step.target else None


_PARAMS = common(
    target=target("object that must be seen for the scan to succeed (optional)", required=False),
    strategy=Param("enum", "auto = horizontal, falling back to arc", "-", choices=tuple(VARIANTS), default="auto"),
    speed_mm_s=SPEED)

ACTIONS = [
    ActionDef("SCAN_AREA", "Look for objects: a horizontal sweep, then an arc scan if the target is unseen.",
              _PARAMS, success=_seen, variants=variants, label="Scan for {target}: horizontal, then arc"),
    ActionDef(SCAN_HORIZONTAL, "The horizontal sweep of SCAN_AREA (compiler kind).", _PARAMS, scan_horizontal,
              success=_seen, in_plan=False, label="horizontal sweep"),
    ActionDef(SCAN_ARC, "The arc scan of SCAN_AREA (compiler kind).", _PARAMS, scan_arc, success=_seen,
              in_plan=False, label="arc scan LEFT/CENTER/RIGHT"),
]
