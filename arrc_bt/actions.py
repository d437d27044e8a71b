"""The actions of the plan vocabulary, one script each, over the cell executor's building blocks.

A script is a generator run one control tick per ``yield`` (see :class:`~arrc_bt.executor.ScriptAction`):
it reads like what the arm does, top to bottom. Motions go through :meth:`CellExecutor.move` (safety-gated,
streamed one setpoint a tick, grasp watched), looks through :meth:`CellExecutor.observe` (perception into
the world model). A script fails by raising :class:`~arrc_bt.executor.ActionFailed` with a reason a person
and a replanner can act on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.executor import EMERGENCY_RETREAT, SCAN_ARC, SCAN_HORIZONTAL, ActionFailed, CellExecutor, Script
from arrc_bt.plan import Step


def scan_horizontal(ex: CellExecutor, step: Step) -> Script:
    """Sweep the configured waypoints at a fixed height, looking down; stop early once the target is seen."""
    scan = ex.config.robot.scan.horizontal
    speed = min(step.params["speed_mm_s"], scan.speed_mm_s)
    yaw = math.degrees(math.atan2(ex.tcp()[1, 0], ex.tcp()[0, 0]))
    waypoints = list(scan.waypoints_xy_mm)
    here = ex.tcp()[:3, 3]
    if math.dist(waypoints[-1], here[:2]) < math.dist(waypoints[0], here[:2]):
        waypoints.reverse()                          # a second sweep starts from the end it is at
    views = [(f"sweep waypoint {i + 1}", ex.gated_line(kin.down_pose((x, y, scan.height_mm), yaw), speed))
             for i, (x, y) in enumerate(waypoints)]
    yield from _look_around(ex, step, views, scan.dwell_s, "horizontal sweep")


def scan_arc(ex: CellExecutor, step: Step) -> Script:
    """Look obliquely from the LEFT, CENTER and RIGHT configurations; stop once the target is seen.

    The views are visited nearest first from wherever the arm is (after a sweep that may be the far end of
    the table), so no leg between views is longer than the single-move limit needs it to be.
    """
    arc = ex.config.robot.scan.arc
    views, here = list(arc.views()), ex.tcp()[:3, 3]
    order = []
    while views:
        nearest = min(views, key=lambda v: float(np.linalg.norm(kin.fk(np.radians(v[1]), ex.offset)[:3, 3] - here)))
        views.remove(nearest)
        order.append(nearest)
        here = kin.fk(np.radians(nearest[1]), ex.offset)[:3, 3]
    views = [(f"arc view {name}", ex.gated_joint(np.radians(joints_deg), arc.joint_speed_deg_s))
             for name, joints_deg in order]
    yield from _look_around(ex, step, views, arc.dwell_s, "arc scan")


def _look_around(ex: CellExecutor, step: Step, views: list[tuple[str, Callable[[np.ndarray], Any]]],
                 dwell_s: float, what: str) -> Script:
    """Move to each view in turn and look; done as soon as the target is seen, a failure if it never is."""
    for name, plan_move in views:
        yield from ex.move(plan_move, name)
        yield from ex.observe(dwell_s)
        if step.target and ex.seen(step.target):
            return
    if not ex.seen(step.target):
        target = f"'{step.target}'" if step.target else "any tagged object"
        raise ActionFailed(f"{target} not seen by the {what}", "not_found")


def approach_object(ex: CellExecutor, step: Step) -> Script:
    """Go to the hover pose above the grasp, re-observe from there, and correct once if the object moved.

    This is the vision gate: the descent that follows uses the estimate confirmed from the hover pose.
    """
    target, hover, speed = step.target, step.params["hover_mm"], step.params["speed_mm_s"]
    for attempt in range(2):
        est = ex.require(target)
        goal = ex.grasp_pose(target, est)
        goal[2, 3] += hover
        yield from ex.travel_above(goal, speed, f"hover {hover:g} mm above {target}")
        seen = yield from ex.observe(0.2)
        for _ in range(2):          # a moved object is "disputed" until consistent frames confirm the move
            known = ex.world.estimate(target, ex.now())
            if known is None or not known.disputed:
                break
            seen = yield from ex.observe(0.1)
        if not any(o.label == target for o in seen):
            # Occluded from above (a tag under an overhang, seen only obliquely): descend on the estimate
            # that was fresh when the approach began, and say so in the record.
            ex.context.events.emit("approach_unconfirmed", target=target, estimate_age_s=round(
                ex.now() - est.last_seen, 2), reason="target not visible from the hover pose")
            ex.context.data.setdefault("grasp_targets", {})[target] = ex.grasp_pose(target, est)
            ex.context.data.setdefault("object_poses", {})[target] = ex.object_pose(target, est)
            # Something overhangs the tag while the grasp point is reachable from above: after the grasp
            # the object is drawn out tag-end last (along tag -> grasp point) before it rises; when the two
            # coincide, back along the line of sight that did see the tag, which is free space.
            grasp_xy = ex.context.data["grasp_targets"][target][:2, 3]
            out = grasp_xy - est.position[:2]
            camera = ex.context.data.get("seen_from", {}).get(target)
            if np.linalg.norm(out) < 10.0 and camera is not None:
                out = np.asarray(camera[:2], dtype=float) - est.position[:2]
            if np.linalg.norm(out) > 1e-6:
                ex.context.data.setdefault("overhang", {})[target] = out / np.linalg.norm(out)
            return
        after = ex.require(target)
        drift = float(np.linalg.norm(after.position[:2] - est.position[:2]))
        if drift <= ex.settings.approach_tolerance_mm:
            ex.context.data.setdefault("grasp_targets", {})[target] = ex.grasp_pose(target, after)
            ex.context.data.setdefault("object_poses", {})[target] = ex.object_pose(target, after)
            return
        ex.context.events.emit("approach_correction", target=target, drift_mm=round(drift, 2), attempt=attempt + 1)
    raise ActionFailed(f"'{target}' kept moving between observations "
                       f"(> {ex.settings.approach_tolerance_mm:g} mm)", "failed")


def descend_to_grasp(ex: CellExecutor, step: Step) -> Script:
    target = step.target
    spec = ex.spec(target)
    width = ex.cell.gripper.state().width_mm
    if spec.grasp is not None and width < spec.grasp.width_mm + ex.settings.jaw_margin_mm:
        raise ActionFailed(f"jaws open {width:.0f} mm, too narrow for '{target}' ({spec.grasp.width_mm:g} mm): "
                           "open the gripper first", "refused")
    goal = ex.context.data.get("grasp_targets", {}).get(target)
    if goal is None:
        goal = ex.grasp_pose(target, ex.require(target))
    goal = goal.copy()
    goal[2, 3] += step.params["offset_mm"]
    ex.context.data["grasp_target"] = target             # what the next CLOSE_GRIPPER will be holding
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"descend to grasp {target}")


def close_gripper(ex: CellExecutor, step: Step) -> Script:
    from arrc_bt.safety import GraspMonitor, GraspOutcome, Refusal, check_gripper_command

    closed = ex.config.gripper.stroke_mm[0]
    speed, force = step.params["speed_sdk"], step.params["force_sdk"]
    try:
        check_gripper_command(closed, speed, force, ex.config, ex.mode)
    except Refusal as err:
        raise ActionFailed(str(err), "refused") from None
    ex.cell.gripper.command(closed, speed, force)
    monitor = GraspMonitor(ex.config, mode=ex.mode)
    monitor.start(ex.now())
    while (outcome := monitor.update(ex.now(), ex.cell.gripper.state())) == GraspOutcome.PENDING:
        yield
    state = ex.cell.gripper.state()
    if outcome in GraspOutcome.EMERGENCY:
        ex.cell.gripper.emergency_open()
        raise ActionFailed(f"gripper {outcome}: opened (width {state.width_mm:.1f} mm, load {state.load:.1f})")
    target = ex.context.data.get("grasp_target")
    if outcome == GraspOutcome.HOLDING:
        if target:
            ex.context.data["held"] = target
            # It rested on the table when grasped: its lowest point hangs this far below the TCP (less a
            # millimetre, so the pose it was picked from passes the floor check it defines).
            ex.context.data["held_below_mm"] = max(0.0, ex.tcp()[2, 3] - ex.floor_z_mm - 1.0)
            seen_at = ex.context.data.get("object_poses", {}).get(target)
            if seen_at is not None:                      # how it sits in the hand (which of the two yaws)
                ex.context.data["held_in_tcp"] = np.linalg.inv(ex.tcp()) @ seen_at
            ex.world.forget(target)          # it moves with the gripper now
        ex.grasp_monitor = monitor
        ex.context.events.emit("grasp", target=target, width_mm=round(state.width_mm, 1), load=round(state.load, 1))
        return
    if step.params["expect_object"] == "yes":
        raise ActionFailed(f"grasp failed: nothing held (jaws at {state.width_mm:.1f} mm, load {state.load:.1f})")


def open_gripper(ex: CellExecutor, step: Step) -> Script:
    from arrc_bt.plan import ACTIONS

    width, speed = step.params["width_mm"], step.params["speed_sdk"]
    force = ACTIONS["CLOSE_GRIPPER"].params["force_sdk"].default(ex.config)
    ex.cell.gripper.command(width, speed, force)
    ex.context.data.pop("held", None)
    ex.context.data.pop("held_below_mm", None)
    ex.context.data.pop("held_in_tcp", None)
    ex.grasp_monitor = None
    yield
    while ex.cell.gripper.state().moving:
        yield


def retreat_z(ex: CellExecutor, step: Step) -> Script:
    """Rise straight up; an object grasped from under an overhang is first drawn out of it (see approach)."""
    out = ex.context.data.get("overhang", {}).pop(ex.held, None) if ex.held else None
    if out is not None:
        d = ex.settings
        slow = min(step.params["speed_mm_s"], d.overhang_speed_mm_s)
        lift = ex.tcp()
        lift[2, 3] += d.overhang_lift_mm
        yield from ex.move(ex.gated_line(lift, slow), "lift clear of the table")
        slide = ex.tcp()
        slide[:2, 3] += out * d.overhang_extract_mm
        ex.context.events.emit("extract", target=ex.held, direction=[round(float(v), 3) for v in out],
                               distance_mm=d.overhang_extract_mm)
        yield from ex.move(ex.gated_line(slide, slow), f"draw {ex.held} out from under the overhang")
    goal = ex.tcp()
    ceiling = ex.config.limits.workspace_mm.z[1]
    want = goal[2, 3] + step.params["distance_mm"]
    goal[2, 3] = min(want, ceiling - 1.0)
    if want > goal[2, 3]:
        ex.context.events.emit("retreat_capped", wanted_z_mm=round(want, 1), z_mm=round(goal[2, 3], 1))
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), f"retreat {step.params['distance_mm']:g} mm")


def move_to_pose(ex: CellExecutor, step: Step) -> Script:
    goal = kin.pose(step.params["xyz_mm"], step.params["rpy_deg"])
    yield from ex.move(ex.gated_line(goal, step.params["speed_mm_s"]), "move to pose")


def place_on(ex: CellExecutor, step: Step) -> Script:
    """Carry the held object above the target, look again, then lower it to ``clearance_mm`` above the surface.

    The target (a tray) does not have to be graspable or freshly seen to be carried to: its last estimate
    takes the arm above it, and the look from there refines where to lower (vision gating for placing).
    """
    held, target = ex.held, step.target
    if not held:
        raise ActionFailed("nothing is held", "refused")
    dest, held_spec = ex.spec(target), ex.spec(held)
    surface = dest.container.floor_mm if dest.container is not None else dest.height_mm()
    speed = step.params["speed_mm_s"]

    below = ex.context.data.get("held_below_mm", held_spec.grasp.height_mm)

    def place_pose(est: Any) -> np.ndarray:
        """The best-fitting placement the arm can reach (IK, joint limits) from where it is."""
        T_dest = ex.object_pose(target, est)
        candidates = _fit_in(ex.tcp(), held_spec, T_dest, dest, ex.context.data.get("held_in_tcp"))
        for T in candidates:
            T[2, 3] = T_dest[2, 3] + surface + below + step.params["clearance_mm"]
            above = T.copy()
            above[2, 3] += step.params["hover_mm"]
            if all(kin.ik(P, ex.q(), ex.offset).ok for P in (above, T)):
                return T
        return candidates[0]                          # the gate will say why it cannot be reached

    est = ex.world.estimate(target, ex.now())
    if est is None:
        raise ActionFailed(f"'{target}' has not been observed", "not_found")
    place = place_pose(est)
    above = place.copy()
    above[2, 3] = place[2, 3] + step.params["hover_mm"]
    yield from ex.travel_above(above, speed, f"carry {held} above {target}")
    seen = yield from ex.observe(0.2)
    if any(o.label == target for o in seen):
        place = place_pose(ex.world.estimate(target, ex.now()))
    else:
        ex.context.events.emit("place_unconfirmed", target=target, age_s=round(ex.now() - est.last_seen, 2))
    x, y, z = place[:3, 3]
    ex.context.events.emit("place", target=target, held=held, tcp_xyz_mm=[round(float(v), 1) for v in (x, y, z)],
                           yaw_deg=round(math.degrees(math.atan2(place[1, 0], place[0, 0])), 1))
    yield from ex.move(ex.gated_line(place, min(speed, ex.settings.place_lower_speed_mm_s)),
                       f"lower {held} onto {target}")


def _fit_in(current: np.ndarray, held: Any, T_dest: np.ndarray, dest: Any,
            held_in_tcp: np.ndarray | None = None) -> list[np.ndarray]:
    """Down-pointing TCP poses over ``dest`` that centre the held object's footprint in it, best first.

    A long object (the screwdriver) fits a tray only along its long side: the yaws every 15° are ranked by
    the margin they leave inside the container's inner rectangle (a plain surface: its footprint), the
    smaller turn from the current yaw breaking ties. ``held_in_tcp`` is how the object sits in the hand
    (recorded at the grasp); without it, as its grasp hint says.
    """
    corners = np.c_[held.footprint_corners_mm(), np.zeros(4), np.ones(4)]           # object frame
    T_tcp_obj = held_in_tcp if held_in_tcp is not None else np.linalg.inv(held.grasp_in_object())
    in_tcp = (T_tcp_obj @ corners.T).T[:, :2]
    centre = in_tcp.mean(axis=0)
    inner = dest.container.inner_size_mm if dest.container is not None else None
    half = np.asarray(inner, dtype=float) / 2 if inner is not None else np.abs(dest.footprint_corners_mm()).max(0)
    R_dest = T_dest[:2, :2]
    yaw_now = math.atan2(current[1, 0], current[0, 0])

    def tcp_xy(yaw: float) -> np.ndarray:
        """Base-frame xy of a TCP-frame point for a down-pointing TCP at ``yaw`` (its y axis is mirrored)."""
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([[c, s], [s, -c]])

    def score(k: int) -> tuple[float, float]:
        yaw = yaw_now + math.radians(15.0 * k)
        in_dest = (in_tcp - centre) @ tcp_xy(yaw).T @ R_dest      # footprint corners, container frame
        turn = abs(math.remainder(yaw - yaw_now, 2 * math.pi))
        return round(float(np.min(half - np.abs(in_dest))), 0), -turn

    def pose(k: int) -> np.ndarray:
        yaw = yaw_now + math.radians(15.0 * k)
        T = kin.down_pose((0.0, 0.0, current[2, 3]), math.degrees(yaw))
        T[:2, 3] = T_dest[:2, 3] - tcp_xy(yaw) @ centre
        return T

    return [pose(k) for k in sorted(range(24), key=score, reverse=True)]


def go_home(ex: CellExecutor, step: Step) -> Script:
    home = np.radians(ex.config.robot.poses.home_joints_deg)
    yield from ex.move(ex.gated_joint(home, step.params["joint_speed_deg_s"]), "go home")


def wait(ex: CellExecutor, step: Step) -> Script:
    yield from ex.dwell(step.params["duration_sec"])


def emergency_retreat(ex: CellExecutor, step: Step | None) -> Script:
    """Stop, open the gripper only on a gripper anomaly, rise to the safe height with a capped move."""
    from arrc_bt.motion import HoldTrajectory, MotionError
    from arrc_bt.safety import emergency_response, plan_retreat

    ex.hold()
    violation = ex.context.violation
    yield                                            # one tick at rest before moving again
    fault = ex.cell.arm.fault()
    if fault:
        ex.cell.arm.clear_fault()
        ex.context.events.emit("arm_fault_cleared", fault=fault, cleared=ex.cell.arm.fault() is None)
        if ex.cell.arm.fault():
            raise ActionFailed(f"cannot retreat: the arm fault does not clear: {fault}", "failed")
        yield
    try:
        if violation is not None and hasattr(violation, "gripper_anomaly"):
            response = emergency_response(violation, ex.q(), ex.config, ex.offset, ex.mode)
            if response.open_gripper:
                ex.cell.gripper.emergency_open()
            traj = response.trajectory
        else:
            traj = plan_retreat(ex.q(), ex.config, ex.offset, mode=ex.mode)
    except MotionError as err:
        raise ActionFailed(f"cannot retreat: {err}", "failed") from None
    if isinstance(traj, HoldTrajectory):
        return
    ex.grasp_monitor = None                          # a slip during the retreat must not abort it
    yield from ex.move(lambda q: traj, "emergency retreat to safe height")


SCRIPTS: dict[str, Callable[[CellExecutor, Any], Script]] = {
    SCAN_HORIZONTAL: scan_horizontal,
    SCAN_ARC: scan_arc,
    "APPROACH_OBJECT": approach_object,
    "DESCEND_TO_GRASP": descend_to_grasp,
    "CLOSE_GRIPPER": close_gripper,
    "OPEN_GRIPPER": open_gripper,
    "RETREAT_Z": retreat_z,
    "MOVE_TO_POSE": move_to_pose,
    "PLACE_ON": place_on,
    "GO_HOME": go_home,
    "WAIT": wait,
    EMERGENCY_RETREAT: emergency_retreat,
}
