"""The cell executor: what every action script of the registry shares over the ports.

The :class:`CellExecutor` is the compiler's action factory and gate for one cell. It runs the script each
registered action declares (the registry is handed to it: this module imports no action) and gives the
scripts their building blocks: safety-gated motions streamed one setpoint a tick with the grasp watched
(:meth:`~CellExecutor.move`), looks that fuse perception into the world model (:meth:`~CellExecutor.observe`),
the typed task state they share (``context.state``) and the object library's geometry.

The action lifecycle (:class:`~arrc_bt.lifecycle.Action`, :class:`~arrc_bt.lifecycle.ScriptAction`,
:class:`~arrc_bt.lifecycle.ActionFailed`, the factory and gate protocols) lives in :mod:`arrc_bt.lifecycle`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.context import TaskContext
from arrc_bt.failures import FailureKind
from arrc_bt.lifecycle import Action, ActionFailed, Script, ScriptAction
from arrc_bt.ports import Cell
from arrc_bt.state import TaskState

if TYPE_CHECKING:
    from arrc_bt.actions.registry import ActionDef
    from arrc_bt.objects import ObjectLibrary, ObjectSpec
    from arrc_bt.perception import Observation, TagPerception
    from arrc_bt.plan import Step
    from arrc_bt.safety import GraspMonitor, SafetyMode, SafetyMonitor, ToolEnvelope
    from arrc_bt.world import ObjectEstimate, WorldModel

__all__ = ["CONTACT_KINDS", "CellExecutor"]

#: How many of an object's grasps (best first) are tried for one whose descent clears the neighbours.
_GRASP_OPTIONS = 8


def _flip(T: np.ndarray) -> np.ndarray:
    """The same grasp with the jaws turned half a turn (a parallel gripper is symmetric)."""
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ kin.rot_z(math.pi)
    return out


def _yaw_deg(T: np.ndarray) -> float:
    return math.degrees(math.atan2(T[1, 0], T[0, 0]))


#: The actions whose moves mean to touch their target (the object grasped, or placed onto): the swept-volume
#: check leaves that object out while they run.
CONTACT_KINDS = frozenset({"DESCEND_TO_GRASP", "CLOSE_GRIPPER", "PLACE_ON"})


def _unseen_near(hm: Any, xy_path: np.ndarray, reach_mm: float) -> bool:
    """Whether the height map has not seen some of the table within ``reach_mm`` of the polyline."""
    from arrc_bt.safety.collision import _distance_to_path

    gx, gy = hm.cell_centres()
    near = _distance_to_path(np.c_[gx.ravel(), gy.ravel()], xy_path) <= reach_mm
    return bool(np.any(~hm.known.ravel()[near]))


class CellExecutor:
    """Makes the actions of a plan for one cell, and holds what they share.

    It is both the compiler's :class:`~arrc_bt.lifecycle.ActionFactory` (``executor(kind, step)``) and its
    :class:`~arrc_bt.lifecycle.Gate` (``precheck``). Motions go through the safety gate
    (:func:`arrc_bt.safety.gate_linear` / :func:`~arrc_bt.safety.gate_joint`), which plans them with the caps;
    frames go through perception into the world model.

    Args:
        cell: the ports.
        config: the cell's configuration.
        context: the run's shared context (world model, events, failures, task state).
        perception: tag + depth perception for this cell's camera.
        objects: the object library (grasp hints, containers) from ``config/objects.yaml``.
        mode: the safety mode (caps off only as a simulation ablation).
        monitor: the runtime safety monitor, told where each move starts (its single-move check).
        actions: the action registry whose scripts run (``arrc_bt.actions.REGISTRY``); passed in, so this
            module never imports the actions whose scripts import it.
    """

    def __init__(self, cell: Cell, config: Config, context: TaskContext, perception: TagPerception,
                 objects: ObjectLibrary, mode: SafetyMode | None = None, monitor: SafetyMonitor | None = None,
                 *, actions: Mapping[str, ActionDef]):
        from arrc_bt.safety import SafetyMode

        self.cell, self.config, self.context = cell, config, context
        self.perception, self.objects, self.actions = perception, objects, actions
        self.monitor = monitor
        self.mode = mode or SafetyMode.for_cell(cell)
        self.offset = tuple(config.gripper.tcp_offset_mm)
        self.settings = config.robot.executor
        self.period = config.robot.control.period_s
        self.follower: Any = None
        self.grasp_monitor: GraspMonitor | None = None
        self.frames = 0
        self.coverage: Any = None    # the scans' arrc_bt.coverage.CoverageMap, built by the first scan of the run
        self.grasp_choice: dict[str, np.ndarray] = {}   # label -> grasp in the object frame a regrasp chose
        self.aimed: dict[str, np.ndarray] = {}          # label -> the grasp last aimed at, object frame (judges)
        self.placed: dict[str, np.ndarray] = {}         # label -> its frame where PLACE_ON set it down this run
        self.current: tuple[str, Step | None] | None = None   # the kind and step of the action running now
        self.seen_tag: dict[str, int] = {}       # the tag last read on each object: how it lies (held: forgotten)
        self._tool_cache: tuple[Any, Any] | None = None        # the swept-volume tool model at the last opening
        self._obstacles_cache: tuple[Any, Any] | None = None   # the known world as of the last check, and its key
        self._separations: list[tuple[Any, Any]] = []   # (planned trajectory, contact it separates), not yet run

    # ---------------------------------------------------------------------------------- factory and gate

    def __call__(self, kind: str, step: Step | None) -> Action:
        defn = self.actions.get(kind)
        if defn is None:
            raise KeyError(f"no registered action {kind!r} (known: {', '.join(self.actions)})")
        script = defn.script
        if script is None:           # only an action with variants may have none: the compiler runs those
            raise KeyError(f"action {kind!r} has no script of its own: compile its step, which runs its variants "
                           "(a fallback of their kinds) instead of asking the factory for it")
        return ScriptAction(kind, lambda: self._begin(kind, step, script), self.hold)

    def _begin(self, kind: str, step: Step | None, script: Callable[[CellExecutor, Any], Script]) -> Script:
        """Note which action runs (the swept-volume check leaves out what its step means to touch), then run it."""
        self.current = (kind, step)
        return script(self, step)

    def precheck(self, step: Step) -> str | None:
        fault = self.cell.arm.fault()
        if fault:
            return f"arm fault: {fault}"
        gripper = self.cell.gripper.state()
        if gripper.fault:
            return f"gripper fault: {gripper.fault}"
        return None

    # ------------------------------------------------------------------------------------------ state

    @property
    def world(self) -> WorldModel:
        assert self.context.world is not None, "the executor needs a world model in its context"
        return self.context.world

    @property
    def state(self) -> TaskState:
        return self.context.state

    @property
    def held(self) -> str | None:
        return self.state.held_label

    def held_below_mm(self) -> float:
        """How far the held object hangs below the TCP (0 when nothing is held)."""
        if self.state.held is not None:
            return self.state.held.below_mm
        return 0.0

    def now(self) -> float:
        return self.cell.clock.now()

    def q(self) -> np.ndarray:
        return np.asarray(self.cell.arm.joint_positions(), dtype=float)

    def tcp(self) -> np.ndarray:
        return kin.fk(self.q(), self.offset)

    def hold(self) -> None:
        """Stop streaming and hold where the arm is (the cancel path of every action)."""
        if self.follower is not None:
            self.follower.cancel(self.now())
            self.follower = None
        self.cell.arm.stop()

    # -------------------------------------------------------------------------------- building blocks

    def move(self, plan_move: Callable[[np.ndarray], Any], what: str) -> Script:
        """Plan a motion from the arm's current joints, then stream it one setpoint per tick.

        ``plan_move(q) -> Trajectory`` is a safety-gated planner; a refusal fails the action as
        ``refused`` before anything moves. While an object is held, the grasp is watched every tick.
        """
        from arrc_bt.motion import MotionError, MotionFollower

        q0 = self.q()
        try:
            traj = plan_move(q0)
        except MotionError as err:
            raise ActionFailed(f"{what} refused: {err}", FailureKind.REFUSED) from None
        if traj.duration <= 0.0:
            return
        self._record_separations(traj)
        self.follower = MotionFollower()
        self.follower.start(traj, self.now())
        self.monitor_move(q0)
        self.context.events.emit("move", what=what, duration=round(traj.duration, 3),
                                 info=getattr(getattr(traj, "info", None), "binding", None))
        while True:
            t_next = self.now() + self.period
            self.cell.arm.command_joints(self.follower.setpoint(t_next))
            self._watch_grasp()
            if self.follower.done(t_next):
                break
            yield
        self.follower = None
        yield from self._settle(traj.joints_at(traj.duration))
        self.monitor_move(None)

    def _record_separations(self, traj: Any) -> None:
        """Write the contacts the swept-volume check let ``traj`` separate (``contact_separates``), now that it
        runs; what other plans noted (checked, never run) is dropped."""
        separations, self._separations = [sep for t, sep in self._separations if t is traj], []
        for sep in separations:
            self.context.events.emit("contact_separates", part=sep.part, obstacle=sep.obstacle,
                                     start_depth_mm=round(sep.start_depth_mm, 1), depth_mm=round(sep.depth_mm, 1),
                                     reason=sep.text())

    def _settle(self, final: np.ndarray) -> Script:
        """Let the servo loop catch up with the last setpoint (at most ``servo_catch_up_s``)."""
        tolerance = math.radians(self.settings.settle_tolerance_deg)
        for _ in range(int(self.settings.servo_catch_up_s / self.period)):
            yield
            self._watch_grasp()
            if np.max(np.abs(self.q() - final)) < tolerance:
                break

    def monitor_move(self, q0: np.ndarray | None) -> None:
        """Tell the runtime monitor where a move starts (its single-move check), or that it ended."""
        if self.monitor is None:
            return
        if q0 is None:
            self.monitor.end_move()
        else:
            self.monitor.begin_move(q0)

    def travel_above(self, goal: np.ndarray, speed: float, what: str) -> Script:
        """Reach ``goal`` from above: rise to a clear height, travel level, then go straight down.

        The clear height keeps the fingers, and a held object hanging below them, ``travel_clearance_mm`` above
        the top of everything known near the path (:meth:`clear_height`). A diagonal move toward a low target
        could sweep the wrist or the load through a tall neighbour; this path cannot, and every leg of it
        passes the swept-volume check before it starts (:meth:`travel_refusal` asks the same of it beforehand).
        """
        rise, via = self._travel_legs(self.tcp(), goal, what)
        if rise is not None:
            yield from self.move(self.gated_line(rise[0], speed), rise[1])
        if via is not None:
            yield from self.level_move(via, speed, f"{what}: level move")
        yield from self.move(self.gated_line(goal, speed), what)

    def travel_refusal(self, goal: np.ndarray, speed: float, what: str) -> str | None:
        """Why :meth:`travel_above` to ``goal`` would be refused as things stand now, in its words (``"<what>:
        level move refused: ..."``), or None when every leg passes. Each leg is planned by the same gate from
        the joints where the one before ends; nothing moves and nothing is recorded (a placement checks the way
        to it before it is chosen)."""
        from arrc_bt.motion import MotionError

        q = self.q()
        rise, via = self._travel_legs(kin.fk(q, self.offset), goal, what)
        try:
            if rise is not None:
                q = self._planned(q, rise[0], speed, rise[1])
            for leg, label in ([] if via is None else self._level_legs(q, via, f"{what}: level move")):
                q = self._planned(q, leg, speed, label)
            self._planned(q, goal, speed, what)
        except MotionError as err:
            return str(err)
        return None

    def line_refusal(self, goal: np.ndarray, speed: float, what: str) -> str | None:
        """Why the straight move from here to ``goal`` would be refused now (None: it passes); nothing moves."""
        from arrc_bt.motion import MotionError

        try:
            self._planned(self.q(), goal, speed, what)
        except MotionError as err:
            return str(err)
        return None

    def _planned(self, q: np.ndarray, goal: np.ndarray, speed: float, what: str) -> np.ndarray:
        """The joints where :meth:`gated_line`'s move from ``q`` to ``goal`` ends, planned and not run.

        Raises:
            MotionError: ``"<what> refused: <the gate's reason>"``, as :meth:`move` words it."""
        from arrc_bt.motion import MotionError

        try:
            traj = self.gated_line(goal, speed)(q)
        except MotionError as err:
            raise MotionError(f"{what} refused: {err}") from None
        return np.asarray(traj.joints_at(traj.duration), dtype=float)

    def _travel_legs(self, here: np.ndarray, goal: np.ndarray,
                     what: str) -> tuple[tuple[np.ndarray, str] | None, np.ndarray | None]:
        """:meth:`travel_above`'s rise from ``here`` (its goal and label; None when already high enough) and the
        goal of its level move at the clear height (None when ``goal`` is no lower than that)."""
        travel_z = max(here[2, 3], goal[2, 3], self.clear_height(np.array([here[:2, 3], goal[:2, 3]])))
        level = self.settings.min_rise_mm
        rise = None
        if travel_z > here[2, 3] + level:
            up = here.copy()
            up[2, 3] = travel_z
            rise = (up, f"{what}: rise to {travel_z:.0f} mm")
        via = goal.copy()
        via[2, 3] = travel_z
        return rise, (via if travel_z > goal[2, 3] + level else None)

    def level_move(self, goal: np.ndarray, speed: float, what: str) -> Script:
        """A level transfer, in legs no longer than the single-move limit allows.

        The limit bounds how far one command can take the arm; a transfer across the table the executor
        planned itself (at a clear height, inside the workspace box) is sent as several such commands, each
        gated on its own, rather than refused. The wrist turns the nearer way round (:func:`arrc_bt.wrist.vias`).
        """
        for leg, label in self._level_legs(self.q(), goal, what):
            yield from self.move(self.gated_line(leg, speed), label)

    def _level_legs(self, q: np.ndarray, goal: np.ndarray, what: str) -> list[tuple[np.ndarray, str]]:
        """:meth:`level_move`'s legs from joints ``q`` to ``goal``: each leg's TCP goal and label."""
        from arrc_bt import wrist

        start = kin.fk(q, self.offset)
        limit = self.settings.single_move_leg_factor * self.config.limits.max_single_move_mm
        legs = max(1, math.ceil(float(np.linalg.norm(goal[:3, 3] - start[:3, 3])) / limit))
        turns = wrist.vias(q, goal, self.offset, legs)     # J6 the nearer way round (arrc_bt/wrist.py)
        out = []
        for i, turn in enumerate(turns, start=1):
            leg = goal.copy()
            leg[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * i / len(turns)
            leg[:3, :3] = turn
            out.append((leg, what if len(turns) == 1 else f"{what} ({i}/{len(turns)})"))
        return out

    def clear_height(self, xy_path: np.ndarray | None = None) -> float:
        """TCP height at which nothing worn or carried can touch what stands near ``xy_path`` (a polyline of TCP
        x/y; None: anywhere on the table); capped below the ceiling.

        What stands there is the highest of: the tagged objects and the height map's obstacles within the tool's
        reach of the path (:meth:`Obstacles.clear_top <arrc_bt.safety.collision.Obstacles.clear_top>`), and,
        where the map has not seen the path, the tallest object of the library (a scan that stopped once it saw
        its target has not mapped the table). When even the ceiling does not clear it, the swept-volume check
        of the travel refuses it, naming the obstacle.
        """
        tallest = max((spec.height_mm() for spec in self.objects.objects.values()), default=0.0)
        reach = self.tool_reach_mm()
        hm = self.world.height_map
        if xy_path is None or hm is None:
            tops = [row["position_mm"][2] for row in self.world.summary(self.now())]
            tops.append(self.floor_z_mm + tallest)
        else:
            tops = [self.obstacles().clear_top(np.asarray(xy_path, dtype=float), reach)]
            if _unseen_near(hm, np.asarray(xy_path, dtype=float), reach):
                tops.append(self.floor_z_mm + tallest)
        clearance = self.settings.travel_clearance_mm
        return min(max(tops) + clearance + self.held_below_mm(), self.ceiling_z_mm)

    def tool_reach_mm(self) -> float:
        """How far from the TCP axis the gripper, its camera and a held object reach (x/y)."""
        geo = self.config.gripper.geometry
        mount = self.config.camera.hand_eye.xyz_mm
        body = math.hypot(geo.body_size_mm[0] / 2, geo.body_size_mm[1] / 2)
        camera = math.hypot(abs(mount[0]) + geo.camera_size_mm[0] / 2, geo.camera_size_mm[1] / 2)
        held, h = 0.0, self.state.held
        if h is not None and h.label in self.objects:
            spec = self.spec(h.label)
            if h.in_tcp is not None:                 # its corners as the grasp holds them, from the TCP axis
                corners = np.concatenate([p.corners_mm() for p in spec.all_parts()]) @ h.in_tcp[:3, :3].T \
                    + h.in_tcp[:3, 3]
                held = float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
            else:                                    # not known how it sits: its whole length either way
                lo, hi = spec.bounds_mm()
                held = float(np.linalg.norm(hi[:2] - lo[:2]))
        return max(body, camera, held)

    @property
    def ceiling_z_mm(self) -> float:
        """The highest TCP z the executor plans to (just under the workspace ceiling)."""
        return self.config.limits.workspace_mm.z[1] - self.settings.ceiling_margin_mm

    def dwell(self, seconds: float) -> Script:
        end = self.now() + seconds
        while self.now() < end - 1e-9:
            self._watch_grasp()
            yield

    def observe(self, dwell_s: float = 0.0) -> Generator[None, None, list[Observation]]:
        """Hold still, capture one frame and fuse its tags into the world model; returns the observations."""
        if dwell_s > 0:
            yield from self.dwell(dwell_s)
        frame = self.cell.camera.capture()
        self.frames += 1
        observations = self.perception.observe(frame)
        self._map_depth(frame)
        if self.held:
            observations = [o for o in observations if o.label != self.held]
        self.world.update(observations)
        for o in observations:
            self.state.target(o.label).seen_from = np.asarray(o.camera_xyz_mm, dtype=float)
        self.context.events.emit("observe", labels=sorted({o.label for o in observations}),
                                 tcp_xyz_mm=[round(v, 1) for v in self.tcp()[:3, 3]])
        return observations

    def seen(self, target: str | None) -> bool:
        if target is None:
            return bool(self.world.labels())
        return self.fresh(target) is not None

    def fresh(self, label: str) -> ObjectEstimate | None:
        """The estimate of ``label`` if it is recent and undisputed, whether or not its tag is reachable.

        The world model judges reachability at the tag; the executor judges it at the grasp point, which
        the object's data places elsewhere (the screwdriver's tag is 115 mm from its handle front), and the
        safety gate refuses a grasp pose outside the workspace anyway.
        """
        est = self.world.estimate(label, self.now())
        return est if est is not None and not est.stale and not est.disputed else None

    def require(self, label: str) -> ObjectEstimate:
        """The usable estimate of ``label``, or a ``not_found`` failure that says why."""
        est = self.fresh(label)
        if est is not None:
            return est
        known = self.world.estimate(label, self.now())
        if known is None:
            raise ActionFailed(f"'{label}' has not been observed", FailureKind.NOT_FOUND)
        state = "disputed" if known.disputed else "stale"
        raise ActionFailed(f"'{label}' is {state}: {known.reason}", FailureKind.NOT_FOUND)

    def spec(self, label: str) -> ObjectSpec:
        if label not in self.objects:
            raise ActionFailed(f"'{label}' is not an object of this cell (config/objects.yaml)", FailureKind.NOT_FOUND)
        return self._as_seen(label)

    def _as_seen(self, label: str) -> ObjectSpec:
        """``label`` lying as the tag last read on it says (``objects.yaml: rests``: each rest pose its own tag; the
        world forgets a held object, the executor remembers how it lay)."""
        est = self.world.estimate(label, self.now()) if self.objects[label].rests else None
        if est is not None:
            self.seen_tag[label] = est.tag_id
        return self.objects.as_seen(label, self.seen_tag.get(label))

    def object_pose(self, label: str, est: ObjectEstimate) -> np.ndarray:
        """The object's frame in the base frame from its tag estimate (position + in-plane yaw)."""
        spec = self.spec(label)
        T_obj_tag = spec.tag_in_object()
        tag_yaw_in_obj = math.atan2(T_obj_tag[1, 0], T_obj_tag[0, 0])
        psi = math.radians(est.yaw_deg) - tag_yaw_in_obj
        R = kin.rot_z(psi)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = est.position - R @ T_obj_tag[:3, 3]
        return T

    def grasp_pose(self, label: str, est: ObjectEstimate) -> np.ndarray:
        """The top-down grasp of ``label``: of the two jaw yaws 180° apart (a parallel gripper is
        symmetric), the one that puts the eye-in-hand camera over the tag, so the look from the hover
        pose can confirm the object; when both see it as well, the one nearer the current yaw.

        Only grasps whose straight descent clears the neighbours (:meth:`descent_clears`) are chosen from, the
        best of the object's grasps first; when none clears, the best is kept and the descent's swept-volume
        check refuses it, naming what is in the way.
        """
        T_obj = self.object_pose(label, est)
        chosen = self._choose_grasp(label, est, T_obj)
        self.aimed[label] = np.linalg.inv(T_obj) @ chosen
        return chosen

    def _choose_grasp(self, label: str, est: ObjectEstimate, T_obj: np.ndarray) -> np.ndarray:
        """The first grasp (best first, both yaws) whose descent clears what is known and passes through no column
        whose top no look saw (:meth:`HeightMap.top_unseen <arrc_bt.height_map.HeightMap.top_unseen>`: the check
        lets a tool through unseen space, and a shelf's plate no look saw from above stood there in the shelf
        family, seed 21); else the first whose descent clears what is known; else the best."""
        options = [T_obj @ g for g in self._grasp_options(label)]
        pairs = [(T, _flip(T)) for T in options]
        unseen = self._unseen_solid(label)
        for world in ([unseen] if unseen is not None else []) + [None]:
            for i, (T, flipped) in enumerate(pairs):
                clear = [G for G in (T, flipped) if self.descent_clears(label, G, T_obj, world)]
                if not clear:
                    continue
                chosen = self._prefer(T, flipped, est) if len(clear) == 2 else clear[0]
                if i > 0 and (len(clear) == 1 or world is not None):
                    self.context.events.emit("grasp_clears", target=label, yaw_deg=round(_yaw_deg(chosen), 1),
                                             option=i, unseen_avoided=world is not None)
                return chosen
        T, flipped = pairs[0]
        return self._prefer(T, flipped, est)

    def _unseen_solid(self, label: str) -> Any:
        """The known world for ``label``'s descent with every column whose top no look saw made solid (the cells
        a tagged object explains left as they are), or None when the map has no such column."""
        world = self.obstacles(contact={label})
        hm = world.height_map
        if hm is None or not hm.top_unseen().any():
            return None
        explained = None if world.explained is None else world.explained > hm.table_z + hm.settings.table_band_mm
        return world.with_height_map(hm.with_unseen_solid(keep=explained))

    def _grasp_options(self, label: str) -> list[np.ndarray]:
        """The grasps of ``label`` to choose from (object frame): a regrasp's choice alone, else the feasible ones
        from its shape, best first (at most ``_GRASP_OPTIONS``)."""
        from arrc_bt import grasping

        if label in self.grasp_choice:
            return [self.grasp_choice[label]]
        best = self.grasp_in_object(label)
        rest = [g.in_object for g in grasping.grasps(self.spec(label), self.config, pitched=False) if g.feasible]
        return [best, *[G for G in rest if not np.allclose(G, best)][:_GRASP_OPTIONS - 1]]

    def descent_clears(self, label: str, grasp: np.ndarray, T_obj: np.ndarray, world: Any = None) -> bool:
        """Whether the gripper, jaws open as this grasp needs, can come along its tool axis (straight down for a
        top-down grasp) onto ``grasp`` from above the object's top without touching a neighbour (the table,
        tagged objects, the height map; ``label`` itself left out; or ``world``)."""
        from arrc_bt import grasping
        from arrc_bt.safety.collision import tool_contact

        world = self.obstacles(contact={label}) if world is None else world
        if not world.solids and world.obstacle_grid() is None:
            return True
        need = grasping.check(self.spec(label), np.linalg.inv(T_obj) @ grasp, self.config).opening_mm
        width = min(self.config.gripper.stroke_mm[1],
                    max(float(self.cell.gripper.state().width_mm), need + self.settings.jaw_margin_mm))
        poses = grasping.descent_poses(self.spec(label), grasp, self.config)
        return tool_contact(poses, self._tool_at(width), world) is None

    def _prefer(self, T: np.ndarray, flipped: np.ndarray, est: ObjectEstimate) -> np.ndarray:
        """Of two symmetric grasps, the nearer for the wrist, unless only the other's look from the hover pose can
        read the tag and the turn for it cannot outlast the estimate (:func:`arrc_bt.grasping.choose_yaw`)."""
        from arrc_bt import grasping, wrist
        from arrc_bt.manipulation import manipulation

        q, here = self.q(), self.tcp()
        hover = self._look_hover_mm()
        near_mm, near_rad = self.settings.approach_tolerance_mm, math.radians(
            manipulation(self.config).grasping.yaw_uncertainty_deg)

        def option(G: np.ndarray) -> grasping.YawOption:
            above = G.copy()
            above[2, 3] += hover
            turn = float(np.linalg.norm(kin.rotation_log(above[:3, :3] @ here[:3, :3].T)))
            at = bool(np.linalg.norm(above[:2, 3] - here[:2, 3]) <= near_mm and turn <= near_rad)
            move_s = wrist.move_time_s(q, above, self.offset, self.config.limits.max_joint_speed_deg_s)
            sees = grasping.reads_tag(above @ self.tcp_cam, est.position, self.config, self.world.height_map)
            return grasping.YawOption(G, move_s, sees, at)

        a, b = option(T), option(flipped)
        chosen = grasping.choose_yaw(a, b, self.now() - est.last_seen, self.world.options.max_age_s)
        if chosen is not a:
            self.context.events.emit("grasp_yaw", yaw_deg=round(_yaw_deg(chosen.grasp), 1),
                                     move_s=[None if o.move_s is None else round(o.move_s, 2) for o in (a, b)],
                                     reads_tag=[a.reads_tag, b.reads_tag])
        return chosen.grasp

    def _look_hover_mm(self) -> float:
        """How high above the grasp the coming look is taken: the approach step's hover, else the default."""
        step = self.current[1] if self.current else None
        hover = step.params.get("hover_mm") if step is not None else None
        return float(hover if hover is not None else self.config.robot.defaults.hover_mm)

    def grasp_in_object(self, label: str) -> np.ndarray:
        """The grasp of ``label`` in its object frame: a regrasp's choice, else the best from its shape and hint
        (:mod:`arrc_bt.grasping`); a refusal naming the object when the gripper cannot hold it from above."""
        from arrc_bt import grasping

        if label in self.grasp_choice:
            return self.grasp_choice[label]
        spec = self.spec(label)
        chosen = grasping.best(spec, self.config) if spec.tag is not None else None
        if chosen is None:
            found = grasping.grasps(spec, self.config) if spec.tag is not None else []
            why = found[0].why if found else "it has no tag to locate it by"
            raise ActionFailed(f"'{label}' cannot be grasped from above: {why}", FailureKind.REFUSED)
        return chosen.in_object

    @property
    def tcp_cam(self) -> np.ndarray:
        """The camera's optical frame in the TCP frame (from the hand-eye mount and the TCP offset)."""
        from arrc_bt.perception import hand_eye_matrix

        T_flange_tcp = np.eye(4)
        T_flange_tcp[:3, 3] = self.offset
        return np.linalg.inv(T_flange_tcp) @ hand_eye_matrix(self.config.camera.hand_eye)

    def envelope(self) -> ToolEnvelope:
        """The fingers at their opening and the held object hanging below them, for the floor check.

        The finger tips are the pads' corners (across the jaws along TCP y, the pad's width along x), all at the
        same depth: for a tool pointing down that is the tips' depth, and for one pitched about the jaw axis
        (:mod:`arrc_bt.grasping`) it is where the tips really are. An object held by a pitched grasp is its own
        corners as the hand holds them (a disc along the tilted tool axis would reach far below the object),
        raised by the slack the pick pose's floor check allows."""
        from arrc_bt.safety import ToolEnvelope

        width = self.cell.gripper.state().width_mm
        below, radius = 0.0, 0.0
        if self.held and self.held in self.objects:
            below = self.held_below_mm()
            radius = self.spec(self.held).footprint_radius_mm()
        env = ToolEnvelope.gripper(width, held_below_mm=below, held_radius_mm=radius,
                                   finger_below_mm=self.config.gripper.finger_below_tcp_mm)
        pad, tip = self.config.gripper.geometry.pad_width_mm / 2.0, self.config.gripper.finger_below_tcp_mm
        tips = tuple((sx * pad, sy * width / 2.0, tip) for sx in (-1.0, 1.0) for sy in (-1.0, 1.0))
        held = self.state.held
        if held is None or held.in_tcp is None or held.label not in self.objects or held.in_tcp[2, 2] < -0.9998:
            return ToolEnvelope(tips + env.points_tcp_mm[4:])
        corners = np.concatenate([p.corners_mm() for p in self.spec(held.label).all_parts()])
        pts = corners @ held.in_tcp[:3, :3].T + held.in_tcp[:3, 3]
        pts = pts + held.in_tcp[:3, 2] * self.settings.held_floor_slack_mm      # up the object's own z
        return ToolEnvelope(tips + tuple(tuple(float(v) for v in p) for p in pts))

    @property
    def floor_z_mm(self) -> float:
        """Nothing worn or carried may go below the table top (the TCP itself stays above workspace z min)."""
        return float(self.objects.table.top_z_mm)

    def gated_line(self, goal: np.ndarray, speed: float | None) -> Callable[[np.ndarray], Any]:
        from arrc_bt.motion import HoldTrajectory
        from arrc_bt.safety import gate_linear

        near_mm, near_rad = self.settings.arrival_tolerance_mm, math.radians(self.settings.settle_tolerance_deg)

        def plan(q: np.ndarray) -> Any:
            here = kin.fk(q, self.offset)
            turn = float(np.linalg.norm(kin.rotation_log(goal[:3, :3] @ here[:3, :3].T)))
            if np.linalg.norm(goal[:3, 3] - here[:3, 3]) < near_mm and turn < near_rad:
                return HoldTrajectory(q, self.offset)   # already there: servo settling, not a move
            return gate_linear(q, goal, self.config, speed, self.offset, envelope=self.envelope(),
                               floor_z_mm=self.floor_z_mm, mode=self.mode, swept=self.swept())

        return plan

    def gated_joint(self, q_goal: Any, speed_deg_s: float | None) -> Callable[[np.ndarray], Any]:
        from arrc_bt.safety import gate_joint

        return lambda q: gate_joint(q, np.asarray(q_goal, dtype=float), self.config, speed_deg_s, self.offset,
                                    envelope=self.envelope(), floor_z_mm=self.floor_z_mm, mode=self.mode,
                                    swept=self.swept())

    # --------------------------------------------------------------------------- collision awareness

    def swept(self, world: Any = None) -> Callable[[Any], None]:
        """The swept-volume check of a planned trajectory against the known world as things stand now (or
        ``world``). A contact it allows only because the move separates two estimates that overlap where they
        stand is written to the record (``contact_separates``) when :meth:`move` starts that trajectory: a move
        let through an estimate says so, once, and a plan only checked (a rise tried before a draw-out, the legs
        home) is no move."""
        from arrc_bt.safety.collision import check_swept

        def check(traj: Any) -> None:
            check_swept(traj, self.offset, self.tool(), self.obstacles() if world is None else world,
                        lambda sep: self._separations.append((traj, sep)))

        return check

    def tool(self) -> Any:
        """The gripper at its jaw opening, with the held object where the grasp put it
        (:class:`~arrc_bt.safety.collision.ToolModel`)."""
        held = self.state.held
        hold = None
        if held is not None and held.in_tcp is not None and held.label in self.objects:
            hold = (held.label, self.spec(held.label), held.in_tcp)
        return self._tool_at(float(self.cell.gripper.state().width_mm), hold)

    def _tool_at(self, width_mm: float, hold: Any = None) -> Any:
        from arrc_bt.safety.collision import ToolModel

        width = round(width_mm, 1)
        key = (width, None if hold is None else (hold[0], hold[2].tobytes()))
        if self._tool_cache is None or self._tool_cache[0] != key:
            self._tool_cache = (key, ToolModel.build(self.config, width, hold))
        return self._tool_cache[1]

    def contact_labels(self) -> set[str]:
        """The objects the running step means to touch: what it grasps, or places onto."""
        if self.current is None:
            return set()
        kind, step = self.current
        if kind not in CONTACT_KINDS:
            return set()
        target = step.target if step is not None else None
        return {label for label in (target, self.state.grasping) if label}

    def obstacles(self, contact: set[str] | None = None) -> Any:
        """The known world a move is checked against (:class:`~arrc_bt.safety.collision.Obstacles`): the table,
        the tagged objects at their estimates (stale ones too) and where this run placed objects, the height map's
        cells these do not account for; the held object and the step's contact objects are not obstacles."""
        from arrc_bt.manipulation import manipulation
        from arrc_bt.safety.collision import Obstacles

        contact, held = (self.contact_labels() if contact is None else contact), self.held
        now = self.now()
        poses = {label: T for label, T in self.placed.items() if label != held}
        for label in self.world.labels():
            est = self.world.estimate(label, now)
            if est is not None and label in self.objects and self.objects[label].tag is not None:
                poses[label] = self.object_pose(label, est)
        picked = self.state.target(held).pose if held else None
        vacated = self.vacated_places(held)
        hm = self.world.height_map
        key = (tuple(sorted(contact)), held, None if picked is None else picked.tobytes(),
               tuple((label, T.tobytes()) for label, T in vacated.items()),
               tuple((label, T.tobytes()) for label, T in sorted(poses.items(), key=lambda kv: kv[0])),
               None if hm is None else (id(hm), hm.frames, hm.scans))
        if self._obstacles_cache is not None and self._obstacles_cache[0] == key:
            return self._obstacles_cache[1]
        t = self.objects.table
        (cx, cy), (sx, sy) = t.center_xy_mm, t.size_mm[:2]
        world = Obstacles(float(t.top_z_mm), ((cx - sx / 2, cy - sy / 2), (cx + sx / 2, cy + sy / 2)),
                          manipulation(self.config).collision, height_map=hm)
        for label, T in poses.items():
            if label in self.objects:
                world.add_object(label, self._as_seen(label), T, solid=label not in contact)
        if held and picked is not None and held in self.objects:
            world.add_object(held, self._as_seen(held), picked, solid=False)   # its old place is no obstacle
        for label, T in vacated.items():
            world.add_object(label, self._as_seen(label), T, solid=False)
        self._obstacles_cache = (key, world)
        return world

    def vacated_places(self, held: str | None) -> dict[str, np.ndarray]:
        """Where the objects this run put down elsewhere were picked from: the map's depth there is theirs from
        before, and nothing else can have moved in without a tag (the arm moves only tagged objects)."""
        out = {}
        for label in sorted(self.placed):
            T = self.state.target(label).pose
            if label != held and label in self.objects and T is not None and \
                    np.linalg.norm(T[:2, 3] - self.placed[label][:2, 3]) > 1.0:
                out[label] = T
        return out

    def height_map(self) -> Any:
        """The run's height map (:class:`arrc_bt.height_map.HeightMap`, kept on the world model), made when first
        asked for."""
        from arrc_bt.height_map import HeightMap

        if self.world.height_map is None:
            t = self.objects.table
            self.world.height_map = HeightMap.for_table(self.config, t.center_xy_mm, t.size_mm[:2], t.top_z_mm)
        return self.world.height_map

    def begin_scan(self) -> None:
        """A scan starts: its looks replace what earlier scans mapped (the arm may have moved things since)."""
        self.height_map().begin_scan()

    def _map_depth(self, frame: Any) -> None:
        """Add a look's depth to the run's height map (the gripper, what it holds and the arm's links at capture
        left out: they are the arm, not the table)."""
        from arrc_bt.manipulation import manipulation
        from arrc_bt.safety.collision import capture_mask

        if getattr(frame, "depth_m", None) is None:
            return
        q = self.q() if frame.joints is None else np.asarray(frame.joints, dtype=float)
        T_tcp, tool = kin.fk(q, self.offset), self.tool()
        self.height_map().add_frame(frame, T_tcp @ self.tcp_cam, T_tcp, tool.boxes,
                                    capture_mask(q, T_tcp, tool, manipulation(self.config).collision))

    def new_grasp_monitor(self) -> GraspMonitor:
        """A grasp monitor with this cell's thresholds (config ``gripper.grasp_monitor``)."""
        from arrc_bt.safety import GraspMonitor

        return GraspMonitor.from_config(self.config, mode=self.mode)

    def _watch_grasp(self) -> None:
        if self.grasp_monitor is None or not self.held:
            return
        from arrc_bt.safety import GraspOutcome

        outcome = self.grasp_monitor.update(self.now(), self.cell.gripper.state())
        if outcome == GraspOutcome.HOLDING:
            return
        held = self.held
        self.state.release()
        self.grasp_monitor = None
        if outcome in GraspOutcome.EMERGENCY:
            self.cell.gripper.emergency_open()
        self.hold()
        raise ActionFailed(f"'{held}' slipped: grasp lost while moving ({outcome})", FailureKind.SLIP)
