"""Executor actions: what a leaf of the tree does, as a tick-driven state machine over the ports.

An action is started once, stepped once per control tick until it returns SUCCESS or FAILURE, and may be
cancelled at any tick (a Timeout firing, a safety violation, a preempting branch). Cancelling must leave
the arm holding still: an action that streams setpoints simply stops streaming and holds.

The compiler asks an :class:`ActionFactory` for one action per step (and for the scan variants and the
emergency retreat); tests hand it scripted actions, ``arrc run`` hands it the :class:`CellExecutor`, whose
actions are the scripts of :mod:`arrc_bt.actions`.
"""

from __future__ import annotations

import enum
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Generator
from typing import Any, Protocol

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config
from arrc_bt.context import TaskContext
from arrc_bt.plan import Step
from arrc_bt.ports import Cell


class Progress(enum.Enum):
    RUNNING = "RUNNING"
    SUCCESS = "SUCCESS"
    FAILURE = "FAILURE"


class Action(ABC):
    """A tick-driven action.

    Subclasses implement :meth:`on_start`, :meth:`on_step` and, when they own motion, :meth:`on_cancel`.
    A failing action calls :meth:`fail` with a reason a person can act on.
    """

    def __init__(self, name: str):
        self.name = name
        self.reason = ""
        self.failure_kind = "failed"

    # The lifecycle the leaf drives; subclasses override the on_* hooks.
    def start(self, now: float) -> None:
        self.reason, self.failure_kind = "", "failed"
        self.on_start(now)

    def step(self, now: float) -> Progress:
        if self.reason:              # on_start already failed
            return Progress.FAILURE
        return self.on_step(now)

    def cancel(self, now: float) -> None:
        self.on_cancel(now)

    def fail(self, reason: str, kind: str = "failed") -> Progress:
        self.reason, self.failure_kind = reason, kind
        return Progress.FAILURE

    def on_start(self, now: float) -> None:  # noqa: B027 - optional hook
        pass

    @abstractmethod
    def on_step(self, now: float) -> Progress: ...

    def on_cancel(self, now: float) -> None:  # noqa: B027 - optional hook
        pass


#: Kinds the compiler asks for besides the plan's own actions.
SCAN_HORIZONTAL = "SCAN_HORIZONTAL"
SCAN_ARC = "SCAN_ARC"
EMERGENCY_RETREAT = "EMERGENCY_RETREAT"


class ActionFactory(Protocol):
    """Makes the action for one step, or for one of the compiler's own kinds.

    Args:
        kind: a plan action (``APPROACH_OBJECT``), ``SCAN_HORIZONTAL``, ``SCAN_ARC`` or ``EMERGENCY_RETREAT``.
        step: the plan step it serves (None for the emergency retreat).
    """

    def __call__(self, kind: str, step: Step | None) -> Action: ...


class Gate(Protocol):
    """Pre-conditions checked before a step starts; the reason when it must not start, else None."""

    def precheck(self, step: Step) -> str | None: ...


class OpenGate:
    """A gate with no pre-conditions (tests; the runtime monitor still applies)."""

    def precheck(self, step: Step) -> str | None:
        return None



class _ReviewOnly(Action):
    def on_step(self, now: float) -> Progress:
        return self.fail("compiled for review only: this tree has no cell to act on", "refused")


def review_only_factory(kind: str, step: Step | None) -> Action:
    """Actions for a tree that is only read (``arrc render``): ticking one fails at once."""
    return _ReviewOnly(kind)


# =============================================================================================================
# The cell executor: what every action script (arrc_bt/actions.py) shares over the ports.
#
# Each action is a short script written as a generator: every ``yield`` ends one control tick (RUNNING),
# returning ends the action (SUCCESS) and raising ``ActionFailed`` fails it with a reason. Read top to bottom,
# a script says what the arm does; the tick-by-tick plumbing lives in ScriptAction and CellExecutor.move().
# =============================================================================================================


class ActionFailed(Exception):
    """Raised inside an action script; ``kind`` as in :class:`~arrc_bt.context.Failure`."""

    def __init__(self, reason: str, kind: str = "failed"):
        super().__init__(reason)
        self.reason, self.kind = reason, kind


Script = Generator[None, None, None]


class ScriptAction(Action):
    """An action whose body is a generator script (see the section comment above)."""

    def __init__(self, name: str, script: Callable[[], Script], on_cancel: Callable[[], None]):
        super().__init__(name)
        self._script_fn, self._cancel_fn = script, on_cancel
        self._script: Script | None = None

    def on_start(self, now: float) -> None:
        self._script = self._script_fn()

    def on_step(self, now: float) -> Progress:
        assert self._script is not None
        try:
            next(self._script)
            return Progress.RUNNING
        except StopIteration:
            return Progress.SUCCESS
        except ActionFailed as exc:
            return self.fail(exc.reason, exc.kind)

    def on_cancel(self, now: float) -> None:
        if self._script is not None:
            self._script.close()
        self._cancel_fn()


class CellExecutor:
    """Makes the actions of a plan for one cell, and holds what they share.

    It is both the compiler's :class:`ActionFactory` (``executor(kind, step)``) and its :class:`Gate`
    (``precheck``). Motions go through the safety gate (:func:`arrc_bt.safety.gate_linear` /
    :func:`~arrc_bt.safety.gate_joint`), which plans them with the caps; frames go through perception
    into the world model.

    Args:
        cell: the ports.
        config: the cell's configuration.
        context: the run's shared context (world model, events, failures).
        perception: tag + depth perception for this cell's camera.
        objects: the object library (grasp hints, containers) from ``config/objects.yaml``.
        mode: the safety mode (caps off only as a simulation ablation).
        monitor: the runtime safety monitor, told where each move starts (its single-move check).
    """

    def __init__(self, cell: Cell, config: Config, context: TaskContext, perception: Any, objects: Any,
                 mode: Any = None, monitor: Any = None):
        from arrc_bt.safety import SafetyMode

        self.cell, self.config, self.context = cell, config, context
        self.perception, self.objects = perception, objects
        self.monitor = monitor
        self.mode = mode or SafetyMode(backend=cell.backend)
        self.offset = tuple(config.gripper.tcp_offset_mm)
        self.settings = config.robot.executor
        self.period = config.robot.control.period_s
        self.follower: Any = None
        self.grasp_monitor: Any = None
        self.frames = 0

    # ---------------------------------------------------------------------------------- factory and gate

    def __call__(self, kind: str, step: Step | None) -> Action:
        from arrc_bt.actions import SCRIPTS

        script = SCRIPTS[kind]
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
    def world(self) -> Any:
        return self.context.world

    @property
    def held(self) -> str | None:
        return self.context.data.get("held")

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
            raise ActionFailed(f"{what} refused: {err}", "refused") from None
        self.follower = MotionFollower()
        self.follower.start(traj, self.now())
        self.monitor_move(q0)
        self.context.events.emit("move", what=what, duration=round(traj.duration, 3),
                                 info=getattr(getattr(traj, "info", None), "binding", None))
        final = traj.joints_at(traj.duration)
        while True:
            t_next = self.now() + self.period
            self.cell.arm.command_joints(self.follower.setpoint(t_next))
            self._watch_grasp()
            if self.follower.done(t_next):
                break
            yield
        self.follower = None
        for _ in range(int(1.0 / self.period)):          # let the servo loop catch up (at most 1 s)
            yield
            self._watch_grasp()
            if np.max(np.abs(self.q() - final)) < math.radians(0.2):
                break
        self.monitor_move(None)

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
        if travel_z > here[2, 3] + 1.0:
            up = here.copy()
            up[2, 3] = travel_z
            yield from self.move(self.gated_line(up, speed), f"{what}: rise to {travel_z:.0f} mm")
        via = goal.copy()
        via[2, 3] = travel_z
        if travel_z > goal[2, 3] + 1.0:
            yield from self.level_move(via, speed, f"{what}: level move")
        yield from self.move(self.gated_line(goal, speed), what)

    def level_move(self, goal: np.ndarray, speed: float, what: str) -> Script:
        """A level transfer, in legs no longer than the single-move limit allows.

        The limit bounds how far one command can take the arm; a transfer across the table the executor
        planned itself (at a clear height, inside the workspace box) is sent as several such commands, each
        gated on its own, rather than refused.
        """
        start = self.tcp()
        limit = 0.95 * self.config.limits.max_single_move_mm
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
        below = self.context.data.get("held_below_mm", 0.0) if self.held else 0.0
        clearance = self.settings.travel_clearance_mm
        return min(max(tops) + clearance + below, self.config.limits.workspace_mm.z[1] - 1.0)

    def dwell(self, seconds: float) -> Script:
        end = self.now() + seconds
        while self.now() < end - 1e-9:
            self._watch_grasp()
            yield

    def observe(self, dwell_s: float = 0.0) -> Script:
        """Hold still, capture one frame and fuse its tags into the world model; returns the observations."""
        if dwell_s > 0:
            yield from self.dwell(dwell_s)
        frame = self.cell.camera.capture()
        self.frames += 1
        observations = self.perception.observe(frame)
        if self.held:
            observations = [o for o in observations if o.label != self.held]
        self.world.update(observations)
        seen_from = self.context.data.setdefault("seen_from", {})
        for o in observations:
            seen_from[o.label] = o.camera_xyz_mm
        self.context.events.emit("observe", labels=sorted({o.label for o in observations}),
                                 tcp_xyz_mm=[round(v, 1) for v in self.tcp()[:3, 3]])
        return observations

    def seen(self, target: str | None) -> bool:
        if target is None:
            return bool(self.world.labels())
        return self.fresh(target) is not None

    def fresh(self, label: str) -> Any:
        """The estimate of ``label`` if it is recent and undisputed, whether or not its tag is reachable.

        The world model judges reachability at the tag; the executor judges it at the grasp point, which
        the object's data places elsewhere (the screwdriver's tag is 115 mm from its handle front), and the
        safety gate refuses a grasp pose outside the workspace anyway.
        """
        est = self.world.estimate(label, self.now())
        return est if est is not None and not est.stale and not est.disputed else None

    def require(self, label: str) -> Any:
        """The usable estimate of ``label``, or a ``not_found`` failure that says why."""
        est = self.fresh(label)
        if est is not None:
            return est
        known = self.world.estimate(label, self.now())
        if known is None:
            raise ActionFailed(f"'{label}' has not been observed", "not_found")
        state = "disputed" if known.disputed else "stale"
        raise ActionFailed(f"'{label}' is {state}: {known.reason}", "not_found")

    def spec(self, label: str) -> Any:
        if label not in self.objects:
            raise ActionFailed(f"'{label}' is not an object of this cell (config/objects.yaml)", "not_found")
        return self.objects[label]

    def object_pose(self, label: str, est: Any) -> np.ndarray:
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

    def grasp_pose(self, label: str, est: Any) -> np.ndarray:
        """The top-down grasp of ``label``: of the two jaw yaws 180° apart (a parallel gripper is
        symmetric), the one that puts the eye-in-hand camera over the tag, so the look from the hover
        pose can confirm the object; when both see it as well, the one nearer the current yaw."""
        spec = self.spec(label)
        if spec.grasp is None:
            raise ActionFailed(f"'{label}' has no grasp hint in config/objects.yaml", "refused")
        T = self.object_pose(label, est) @ spec.grasp_in_object()
        flipped = T.copy()
        flipped[:3, :3] = T[:3, :3] @ kin.rot_z(math.pi)
        here = self.tcp()

        def camera_to_tag(G: np.ndarray) -> float:
            return float(np.linalg.norm((G @ self.tcp_cam)[:2, 3] - est.position[:2]))

        def turn(G: np.ndarray) -> float:
            return float(np.linalg.norm(kin.rotation_log(G[:3, :3] @ here[:3, :3].T)))

        if abs(camera_to_tag(T) - camera_to_tag(flipped)) > 20.0:
            return min((T, flipped), key=camera_to_tag)
        return min((T, flipped), key=turn)            # no view to gain: never swing the wrist half a turn

    @property
    def tcp_cam(self) -> np.ndarray:
        """The camera's optical frame in the TCP frame (from the hand-eye mount and the TCP offset)."""
        from arrc_bt.perception import hand_eye_matrix

        T_flange_tcp = np.eye(4)
        T_flange_tcp[:3, 3] = self.offset
        return np.linalg.inv(T_flange_tcp) @ hand_eye_matrix(self.config.camera.hand_eye)

    def envelope(self) -> Any:
        """The fingers at their opening and the held object hanging below them, for the floor check."""
        from arrc_bt.safety import ToolEnvelope

        width = self.cell.gripper.state().width_mm
        below, radius = 0.0, 0.0
        if self.held and self.held in self.objects:
            below = self.context.data.get("held_below_mm", self.spec(self.held).grasp.height_mm)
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

        def plan(q: np.ndarray) -> Any:
            here = kin.fk(q, self.offset)
            turn = float(np.linalg.norm(kin.rotation_log(goal[:3, :3] @ here[:3, :3].T)))
            if np.linalg.norm(goal[:3, 3] - here[:3, 3]) < 0.5 and turn < math.radians(0.2):
                return HoldTrajectory(q, self.offset)   # already there: servo settling, not a move
            return gate_linear(q, goal, self.config, speed, self.offset, envelope=self.envelope(),
                               floor_z_mm=self.floor_z_mm, mode=self.mode)

        return plan

    def gated_joint(self, q_goal: Any, speed_deg_s: float | None) -> Callable[[np.ndarray], Any]:
        from arrc_bt.safety import gate_joint

        return lambda q: gate_joint(q, np.asarray(q_goal, dtype=float), self.config, speed_deg_s, self.offset,
                                    envelope=self.envelope(), floor_z_mm=self.floor_z_mm, mode=self.mode)

    def _watch_grasp(self) -> None:
        if self.grasp_monitor is None or not self.held:
            return
        from arrc_bt.safety import GraspOutcome

        outcome = self.grasp_monitor.update(self.now(), self.cell.gripper.state())
        if outcome == GraspOutcome.HOLDING:
            return
        held = self.held
        self.context.data.pop("held", None)
        self.grasp_monitor = None
        if outcome in GraspOutcome.EMERGENCY:
            self.cell.gripper.emergency_open()
        self.hold()
        raise ActionFailed(f"'{held}' slipped: grasp lost while moving ({outcome})", "slip")
