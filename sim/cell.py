"""The whole simulated cell: table, tagged objects, the UF850 with its gripper and eye-in-hand camera, as one
:class:`SimCell` (the ``sim`` backend of :func:`arrc_bt.backends.make_cell`).

``make_sim_cell`` connects PyBullet (DIRECT, or GUI when asked and a display exists), lays out the scene
(:func:`arrc_bt.scene.load_layout`), builds its bodies (``sim/objects.py``), loads the robot (``sim/robot.py``)
at the home joints, mounts the camera on the flange and lets the objects settle, so the first frame shows a
scene at rest. Physics runs at the fixed rate and under the engine settings of ``config/physics.yaml``
(``sim/physics.py``: rate, motor gains, solver iterations, objects at rest sleeping); ``SimCell.advance(dt)``
steps it (the robot's controllers run before every step) and moves the sim clock. The robot base is the world origin, so
world == robot base frame (mm in every API here).

``SimCell.ground_truth`` (:class:`arrc_bt.sim.ground_truth.GroundTruth`) is the simulator's oracle for tests
and evaluation; nothing on the execution path may read it. ``SimCell.handles`` (:class:`SimHandles`) gives
tests, benchmarks and pictures the PyBullet client, the robot and the scene.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from arrc_bt.backends import BackendError
from arrc_bt.config import Config
from arrc_bt.ports import Cell
from arrc_bt.scene import Layout, load_layout
from arrc_bt.sim.camera import CameraNoise, SimCamera, load_renderer, quiet_stdout
from arrc_bt.sim.faults import Faults
from arrc_bt.sim.ground_truth import GroundTruth
from arrc_bt.sim.objects import BuiltObject, MeshDir, build_object, build_table
from arrc_bt.sim.physics import PhysicsSettings, SleepAwareStepper, apply_engine, enable_sleeping, load_physics
from arrc_bt.sim.ports import PhysicsStepper, SimClock
from arrc_bt.sim.robot import SimRobot, load_robot

log = logging.getLogger(__name__)

#: Sim time objects are given to come to rest after spawning (s).
SETTLE_S = 0.5


@dataclass
class SimHandles:
    """Everything behind a :class:`SimCell`, for tests, benchmarks and pictures (``cell.handles``)."""

    client: int
    robot: SimRobot | None
    camera: SimCamera
    stepper: PhysicsStepper
    layout: Layout
    objects: dict[str, BuiltObject]
    table_body: int
    renderer: str
    meshes: MeshDir
    faults: Faults | None = None        # injected faults (sim/faults.py), when an evaluation condition asks


def _connect(gui: bool) -> tuple[int, bool]:
    if gui and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        with quiet_stdout():
            client = pb.connect(pb.GUI)
        if client >= 0:
            pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=client)
            pb.resetDebugVisualizerCamera(1.3, 40, -30, [0.4, 0.0, 0.05], physicsClientId=client)
            return client, True
        log.warning("PyBullet GUI did not open; running headless")
    elif gui:
        log.warning("--gui asked for but no display ($DISPLAY unset); running headless")
    with quiet_stdout():
        client = pb.connect(pb.DIRECT)
    return client, False


class SimCell(Cell):
    """The PyBullet twin as a :class:`arrc_bt.ports.Cell`.

    Args:
        handles: the PyBullet client, robot, camera, stepper and scene behind the ports.
        ground_truth: the simulator's oracle.
    """

    backend = "sim"

    def __init__(self, handles: SimHandles, ground_truth: GroundTruth, faults: Faults | None = None):
        robot = handles.robot
        super().__init__(robot.arm if robot else None, robot.gripper if robot else None,  # type: ignore[arg-type]
                         handles.camera, handles.stepper.clock)
        self.handles = handles
        if faults is not None:
            handles.faults = faults
            self.arm, self.gripper, self.camera = faults.wrap(self.arm, self.gripper, self.camera)  # type: ignore
            handles.stepper.before_step(faults.on_step)
        self._truth = ground_truth
        self._closed = False

    @property
    def ground_truth(self) -> GroundTruth:
        return self._truth

    @property
    def faults(self) -> Faults | None:
        """The faults injected into the ports (evaluation conditions), whose report goes into the run record."""
        return self.handles.faults

    @property
    def is_hardware(self) -> bool:
        return False

    def advance(self, dt: float) -> None:
        self.handles.stepper.advance(dt)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            with quiet_stdout():  # the EGL plugin says goodbye on stdout
                pb.disconnect(physicsClientId=self.handles.client)
        finally:
            self.handles.meshes.cleanup()


def make_sim_cell(config: Config, scene: str = "default", seed: int = 0, gui: bool = False, renderer: str = "auto",
                  camera_noise: CameraNoise | None = None, with_robot: bool = True,
                  faults: Sequence[tuple[str, float]] = ()) -> SimCell:
    """Build the simulated cell for ``scene`` (``config/scenes/NAME.yaml``) drawn with ``seed``.

    Args:
        config: the cell configuration.
        scene: scene name.
        seed: seed of the scene's random choices (same seed, same layout).
        gui: open the PyBullet window when a display exists.
        renderer: ``auto`` (EGL when it loads, else TinyRenderer), ``egl`` or ``tiny``.
        camera_noise: imperfections added to every frame, or None for clean renders.
        with_robot: False builds the scene alone (the camera then hangs at the home flange pose); for
            scene pictures and tests that need no arm.
        faults: ``(kind, rate)`` pairs injected into the ports (``sim/faults.py``), drawn from ``seed``.

    Returns:
        A :class:`SimCell` at rest, the arm at the home joints.

    Raises:
        ConfigError: the scene, objects or physics file is wrong.
    """
    layout = load_layout(config, scene, seed)
    physics = load_physics(config.root)
    problem = physics.rate_problem(config.robot.control.rate_hz)
    if problem is not None:
        raise BackendError(f"backend 'sim': {problem}")
    injected = None
    if faults:
        try:
            injected = Faults(faults, seed, lambda: stepper.clock.now())
        except ValueError as exc:
            raise BackendError(f"backend 'sim': faults: {exc}") from None
    client, gui_on = _connect(gui)
    meshes = MeshDir()
    try:
        rend = load_renderer(client, renderer, gui=gui_on)
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        stepper = SleepAwareStepper(client, SimClock(physics_hz=physics.rate_hz), physics.rate_hz)
        apply_engine(client, physics)
        table = build_table(client, layout.library.table)
        objects = _build_objects(client, layout, meshes)
        stepper.watch(enable_sleeping(client, (o.body_id for o in objects.values()), physics))
        robot = _load_robot(client, config, stepper, physics) if with_robot else None
        flange, joints = _camera_mount(config, robot)
        camera = SimCamera(client, config.camera, flange, stepper.clock, joints=joints, renderer=rend,
                           noise=camera_noise)
        truth = GroundTruth(client, objects, robot.body_id if robot else None, table, layout)
        stepper.step(round(SETTLE_S / stepper.dt))
        truth.mark_rest()
    except BaseException:
        with quiet_stdout():
            pb.disconnect(physicsClientId=client)
        meshes.cleanup()
        raise
    handles = SimHandles(client=client, robot=robot, camera=camera, stepper=stepper, layout=layout,
                         objects=objects, table_body=table, renderer=rend, meshes=meshes)
    return SimCell(handles, truth, injected)


def _build_objects(client: int, layout: Layout, meshes: MeshDir) -> dict[str, BuiltObject]:
    objects: dict[str, BuiltObject] = {}
    for placed in layout.objects:
        T = placed.T_world_object(layout.library.table.top_z_mm)
        if placed.spec.role != "obstacle":
            T[2, 3] += 0.5  # spawn a hair above the table so nothing starts interpenetrating
        objects[placed.label] = build_object(client, placed.label, placed.spec, T, meshes)
    return objects


def _load_robot(client: int, config: Config, stepper: PhysicsStepper, physics: PhysicsSettings) -> SimRobot:
    robot = load_robot(client, config, physics_hz=physics.rate_hz, gains=physics.motors)
    robot.share_readings(stepper.clock)
    robot.reset_joints(np.radians(config.robot.poses.home_joints_deg), config.gripper.stroke_mm[1])
    stepper.before_step(robot.apply_controls)
    return robot


def _camera_mount(config: Config, robot: SimRobot | None) -> tuple[Callable[[], np.ndarray],
                                                                   Callable[[], np.ndarray]]:
    """Where the eye-in-hand camera hangs (the flange pose) and the joints it reports with each frame."""
    if robot is not None:
        return (lambda: robot.link_pose_mm(robot.flange_link)), robot.arm.joint_positions
    from arrc_bt.kinematics import fk

    q_home = np.radians(config.robot.poses.home_joints_deg)
    T_home = fk(q_home)
    return (lambda: T_home), (lambda: q_home)
