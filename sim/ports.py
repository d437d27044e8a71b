"""The Arm, Gripper and Clock ports over PyBullet, and fixed-rate physics stepping.

Physics runs at a fixed rate (``rate_hz`` of ``config/physics.yaml``; :data:`PHYSICS_HZ`, 240 Hz, PyBullet's
default, without the file); the behaviour tree and the arm setpoints run at ``config.robot.control.rate_hz``.
The two meet in :class:`PhysicsStepper`: ``advance(dt)`` runs ``round(dt * rate)`` physics steps (carrying the
fractional remainder), calls every registered ``before_step`` hook (e.g. ``SimRobot.apply_controls``) before
each step, and moves :class:`SimClock` by one physics period per step. Sim time is therefore exact and
independent of the wall clock.

The motors' gains are given per second (:class:`MotorGains`), not per step: PyBullet's POSITION_CONTROL asks
a joint for ``kp * error / dt`` (plus the target velocity), so the same ``kp`` per step is twice as soft at
half the rate. A gain per second divided by the rate gives the same response at any rate.

:class:`SimArm` behaves like the xArm in servo mode (mode 1): one joint setpoint per control tick,
linearly interpolated between ticks by the "controller" (here: every physics step), followed with
PyBullet POSITION_CONTROL under per-joint torque limits. Setpoints outside the joint limits or faster than
the joints' rated speed fault the arm (like xArm errors 23 and 24), and so does a joint held more than 2°
behind its target (the arm hit something: xArm error 31, collision). A faulted arm holds where it is until
:meth:`SimArm.clear_fault`.

:class:`SimGripper` behaves like a Dynamixel in current-limited position mode: the goal width is
approached at the commanded jaw speed, each finger pushes with at most the commanded grip force, and
``load`` is the fingers' measured motor force in SDK units. See ``sim/robot.py`` for the geometry.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from arrc_bt.config import GripperConfig, Limits
from arrc_bt.ports import GripperState

log = logging.getLogger(__name__)

#: PyBullet's default physics rate (Hz): the rate without a ``physics.yaml`` (``sim/physics.py``).
PHYSICS_HZ = 240.0
_ZERO6 = [0.0] * 6


def _nothing() -> None:
    return None


@dataclass(frozen=True)
class MotorGains:
    """The twin's motor gains per second of sim time (``motors`` of ``config/physics.yaml``).

    The defaults are the per-step gains tuned at 240 Hz (0.3, 0.2, 0.2) times 240.

    Attributes:
        arm_position_per_s: the arm joints' POSITION_CONTROL position gain times the rate (1/s).
        finger_position_per_s: the same for the two fingers (1/s).
        finger_coupling_erp_per_s: the fingers' gear constraint's error reduction per step times the rate (1/s).
    """

    arm_position_per_s: float = 72.0
    finger_position_per_s: float = 48.0
    finger_coupling_erp_per_s: float = 48.0

    def per_step(self, value_per_s: float, physics_hz: float) -> float:
        """A gain per second as PyBullet's per-step gain at ``physics_hz`` (at most 1: one step's whole error)."""
        return min(1.0, value_per_s / physics_hz)


#: The gains without a ``physics.yaml``.
DEFAULT_GAINS = MotorGains()


class SimClock:
    """Simulation time (s): moves only when physics is stepped by :class:`PhysicsStepper`.

    Args:
        start: sim time at step 0 (s).
        physics_hz: the physics rate (one step is ``1 / physics_hz`` s).
    """

    def __init__(self, start: float = 0.0, physics_hz: float = PHYSICS_HZ):
        self._steps = 0
        self._start = float(start)
        self._dt = 1.0 / physics_hz

    def now(self) -> float:
        return self._start + self._steps * self._dt

    @property
    def steps(self) -> int:
        """Physics steps taken so far."""
        return self._steps

    def _step(self) -> None:
        self._steps += 1


class PhysicsStepper:
    """Steps a PyBullet client at a fixed rate and keeps a :class:`SimClock` in step with it.

    Args:
        client: the PyBullet physics client id.
        clock: the clock to advance (a new one at ``physics_hz`` when omitted).
        physics_hz: the physics rate; :func:`pybullet.setTimeStep` is set to match.

    Raises:
        ValueError: ``physics_hz`` is not positive, or ``clock`` counts steps of another length.
    """

    def __init__(self, client: int, clock: SimClock | None = None, physics_hz: float = PHYSICS_HZ):
        if not physics_hz > 0:
            raise ValueError(f"physics_hz must be > 0, got {physics_hz}")
        self.client = client
        self.clock = clock or SimClock(physics_hz=physics_hz)
        self.dt = 1.0 / physics_hz
        if abs(self.clock._dt - self.dt) > 1e-12:
            raise ValueError(f"the clock counts steps of {self.clock._dt:g} s, the stepper {self.dt:g} s")
        self._hooks: list[Callable[[], None]] = []
        self._carry = 0.0
        pb.setTimeStep(self.dt, physicsClientId=client)

    def before_step(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` before every physics step (controllers apply their motor commands here)."""
        self._hooks.append(hook)

    def step(self, n: int = 1) -> None:
        """Run exactly ``n`` physics steps."""
        for _ in range(n):
            for hook in self._hooks:
                hook()
            pb.stepSimulation(physicsClientId=self.client)
            self.clock._step()

    def advance(self, dt: float) -> int:
        """Run physics for ``dt`` seconds of sim time; returns the number of steps taken.

        Raises:
            ValueError: ``dt`` is negative or not finite.
        """
        if not math.isfinite(dt) or dt < 0:
            raise ValueError(f"advance(dt): dt must be a finite number >= 0, got {dt}")
        want = dt / self.dt + self._carry
        n = math.floor(want + 1e-9)
        self._carry = want - n
        self.step(n)
        return n


class JointReadings:
    """A robot's joint states (``getJointStates`` of its eight joints), read from PyBullet once per physics step.

    Between two steps only a reset moves the joints (``SimRobot.reset_joints`` and the gripper's reset call
    :meth:`forget`), so within a step the monitor, the trace, the executor, the camera and the next step's
    motor commands all see the one reading a fresh read would give.

    Args:
        client, body: PyBullet client and robot body.
        joints: the joint indices, in the order the states are returned.
        clock: the clock the stepper counts steps on.
    """

    def __init__(self, client: int, body: int, joints: Sequence[int], clock: SimClock):
        self._c, self._b, self._j, self._clock = client, body, tuple(joints), clock
        self._step = -1
        self._states: tuple = ()

    def read(self) -> tuple:
        step = self._clock.steps
        if step != self._step:
            self._states = pb.getJointStates(self._b, self._j, physicsClientId=self._c)
            self._step = step
        return self._states

    def forget(self) -> None:
        """The joints were set from outside physics: the next read asks PyBullet again."""
        self._step = -1


# ------------------------------------------------------------------------------------------------ arm


class SimArm:
    """Six UF850 joints under servo-mode semantics. Implements :class:`arrc_bt.ports.Arm`.

    Args:
        client, body: PyBullet client and robot body.
        joints: the six arm joint indices.
        limits_rad: (6, 2) joint limits.
        max_velocity_rad_s: rated joint speed; faster setpoints fault the arm.
        max_torque_nm: per-joint motor torque limits.
        control_period_s: the period at which setpoints are expected (interpolation horizon).
        physics_hz: physics rate (steps per second of sim time).
        gains: the motor gains per second (the position gain per step is ``gains.arm_position_per_s /
            physics_hz``); the velocity gain is 1 (the motor asks for the target velocity).
        max_following_error_rad: a joint further than this behind its target means the arm is blocked
            (it hit something): the arm faults, like the xArm's collision detection (error 31).
    """

    def __init__(self, client: int, body: int, joints: Sequence[int], limits_rad: np.ndarray,
                 max_velocity_rad_s: float, max_torque_nm: Sequence[float], control_period_s: float,
                 physics_hz: float = PHYSICS_HZ, gains: MotorGains = DEFAULT_GAINS,
                 max_following_error_rad: float = math.radians(2.0)):
        self._c, self._b = client, body
        self._j = list(joints)
        self._lim = np.asarray(limits_rad, dtype=float)
        self._lim_f = [(float(lo), float(hi)) for lo, hi in self._lim]
        self._vmax = float(max_velocity_rad_s)
        self._tau = [float(t) for t in max_torque_nm]
        self._period = float(control_period_s)
        self._dt = 1.0 / physics_hz
        self._max_err = float(max_following_error_rad)
        self._gains = ([gains.per_step(gains.arm_position_per_s, physics_hz)] * 6, [1.0] * 6)
        self._fault: str | None = None
        self._read: Callable[[], Sequence[Sequence[float]]] = self._read_own
        self._sent: tuple[list[float] | None, list[float] | None] = (None, None)   # the motors' last command
        q = self.joint_positions()
        self._hold(q, q, 0.0)

    def _read_own(self) -> Sequence[Sequence[float]]:
        return pb.getJointStates(self._b, self._j, physicsClientId=self._c)

    # --- the port
    def joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self._read()])

    def joint_velocities(self) -> np.ndarray:
        return np.array([s[1] for s in self._read()])

    def command_joints(self, q: np.ndarray) -> None:
        """Take one setpoint (rad). A setpoint outside the limits or too fast faults the arm instead.

        Checked on plain floats: this runs every control tick, and numpy's per-call cost on six numbers is
        most of what the checks would cost.
        """
        if self._fault is not None:
            return
        qf = np.asarray(q, dtype=float).reshape(-1).tolist()
        if len(qf) != 6 or not all(map(math.isfinite, qf)):
            self._set_fault(f"invalid joint setpoint {qf}")
            return
        for i, (v, (lo, hi)) in enumerate(zip(qf, self._lim_f)):
            if not lo - 1e-9 <= v <= hi + 1e-9:
                self._set_fault(f"joint limit: J{i + 1} setpoint {v:.4f} rad outside [{lo:.4f}, {hi:.4f}]")
                return
        start = self._target()
        dt = max(self._since, self._period)
        step = [abs(a - b) for a, b in zip(qf, start)]
        i = max(range(6), key=step.__getitem__)          # the first largest, as numpy's argmax
        if step[i] / dt > self._vmax * 1.05:
            self._set_fault(f"speed limit: J{i + 1} setpoint jumps {step[i]:.4f} rad in {dt:.3f} s "
                            f"({step[i] / dt:.2f} rad/s > {self._vmax:.2f} rad/s)")
            return
        self._hold_f(start, qf, 0.0)

    def fault(self) -> str | None:
        return self._fault

    def stop(self) -> None:
        q = self.joint_positions()
        self._hold(q, q, self._period)

    # --- beyond the port
    def clear_fault(self) -> None:
        """Clear a fault and hold the current position (like ``clean_error`` + ``set_state(0)``)."""
        self._fault = None
        self.stop()

    def setpoint(self) -> np.ndarray:
        """The last accepted setpoint (rad)."""
        return np.array(self._goal_f)

    def _set_fault(self, reason: str) -> None:
        log.warning("SimArm fault: %s", reason)
        self._fault = reason
        self.stop()

    def _hold(self, start: np.ndarray, goal: np.ndarray, since: float) -> None:
        """Interpolate from ``start`` (the setpoint in force before the last command) to ``goal`` (the last
        commanded setpoint), ``since`` sim seconds after the command. Kept as floats too: :meth:`apply` runs
        every physics step, where numpy's per-call cost on six numbers outweighs the arithmetic."""
        self._hold_f(np.asarray(start, dtype=float).reshape(-1).tolist(),
                     np.asarray(goal, dtype=float).reshape(-1).tolist(), since)

    def _hold_f(self, start: list[float], goal: list[float], since: float) -> None:
        """:meth:`_hold` given the two setpoints as lists of floats (the caller's own)."""
        self._from_f, self._goal_f, self._since = start, goal, since
        self._vel_f, self._vel_period = self._velocity(), self._period
        self._at_goal: list[float] | None = None       # _target() once the horizon has passed, made once

    def _velocity(self) -> list[float]:
        """The interpolation's joint velocities (rad/s) over the horizon (the same until the next setpoint)."""
        return ([(b - a) / self._period for a, b in zip(self._from_f, self._goal_f)] if self._period > 0
                else [0.0] * 6)

    def _target(self) -> list[float]:
        """The interpolated setpoint now. Past the horizon it is the same list until the next setpoint (the arm
        holds there most physics steps); nobody changes it in place."""
        f = min(1.0, self._since / self._period) if self._period > 0 else 1.0
        if f == 1.0:
            if self._at_goal is None:
                self._at_goal = [a + (b - a) * f for a, b in zip(self._from_f, self._goal_f)]
            return self._at_goal
        return [a + (b - a) * f for a, b in zip(self._from_f, self._goal_f)]

    def _reset(self, q: np.ndarray) -> None:
        self._hold(q, q, self._period)
        self._sent = (None, None)            # after a teleport, command the motors afresh

    def apply(self, states: Sequence[Sequence[float]] | None = None) -> None:
        """Before one physics step: check the following error, send the interpolated target to the motors.

        ``states``: the six joints' ``getJointStates`` of this step, when the caller has read them already.
        """
        if self._fault is None:
            if states is None:
                states = self._read()
            err = [abs(st[0] - t) for st, t in zip(states, self._target())]
            if max(err) > self._max_err:              # the value max(range(6), key=...) below picks
                i = max(range(6), key=err.__getitem__)
                self._set_fault(f"collision: J{i + 1} is {math.degrees(err[i]):.1f} deg behind its setpoint "
                                f"(limit {math.degrees(self._max_err):.1f} deg); the arm is blocked")
        self._since += self._dt
        target = self._target()
        if self._vel_period != self._period:         # the horizon was changed (sim/emulators/twin.py)
            self._vel_f, self._vel_period = self._velocity(), self._period
        vel = self._vel_f if self._since < self._period else _ZERO6
        if target == self._sent[0] and vel == self._sent[1]:
            return                       # PyBullet's motors keep their last command: holding, nothing to send
        pb.setJointMotorControlArray(
            self._b, self._j, pb.POSITION_CONTROL, targetPositions=target, targetVelocities=vel, forces=self._tau,
            positionGains=self._gains[0], velocityGains=self._gains[1], physicsClientId=self._c)
        self._sent = (target, vel)


# -------------------------------------------------------------------------------------------- gripper


class SimGripper:
    """A two-finger parallel gripper driven like a current-limited Dynamixel. Implements ports.Gripper.

    Each finger is a prismatic joint whose position is its half of the jaw width (m). Commands are in
    SDK units: ``speed * cfg.sdk_speed_to_mm_s`` is the jaw-width speed (mm/s), ``force *
    cfg.sdk_force_to_n`` the force each finger may push with (N). Values above the caps in
    ``config.robot.limits`` are clamped to them (a hardware adapter would be refused by the device) and a
    warning is logged. ``load`` is the mean finger motor force divided by ``sdk_force_to_n``, low-pass
    filtered over ~20 ms: near 0 when closing on nothing, near the commanded force when squeezing.

    Args:
        client, body: PyBullet client and robot body.
        fingers: the two finger joint indices.
        cfg: ``config.gripper``; limits: ``config.robot.limits``.
        physics_hz: physics rate.
        gains: the motor gains per second (the fingers' position gain).
    """

    _LOAD_TAU_S = 0.02
    _MOVING_MM_S = 2.0

    def __init__(self, client: int, body: int, fingers: Sequence[int], cfg: GripperConfig, limits: Limits,
                 physics_hz: float = PHYSICS_HZ, gains: MotorGains = DEFAULT_GAINS):
        self._c, self._b = client, body
        self._f = list(fingers)
        self._read: Callable[[], Sequence[Sequence[float]]] = self._read_own
        self._on_reset: Callable[[], None] = _nothing
        self._sent: tuple[float, float] | None = None       # the motors' last (target, force)
        kp = gains.per_step(gains.finger_position_per_s, physics_hz)
        self._gains = ([kp, kp], [1.0, 1.0])
        self._cfg = cfg
        self._lim = limits
        self._dt = 1.0 / physics_hz
        self._lo, self._hi = cfg.stroke_mm
        self._target_mm = self.width_mm()
        self._setpoint_mm = self._target_mm
        self._speed_mm_s = limits.gripper_max_speed * cfg.sdk_speed_to_mm_s
        self._force_n = limits.gripper_max_force * cfg.sdk_force_to_n
        self._load = 0.0
        self._fault: str | None = None
        self._renewing: list[tuple[int, int, int]] = []   # (finger, body, link) pairs filtered for one step
        self._renew_after = 0

    def _read_own(self) -> Sequence[Sequence[float]]:
        return pb.getJointStates(self._b, self._f, physicsClientId=self._c)

    def command(self, width_mm: float, speed: float, force: float) -> None:
        """Go to ``width_mm`` (clamped into the stroke) at ``speed``, squeezing with at most ``force``.

        Raises:
            ValueError: a value is not a finite number or speed/force is not positive.
        """
        for name, v in (("width_mm", width_mm), ("speed", speed), ("force", force)):
            if not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ValueError(f"gripper command: {name} must be a finite number, got {v!r}")
        if speed <= 0 or force <= 0:
            raise ValueError(f"gripper command: speed and force must be > 0, got speed={speed}, force={force}")
        if speed > self._lim.gripper_max_speed or force > self._lim.gripper_max_force:
            log.warning("gripper command speed=%s force=%s clamped to the caps %s / %s", speed, force,
                        self._lim.gripper_max_speed, self._lim.gripper_max_force)
        speed = min(float(speed), self._lim.gripper_max_speed)
        force = min(float(force), self._lim.gripper_max_force)
        self._target_mm = min(max(float(width_mm), self._lo), self._hi)
        self._speed_mm_s = speed * self._cfg.sdk_speed_to_mm_s
        self._force_n = force * self._cfg.sdk_force_to_n
        # Like a servo's goal position, the ramp restarts from where the jaws are.
        self._setpoint_mm = self.width_mm()
        if self._target_mm > self._setpoint_mm:
            self._renew_contacts()

    def _renew_contacts(self) -> None:
        """Let the pads' contacts with what they touch be made afresh: off for the next physics step, back on
        in the step after (:meth:`apply`).

        Bullet keeps a contact point whose friction stays inside the cone (the pads' friction anchor), and the
        point's normal is the world direction it had when it was made: it does not turn with the hand. After the
        wrist turned ~170 degrees with a bottle's neck in the jaws, the kept normals pointed into the pads, and
        the opening jaws were pulled back onto the neck (issue 13). The pair's manifold is dropped while it is
        filtered, so the next step's contacts are found from the bodies as they are; for that one step what
        is held is not squeezed, as when real jaws start to open.
        """
        touching = {(p[3], p[2], p[4]) for f in self._f
                    for p in pb.getContactPoints(bodyA=self._b, linkIndexA=f, physicsClientId=self._c)}
        for link, other, other_link in touching:
            pb.setCollisionFilterPair(self._b, other, link, other_link, 0, physicsClientId=self._c)
        self._renewing.extend(touching)
        self._renew_after = 1

    def state(self) -> GripperState:
        states = self._read()
        width = (states[0][0] + states[1][0]) * 1000.0
        vel = (states[0][1] + states[1][1]) * 1000.0
        ramping = abs(self._setpoint_mm - self._target_mm) > 1e-6
        following = abs(self._setpoint_mm - width) < 2.0
        moving = abs(vel) > self._MOVING_MM_S or (ramping and following)
        return GripperState(width_mm=width, load=self._load, moving=moving, fault=self._fault)

    def emergency_open(self) -> None:
        self.command(self._hi, self._lim.gripper_max_speed, 1.0)

    def width_mm(self) -> float:
        states = self._read()
        return (states[0][0] + states[1][0]) * 1000.0

    def _reset(self, width_mm: float) -> None:
        w = min(max(float(width_mm), self._lo), self._hi)
        for j in self._f:
            pb.resetJointState(self._b, j, w / 2000.0, 0.0, physicsClientId=self._c)
        self._on_reset()
        self._sent = None
        self._target_mm = self._setpoint_mm = w
        self._load = 0.0

    def apply(self, states: Sequence[Sequence[float]] | None = None) -> None:
        """Before one physics step: ramp the goal width, drive both fingers, update the load reading.

        ``states``: the two fingers' ``getJointStates`` of this step, when the caller has read them already
        (the motor force they report is the last step's either way).
        """
        if self._renewing:
            self._restore_contacts()
        step = self._speed_mm_s * self._dt
        d = self._target_mm - self._setpoint_mm
        self._setpoint_mm = self._target_mm if abs(d) <= step else self._setpoint_mm + math.copysign(step, d)
        half_m = self._setpoint_mm / 2000.0
        if (half_m, self._force_n) != self._sent:          # PyBullet's motors keep their last command
            pb.setJointMotorControlArray(
                self._b, self._f, pb.POSITION_CONTROL, targetPositions=[half_m, half_m],
                forces=[self._force_n, self._force_n], positionGains=self._gains[0], velocityGains=self._gains[1],
                physicsClientId=self._c)
            self._sent = (half_m, self._force_n)
        if states is None:
            states = self._read()
        applied = 0.5 * (abs(states[0][3]) + abs(states[1][3])) / self._cfg.sdk_force_to_n
        a = self._dt / (self._LOAD_TAU_S + self._dt)
        self._load += a * (applied - self._load)

    def _restore_contacts(self) -> None:
        """Before a step: the pairs :meth:`_renew_contacts` filtered collide again once one step ran without them."""
        if self._renew_after > 0:
            self._renew_after -= 1
            return
        for link, other, other_link in self._renewing:
            with contextlib.suppress(pb.error):     # the body was removed in between (a scene reset)
                pb.setCollisionFilterPair(self._b, other, link, other_link, 1, physicsClientId=self._c)
        self._renewing.clear()
