"""The one owner of the twin behind the device emulators: a :class:`SimCell` stepped in real time.

The xArm controller, the Dynamixel bus and the RealSense device emulators all read and command the same
simulated cell from their own threads (socket servers, a pty reader, a frame feeder). PyBullet is not thread
safe, so every call into it, from any emulator, holds :attr:`Twin.lock`; the stepping thread takes the lock
for each batch of physics steps and releases it between them.

Real time: a real controller's arm moves while nobody asks, so the stepping thread keeps sim time equal to
the wall time elapsed since :meth:`Twin.start` (a batch of 1/240 s steps each time it wakes, and
:meth:`Twin.catch_up` before each emulator request). When a caller
holds the lock for long (a camera render takes 30-140 ms) the twin falls behind; it catches up by at most
``max_catch_up_s`` at once and drops the rest (counted in :attr:`Twin.dropped_s`), as a real arm does not
run faster after a stall.

Lockstep (``realtime=False``): no stepping thread; the xArm controller emulator steps the twin by one
control period for each servo setpoint it receives (:meth:`Twin.step_period`). The arm then moves exactly
one setpoint per period of physics whatever the machine's load, so runs are repeatable on a busy machine
(CI, a test suite sharing two cores); the servo stream never pauses during a run (it resends the held
setpoint), so physics still advances while the tree looks or waits. Real time is what the benchmarks and
``arrc emulate`` use.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from arrc_bt.config import Config

log = logging.getLogger(__name__)


class Twin:
    """A simulated cell shared by the emulators, with its lock and its real-time stepping thread.

    Args:
        config: the cell configuration.
        scene, seed, renderer: as for :func:`arrc_bt.sim.cell.make_sim_cell`.
        max_catch_up_s: the most sim time one wake-up may step to catch up with the wall clock.
        realtime: step in real time (a thread); False: in lockstep with the servo setpoints.
        servo_horizon_s: how long the arm takes to reach each servo setpoint (default half a control period:
            a real xArm in servo mode goes to each setpoint at once, so a reading a period after a send finds
            the arm there whatever the jitter).

    Attributes:
        cell: the :class:`arrc_bt.sim.cell.SimCell` (its ground truth judges emulated runs).
        lock: held around every PyBullet call, by every emulator and by the stepping thread.
    """

    def __init__(self, config: Config, scene: str = "default", seed: int = 0, renderer: str = "auto",
                 max_catch_up_s: float = 0.1, realtime: bool = True, servo_horizon_s: float | None = None):
        from arrc_bt.sim.cell import make_sim_cell

        self.config = config
        self.cell: Any = make_sim_cell(config, scene=scene, seed=seed, renderer=renderer)
        self.lock = threading.RLock()
        horizon = 0.25 * config.robot.control.period_s if servo_horizon_s is None else servo_horizon_s
        self.cell.arm._period = float(horizon)        # SimArm's interpolation horizon (sim/ports.py)
        self.max_catch_up_s = float(max_catch_up_s)
        self.realtime = bool(realtime)
        self.dropped_s = 0.0
        self._dt = self.cell.handles.stepper.dt
        self._run = threading.Event()
        self._thread: threading.Thread | None = None
        self._wall0: float | None = None
        self._steps = 0
        self._max_batch = max(1, round(self.max_catch_up_s / self._dt))
        self.links: list[Any] = []

    @property
    def arm(self) -> Any:
        """The twin's :class:`arrc_bt.sim.ports.SimArm` (call it under :attr:`lock`)."""
        return self.cell.arm

    @property
    def intrinsics(self) -> Any:
        return self.cell.camera.intrinsics

    @property
    def ground_truth(self) -> Any:
        return self.cell.ground_truth

    def home(self) -> None:
        """Put the arm back at the home joints, jaws open, holding (between tests that share a twin)."""
        import numpy as np

        with self.lock:
            robot = self.cell.handles.robot
            robot.reset_joints(np.radians(self.config.robot.poses.home_joints_deg), self.config.gripper.stroke_mm[1])
            robot.arm.clear_fault()

    def render(self) -> Any:
        """One frame of the eye-in-hand camera (under the lock)."""
        with self.lock:
            return self.cell.camera.capture()

    def start(self) -> Twin:
        """Start stepping physics in real time (idempotent; nothing to start in lockstep)."""
        if self._thread is None and self.realtime:
            self._run.set()
            self._thread = threading.Thread(target=self._loop, name="twin-physics", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop stepping (the cell stays open: ground truth can still be read)."""
        self._run.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self.lock:
            self._wall0 = None

    def close(self) -> None:
        """Stop stepping and release PyBullet. Safe to call twice."""
        self.stop()
        with self.lock:
            self.cell.close()

    def step_period(self) -> None:
        """Lockstep: one control period of physics (for one servo setpoint). A no-op in real time."""
        if not self.realtime:
            with self.lock:
                self._before_steps()
                self.cell.advance(self.config.robot.control.period_s)
                self._after_steps()

    def catch_up(self) -> None:
        """Step physics up to the wall clock now (the emulators call it before they read or command the arm).

        The stepping thread may be starved of the CPU; a controller's arm is not. Catching up before each
        command keeps a setpoint from landing on a twin that is behind, which would make it follow several
        setpoints' worth of motion at once when it resumes.
        """
        with self.lock:
            if self._wall0 is None or not self.realtime:
                return
            due = int((time.monotonic() - self._wall0) / self._dt) - self._steps
            if due > self._max_batch:                # a long stall: do not race to catch up
                self.dropped_s += (due - self._max_batch) * self._dt
                self._steps += due - self._max_batch
                due = self._max_batch
            if due > 0:
                self._before_steps()
                self.cell.handles.stepper.step(due)
                self._steps += due
                self._after_steps()

    def attach_gripper(self, make: Callable[[Any, Any], Any]) -> Any:
        """``make(gripper, clock)``: a link (``apply()``, ``refresh()``) the twin calls around each batch of steps.

        A servo emulator answers from the link's copy of the gripper, never waiting for :attr:`lock`
        (:class:`~arrc_bt.sim.emulators.bus_process.BusProcess`): the latest command is applied before
        physics and the state copied after it, under the lock.
        """
        with self.lock:
            link = make(self.cell.gripper, self.cell.clock)
            self.links.append(link)
            return link

    def _before_steps(self) -> None:
        for link in self.links:
            link.apply()

    def _after_steps(self) -> None:
        for link in self.links:
            link.refresh()

    def _loop(self) -> None:
        self._wall0, self._steps = time.monotonic(), 0
        while self._run.is_set():
            self.catch_up()
            next_due = self._wall0 + (self._steps + 1) * self._dt
            time.sleep(max(0.0, next_due - time.monotonic()))

    def __enter__(self) -> Twin:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


# ------------------------------------------------------------------------------------- in a process of its own


def serve_at(args_json: str) -> None:
    """A twin process's entry (``python -c``): connect back to the parent's listener and :func:`serve`."""
    import json
    import os
    import sys
    from multiprocessing.connection import Client

    args = json.loads(args_json)
    conn = Client(args["address"], family="AF_UNIX", authkey=bytes.fromhex(os.environ.pop("ARRC_EMULATOR_KEY")))
    sys.setswitchinterval(0.0005)
    serve(conn, args["config"], args["scene"], args["seed"], args["renderer"], args["realtime"])


def serve(conn: Any, config_root: str, scene: str, seed: int, renderer: str, realtime: bool) -> None:
    """Serve a twin over ``conn`` until told to close (or the parent goes away).

    PyBullet holds the interpreter lock while it steps and renders (a render takes 30 ms to seconds on a busy
    machine), so a device emulator sharing its process would stop answering meanwhile. Here the twin has a
    process of its own and the emulators reach it through :class:`~arrc_bt.sim.emulators.RemoteTwin`.
    Requests are ``(op, args)``, replies ``("ok", value)`` or ``("error", exception)``:
    ``servo(q | None, gripper_command | None, periods)`` commands the arm and the gripper and (in lockstep)
    steps that many control periods, answering a snapshot ``(joints, arm fault, gripper state, sim time)``; ``stop``,
    ``clear_fault``; ``home``; ``render``; ``truth(method, *args)``; ``close``.
    """
    from arrc_bt.config import load_config

    try:
        twin = Twin(load_config(config_root), scene=scene, seed=seed, renderer=renderer, realtime=realtime)
        twin.render()                            # the renderer's slow first frame, before anyone waits on it
        twin.start()
    except BaseException as exc:
        conn.send(("error", exc))
        return
    try:
        conn.send(("ok", {"intrinsics": twin.intrinsics, "snapshot": _snapshot(twin)}))
        _serve_requests(conn, twin)
    finally:
        twin.close()


def _snapshot(twin: Twin) -> tuple[Any, str | None, Any, float]:
    with twin.lock:
        cell = twin.cell
        return cell.arm.joint_positions(), cell.arm.fault(), cell.gripper.state(), cell.clock.now()


def _servo(twin: Twin, q: Any, gripper_command: Any, periods: int = 1) -> tuple[Any, str | None, Any, float]:
    with twin.lock:
        if q is not None:
            twin.cell.arm.command_joints(q)
        if gripper_command is not None:
            twin.cell.gripper.command(*gripper_command)
        for _ in range(max(1, int(periods))):
            twin.step_period()
    return _snapshot(twin)


def _serve_requests(conn: Any, twin: Twin) -> None:
    ops: dict[str, Any] = {
        "servo": lambda q, cmd, periods=1: _servo(twin, q, cmd, periods),
        "snapshot": lambda: _snapshot(twin),
        "stop": lambda: twin.cell.arm.stop(),
        "clear_fault": lambda: twin.cell.arm.clear_fault(),
        "render": twin.render,
        "home": twin.home,
        "truth": lambda name, *args: getattr(twin.ground_truth, name)(*args),
    }
    while True:
        try:
            op, args = conn.recv()
        except (EOFError, OSError):
            return
        if op == "close":
            conn.send(("ok", None))
            return
        try:
            with twin.lock:
                value = ops[op](*args)
            conn.send(("ok", value))
        except Exception as exc:
            conn.send(("error", exc))
