"""``arrc calibrate hand-eye`` in the twin: calibrate the eye-in-hand mount on a simulated cell.

The procedure (views, solver, writing) is :mod:`arrc_bt.calibration` and runs on any backend; this module
only builds the PyBullet cell, optionally with the camera mounted somewhere other than the configuration
says (so a test can check that calibration finds the true mount, not the configured one), and knows the
reference to measure the answer against.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from arrc_bt.calibration import (
    DEFAULT_METHOD,
    HandEyeResult,
    calibrate_hand_eye,
    calibration_tag,
    write_hand_eye,
)
from arrc_bt.config import Config, MountConfig
from arrc_bt.sim.cell import make_sim_cell


def calibrate_hand_eye_sim(config: Config, n_poses: int = 12, seed: int = 0, write: bool = False,
                           scene: str = "default", tag_label: str | None = None, method: str = DEFAULT_METHOD,
                           source: str = "depth", refine_corners: bool = True,
                           true_mount: MountConfig | None = None, camera_noise: Any = None) -> HandEyeResult:
    """Build the PyBullet cell and calibrate on it (the ``arrc calibrate hand-eye`` simulation path).

    Args:
        config: the cell's config; its mount aims the views and is the reference the answer is checked
            against unless ``true_mount`` says the simulated camera sits elsewhere.
        n_poses, seed: how many views, and the random stream that picks them.
        write: write the solved mount into ``config/camera.yaml`` of ``config.root``.
        scene: the scene to load; ``tag_label``: the object whose tag is the target (default: the largest
            tag in the scene).
        true_mount: mount the simulated camera really has (to check that calibration finds it, not the
            configured one).
        camera_noise: :class:`arrc_bt.sim.camera.CameraNoise` for the frames.
    """
    sim_config = config
    if true_mount is not None:
        sim_config = replace(config, camera=replace(config.camera, hand_eye=true_mount))
    cell = make_sim_cell(sim_config, scene=scene, seed=seed, camera_noise=camera_noise)
    try:
        tag = calibration_tag(config, tag_label, cell.ground_truth.labels())
        reference = true_mount if true_mount is not None else config.camera.hand_eye
        result = calibrate_hand_eye(cell, config, tag, n_poses, seed, method, source, refine_corners, reference)
    finally:
        cell.close()
    if write:
        path = write_hand_eye(config.root, result.xyz_mm, result.rpy_deg)
        result = replace(result, written_to=path)
    return result
