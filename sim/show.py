"""``arrc scene show NAME [--seed N] --out DIR``: look at a scene before running anything in it.

Writes an overview picture of the cell, a top view of the table, what the eye-in-hand camera sees from the
home pose (colour and depth) and from the three arc-scan views, and ``objects.txt`` listing every object with
its tag id and ground-truth position, plus which tags the detector reads from home and from each arc view.
Users check here that their YAML objects and scenes are where they meant them to be.
"""

from __future__ import annotations

import functools
import itertools
import math
from pathlib import Path

import numpy as np

from arrc_bt.config import Config
from arrc_bt.sim.camera import CameraNoise, SceneCamera
from arrc_bt.sim.cell import SimCell, make_sim_cell


def depth_image(depth_m: np.ndarray, lo_m: float | None = None, hi_m: float | None = None) -> np.ndarray:
    """A colour picture (H, W, 3 uint8) of a depth map: near = warm, far = cool, invalid (0) = black."""
    import cv2

    valid = depth_m > 0
    if not valid.any():
        return np.zeros((*depth_m.shape, 3), np.uint8)
    lo = float(np.min(depth_m[valid])) if lo_m is None else lo_m
    hi = float(np.max(depth_m[valid])) if hi_m is None else hi_m
    scaled = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    grey = (255 * (1.0 - scaled)).astype(np.uint8)
    colour = cv2.applyColorMap(grey, cv2.COLORMAP_TURBO)[:, :, ::-1]
    colour[~valid] = 0
    return colour


@functools.lru_cache(maxsize=1)
def _detector():
    # One per process, and the teardown-safe subclass: pupil-apriltags 1.0.4's Detector.__del__ can segfault.
    from arrc_bt import tags
    from arrc_bt.perception import SafeDetector

    return SafeDetector(families=tags.FAMILY, quad_decimate=1.0)


def visible_tags(color: np.ndarray) -> list[int]:
    """Tag ids the real detector reads in an RGB image (tagStandard41h12)."""
    grey = (0.299 * color[..., 0] + 0.587 * color[..., 1] + 0.114 * color[..., 2]).astype(np.uint8)
    return sorted({d.tag_id for d in _detector().detect(grey)})


def objects_text(cell: SimCell, home_tags: list[int], arc_tags: dict[str, list[int]] | None = None) -> str:
    """The ``objects.txt`` table: one object per line, aligned columns, positions in the robot base frame."""
    gt = cell.ground_truth
    layout = cell.handles.layout
    arcs = "; ".join(f"{view}: {ids or 'none'}" for view, ids in (arc_tags or {}).items())
    lines = [f"# scene {layout.name} seed {layout.seed}: {len(gt.labels())} objects; robot base frame, mm",
             f"# table top z = {layout.library.table.top_z_mm:g} mm; tags read from home: {home_tags or 'none'}",
             f"# tags read from the arc views: {arcs or 'not rendered'}",
             f"{'label':<12} {'role':<10} {'tag':>4} {'x':>7} {'y':>7} {'z':>6} {'yaw':>6}  {'tilt':>5}  "
             f"{'in_tray':<7} {'seen_home':<9} grasp z"]
    for row in gt.summary():
        label = row["label"]
        T = gt.object_T(label)
        yaw = round(math.degrees(math.atan2(T[1, 0], T[0, 0])), 1) + 0.0  # + 0.0 turns -0.0 into 0.0
        spec = gt.spec(label)
        tag = "-" if row["tag_id"] is None else str(row["tag_id"])
        seen = "-" if row["tag_id"] is None else ("yes" if row["tag_id"] in home_tags else "no")
        grasp = "-"
        if spec.grasp is not None and spec.tag is not None:
            grasp = f"{(T @ spec.grasp_in_object())[2, 3]:.0f}"
        in_tray = "-" if row["in_tray"] is None else ("yes" if row["in_tray"] else "no")
        x, y, z = row["xyz_mm"]
        lines.append(f"{label:<12} {row['role']:<10} {tag:>4} {x:7.1f} {y:7.1f} {z:6.1f} {yaw:6.1f}  "
                     f"{row['tilt_deg']:5.1f}  {in_tray:<7} {seen:<9} {grasp}")
    return "\n".join(lines) + "\n"


def scene_show(config: Config, name: str, seed: int = 0, out_dir: str | Path = ".", renderer: str = "auto",
               camera_noise: CameraNoise | None = None) -> list[Path]:
    """Build scene ``name`` with ``seed`` and write its pictures and object list into ``out_dir``.

    Returns:
        The written files: ``overview.png``, ``top.png``, ``home_color.png``, ``home_depth.png``,
        ``arc_views.png`` (LEFT, CENTER, RIGHT side by side), ``objects.txt``.

    Raises:
        ConfigError: the scene or objects file is wrong (file and key named).
    """
    import imageio.v2 as imageio

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cell = make_sim_cell(config, scene=name, seed=seed, renderer=renderer, camera_noise=camera_noise)
    try:
        sim = cell.handles
        table = sim.layout.library.table
        cx, cy = table.center_xy_mm
        overview = SceneCamera(sim.client, sim.renderer, eye_mm=(cx + 850.0, cy - 900.0, table.top_z_mm + 800.0),
                               target_mm=(cx - 120.0, cy, table.top_z_mm + 80.0), width=960, height=720)
        top = SceneCamera(sim.client, sim.renderer, eye_mm=(cx, cy - 1.0, table.top_z_mm + 1500.0),
                          target_mm=(cx, cy, table.top_z_mm), width=800, height=800, fov_deg=33.0)
        frame = cell.camera.capture()
        home_tags = visible_tags(frame.color)
        arc_images, arc_tags = [], {}
        for view, joints in config.robot.scan.arc.views():   # teleported: pictures, not motion
            sim.robot.reset_joints(np.radians(joints))
            colour = cell.camera.capture().color
            arc_tags[view] = visible_tags(colour)
            arc_images.append(colour)
        sim.robot.reset_joints(np.radians(config.robot.poses.home_joints_deg))
        files = {
            "overview.png": overview.render(),
            "top.png": top.render(),
            "home_color.png": frame.color,
            "home_depth.png": depth_image(frame.depth_m),
            "arc_views.png": np.concatenate(arc_images, axis=1),
        }
        paths = []
        for fname, img in files.items():
            imageio.imwrite(out / fname, img)
            paths.append(out / fname)
        text = out / "objects.txt"
        text.write_text(objects_text(cell, home_tags, arc_tags), encoding="utf-8")
        paths.append(text)
        return paths
    finally:
        cell.close()


def main_scene_show(config: Config, name: str, seed: int, out_dir: str | Path, renderer: str = "auto") -> int:
    """CLI entry: write the files, print their paths; 0 on success."""
    for path in scene_show(config, name, seed, out_dir, renderer=renderer):
        print(path)
    return 0


def sweep_configurations(config: Config, step_mm: float = 45.0) -> list[np.ndarray]:
    """Joint configurations along the whole horizontal sweep (not only at its waypoints), camera looking down.

    ``step_mm`` larger than the waypoint spacing gives just the waypoints, where the sweep dwells and looks.

    Raises:
        ValueError: a point of the sweep has no IK solution (the scan config is broken).
    """
    from arrc_bt import kinematics as kin

    scan = config.robot.scan.horizontal
    wps = [np.array(w, float) for w in scan.waypoints_xy_mm]
    points = []
    for a, b in itertools.pairwise(wps):
        n = int(np.linalg.norm(b - a) // step_mm) + 1
        points += [a + (b - a) * i / n for i in range(n)]
    points.append(wps[-1])
    q = np.radians(config.robot.poses.home_joints_deg)
    out = []
    for x, y in points:
        r = kin.ik(kin.down_pose((x, y, scan.height_mm)), q, config.gripper.tcp_offset_mm)
        if not r.ok:
            raise ValueError(f"sweep point ({x:.0f}, {y:.0f}) at {scan.height_mm:g} mm: {r.reason}")
        q = r.q
        out.append(q)
    return out
