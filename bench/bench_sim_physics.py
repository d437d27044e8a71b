"""Physics speed of the simulated UF850 + gripper: steps per second and the wall time of a 10 s motion.

Run: ``.venv/bin/python bench/bench_sim_physics.py [--bodies N] [--repeat R]``

Rows:
- ``step only``: ``stepSimulation`` alone, arm holding still (the floor of what any cell can do).
- ``step + controls``: the same with ``SimRobot.apply_controls`` before every step (what the cell runs).
- ``moving arm``: joint setpoints at the control rate along a sinusoid, controls on.
- ``10 s pick-and-place``: IK-interpolated straight-line moves at the control rate (hover, descend,
  close on a box, lift, transport 300 mm, lower, open, retreat) for 10 s of sim time, IK included.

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
from arrc_bt.sim.ports import PHYSICS_HZ, PhysicsStepper
from arrc_bt.sim.robot import load_robot

TABLE_TOP_M = 0.04


def _world(cfg, n_bodies: int, seed: int = 0):
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    robot = load_robot(c, cfg)
    stepper = PhysicsStepper(c)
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
    stepper.advance(0.5)
    return c, robot, stepper, bodies


def _rate(fn, steps: int) -> float:
    t0 = time.perf_counter()
    fn(steps)
    return steps / (time.perf_counter() - t0)


def bench_steps(cfg, n_bodies: int, steps: int) -> dict[str, float]:
    c, robot, stepper, _ = _world(cfg, n_bodies)
    out = {}
    out["step only"] = _rate(lambda n: [pb.stepSimulation(physicsClientId=c) for _ in range(n)], steps)
    out["step + controls"] = _rate(stepper.step, steps)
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
    out["moving arm"] = _rate(moving, steps)
    pb.disconnect(c)
    return out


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


def bench_pick_and_place(cfg, n_bodies: int) -> tuple[float, float, bool]:
    """Returns (sim seconds, wall seconds, object ended on the table at the place spot)."""
    c, robot, stepper, bodies = _world(cfg, n_bodies)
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
    return sim, wall, placed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bodies", type=int, default=4, help="loose bodies on the table (default 4)")
    ap.add_argument("--steps", type=int, default=4800, help="physics steps per rate measurement")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config()
    rates: dict[str, float] = {}
    for _ in range(args.repeat):
        for k, v in bench_steps(cfg, args.bodies, args.steps).items():
            rates[k] = max(rates.get(k, 0.0), v)
    best = None
    for _ in range(args.repeat):
        r = bench_pick_and_place(cfg, args.bodies)
        best = r if best is None or r[1] < best[1] else best
    assert best is not None
    print(f"UF850 + gripper + table + {args.bodies} bodies, physics {PHYSICS_HZ:g} Hz, "
          f"control {cfg.robot.control.rate_hz:g} Hz, best of {args.repeat}")
    print(f"{'case':<24}{'steps/s':>10}{'x real time':>13}")
    for k, v in rates.items():
        print(f"{k:<24}{v:>10.0f}{v / PHYSICS_HZ:>13.1f}")
    sim, wall, placed = best
    print(f"{'10 s pick-and-place':<24}{'wall ' + format(wall, '.2f') + ' s':>10}{sim / wall:>13.1f}"
          f"   (sim {sim:.2f} s, IK each tick, box placed: {'yes' if placed else 'NO'})")


if __name__ == "__main__":
    main()
