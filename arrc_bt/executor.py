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

__all__ = ["CellExecutor"]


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
        self.placed: dict[str, np.ndarray] = {}         # label -> its frame where PLACE_ON set it down this run

    # ---------------------------------------------------------------------------------- factory and gate

    def __call__(self, kind: str, step: Step | None) -> Action:
        defn = self.actions.get(kind)
        if defn is None:
            raise KeyError(f"no registered action {kind!r} (known: {', '.join(self.actions)})")
        script = defn.script
        if script is None:           # only an action with variants may have none: the compiler runs those
            raise KeyError(f"action {kind!r} has no script of its own: compile its step, which runs its variants "
                           "(a fallback of their kinds) instead of asking the factory for it")
        return ScriptAction(kind, lambda: script(self, step), self.hold)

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
            if traj.duration <= 0.0:
                return
        except MotionError as err:
            raise ActionFailed(f"{what} refused: {err}", FailureKind.REFUSED) from None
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
        the top of every object the world model knows (stale ones included: being cautious is cheap). A
        diagonal move toward a low target could sweep the wrist or the load through a tall neighbour;
        this path cannot.
        """
        here = self.tcp()
        travel_z = max(here[2, 3], goal[2, 3], self.clear_height())
        level = self.settings.min_rise_mm
        if travel_z > here[2, 3] + level:
            up = here.copy()
            up[2, 3] = travel_z
            yield from self.move(self.gated_line(up, speed), f"{what}: rise to {travel_z:.0f} mm")
        via = goal.copy()
        via[2, 3] = travel_z
        if travel_z > goal[2, 3] + level:
            yield from self.level_move(via, speed, f"{what}: level move")
        yield from self.move(self.gated_line(goal, speed), what)

    def level_move(self, goal: np.ndarray, speed: float, what: str) -> Script:
        """A level transfer, in legs no longer than the single-move limit allows.

        The limit bounds how far one command can take the arm; a transfer across the table the executor
        planned itself (at a clear height, inside the workspace box) is sent as several such commands, each
        gated on its own, rather than refused.
        """
        start = self.tcp()
        limit = self.settings.single_move_leg_factor * self.config.limits.max_single_move_mm
        legs = max(1, math.ceil(float(np.linalg.norm(goal[:3, 3] - start[:3, 3])) / limit))
        for i in range(1, legs + 1):
            leg = goal.copy()
            leg[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * i / legs
            label = what if legs == 1 else f"{what} ({i}/{legs})"
            yield from self.move(self.gated_line(leg, speed), label)

    def clear_height(self) -> float:
        """TCP height at which nothing worn or carried can touch an object on the table; capped below the ceiling.

        Objects not (yet) observed count too: a scan that stopped once it saw its target has not mapped
        the table, so the tallest object in the library bounds what may stand anywhere.
        """
        tops = [row["position_mm"][2] for row in self.world.summary(self.now())]
        tallest = max((spec.height_mm() for spec in self.objects.objects.values()), default=0.0)
        tops.append(self.floor_z_mm + tallest)
        clearance = self.settings.travel_clearance_mm
        return min(max(tops) + clearance + self.held_below_mm(), self.ceiling_z_mm)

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
        return self.objects[label]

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
        pose can confirm the object; when both see it as well, the one nearer the current yaw."""
        T = self.object_pose(label, est) @ self.grasp_in_object(label)
        flipped = T.copy()
        flipped[:3, :3] = T[:3, :3] @ kin.rot_z(math.pi)
        here = self.tcp()

        def camera_to_tag(G: np.ndarray) -> float:
            return float(np.linalg.norm((G @ self.tcp_cam)[:2, 3] - est.position[:2]))

        def turn(G: np.ndarray) -> float:
            return float(np.linalg.norm(kin.rotation_log(G[:3, :3] @ here[:3, :3].T)))

        if abs(camera_to_tag(T) - camera_to_tag(flipped)) > self.settings.camera_tag_preference_mm:
            return min((T, flipped), key=camera_to_tag)
        return min((T, flipped), key=turn)            # no view to gain: never swing the wrist half a turn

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
        """The fingers at their opening and the held object hanging below them, for the floor check."""
        from arrc_bt.safety import ToolEnvelope

        width = self.cell.gripper.state().width_mm
        below, radius = 0.0, 0.0
        if self.held and self.held in self.objects:
            below = self.held_below_mm()
            radius = self.spec(self.held).footprint_radius_mm()
        return ToolEnvelope.gripper(width, held_below_mm=below, held_radius_mm=radius,
                                    finger_below_mm=self.config.gripper.finger_below_tcp_mm)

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
                               floor_z_mm=self.floor_z_mm, mode=self.mode)

        return plan

    def gated_joint(self, q_goal: Any, speed_deg_s: float | None) -> Callable[[np.ndarray], Any]:
        from arrc_bt.safety import gate_joint

        return lambda q: gate_joint(q, np.asarray(q_goal, dtype=float), self.config, speed_deg_s, self.offset,
                                    envelope=self.envelope(), floor_z_mm=self.floor_z_mm, mode=self.mode)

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
