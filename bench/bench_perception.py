"""Perception benchmark: accuracy, detection rate and time per frame over random eye-in-hand views.

For each case (clean renders, a realistic D435-like noise model, a heavy one, and depth gone altogether so
every observation is the tag-pose fallback) the arm is placed at N random
joint configurations whose camera looks at one of the scene's tags from 30-60 cm (tilt up to 35 deg, any
roll about the optical axis), found by IK through the configured hand-eye mount and teleported there
(``SimRobot.reset_joints``: no physics is needed to look). Each frame comes from the cell's own camera port
(``cell.camera.capture()``, joints included) and goes through the same code a run uses:
``TagPerception.observe`` (detect + depth fusion + FK + hand-eye) and ``WorldModel.update``.

Ground truth is ``cell.ground_truth.tag_world_pose`` (the drawn tag quad). Time per frame is given as wall
time and as CPU time of this process (the machine is shared: CPU time is the steadier figure).

A tag counts as *visible* when its four corners project inside the image, the segmentation at its centre
is the object (not occluded), it faces the camera (< 70 deg) and its black ring spans >= 10 px.

``--calibration`` instead benchmarks hand-eye calibration: for several seeds the simulated camera is mounted
at a random offset (up to 5 mm, 3 deg) from the configured mount, ``calibrate_hand_eye_sim`` visits 12 views,
and every OpenCV method (plus the corner refinement) is scored against the true mount, with target poses from
depth (default) and from pupil-apriltags alone, on clean and realistic frames.

Usage::

    .venv/bin/python bench/bench_perception.py                      # 60 poses, default scene, 3 cases
    .venv/bin/python bench/bench_perception.py --poses 100 --scene default --seed 7 --cases clean
    .venv/bin/python bench/bench_perception.py --calibration --seeds 5
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import load_config
from arrc_bt.perception import TagPerception, hand_eye_matrix, tag_specs_from_objects
from arrc_bt.tags import tag_corners_mm
from arrc_bt.world import WorldModel

CASES = {
    "clean": None,
    "realistic": {"depth_sigma_m": 0.002, "depth_dropout": 0.01, "blur_sigma_px": 0.7, "colour_sigma": 3.0},
    "heavy": {"depth_sigma_m": 0.01, "depth_dropout": 0.25, "blur_sigma_px": 1.2, "colour_sigma": 8.0},
    "no-depth": {"depth_dropout": 0.999, "blur_sigma_px": 0.7, "colour_sigma": 3.0},   # tag-pose fallback only
}


def random_views(config, targets, n, rng, q_home):
    """``n`` (joints, target label) pairs: the camera 30-60 cm from a random tag, looking at it."""
    H = hand_eye_matrix(config.camera.hand_eye)
    H_inv = np.linalg.inv(H)
    ws = config.robot.limits.workspace_mm
    out = []
    attempts = 0
    while len(out) < n and attempts < n * 60:
        attempts += 1
        label = list(targets)[rng.integers(len(targets))]
        target = targets[label] + np.append(rng.uniform(-30, 30, 2), 0.0)
        d = rng.uniform(300.0, 600.0)
        tilt, az, roll = math.radians(rng.uniform(0, 35)), rng.uniform(0, 2 * math.pi), rng.uniform(-math.pi, math.pi)
        z = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)])
        x0 = np.cross(z, (0.0, 0.0, 1.0))
        x0 = x0 / np.linalg.norm(x0) if np.linalg.norm(x0) > 1e-6 else np.array([0.0, -1.0, 0.0])
        y0 = np.cross(z, x0)
        x = math.cos(roll) * x0 + math.sin(roll) * y0
        T_cam = np.eye(4)
        T_cam[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T_cam[:3, 3] = target - d * z
        res = kin.ik(T_cam @ H_inv, q_home, pos_tol_mm=0.5, rot_tol_deg=0.2)
        if not res.ok:
            continue
        if kin.fk(res.q, config.gripper.tcp_offset_mm)[2, 3] < ws.z[0]:
            continue  # the tool would be in the table
        out.append((res.q, label))
    return out


def visible(cell, label, T_cam, intr, seg, spec):
    T_tag = cell.ground_truth.tag_world_pose(label)
    p = np.linalg.inv(T_cam) @ T_tag[:, 3]
    if p[2] <= 0:
        return False
    u, v = (intr.matrix @ p[:3])[:2] / p[2]
    corners = (np.linalg.inv(T_cam) @ T_tag @ np.c_[tag_corners_mm(spec.printed_mm), np.ones(4)].T)[:3]
    if np.any(corners[2] <= 0):
        return False
    cu, cv = (intr.matrix @ corners)[:2] / corners[2]
    if not (np.all((cu >= 2) & (cu < intr.width - 2)) and np.all((cv >= 2) & (cv < intr.height - 2))):
        return False
    if int(seg[round(v), round(u)]) & ((1 << 24) - 1) != cell.ground_truth.body_id(label):
        return False
    # The tag frame's z points into the tag (detector convention), i.e. away from a camera that sees it.
    facing = (T_tag[:3, 2] @ (T_tag[:3, 3] - T_cam[:3, 3])) / np.linalg.norm(T_tag[:3, 3] - T_cam[:3, 3])
    if facing < math.cos(math.radians(70)):
        return False
    return spec.pose_size_mm * intr.fx / p[2] >= 10.0


def run_case(config, name, noise_kw, n_poses, scene, seed, renderer, options):
    from arrc_bt.sim.camera import CameraNoise, render
    from arrc_bt.sim.cell import make_sim_cell

    noise = CameraNoise(seed=seed, **noise_kw) if noise_kw else None
    cell = make_sim_cell(config, scene, seed=seed, renderer=renderer, camera_noise=noise)
    try:
        specs = {s.label: s for s in tag_specs_from_objects(config.objects_file).values()}
        labels = [lab for lab in cell.ground_truth.labels() if lab in specs]
        targets = {lab: cell.ground_truth.tag_world_pose(lab)[:3, 3] for lab in labels}
        rng = np.random.default_rng(seed)
        q_home = np.radians(config.robot.poses.home_joints_deg)
        views = random_views(config, targets, n_poses, rng, q_home)
        perception = TagPerception.from_config(config, options=options)
        world = WorldModel.from_config(config)
        robot = cell.handles.robot
        pos_err, yaw_err, conf_wrong, fallback = [], [], 0, 0
        n_visible = n_detected = 0
        t_frame, t_capture, t_cpu = [], [], []
        for q, _ in views:
            robot.reset_joints(q)
            t0 = time.perf_counter()
            frame = cell.camera.capture()
            t1, c1 = time.perf_counter(), time.process_time()
            obs = perception.observe(frame)
            world.update(obs)
            t2, c2 = time.perf_counter(), time.process_time()
            t_cpu.append(c2 - c1)
            t_capture.append(t1 - t0)
            t_frame.append(t2 - t1)
            T_cam = cell.handles.camera.pose()
            _, _, seg = render(cell.handles.client, cell.handles.renderer, frame.intrinsics, T_cam)
            vis = {lab for lab in labels if visible(cell, lab, T_cam, frame.intrinsics, seg, specs[lab])}
            n_visible += len(vis)
            for o in obs:
                T = cell.ground_truth.tag_world_pose(o.label)
                e = float(np.linalg.norm(o.position - T[:3, 3]))
                ye = abs((o.yaw_deg - math.degrees(math.atan2(T[1, 0], T[0, 0])) + 180) % 360 - 180)
                pos_err.append(e)
                yaw_err.append(ye)
                n_detected += o.label in vis
                fallback += o.source != "depth"
                conf_wrong += (o.confidence >= world.options.min_confidence) and e > 5.0
        fused = []
        now = cell.clock.now()
        for lab in labels:
            est = world.estimate(lab, now)
            if est is not None:
                fused.append(float(np.linalg.norm(est.position - cell.ground_truth.tag_world_pose(lab)[:3, 3])))
        pe, ye = np.array(pos_err), np.array(yaw_err)
        return {
            "case": name, "poses": len(views), "obs": len(pe),
            "pos_med": np.median(pe), "pos_p95": np.percentile(pe, 95), "pos_max": pe.max(),
            "yaw_med": np.median(ye), "yaw_p95": np.percentile(ye, 95),
            "det_rate": n_detected / max(n_visible, 1), "visible": n_visible,
            "fallback": fallback, "conf_wrong": conf_wrong,
            "fused_max": max(fused) if fused else math.nan,
            "ms_med": 1e3 * np.median(t_frame), "ms_p95": 1e3 * np.percentile(t_frame, 95),
            "cpu_ms": 1e3 * np.median(t_cpu),
            "capture_ms": 1e3 * np.median(t_capture), "renderer": cell.handles.renderer,
        }
    finally:
        cell.close()


def bench_calibration(config, seeds, n_views):
    from arrc_bt.calibration import METHODS, solve_hand_eye
    from arrc_bt.config import MountConfig
    from arrc_bt.sim.calibration import calibrate_hand_eye_sim
    from arrc_bt.sim.camera import CameraNoise

    base = config.camera.hand_eye
    table: dict[tuple[str, str, str], list[tuple[float, float]]] = {}
    t0 = time.perf_counter()
    for noise_name in ("clean", "realistic"):
        for seed in range(seeds):
            rng = np.random.default_rng(100 + seed)
            true = MountConfig(tuple(float(v) for v in np.add(base.xyz_mm, rng.uniform(-5, 5, 3))),
                               tuple(float(v) for v in np.add(base.rpy_deg, rng.uniform(-3, 3, 3))))
            noise = CameraNoise.realistic(seed) if noise_name == "realistic" else None
            res = calibrate_hand_eye_sim(config, n_poses=n_views, seed=seed, true_mount=true, camera_noise=noise)
            apr = [replace(s, T_cam_tag=s.T_cam_tag_apriltag, corners_cam_mm=None, source="apriltag")
                   for s in res.samples]
            res_apr = solve_hand_eye(apr, printed_mm=None, refine_corners=False, reference=true)
            res_apr_ref = solve_hand_eye(apr, printed_mm=res.tag.printed_mm, reference=true,
                                         compare=False)
            for source, r in (("depth", res), ("apriltag", res_apr)):
                for m, e in r.methods.items():
                    if "error_mm" in e:
                        table.setdefault((noise_name, source, m), []).append((e["error_mm"], e["error_deg"]))
            table.setdefault((noise_name, "apriltag", "park+refine"), []).append(
                (res_apr_ref.reference_error_mm, res_apr_ref.reference_error_deg))
    print(f"\nhand-eye calibration: {seeds} seeds x {n_views} views, true mount up to 5 mm / 3 deg off the "
          f"configured one ({time.perf_counter() - t0:.0f} s)")
    head = (f"{'frames':<10} {'target pose':<11} {'method':<13} {'err mm mean':>11} {'max':>6} "
            f"{'err deg mean':>12} {'max':>6}")
    print(head)
    print("-" * len(head))
    order = [*METHODS, "park+refine"]
    for noise_name in ("clean", "realistic"):
        for source in ("depth", "apriltag"):
            for m in order:
                v = table.get((noise_name, source, m))
                if not v:
                    continue
                a = np.array(v)
                print(f"{noise_name:<10} {source:<11} {m:<13} {a[:, 0].mean():>11.2f} {a[:, 0].max():>6.2f} "
                      f"{a[:, 1].mean():>12.3f} {a[:, 1].max():>6.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--scene", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--renderer", default="auto", choices=["auto", "egl", "tiny"])
    ap.add_argument("--quad-sigma", type=float, default=None, help="override PerceptionOptions.quad_sigma")
    ap.add_argument("--quad-decimate", type=float, default=None, help="override PerceptionOptions.quad_decimate")
    ap.add_argument("--calibration", action="store_true", help="benchmark hand-eye calibration instead")
    ap.add_argument("--seeds", type=int, default=5, help="calibration: seeds (random true mounts)")
    ap.add_argument("--views", type=int, default=12, help="calibration: views per run")
    args = ap.parse_args()
    config = load_config()
    if args.calibration:
        bench_calibration(config, args.seeds, args.views)
        return
    opts = config.perception
    if args.quad_sigma is not None:
        opts = replace(opts, quad_sigma=args.quad_sigma)
    if args.quad_decimate is not None:
        opts = replace(opts, quad_decimate=args.quad_decimate)
    rows = [run_case(config, c, CASES[c], args.poses, args.scene, args.seed, args.renderer, opts)
            for c in args.cases.split(",")]
    print(f"\nperception benchmark: scene {args.scene!r}, seed {args.seed}, renderer {rows[0]['renderer']}, "
          f"{args.poses} random views 30-60 cm, tilt <= 35 deg; quad_sigma {opts.quad_sigma}, "
          f"quad_decimate {opts.quad_decimate}")
    head = (f"{'case':<10} {'poses':>5} {'obs':>4} {'pos med':>8} {'p95':>6} {'max':>6} {'yaw med':>8} {'p95':>6} "
            f"{'detect':>7} {'fallbk':>6} {'conf>5mm':>8} {'fused':>6} {'ms med':>7} {'p95':>6} {'cpu ms':>6} "
            f"{'render':>7}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['case']:<10} {r['poses']:>5} {r['obs']:>4} {r['pos_med']:>6.2f}mm {r['pos_p95']:>6.2f} "
              f"{r['pos_max']:>6.2f} {r['yaw_med']:>6.2f}\u00b0 {r['yaw_p95']:>6.2f} {100 * r['det_rate']:>6.1f}% "
              f"{r['fallback']:>6} {r['conf_wrong']:>8} {r['fused_max']:>6.2f} {r['ms_med']:>7.1f} "
              f"{r['ms_p95']:>6.1f} {r['cpu_ms']:>6.1f} {r['capture_ms']:>7.1f}")
    print("pos: |observed - true tag centre| (mm); detect: detected / visible tags; fallbk: tag-pose fallbacks "
          "(no depth); conf>5mm: observations the world would fuse (confidence >= min) yet > 5 mm off; fused: "
          "worst world-model error after all frames (mm); ms: detect + fuse per frame, wall; cpu ms: the same "
          "in CPU time; render: capture (ms)")


if __name__ == "__main__":
    main()
