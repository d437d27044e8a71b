"""Hand-eye calibration: the solver on exact and noisy views, the config writer, and (sim) the whole loop."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.calibration import (
    METHODS,
    CalibrationSample,
    solve_hand_eye,
    view_poses,
    write_hand_eye,
)
from arrc_bt.config import CameraConfig, ConfigError, MountConfig, load_config, load_dataclass
from arrc_bt.perception import tag_specs_from_objects
from arrc_bt.tags import tag_corners_mm

MOUNT = kin.pose((70.0, 0.0, 30.0), (0.0, 0.0, -90.0))
T_BASE_TAG = kin.pose((450.0, 20.0, 46.0), (0.0, 0.0, 17.0))


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def views(config):
    q0 = np.radians(config.robot.poses.home_joints_deg)
    return view_poses(T_BASE_TAG[:3, 3], MOUNT, 12, 0, q0, config.gripper.tcp_offset_mm,
                      config.robot.limits.workspace_mm)


def samples_for(views, X, rng=None, pos_mm=0.0, rot_deg=0.0, corner_mm=0.0):
    out = []
    for q in views:
        T_bf = kin.fk(q)
        T_ct = np.linalg.inv(T_bf @ X) @ T_BASE_TAG
        if rng is not None:
            T_ct = T_ct @ kin.pose(rng.normal(0, pos_mm, 3), rng.normal(0, rot_deg, 3))
        corners = (T_ct @ np.c_[tag_corners_mm(40.0), np.ones(4)].T)[:3].T
        if rng is not None:
            corners = corners + rng.normal(0, corner_mm, corners.shape)
        out.append(CalibrationSample(q, T_bf, T_ct, T_ct, corners, "depth", 100.0, 40.0))
    return out


def test_views_look_at_the_tag_from_varied_directions(views, config):
    assert len(views) == 12
    cams = [kin.fk(q) @ MOUNT for q in views]
    for q, T in zip(views, cams):
        to_tag = T_BASE_TAG[:3, 3] - T[:3, 3]
        d = np.linalg.norm(to_tag)
        assert 250 < d < 480
        off_axis = np.degrees(np.arccos(np.clip(T[:3, 2] @ to_tag / d, -1, 1)))
        assert off_axis < 12  # the tag stays near the image centre
        tcp = kin.fk(q, config.gripper.tcp_offset_mm)[:3, 3]
        assert config.robot.limits.workspace_mm.contains(tcp)
    tilts = [np.degrees(np.arccos(-T[2, 2])) for T in cams]
    assert max(tilts) > 20 and min(tilts) < 15


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_recovers_an_exact_mount(views, method):
    res = solve_hand_eye(samples_for(views, MOUNT), method=method, refine_corners=False, reference=MOUNT,
                         compare=False)
    assert res.reference_error_mm < 1e-3 and res.reference_error_deg < 1e-3
    assert res.residual_mm.max() < 1e-3


def test_noisy_views_are_solved_within_the_spec_and_residuals_show_the_noise(views):
    rng = np.random.default_rng(4)
    samples = samples_for(views, MOUNT, rng, pos_mm=0.2, rot_deg=0.2, corner_mm=0.05)
    res = solve_hand_eye(samples, printed_mm=40.0, reference=MountConfig((70.0, 0.0, 30.0), (0.0, 0.0, -90.0)))
    assert res.method == "park+refine"
    assert res.reference_error_mm < 2.0 and res.reference_error_deg < 0.5
    assert 0.05 < float(np.median(res.residual_mm)) < 1.0
    assert set(res.methods) >= {*METHODS, "park+refine"}
    assert "residuals" in res.report()


def test_degenerate_views_are_refused(views):
    same = samples_for([views[0]] * 5, MOUNT)
    with pytest.raises(ValueError, match="barely rotate"):
        solve_hand_eye(same, refine_corners=False)
    with pytest.raises(ValueError, match="at least 3"):
        solve_hand_eye(same[:2])
    with pytest.raises(ValueError, match="unknown hand-eye method"):
        solve_hand_eye(samples_for(views, MOUNT), method="magic", compare=False, refine_corners=False)


def test_calibration_tag_is_chosen_by_label_or_size(config):
    from arrc_bt.calibration import calibration_tag

    biggest = calibration_tag(config)
    assert biggest.printed_mm == max(s.printed_mm for s in tag_specs_from_objects(config.objects_file).values())
    assert calibration_tag(config, "screwdriver").label == "screwdriver"
    assert calibration_tag(config, among=["bottle", "screwdriver"]).label == "screwdriver"
    with pytest.raises(ValueError, match="no tagged object 'cup'"):
        calibration_tag(config, "cup")


def test_write_hand_eye_keeps_comments_and_checks_the_result(tmp_path, config):
    shutil.copy(config.root / "camera.yaml", tmp_path / "camera.yaml")
    before = (tmp_path / "camera.yaml").read_text()
    path = write_hand_eye(tmp_path, (71.234, -0.5, 29.9), (0.1, -0.25, -90.5))
    after = path.read_text()
    comments = [ln for ln in before.splitlines() if ln.strip().startswith("#")]
    assert comments and all(c in after for c in comments)
    assert "xyz_mm: [71.23, -0.50, 29.90]" in after and "rpy_deg: [0.100, -0.250, -90.500]" in after
    assert len(after.splitlines()) == len(before.splitlines())
    loaded = load_dataclass(CameraConfig, path)
    assert loaded.hand_eye.xyz_mm == pytest.approx((71.23, -0.5, 29.9))
    assert loaded.intrinsics == config.camera.intrinsics
    (tmp_path / "camera.yaml").write_text("intrinsics: {}\n")
    with pytest.raises(ConfigError, match="hand_eye"):
        write_hand_eye(tmp_path, (0, 0, 0), (0, 0, 0))
    with pytest.raises(ValueError, match="3 finite"):
        write_hand_eye(tmp_path, (0, 0), (0, 0, 0))


@pytest.mark.sim
def test_sim_calibration_recovers_the_true_mount_and_writes_only_when_asked(tmp_path, config):
    """The simulated camera sits 5 mm / 3 deg away from what camera.yaml says; calibration must find it."""
    from arrc_bt.sim.calibration import calibrate_hand_eye_sim

    cfg_dir = tmp_path / "config"
    shutil.copytree(config.root, cfg_dir)
    cfg = load_config(cfg_dir)
    true = MountConfig((73.0, -4.0, 27.5), (1.5, -2.0, -87.0))
    before = (cfg_dir / "camera.yaml").read_text()
    res = calibrate_hand_eye_sim(cfg, n_poses=10, seed=3, true_mount=true, write=False)
    assert (cfg_dir / "camera.yaml").read_text() == before and res.written_to is None
    assert res.n_samples >= 8
    assert res.reference_error_mm < 2.0 and res.reference_error_deg < 0.5, res.report()
    assert np.median(res.residual_mm) < 1.0 and np.median(res.residual_deg) < 0.5
    # The configured (wrong) mount does not explain the views: its residuals are far larger.
    from arrc_bt.calibration import consensus

    _, res_nominal, _ = consensus(res.samples, kin.pose(config.camera.hand_eye.xyz_mm, config.camera.hand_eye.rpy_deg))
    assert np.median(res_nominal) > 5 * np.median(res.residual_mm)
    path = write_hand_eye(cfg_dir, res.xyz_mm, res.rpy_deg)
    written = load_config(cfg_dir).camera.hand_eye
    assert path == cfg_dir / "camera.yaml"
    assert np.allclose(written.xyz_mm, true.xyz_mm, atol=2.0)
    assert np.allclose(written.rpy_deg, true.rpy_deg, atol=0.5)


def test_the_cli_asks_for_as_many_views_as_the_solver_needs():
    from arrc_bt import calibration, cli

    assert cli.MIN_HAND_EYE_POSES == calibration.MIN_POSES
