"""Render time per eye-in-hand frame (640x480 colour + depth) for each renderer, in the full default cell.

Usage:
    .venv/bin/python bench/bench_render.py [--frames 30] [--scene default] [--json]

Reports, per renderer: the first frame (EGL compiles shaders then), then the median and 90th percentile of
``SimCamera.capture()`` (render + depth conversion + range masking), with the arm moving between frames so
nothing is cached. Also the same with ``CameraNoise.realistic()`` on, and the cost of building the cell.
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
        robot = cell.sim.robot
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
        noisy = SimCamera(cell.sim.client, config.camera, lambda: robot.link_pose_mm(robot.flange_link), cell.clock,
                          renderer=cell.sim.renderer, noise=CameraNoise.realistic())
        noise_times = []
        for _ in range(max(3, frames // 3)):
            t0 = time.perf_counter()
            noisy.capture()
            noise_times.append(time.perf_counter() - t0)
        times.sort()
        return {
            "renderer": cell.sim.renderer,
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--scene", default="default")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args(argv)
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
