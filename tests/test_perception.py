"""Perception on synthetic RGB-D frames of known geometry, and (marked sim) on the PyBullet cell.

The synthetic frames draw real tagStandard41h12 bitmaps (``arrc_bt.tags``) through the exact pinhole
homography of a known tag pose, supersampled 4x and area-averaged (so edges are anti-aliased like a real
camera's), with a depth map that is the exact ray/plane intersection. Ground truth is therefore known to
machine precision and any error is perception's.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt.config import ConfigError, MountConfig
from arrc_bt.perception import (
    APRILTAG_PIXEL_OFFSET,
    PerceptionOptions,
    TagPerception,
    TagSpec,
    backproject,
    camera_pose,
    fit_rotation,
    hand_eye_matrix,
    robust_region_depth,
    tag_specs_from_objects,
)
from arrc_bt.ports import Frame, Intrinsics
from arrc_bt.tags import tag_corners_mm, tag_image

INTR = Intrinsics(640, 480, 613.8, 613.9, 317.1, 248.8)
SPECS = {3: TagSpec(3, "screwdriver", 45.0), 5: TagSpec(5, "cube", 40.0), 11: TagSpec(11, "cup", 45.0)}


def render(tags, T_base_cam, intr=INTR, ss=4, background_mm=None):
    """Colour and depth of planar tags ``(tag_id, printed_mm, T_base_tag)`` seen from ``T_base_cam``.

    Each tag sits on a white square one module wider than the printed tag on every side; its depth is
    the exact ray/plane intersection over that square. Elsewhere depth is ``background_mm`` (along z of
    the camera) or 0 (no return).
    """
    K = intr.matrix
    W, H = intr.width, intr.height
    Ks = K.copy()
    Ks[0, 0] *= ss
    Ks[1, 1] *= ss
    Ks[0, 2] = (K[0, 2] + 0.5) * ss - 0.5  # pixel centres stay at integers at both resolutions
    Ks[1, 2] = (K[1, 2] + 0.5) * ss - 0.5
    big = np.full((H * ss, W * ss), 150, np.uint8)
    depth = np.zeros((H, W), np.float32)
    if background_mm is not None:
        depth[:] = background_mm / 1000.0
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1)
    T_cam_base = np.linalg.inv(T_base_cam)
    for tag_id, printed, T_base_tag in tags:
        T = T_cam_base @ T_base_tag
        margin, ppm = 1, 16
        bm = tag_image(tag_id, ppm, margin)
        S = bm.shape[0]
        wt = printed * (9 + 2 * margin) / 9
        A = np.array([[wt / S, 0, -wt / 2], [0, -wt / S, wt / 2], [0, 0, 1.0]])   # bitmap -> tag plane
        P = np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]])
        Hm = Ks @ P @ A @ np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1.0]])
        warped = cv2.warpPerspective(bm, Hm, (W * ss, H * ss), flags=cv2.INTER_LINEAR, borderValue=0)
        m = cv2.warpPerspective(np.ones_like(bm), Hm, (W * ss, H * ss), flags=cv2.INTER_NEAREST) > 0
        big[m] = warped[m]
        n = T[:3, 2]
        z = (n @ T[:3, 3]) / (rays @ n)
        loc = (rays * z[..., None] - T[:3, 3]) @ T[:3, :3]
        inside = (np.abs(loc[..., 0]) <= wt / 2) & (np.abs(loc[..., 1]) <= wt / 2) & (z > 0)
        depth[inside] = z[inside] / 1000.0
    grey = cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)
    return np.repeat(grey[..., None], 3, axis=-1), depth


def look_at(eye, target, up=(1.0, 0.0, 0.0)):
    """Camera pose (optical frame: z forward, y down) at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, (0.0, 1.0, 0.0))
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def flat_tag(xyz, yaw_deg):
    return kin.pose(xyz, (0.0, 0.0, yaw_deg))


@pytest.fixture(scope="module")
def perception():
    return TagPerception(np.eye(4), SPECS)


def frame_of(color, depth, stamp=1.0, joints=None):
    return Frame(color, depth, INTR, stamp, joints)


def test_backprojection_is_the_exact_inverse_of_the_pinhole_model():
    assert np.allclose(backproject(INTR.cx, INTR.cy, 400.0, INTR), [0, 0, 400])
    p = backproject(INTR.cx + INTR.fx, INTR.cy - INTR.fy / 2, 300.0, INTR)
    assert np.allclose(p, [300.0, -150.0, 300.0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        X = rng.uniform([-200, -200, 200], [200, 200, 900])
        u, v, w = INTR.matrix @ X
        assert np.allclose(backproject(u / w, v / w, X[2], INTR), X, atol=1e-9)


def test_backprojection_matches_librealsense_on_device_intrinsics():
    """RealSense frames use the same pixel convention: librealsense deprojects pixel indices as we do."""
    rs = pytest.importorskip("pyrealsense2")
    ri = rs.intrinsics()
    ri.width, ri.height, ri.fx, ri.fy, ri.ppx, ri.ppy = 640, 480, 613.8, 613.9, 317.1, 248.8
    ri.model = rs.distortion.none
    ri.coeffs = [0.0] * 5
    intr = Intrinsics(ri.width, ri.height, ri.fx, ri.fy, ri.ppx, ri.ppy)
    for u, v, z in [(0, 0, 0.4), (639, 479, 0.55), (317, 249, 0.3), (100.25, 400.75, 1.2)]:
        theirs = np.array(rs.rs2_deproject_pixel_to_point(ri, [u, v], z)) * 1000.0
        assert np.allclose(backproject(u, v, z * 1000.0, intr), theirs, atol=1e-3)


def test_top_down_tags_are_placed_to_a_tenth_of_a_millimetre(perception):
    """Sub-pixel geometry exact: a half-pixel convention slip alone would cost 0.33 mm at 45 cm."""
    T_cam = look_at((400, 0, 500), (400, 0, 0))
    truth = {"screwdriver": (flat_tag((420, 30, 60), 25.0)), "cube": flat_tag((370, -60, 80), -70.0)}
    color, depth = render([(3, 45, truth["screwdriver"]), (5, 40, truth["cube"])], T_cam)
    obs = {o.label: o for o in perception.observe(frame_of(color, depth), T_base_cam=T_cam)}
    assert set(obs) == set(truth)
    for label, T in truth.items():
        o = obs[label]
        assert np.abs(o.position - T[:3, 3]).max() < 0.1, (label, o.position_mm)
        assert abs(o.yaw_deg - kin.xyz_rpy(T)[1][2]) < 0.2
        assert o.source == "depth" and o.consistent
        assert o.confidence > 0.9


def test_libapriltag_centres_are_half_a_pixel_off_and_are_corrected(perception):
    T_cam = look_at((400, 0, 450), (400, 0, 0))
    T_tag = flat_tag((411.3, -7.9, 60), 10.0)
    color, depth = render([(3, 45, T_tag)], T_cam)
    det = perception.detect(frame_of(color, depth))[0]
    p = np.linalg.inv(T_cam) @ T_tag[:, 3]
    uv = (INTR.matrix @ p[:3])[:2] / p[2]
    # Our corrected centre matches the OpenCV projection; the raw libapriltag one is +0.5 off.
    assert np.abs(det.center_px - uv).max() < 0.06
    raw = det.center_px + APRILTAG_PIXEL_OFFSET
    assert np.abs(raw - uv - 0.5).max() < 0.06
    corners = (INTR.matrix @ (np.linalg.inv(T_cam) @ T_tag @ np.c_[tag_corners_mm(45), np.ones(4)].T)[:3])
    assert np.abs(det.corners_px - (corners[:2] / corners[2]).T).max() < 0.25


@pytest.mark.parametrize("tilt_deg", [20.0, 40.0])
def test_oblique_views_use_the_depth_plane_not_the_median(perception, tilt_deg):
    """Seen at an angle, depth varies across the tag; the plane fit keeps the centre exact."""
    target = np.array([450.0, 40.0, 70.0])
    d = 420.0
    eye = target + d * np.array([-math.sin(math.radians(tilt_deg)), 0.0, math.cos(math.radians(tilt_deg))])
    T_cam = look_at(eye, target, up=(0.0, 1.0, 0.0))
    T_tag = flat_tag(target, 130.0)
    color, depth = render([(11, 45, T_tag)], T_cam)
    (o,) = perception.observe(frame_of(color, depth), T_base_cam=T_cam)
    assert np.linalg.norm(o.position - target) < 0.3
    assert abs(o.yaw_deg - 130.0) < 0.5
    # The tag's normal (from the depth plane) is vertical in the base frame.
    assert math.degrees(math.acos(o.R_base_tag[2, 2])) < 1.0


def test_depth_holes_and_outliers_are_rejected(perception):
    T_cam = look_at((430, 20, 470), (430, 20, 0))
    T_tag = flat_tag((440, 10, 65), 0.0)
    color, depth = render([(3, 45, T_tag)], T_cam, background_mm=470 - 40)
    rng = np.random.default_rng(7)
    bad = depth.copy()
    holes = rng.random(bad.shape) < 0.5
    bad[holes] = 0.0                                     # half the pixels: no return
    spikes = (rng.random(bad.shape) < 0.2) & ~holes      # a fifth: flying pixels 5-25 cm off
    bad[spikes] += rng.uniform(-0.25, 0.05, spikes.sum()).astype(np.float32)
    bad[spikes & (bad < 0)] = 0.0
    (o,) = perception.observe(frame_of(color, bad), T_base_cam=T_cam)
    assert o.source == "depth"
    assert np.linalg.norm(o.position - T_tag[:3, 3]) < 0.3
    # The same region averaged naively is centimetres off: the gate is what makes the difference.
    det = perception.detect(frame_of(color, bad))[0]
    x0, y0, x1, y1 = (int(v) for v in det.bbox)
    patch = bad[y0:y1, x0:x1]
    naive_mm = float(patch[patch > 0].mean()) * 1000
    assert abs(naive_mm - (470 - 65)) > 10


def test_robust_depth_of_a_tilted_plane_is_exact_at_the_centre():
    T_cam = look_at((380, -100, 450), (450, 0, 60), up=(0.0, 1.0, 0.0))
    T_tag = flat_tag((450, 0, 60), 0.0)
    _, depth = render([(3, 45, T_tag)], T_cam)
    p = np.linalg.inv(T_cam) @ T_tag[:, 3]
    uv = (INTR.matrix @ p[:3])[:2] / p[2]
    corners = (INTR.matrix @ (np.linalg.inv(T_cam) @ T_tag @ np.c_[tag_corners_mm(45), np.ones(4)].T)[:3])
    est = robust_region_depth(depth, (corners[:2] / corners[2]).T, uv, INTR)
    assert est is not None and est.plane is not None
    assert abs(est.z_mm - p[2]) < 0.01
    assert est.spread_mm < 0.01
    # An all-hole region has no depth at all.
    assert robust_region_depth(np.zeros_like(depth), (corners[:2] / corners[2]).T, uv, INTR) is None


def test_no_depth_falls_back_to_the_tag_pose_with_lower_confidence(perception):
    T_cam = look_at((400, 0, 480), (400, 0, 0))
    T_tag = flat_tag((400, 20, 60), 45.0)
    color, depth = render([(3, 45, T_tag)], T_cam)
    (good,) = perception.observe(frame_of(color, depth), T_base_cam=T_cam)
    (fb,) = perception.observe(frame_of(color, np.zeros_like(depth)), T_base_cam=T_cam)
    assert fb.source == "tag_pose" and math.isnan(fb.depth_spread_mm)
    assert fb.confidence <= 0.5 * good.confidence + 1e-6
    assert np.linalg.norm(fb.position - T_tag[:3, 3]) < 5.0   # the pose's size-based range: a few mm
    assert abs(fb.yaw_deg - 45.0) < 1.0
    dropper = TagPerception(np.eye(4), SPECS, PerceptionOptions(fallback="drop"))
    assert dropper.observe(frame_of(color, np.zeros_like(depth)), T_base_cam=T_cam) == []


def test_depth_that_contradicts_the_tag_is_never_confident(perception):
    """Something 10 cm in front of the tag in depth only (misregistered depth, a transparent cover)."""
    T_cam = look_at((400, 0, 480), (400, 0, 0))
    T_tag = flat_tag((400, 20, 60), 0.0)
    color, depth = render([(3, 45, T_tag)], T_cam)
    wrong = np.where(depth > 0, depth - 0.1, 0).astype(np.float32)
    (o,) = perception.observe(frame_of(color, wrong), T_base_cam=T_cam)
    assert not o.consistent
    assert o.confidence < 0.25


def test_confidence_falls_with_distance_and_noise(perception):
    T_tag = flat_tag((450, 0, 60), 0.0)
    confs = []
    for h in (300, 800, 1100):
        T_cam = look_at((450, 0, 60 + h), (450, 0, 60))
        color, depth = render([(3, 45, T_tag)], T_cam)
        (o,) = perception.observe(frame_of(color, depth), T_base_cam=T_cam)
        confs.append(o.confidence)
    assert confs[0] > confs[1] > confs[2]
    T_cam = look_at((450, 0, 460), (450, 0, 60))
    color, depth = render([(3, 45, T_tag)], T_cam)
    (clean,) = perception.observe(frame_of(color, depth), T_base_cam=T_cam)
    rng = np.random.default_rng(3)
    noisy_depth = (depth + rng.normal(0, 0.02, depth.shape)).astype(np.float32)  # 20 mm sigma
    (noisy,) = perception.observe(frame_of(color, noisy_depth), T_base_cam=T_cam)
    assert noisy.depth_spread_mm > 10 and noisy.confidence < 0.5 * clean.confidence
    assert np.linalg.norm(noisy.position - T_tag[:3, 3]) < 5.0


def test_options_are_checked_where_used_and_load_from_yaml(tmp_path):
    from arrc_bt.config import load_dataclass

    with pytest.raises(ValueError, match="fallback"):
        TagPerception(np.eye(4), SPECS, PerceptionOptions(fallback="guess"))
    f = tmp_path / "perception.yaml"
    f.write_text("quad_sigma: 0.0\nfallback: drop\n")
    assert load_dataclass(PerceptionOptions, f) == PerceptionOptions(quad_sigma=0.0, fallback="drop")
    f.write_text("region_shrink: 3\n")
    with pytest.raises(ConfigError, match="region_shrink"):
        load_dataclass(PerceptionOptions, f)


def test_from_config_takes_the_perception_section_of_perception_yaml(tmp_path):
    import shutil

    import yaml

    from arrc_bt.config import DEFAULT_CONFIG_DIR, load_config

    shutil.copytree(DEFAULT_CONFIG_DIR, tmp_path / "config")
    f = tmp_path / "config" / "perception.yaml"
    data = yaml.safe_load(f.read_text())
    data["perception"].update(fallback="drop", min_side_px=45.0, good_side_px=90.0)
    f.write_text(yaml.safe_dump(data))
    cfg = load_config(tmp_path / "config")
    p = TagPerception.from_config(cfg, tags=SPECS)
    assert p.options == cfg.perception and p.options.fallback == "drop"
    T_cam = look_at((400, 0, 480), (400, 0, 0))
    color, depth = render([(3, 45, flat_tag((400, 40, 60), 0))], T_cam)
    frame = frame_of(color, depth)
    assert p.observe(frame, T_cam) == []                       # its ~37 px side is under min_side_px 45
    assert [o.label for o in TagPerception(np.eye(4), SPECS).observe(frame, T_cam)] == ["screwdriver"]
    assert TagPerception.from_config(cfg, tags=SPECS, options=PerceptionOptions()).options.fallback == "tag_pose"


def test_unknown_tags_are_reported_but_not_observed():
    only_cube = TagPerception(np.eye(4), {5: SPECS[5]})
    T_cam = look_at((400, 0, 480), (400, 0, 0))
    color, depth = render([(3, 45, flat_tag((400, 40, 60), 0)), (5, 40, flat_tag((400, -50, 60), 0))], T_cam)
    obs = only_cube.observe(frame_of(color, depth), T_base_cam=T_cam)
    assert [o.label for o in obs] == ["cube"]
    assert only_cube.unknown_ids == [3]


def test_camera_is_placed_by_forward_kinematics_and_the_hand_eye_mount():
    """The frame's joints and the flange->camera mount give the same answer as the true camera pose."""
    mount = MountConfig((70.0, 0.0, 30.0), (0.0, 0.0, -90.0))
    H = hand_eye_matrix(mount)
    q = np.radians([5.0, 20.0, -40.0, 3.0, -60.0, 12.0])
    T_cam = camera_pose(q, H)
    assert np.allclose(T_cam, kin.fk(q) @ kin.pose((70, 0, 30), (0, 0, -90)))
    assert T_cam[2, 2] < -0.9  # this configuration looks down
    target = T_cam[:3, 3] + T_cam[:3, 2] * (T_cam[2, 3] - 60) / -T_cam[2, 2]
    T_tag = flat_tag(target + np.array([10.0, -15.0, 0.0]), 33.0)
    color, depth = render([(3, 45, T_tag)], T_cam)
    p = TagPerception(mount, SPECS)
    (o,) = p.observe(frame_of(color, depth, joints=q))
    assert np.linalg.norm(o.position - T_tag[:3, 3]) < 0.2
    assert o.camera_xyz_mm == pytest.approx(tuple(T_cam[:3, 3]))
    with pytest.raises(ValueError, match="joints"):
        p.observe(frame_of(color, depth, joints=None))


def test_fit_rotation_recovers_a_rotation():
    rng = np.random.default_rng(0)
    R = kin.rpy_to_matrix(rng.uniform(-3, 3, 3))
    model = tag_corners_mm(45)
    assert np.allclose(fit_rotation(model, model @ R.T + [1, 2, 3]), R)


def test_tag_catalogue_reads_objects_and_names_bad_entries(tmp_path):
    good = tmp_path / "objects.yaml"
    good.write_text("objects:\n  screwdriver: {shape: box, tag: {id: 3, size_mm: 45, face: top}}\n"
                    "  tray: {tag: {id: 7, size_mm: 60.0}, mass_kg: 0.3}\n  crate: {shape: box}\n")
    specs = tag_specs_from_objects(good)
    assert specs == {3: TagSpec(3, "screwdriver", 45.0), 7: TagSpec(7, "tray", 60.0)}
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  a: {tag: {id: 3, size_mm: 45}}\n  b: {tag: {id: 3, size_mm: 45}}\n"
                   "  c: {tag: {id: 4}}\n")
    with pytest.raises(ConfigError) as err:
        tag_specs_from_objects(bad)
    text = str(err.value)
    assert "bad.yaml" in text and "objects.b.tag.id" in text and "already used by 'a'" in text
    assert "objects.c.tag.size_mm" in text


# ----------------------------------------------------------------------------------- in the PyBullet cell

#: Agreement with the simulator's ground truth (the drawn tag quad) on clean renders. Measured over 60
#: random views: median 0.03 mm, max 0.5 mm (bench/bench_perception.py); 1 mm leaves room for other seeds.
SIM_POS_TOL_MM = 1.0
SIM_YAW_TOL_DEG = 1.5


def _gt_yaw(T):
    return math.degrees(math.atan2(T[1, 0], T[0, 0]))


def _errors(cell, observations):
    gt = cell.ground_truth
    out = []
    for o in observations:
        T = gt.tag_world_pose(o.label)
        out.append((o, float(np.linalg.norm(o.position - T[:3, 3])), abs(angle_diff(o.yaw_deg, _gt_yaw(T)))))
    return out


def angle_diff(a, b):
    return (a - b + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def sim_config():
    from arrc_bt.config import load_config

    return load_config()


@pytest.fixture(scope="module")
def sim_views(sim_config):
    """Home, three IK views of the table centre from 38-46 cm at up to 30 deg tilt, and the arc-scan views
    of config/robot.yaml (40-55 deg oblique, as SCAN_AREA uses them)."""
    from arrc_bt.calibration import view_poses

    q0 = np.radians(sim_config.robot.poses.home_joints_deg)
    more = view_poses((420.0, -20.0, 60.0), hand_eye_matrix(sim_config.camera.hand_eye), 3, 5, q0,
                      sim_config.gripper.tcp_offset_mm, sim_config.robot.limits.workspace_mm,
                      distance_mm=(380.0, 460.0), max_tilt_deg=30.0, max_roll_deg=30.0, max_aim_offset_mm=20.0)
    assert len(more) == 3
    arc = [np.radians(q) for _, q in sim_config.robot.scan.arc.views()]
    return [q0, *more, *arc]


@pytest.fixture(scope="module")
def clean_run(sim_config, sim_views):
    """(cell, [(joints, frame), ...]) on the default scene with clean renders."""
    from arrc_bt.calibration import move_joints
    from arrc_bt.sim.cell import make_sim_cell

    cell = make_sim_cell(sim_config, "default", seed=0)
    frames = []
    for q in sim_views:
        move_joints(cell, q, sim_config)
        frames.append(cell.camera.capture())
    yield cell, frames
    cell.close()


@pytest.mark.sim
def test_every_default_object_is_observed_where_it_is(clean_run, sim_config):
    cell, frames = clean_run
    perception = TagPerception.from_config(sim_config)
    seen: dict[str, int] = {}
    for frame in frames:
        for o, pos_err, yaw_err in _errors(cell, perception.observe(frame)):
            assert pos_err < SIM_POS_TOL_MM, (o.label, o.position_mm, pos_err)
            assert yaw_err < SIM_YAW_TOL_DEG, (o.label, o.yaw_deg, yaw_err)
            assert o.confidence > 0.5 and o.source == "depth"
            seen[o.label] = seen.get(o.label, 0) + 1
    assert set(seen) == set(cell.ground_truth.labels())
    assert sum(seen.values()) >= 2 * len(seen)   # most objects are seen from more than one pose


@pytest.mark.sim
def test_world_rejects_an_injected_outlier_frame(clean_run, sim_config):
    """A frame stamped with the wrong joints (J1 off by 3 deg: every tag 2-3 cm off) moves nothing."""
    from dataclasses import replace

    from arrc_bt.world import WorldModel

    cell, frames = clean_run
    perception = TagPerception.from_config(sim_config)
    world = WorldModel.from_config(sim_config)
    home = frames[0]
    for k in range(3):
        world.update(perception.observe(replace(home, stamp=home.stamp + 0.1 * k)))
    before = {lab: world.get(lab, home.stamp + 0.3).position for lab in world.labels()}
    bad_q = np.asarray(home.joints).copy()
    bad_q[0] += math.radians(3.0)
    results = world.update(perception.observe(replace(home, joints=bad_q, stamp=home.stamp + 0.4)))
    assert results and {r.outcome for r in results} == {"candidate"}
    for lab, p in before.items():
        est = world.estimate(lab, home.stamp + 0.5)
        assert np.linalg.norm(est.position - p) < 1e-9 and est.disputed
        assert world.get(lab, home.stamp + 0.5) is None      # doubt: not acted on until re-observed
    world.update(perception.observe(replace(home, stamp=home.stamp + 0.6)))
    for lab in before:
        est = world.get(lab, home.stamp + 0.7)
        truth = cell.ground_truth.tag_world_pose(lab)[:3, 3]
        assert est is not None and np.linalg.norm(est.position - truth) < SIM_POS_TOL_MM


@pytest.mark.sim
def test_an_unobserved_object_goes_stale_on_the_sim_clock(sim_config):
    from arrc_bt.sim.cell import make_sim_cell
    from arrc_bt.world import WorldModel, WorldOptions

    cell = make_sim_cell(sim_config, "default", seed=0)
    try:
        perception = TagPerception.from_config(sim_config)
        world = WorldModel.from_config(sim_config, WorldOptions(max_age_s=1.0))
        world.update(perception.observe(cell.camera.capture()))
        assert world.get("box", cell.clock.now()) is not None
        q = cell.arm.joint_positions()
        for _ in range(int(1.5 / sim_config.robot.control.period_s)):
            cell.arm.command_joints(q)
            cell.advance(sim_config.robot.control.period_s)
        now = cell.clock.now()
        assert world.is_stale("box", now) and world.get("box", now) is None
        assert all(row["stale"] for row in world.summary(now))
        world.update(perception.observe(cell.camera.capture()))
        assert not world.is_stale("box", cell.clock.now())
    finally:
        cell.close()


@pytest.mark.sim
@pytest.mark.parametrize("noise", [
    {"depth_sigma_m": 0.002, "depth_dropout": 0.01, "blur_sigma_px": 0.7, "colour_sigma": 3.0},   # realistic
    {"depth_sigma_m": 0.02, "depth_dropout": 0.4, "blur_sigma_px": 1.2, "colour_sigma": 8.0},     # bad
    {"depth_sigma_m": 0.0, "depth_dropout": 0.995, "blur_sigma_px": 0.0, "colour_sigma": 0.0},    # no depth
])
def test_noise_and_dropout_degrade_gracefully_never_confidently_wrong(sim_config, sim_views, noise):
    from arrc_bt.calibration import move_joints
    from arrc_bt.sim.camera import CameraNoise
    from arrc_bt.sim.cell import make_sim_cell

    min_conf = sim_config.world.min_confidence
    cell = make_sim_cell(sim_config, "default", seed=0, camera_noise=CameraNoise(seed=1, **noise))
    try:
        perception = TagPerception.from_config(sim_config)
        errs = []
        for q in sim_views[:2]:
            move_joints(cell, q, sim_config)
            for o, pos_err, yaw_err in _errors(cell, perception.observe(cell.camera.capture())):
                errs.append(pos_err)
                if o.confidence >= min_conf:   # what the world model would fuse
                    assert pos_err < 5.0 and yaw_err < 3.0, (o.label, pos_err, yaw_err, o.confidence, o.source)
                if noise["depth_dropout"] > 0.99:
                    assert o.source == "tag_pose" and o.confidence <= 0.5
        assert len(errs) >= 4                   # still detects: noise costs accuracy, not the objects
        assert np.median(errs) < (2.0 if noise["depth_sigma_m"] <= 0.002 else 6.0)
    finally:
        cell.close()


@pytest.mark.sim
def test_miscalibrated_depth_is_flagged_not_believed(clean_run, sim_config):
    """Depth scaled by 15% (a wrong depth scale) contradicts every tag's size: nothing is confident."""
    from dataclasses import replace

    _, frames = clean_run
    perception = TagPerception.from_config(sim_config)
    obs = perception.observe(replace(frames[0], depth_m=frames[0].depth_m * 1.15))
    assert obs and all(not o.consistent and o.confidence < 0.3 for o in obs)
