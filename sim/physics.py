"""The twin's physics-engine settings (``config/physics.yaml``) and the sleeping of objects at rest.

The physics rate (``rate_hz``) and the motors' gains per second (``motors``, :class:`MotorGains`) are read here
too: the gains are divided by the rate for PyBullet, so the arm and fingers respond alike at any rate.

Where a step's time goes (PyBullet's profile timings over the demo): most of it is the constraint solver,
and most of that is objects lying on the table (the tray alone keeps 20 contact points with it) that the
solver re-solves every 1/240 s although nothing moves them. Two settings remove that work without
changing what the twin is:

- **Solver iterations** (``solver_iterations``): PyBullet's sequential-impulse solver runs at most this
  many iterations per step (its default, 50, is rarely reached: it stops on a small residual).
- **Sleeping** (``sleeping``): an object still for 2 s of sim time goes to sleep and costs nothing per step
  until an awake body touches it (the fingers, an object set down on it): PyBullet's islands wake every body
  a contact joins. The robot never sleeps (it is loaded without ``URDF_ENABLE_SLEEPING``), so a held object,
  in the robot's island, never does either.

PyBullet does not wake a sleeping body whose pose is *set* (``resetBasePositionAndOrientation``: scene
setup, a test's nudge, an injected disturbance): it would hang where it was put. :class:`SleepAwareStepper`
therefore compares every sleeping-capable body's pose before each batch of steps with the pose physics left
it in, and wakes the ones that were moved in between. A velocity set alone (``resetBaseVelocity`` without a
new pose) is not seen: set the pose too, or wake the body (:func:`wake`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import pybullet as pb

from arrc_bt.config import load_dataclass
from arrc_bt.sim.ports import PHYSICS_HZ, MotorGains, PhysicsStepper, SimClock

#: The settings' file, in the config folder.
PHYSICS_FILE = "physics.yaml"
MAX_SOLVER_ITERATIONS = 200
#: PyBullet's defaults, used when the config folder has no physics.yaml.
PYBULLET_SOLVER_ITERATIONS = 50
SLEEP_THRESHOLD_RANGE = (1e-8, 0.05)
#: The physics rates accepted (Hz). Grasps were swept at 120 and 240 Hz; below 100 Hz (two steps or fewer per
#: 60 Hz tick) nothing was measured, and above 1 kHz there is only cost.
RATE_RANGE = (100.0, 1000.0)
GAIN_RANGE = (1.0, 1000.0)


@dataclass(frozen=True)
class Sleeping:
    """``sleeping``: whether objects at rest sleep, and below what ``dot(v, v)`` an object counts as still."""

    enabled: bool = False
    velocity_threshold: float = 1e-4

    def check(self) -> list[tuple[str, str]]:
        lo, hi = SLEEP_THRESHOLD_RANGE
        if not lo <= self.velocity_threshold <= hi:
            return [("velocity_threshold", f"{self.velocity_threshold:g} is outside [{lo:g}, {hi:g}] "
                                           "(dot(v, v) over m/s and rad/s)")]
        return []


@dataclass(frozen=True)
class PhysicsSettings:
    """``config/physics.yaml``. The defaults are PyBullet's own (what a config folder without the file gets)."""

    solver_iterations: int = PYBULLET_SOLVER_ITERATIONS
    sleeping: Sleeping = field(default_factory=Sleeping)
    rate_hz: float = PHYSICS_HZ
    motors: MotorGains = field(default_factory=MotorGains)

    def check(self) -> list[tuple[str, str]]:
        out = []
        if not 1 <= self.solver_iterations <= MAX_SOLVER_ITERATIONS:
            out.append(("solver_iterations", f"{self.solver_iterations} is outside [1, {MAX_SOLVER_ITERATIONS}]"))
        lo, hi = RATE_RANGE
        if not lo <= self.rate_hz <= hi:
            out.append(("rate_hz", f"{self.rate_hz:g} Hz is outside [{lo:g}, {hi:g}]"))
        glo, ghi = GAIN_RANGE
        for name in ("arm_position_per_s", "finger_position_per_s", "finger_coupling_erp_per_s"):
            v = getattr(self.motors, name)
            if not glo <= v <= ghi:
                out.append((f"motors.{name}", f"{v:g} is outside [{glo:g}, {ghi:g}] (1/s)"))
            elif v > self.rate_hz:
                out.append((f"motors.{name}", f"{v:g}/s is more than one step's whole error at "
                                              f"rate_hz {self.rate_hz:g} (at most the rate)"))
        return out

    def rate_problem(self, control_rate_hz: float) -> str | None:
        """Why ``control_rate_hz`` cannot drive physics at :attr:`rate_hz` (a whole number of steps a tick), or None."""
        steps = self.rate_hz / control_rate_hz if control_rate_hz > 0 else 0.0
        if steps >= 1 and abs(steps - round(steps)) <= 1e-6:
            return None
        return (f"control rate {control_rate_hz:g} Hz: physics steps at {self.rate_hz:g} Hz ({PHYSICS_FILE} "
                f"rate_hz), so the control rate must divide it; an uneven tick makes measured speeds jitter")


def load_physics(config_root: str | Path) -> PhysicsSettings:
    """The settings in ``config_root/physics.yaml``, or PyBullet's defaults when the file is absent.

    Raises:
        ConfigError: the file is malformed, has an unknown key or a value out of range (file, key, value, range).
    """
    path = Path(config_root) / PHYSICS_FILE
    if not path.is_file():
        return PhysicsSettings()
    return load_dataclass(PhysicsSettings, path)


def apply_engine(client: int, settings: PhysicsSettings) -> None:
    """Set the engine-wide parameters on ``client`` (call once, before any body is stepped)."""
    pb.setPhysicsEngineParameter(numSolverIterations=settings.solver_iterations, physicsClientId=client)


def enable_sleeping(client: int, bodies: Iterable[int], settings: PhysicsSettings) -> list[int]:
    """Let the dynamic ``bodies`` (mass > 0) sleep when still; returns those that may now sleep."""
    if not settings.sleeping.enabled:
        return []
    out = []
    for body in bodies:
        if pb.getDynamicsInfo(body, -1, physicsClientId=client)[0] <= 0.0:
            continue                                    # static: never simulated anyway
        pb.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING,
                          sleepThreshold=settings.sleeping.velocity_threshold, physicsClientId=client)
        out.append(body)
    return out


def wake(client: int, body: int) -> None:
    """Wake ``body`` now (it sleeps again after 2 s still)."""
    pb.changeDynamics(body, -1, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=client)


class SleepAwareStepper(PhysicsStepper):
    """A :class:`PhysicsStepper` that wakes sleeping bodies whose pose was set between its batches of steps.

    Args:
        client, clock, physics_hz: as for :class:`PhysicsStepper`.
    """

    def __init__(self, client: int, clock: SimClock | None = None, physics_hz: float = PHYSICS_HZ):
        super().__init__(client, clock, physics_hz)
        self._watched: list[int] = []
        self._poses: dict[int, tuple] = {}
        self._inside = False

    def watch(self, bodies: Iterable[int]) -> None:
        """Watch these sleeping-capable bodies from now on."""
        self._watched += [b for b in bodies if b not in self._watched]
        self._record()

    def step(self, n: int = 1) -> None:
        self._batch(super().step, n)

    def advance(self, dt: float) -> int:
        return self._batch(super().advance, dt)

    def _batch(self, run, arg):
        # Both entry points are wrapped (advance() need not go through step()); the outer one checks, once.
        if self._inside or not self._watched:
            return run(arg)
        self._inside = True
        try:
            self._wake_moved()
            out = run(arg)
            self._record()
            return out
        finally:
            self._inside = False

    def _wake_moved(self) -> None:
        for body in self._watched:
            if pb.getBasePositionAndOrientation(body, physicsClientId=self.client) != self._poses.get(body):
                wake(self.client, body)

    def _record(self) -> None:
        self._poses = {b: pb.getBasePositionAndOrientation(b, physicsClientId=self.client) for b in self._watched}
