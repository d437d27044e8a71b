"""Render time per eye-in-hand frame (640x480 colour + depth) for each renderer, in the full default cell.

Usage:
    .venv/bin/python bench/bench_render.py [--frames 30] [--scene default] [--json]
    .venv/bin/python bench/bench_render.py --margins [--renderer auto]

Reports, per renderer: the first frame (EGL compiles shaders then), then the median and 90th percentile of
``SimCamera.capture()`` (render + depth conversion + range masking), with the arm moving between frames so
nothing is cached. Also the same with ``CameraNoise.realistic()`` on, and the cost of building the cell.

``--margins`` measures, with real renders and the real detector, how robust the scan scenes are: how far
the screwdriver of ``occluded_screwdriver`` can slide along its axis before the sweep starts reading its tag
or the LEFT arc view stops reading it, and, over cluttered seeds, which task tags the sweep and arc miss.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np


def bench(renderer: str, frames: int, scene: str) -> dict:
    from arrc_bt.config import load_config
    from arrc_bt.sim.camera import CameraNoise, SimCamera
    from arrc_bt.sim.cell import make_sim_cell

    config = load_config()
    t0 = time.perf_counter()
    cell = make_sim_cell(config, scene, renderer=renderer)
    build_s = time.perf_counter() - t0
    try:
        robot = cell.handles.robot
        home = np.radians(config.robot.poses.home_joints_deg)
        t0 = time.perf_counter()
        cell.camera.capture()
        first_s = time.perf_counter() - t0
        times = []
        for i in range(frames):
            robot.reset_joints(home + np.radians([8.0 * np.sin(i), 3.0 * np.cos(i), 0.0, 0.0, 4.0 * np.sin(i), 0.0]))
            t0 = time.perf_counter()
            cell.camera.capture()
            times.append(time.perf_counter() - t0)
        noisy = SimCamera(cell.handles.client, config.camera, lambda: robot.link_pose_mm(robot.flange_link), cell.clock,
                          renderer=cell.handles.renderer, noise=CameraNoise.realistic())
        noise_times = []
        for _ in range(max(3, frames // 3)):
            t0 = time.perf_counter()
            noisy.capture()
            noise_times.append(time.perf_counter() - t0)
        times.sort()
        return {
            "renderer": cell.handles.renderer,
            "frames": frames,
            "build_cell_s": round(build_s, 3),
            "first_frame_ms": round(first_s * 1000, 1),
            "median_ms": round(statistics.median(times) * 1000, 1),
            "p90_ms": round(times[int(0.9 * (len(times) - 1))] * 1000, 1),
            "fps": round(1.0 / statistics.median(times), 1),
            "median_with_noise_ms": round(statistics.median(noise_times) * 1000, 1),
        }
    finally:
        cell.close()


def _tags_at(cell, q: np.ndarray) -> set[int]:
    """Teleport the arm to ``q`` and return the tag ids the detector reads in the eye-in-hand frame."""
    from arrc_bt.sim.show import visible_tags

    cell.handles.robot.reset_joints(q)
    return set(visible_tags(cell.camera.capture().color))


def margins(renderer: str, seeds: int = 10) -> None:
    import pybullet as pb

    from arrc_bt.config import load_config
    from arrc_bt.sim.cell import make_sim_cell
    from arrc_bt.sim.show import sweep_configurations

    config = load_config()
    sweep = sweep_configurations(config, 45.0)
    views = dict(config.robot.scan.arc.views())
    cell = make_sim_cell(config, "occluded_screwdriver", renderer=renderer)
    try:
        gt, c = cell.ground_truth, cell.handles.client
        body = gt.body_id("screwdriver")
        tag_id = gt.spec("screwdriver").tag.id
        pos0, orn = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        T = gt.object_T("screwdriver")
        axis = np.array([T[0, 0], T[1, 0], 0.0])            # the handle points out of the shelf along +x
        print(f"occluded_screwdriver ({cell.handles.renderer}): slide the screwdriver along its axis "
              f"(+ = out of the shelf); {len(sweep)} sweep poses every 45 mm")
        for d in range(-70, 71, 10):
            pb.resetBasePositionAndOrientation(body, np.array(pos0) + axis * d / 1000.0, orn, physicsClientId=c)
            sw = sum(tag_id in _tags_at(cell, q) for q in sweep)
            arc = [name for name, j in views.items() if tag_id in _tags_at(cell, np.radians(j))]
            print(f"  {d:+4d} mm: sweep reads the tag in {sw:2d}/{len(sweep)} poses; arc views reading it: "
                  f"{', '.join(arc) or 'none'}")
        pb.resetBasePositionAndOrientation(body, pos0, orn, physicsClientId=c)
    finally:
        cell.close()
    way = sweep_configurations(config, 1000.0)
    print(f"cluttered seeds 0..{seeds - 1}: task tags missed by the sweep waypoints / by sweep and arc")
    for seed in range(seeds):
        cell = make_sim_cell(config, "cluttered", seed=seed, renderer=renderer)
        try:
            gt = cell.ground_truth
            ids = {gt.spec(k).tag.id: k for k in ("bottle", "box", "screwdriver", "tray")}
            s = set().union(*(_tags_at(cell, q) for q in way))
            a = set().union(*(_tags_at(cell, np.radians(j)) for j in views.values()))
            miss_s = sorted(ids[i] for i in ids if i not in s)
            miss_b = sorted(ids[i] for i in ids if i not in s | a)
            print(f"  seed {seed}: {miss_s or '-'} / {miss_b or '-'}")
        finally:
            cell.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--scene", default="default")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    ap.add_argument("--margins", action="store_true", help="measure the scan scenes' robustness instead")
    ap.add_argument("--renderer", default="auto", help="for --margins: auto, egl or tiny")
    args = ap.parse_args(argv)
    if args.margins:
        margins(args.renderer)
        return 0
    results = []
    for renderer in ("egl", "tiny"):
        try:
            results.append(bench(renderer, args.frames, args.scene))
        except RuntimeError as exc:  # no EGL here
            results.append({"renderer": renderer, "error": str(exc)})
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"eye-in-hand capture, 640x480 RGB-D, scene {args.scene!r}, {args.frames} frames per renderer")
    print(f"{'renderer':<9} {'first ms':>9} {'median ms':>10} {'p90 ms':>8} {'fps':>6} {'+noise ms':>10} {'cell s':>7}")
    for r in results:
        if "error" in r:
            print(f"{r['renderer']:<9} unavailable: {r['error']}")
            continue
        print(f"{r['renderer']:<9} {r['first_frame_ms']:9.1f} {r['median_ms']:10.1f} {r['p90_ms']:8.1f} "
              f"{r['fps']:6.1f} {r['median_with_noise_ms']:10.1f} {r['build_cell_s']:7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
