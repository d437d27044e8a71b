"""Physics speed of the simulated UF850 + gripper: steps per second, physics CPU per step, a 10 s motion.

Run: ``.venv/bin/python bench/bench_sim_physics.py [--bodies N] [--repeat R]``

Every figure is measured twice, alternately: under ``config/physics.yaml`` (the settings every simulated
cell gets, ``sim/physics.py``: rate, motor gains, solver iterations, sleeping) and under PyBullet's own
defaults (240 Hz, 50 solver iterations, no sleeping), the anchor. Rows:

- ``step only``: ``stepSimulation`` alone, arm holding still (the floor of what any cell can do).
- ``step + controls``: the same with ``SimRobot.apply_controls`` before every step (what the cell runs).
- ``moving arm``: joint setpoints at the control rate along a sinusoid, controls on.
- ``10 s pick-and-place``: IK-interpolated straight-line moves at the control rate (hover, descend,
  close on a box, lift, transport 300 mm, lower, open, retreat) for 10 s of sim time, IK included; the
  box must end where it was placed (it is carried by friction alone).
- physics CPU per step (``time.process_time`` around ``stepSimulation``) at rest (the scene left alone
  for 2 s after 3 s), moving (the sinusoid) and holding (the pick-and-place while the box is in the jaws),
  and the same per simulated second (per step x the rate: what compares across rates).

The machine is shared: take the best of ``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import pybullet as pb

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.sim.physics import PhysicsSettings, SleepAwareStepper, apply_engine, enable_sleeping, load_physics
from arrc_bt.sim.ports import SimClock
from arrc_bt.sim.robot import load_robot

TABLE_TOP_M = 0.04


class StepTimer:
    """CPU seconds spent inside ``stepSimulation`` (all clients), and how many steps, while installed."""

    def __init__(self):
        self.cpu, self.steps = 0.0, 0
        self._real = pb.stepSimulation

    def __enter__(self):
        def timed(*args, **kw):
            t = time.process_time()
            out = self._real(*args, **kw)
            self.cpu += time.process_time() - t
            self.steps += 1
            return out

        pb.stepSimulation = timed
        return self

    def __exit__(self, *exc):
        pb.stepSimulation = self._real

    def ms_per_step(self) -> float:
        return 1000.0 * self.cpu / max(1, self.steps)


def _world(cfg, n_bodies: int, physics: PhysicsSettings, seed: int = 0):
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    stepper = SleepAwareStepper(c, SimClock(physics_hz=physics.rate_hz), physics.rate_hz)
    apply_engine(c, physics)
    robot = load_robot(c, cfg, physics_hz=physics.rate_hz, gains=physics.motors)
    stepper.before_step(robot.apply_controls)
    half = [0.35, 0.45, 0.02]
    table = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c),
                               basePosition=[0.45, 0, TABLE_TOP_M - half[2]], physicsClientId=c)
    pb.changeDynamics(table, -1, lateralFriction=0.5, physicsClientId=c)
    rng = np.random.default_rng(seed)
    bodies = []
    box = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.025, 0.025, 0.05], physicsClientId=c)
    cyl = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=0.03, height=0.12, physicsClientId=c)
    # The first body is the one the pick-and-place picks, at a known place.
    bodies.append(pb.createMultiBody(0.2, box, basePosition=[0.45, -0.15, TABLE_TOP_M + 0.05], physicsClientId=c))
    # Clutter on rows in front of and behind the pick-and-place path (x = 450 mm, y -150..150 mm).
    for i in range(1, n_bodies):
        shape, h = (box, 0.05) if i % 2 else (cyl, 0.06)
        xy = [0.30 if i % 2 else 0.60, rng.uniform(-0.28, 0.28)]
        bodies.append(pb.createMultiBody(0.2, shape, basePosition=[*xy, TABLE_TOP_M + h], physicsClientId=c))
    for b in bodies:
        pb.changeDynamics(b, -1, lateralFriction=0.6, rollingFriction=0.001, physicsClientId=c)
    stepper.watch(enable_sleeping(c, bodies, physics))
    stepper.advance(0.5)
    return c, robot, stepper, bodies


def _rate(fn, steps: int) -> float:
    t0 = time.perf_counter()
    fn(steps)
    return steps / (time.perf_counter() - t0)


def bench_steps(cfg, n_bodies: int, steps: int, physics: PhysicsSettings) -> tuple[dict[str, float], dict[str, float]]:
    """Steps per second of each row, and physics ms per step at rest and moving."""
    c, robot, stepper, _ = _world(cfg, n_bodies, physics)
    rates, cpu = {}, {}
    stepper.advance(2.5)                            # long enough for a still body to fall asleep
    with StepTimer() as rest:
        stepper.advance(2.0)
    cpu["at rest"] = rest.ms_per_step()
    rates["step only"] = _rate(lambda n: [pb.stepSimulation(physicsClientId=c) for _ in range(n)], steps)
    rates["step + controls"] = _rate(stepper.step, steps)
    home = np.radians(cfg.robot.poses.home_joints_deg)
    period = cfg.robot.control.period_s
    amp = np.radians([20, 10, 10, 20, 15, 30])

    def moving(n):
        t = 0.0
        while stepper.clock.steps < start + n:
            t += period
            robot.arm.command_joints(home + amp * 0.5 * (1 - np.cos(2 * math.pi * 0.3 * t)))
            stepper.advance(period)

    start = stepper.clock.steps
    with StepTimer() as move:
        rates["moving arm"] = _rate(moving, steps)
    cpu["moving"] = move.ms_per_step()
    pb.disconnect(c)
    return rates, cpu


def _line(robot, stepper, period, target, speed_mm_s, tcp):
    q = robot.arm.setpoint()
    T0 = kin.fk(q, tcp)
    n = max(math.ceil(np.linalg.norm(target[:3, 3] - T0[:3, 3]) / speed_mm_s / period), 1)
    for k in range(1, n + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * k / n)
        T = target.copy()
        T[:3, 3] = T0[:3, 3] + s * (target[:3, 3] - T0[:3, 3])
        res = kin.ik(T, q, tcp)
        if not res.ok:
            raise RuntimeError(res.reason)
        q = res.q
        robot.arm.command_joints(q)
        stepper.advance(period)


def bench_pick_and_place(cfg, n_bodies: int, physics: PhysicsSettings) -> tuple[float, float, bool, float]:
    """Returns (sim seconds, wall seconds, object ended on the table at the place spot, ms per step holding)."""
    c, robot, stepper, bodies = _world(cfg, n_bodies, physics)
    tcp = cfg.gripper.tcp_offset_mm
    period = cfg.robot.control.period_s
    g = robot.gripper
    pick = np.array([450.0, -150.0, 100.0])
    place = pick + np.array([0.0, 300.0, 0.0])
    t_start = stepper.clock.now()
    w0 = time.perf_counter()
    _line(robot, stepper, period, kin.down_pose(pick + np.array([0, 0, 120])), 120.0, tcp)
    _line(robot, stepper, period, kin.down_pose(pick), 80.0, tcp)
    g.command(0.0, 200.0, 50.0)
    stepper.advance(0.6)
    with StepTimer() as holding:
        _line(robot, stepper, period, kin.down_pose(pick + np.array([0, 0, 150])), 120.0, tcp)
        _line(robot, stepper, period, kin.down_pose(place + np.array([0, 0, 150])), 150.0, tcp)
        _line(robot, stepper, period, kin.down_pose(place + np.array([0, 0, 2])), 80.0, tcp)
    g.command(cfg.gripper.stroke_mm[1], 200.0, 50.0)
    stepper.advance(0.5)
    _line(robot, stepper, period, kin.down_pose(place + np.array([0, 0, 120])), 120.0, tcp)
    rest = 10.0 - (stepper.clock.now() - t_start)
    if rest > 0:
        stepper.advance(rest)
    wall = time.perf_counter() - w0
    sim = stepper.clock.now() - t_start
    p = np.array(pb.getBasePositionAndOrientation(bodies[0], physicsClientId=c)[0]) * 1000
    placed = bool(np.linalg.norm(p[:2] - place[:2]) < 10 and abs(p[2] - (TABLE_TOP_M * 1000 + 50)) < 3)
    pb.disconnect(c)
    return sim, wall, placed, holding.ms_per_step()


def measure(cfg, args, physics: PhysicsSettings, out: dict) -> None:
    """One round of every figure under ``physics``, kept in ``out`` as the best so far."""
    rates, cpu = bench_steps(cfg, args.bodies, args.steps, physics)
    sim, wall, placed, hold = bench_pick_and_place(cfg, args.bodies, physics)
    cpu["holding"] = hold
    for k, v in rates.items():
        out.setdefault("rates", {})[k] = max(out.get("rates", {}).get(k, 0.0), v)
    for k, v in cpu.items():
        out.setdefault("cpu", {})[k] = min(out.get("cpu", {}).get(k, math.inf), v)
    if wall < out.get("wall", math.inf):
        out.update(sim=sim, wall=wall)
    out["placed"] = out.get("placed", True) and placed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", type=int, default=4, help="loose bodies on the table (default 4)")
    ap.add_argument("--steps", type=int, default=4800, help="physics steps per rate measurement")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config()
    kinds = {"config/physics.yaml": load_physics(cfg.root), "PyBullet defaults": PhysicsSettings()}
    best: dict[str, dict] = {k: {} for k in kinds}
    for _ in range(args.repeat):
        for name, physics in kinds.items():            # alternately, so the machine's load lands on both
            measure(cfg, args, physics, best[name])
    mine, anchor = best["config/physics.yaml"], best["PyBullet defaults"]
    p, hz, hz0 = kinds["config/physics.yaml"], kinds["config/physics.yaml"].rate_hz, kinds["PyBullet defaults"].rate_hz
    print(f"UF850 + gripper + table + {args.bodies} bodies, control {cfg.robot.control.rate_hz:g} Hz, best of "
          f"{args.repeat}; config: {hz:g} Hz, {p.solver_iterations} solver iterations, sleeping "
          f"{'on' if p.sleeping.enabled else 'off'}; anchor: PyBullet's defaults ({hz0:g} Hz)")
    print(f"{'steps/s (x real time)':<26}{'config':>16}{'anchor':>16}")
    for k in mine["rates"]:
        a, b = mine["rates"][k], anchor["rates"][k]
        print(f"{k:<26}{a:>8.0f} ({a / hz:>4.1f}x){b:>9.0f} ({b / hz0:>4.1f}x)")
    print(f"{'physics CPU ms/step':<26}{'config':>16}{'anchor':>16}{'ratio':>8}"
          f"{'ms per sim s: config':>24}{'anchor':>9}{'ratio':>8}")
    for k in mine["cpu"]:
        a, b = mine["cpu"][k], anchor["cpu"][k]
        print(f"{k:<26}{a:>16.3f}{b:>16.3f}{b / a:>7.1f}x{a * hz:>24.1f}{b * hz0:>9.1f}{b * hz0 / (a * hz):>7.1f}x")
    for name, r in (("config", mine), ("anchor", anchor)):
        print(f"10 s pick-and-place, {name}: wall {r['wall']:.2f} s, {r['sim'] / r['wall']:.1f}x real time "
              f"(sim {r['sim']:.2f} s, IK each tick), box placed: {'yes' if r['placed'] else 'NO'}")


if __name__ == "__main__":
    main()
