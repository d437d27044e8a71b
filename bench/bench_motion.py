"""Benchmark of motion shaping over random Cartesian moves in the workspace.

Measures, over N random straight-line moves (random start and goal in the workspace box, tool pointing down
with random yaw, at most ``max_single_move_mm``, random requested speed or the cap):

- computation time per move (IK sampling + ruckig + verification), wall clock;
- duration / time-optimal bound of the path-length problem (closed form for the TCP caps, independent of
  ruckig), overall and for the moves where the joint caps did not bind;
- peak TCP speed measured from the joint setpoints through forward kinematics / the cap (must be <= 1);
- peak joint speed / the joint cap.

Usage::

    .venv/bin/python bench/bench_motion.py            # 1000 moves, seed 0
    .venv/bin/python bench/bench_motion.py --n 200 --seed 3 --loose-joints
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.motion import MotionCaps, MotionError, plan_joint, plan_linear, time_optimal_duration


def random_move(rng: np.random.Generator, config, q_home: np.ndarray, offset) -> tuple | None:
    ws = config.robot.limits.workspace_mm
    lo = np.array([ws.x[0], ws.y[0], ws.z[0]])
    hi = np.array([ws.x[1], ws.y[1], ws.z[1]])
    p0 = rng.uniform(lo, hi)
    res = kin.ik(kin.down_pose(p0, rng.uniform(-60, 60)), q_home, offset)
    if not res.ok:
        return None
    for _ in range(20):
        p1 = rng.uniform(lo, hi)
        if 1.0 < np.linalg.norm(p1 - p0) <= config.robot.limits.max_single_move_mm:
            break
    else:
        return None
    speed = None if rng.random() < 0.5 else float(rng.uniform(config.robot.plan_bounds.min_speed_mm_s,
                                                               config.robot.limits.max_tcp_speed_mm_s))
    return res.q, kin.down_pose(p1, rng.uniform(-60, 60)), speed


def pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dt", type=float, default=0.005, help="sampling step (s) for measured peaks")
    ap.add_argument("--loose-joints", action="store_true", help="joint caps far above need (path problem only)")
    args = ap.parse_args()

    config = load_config()
    lim = config.robot.limits
    offset = config.gripper.tcp_offset_mm
    q_home = np.radians(config.robot.poses.home_joints_deg)
    caps = MotionCaps.from_config(config)
    if args.loose_joints:
        caps = replace(caps, joint_speed_rad_s=50.0, joint_acc_rad_s2=1e4, joint_jerk_rad_s3=1e6)
    rng = np.random.default_rng(args.seed)

    plan_ms, ratio, ratio_free, ratio_eff, v_peak, qd_peak, bindings = [], [], [], [], [], [], {}
    refused: dict[str, int] = {}
    done = 0
    while done < args.n:
        mv = random_move(rng, config, q_home, offset)
        if mv is None:
            continue
        q0, goal, speed = mv
        done += 1
        t = time.perf_counter()
        try:
            traj = plan_linear(q0, goal, config, speed_mm_s=speed, caps=caps)
        except MotionError as err:
            refused[err.limit] = refused.get(err.limit, 0) + 1
            continue
        plan_ms.append((time.perf_counter() - t) * 1e3)
        info = traj.info
        v_req = lim.max_tcp_speed_mm_s if speed is None else speed
        bound = time_optimal_duration(info.path_mm, v_req, lim.max_tcp_acc_mm_s2, lim.max_tcp_jerk_mm_s3)
        ratio.append(traj.duration / bound)
        ratio_eff.append(traj.duration / time_optimal_duration(info.path_mm, info.speed_mm_s, info.acc_mm_s2,
                                                               info.jerk_mm_s3))
        if not info.binding.startswith("joint"):
            ratio_free.append(traj.duration / bound)
        bindings[info.binding] = bindings.get(info.binding, 0) + 1
        ts = np.arange(0.0, traj.duration + args.dt / 2, args.dt)
        Q = np.array([traj.joints_at(float(x)) for x in ts])
        Pm = np.array([kin.fk(q, offset)[:3, 3] for q in Q])
        v_peak.append(float(np.max(np.linalg.norm(np.diff(Pm, axis=0), axis=1)) / args.dt) / v_req)
        qd_peak.append(float(np.max(np.abs(np.diff(Q, axis=0)))) / args.dt / caps.joint_speed_rad_s)

    # Joint moves between random reachable configurations near home.
    joint_ms = []
    for _ in range(min(200, args.n)):
        q1 = np.clip(q_home + rng.uniform(-0.6, 0.6, 6), kin.JOINT_LIMITS_RAD[:, 0], kin.JOINT_LIMITS_RAD[:, 1])
        t = time.perf_counter()
        try:
            plan_joint(q_home, q1, config, caps=caps)
        except MotionError:
            continue
        joint_ms.append((time.perf_counter() - t) * 1e3)

    rows = [
        ("moves planned / tried", f"{len(plan_ms)} / {done}", ""),
        ("refused (by check)", ", ".join(f"{k}: {v}" for k, v in sorted(refused.items())) or "none", ""),
        ("binding limit", ", ".join(f"{k}: {v}" for k, v in sorted(bindings.items())), ""),
        ("linear plan time ms (median / p95 / max)",
         f"{pct(plan_ms, 50):.1f} / {pct(plan_ms, 95):.1f} / {max(plan_ms):.1f}", ""),
        ("joint plan time ms (median / p95 / max)",
         f"{pct(joint_ms, 50):.1f} / {pct(joint_ms, 95):.1f} / {max(joint_ms):.1f}" if joint_ms else "-", ""),
        ("duration / path-length bound, all (median / max)", f"{pct(ratio, 50):.4f} / {max(ratio):.4f}", ""),
        ("  ... joint caps not binding (median / max)",
         f"{pct(ratio_free, 50):.4f} / {max(ratio_free):.4f}" if ratio_free else "-", f"n={len(ratio_free)}"),
        ("duration / bound for the limits used (median / max)", f"{pct(ratio_eff, 50):.4f} / {max(ratio_eff):.4f}",
         ""),
        ("peak sampled TCP speed / cap (median / max)", f"{pct(v_peak, 50):.4f} / {max(v_peak):.4f}", ""),
        ("peak sampled joint speed / cap (median / max)", f"{pct(qd_peak, 50):.4f} / {max(qd_peak):.4f}", ""),
    ]
    w = max(len(r[0]) for r in rows)
    print(f"bench_motion: n={args.n} seed={args.seed} caps={'loose joints' if args.loose_joints else 'config'} "
          f"(TCP {lim.max_tcp_speed_mm_s} mm/s, {lim.max_tcp_acc_mm_s2} mm/s², {lim.max_tcp_jerk_mm_s3} mm/s³; "
          f"joints {math.degrees(caps.joint_speed_rad_s):.0f} deg/s, {math.degrees(caps.joint_acc_rad_s2):.0f} deg/s²)")
    for name, val, note in rows:
        print(f"  {name:<{w}}  {val}  {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
