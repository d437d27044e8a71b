"""The simulated eye-in-hand camera: geometry faithful to the pinhole model, metric depth, real tag decoding."""

import dataclasses

import cv2
import numpy as np
import pytest

from arrc_bt import kinematics as kin
from arrc_bt import tags
from arrc_bt.config import load_config
from arrc_bt.perception import SafeDetector
from arrc_bt.ports import Frame
from arrc_bt.sim import camera as simcam
from arrc_bt.sim.cell import make_sim_cell

pytestmark = pytest.mark.sim

CONFIG = load_config()


@pytest.fixture(scope="module")
def cell():
    c = make_sim_cell(CONFIG, "default", seed=0, renderer="auto")
    yield c
    c.close()


@pytest.fixture(scope="module")
def tiny_cell():
    c = make_sim_cell(CONFIG, "default", seed=0, renderer="tiny", with_robot=False)
    yield c
    c.close()


@pytest.fixture(scope="module")
def detector():
    return SafeDetector(families=tags.FAMILY, quad_decimate=1.0)


def grey(rgb: np.ndarray) -> np.ndarray:
    return (0.299 * rgb[..., 0] + 0.587 * rgb[..., 1] + 0.114 * rgb[..., 2]).astype(np.uint8)


def project(frame: Frame, T_world_cam: np.ndarray, p_world: np.ndarray) -> tuple[np.ndarray, float]:
    pc = np.linalg.inv(T_world_cam) @ np.append(p_world, 1.0)
    uv = frame.intrinsics.matrix @ pc[:3]
    return uv[:2] / uv[2], float(pc[2])


def test_frame_follows_the_camera_port(cell):
    frame = cell.camera.capture()
    i = CONFIG.camera.intrinsics
    assert frame.color.shape == (i.height, i.width, 3) and frame.color.dtype == np.uint8
    assert frame.depth_m.shape == (i.height, i.width) and frame.depth_m.dtype == np.float32
    assert (frame.intrinsics.fx, frame.intrinsics.cy) == (i.fx, i.cy)
    assert frame.stamp == cell.clock.now()
    np.testing.assert_allclose(frame.joints, cell.arm.joint_positions(), atol=1e-9)
    cell.advance(0.1)
    later = cell.camera.capture()
    assert later.stamp == pytest.approx(frame.stamp + 0.1, abs=1e-9)


def test_camera_hangs_on_the_flange_by_the_hand_eye_transform(cell):
    robot = cell.handles.robot
    expected = robot.link_pose_mm(robot.flange_link) @ simcam.hand_eye_transform(CONFIG.camera)
    np.testing.assert_allclose(cell.camera.pose(), expected, atol=1e-6)


def test_home_view_decodes_every_tag_of_default(cell, detector):
    frame = cell.camera.capture()
    found = {d.tag_id for d in detector.detect(grey(frame.color))}
    gt = cell.ground_truth
    want = {gt.spec(label).tag.id for label in gt.labels() if gt.spec(label).tag is not None}
    assert want == {1, 2, 3, 10}
    assert want <= found


@pytest.mark.parametrize("which", ["cell", "tiny_cell"])
def test_tags_appear_where_the_intrinsics_project_them(which, request, detector):
    """Both renderers, with their pixel offsets, agree with the OpenCV pinhole model to a fraction of a pixel."""
    c = request.getfixturevalue(which)
    frame = c.camera.capture()
    T_cam = c.camera.pose()
    gt = c.ground_truth
    centre_err, corner_err = [], []
    for det in detector.detect(grey(frame.color)):
        label = gt.layout.library.by_tag(det.tag_id)
        T_tag = gt.tag_world_pose(label)
        uv, _ = project(frame, T_cam, T_tag[:3, 3])
        centre_err.append(np.linalg.norm(det.center - 0.5 - uv))  # libapriltag: pixel centres at +0.5
        corners = (T_tag @ np.c_[tags.tag_corners_mm(gt.spec(label).tag.size_mm), np.ones(4)].T).T[:, :3]
        proj = np.array([project(frame, T_cam, p)[0] for p in corners])
        # the detector's corners are the same set (its order depends on the tag's rotation)
        corner_err += [np.min(np.linalg.norm(proj - q, axis=1)) for q in det.corners - 0.5]
    assert len(centre_err) == 4
    # Centres average out the renderers' aliasing; single corners do not.
    assert max(centre_err) < 0.4, f"{c.handles.renderer}: tag centres off by up to {max(centre_err):.2f} px"
    assert max(corner_err) < 1.0, f"{c.handles.renderer}: tag corners off by up to {max(corner_err):.2f} px"
    assert np.median(corner_err) < 0.4


@pytest.mark.parametrize("which", ["cell", "tiny_cell"])
def test_depth_is_the_metric_distance_along_the_optical_axis(which, request):
    c = request.getfixturevalue(which)
    frame = c.camera.capture()
    T_cam = c.camera.pose()
    gt = c.ground_truth
    # Tag centres: depth = the tag's z in the camera frame (quads float <= 1.6 mm above their faces).
    for label in gt.labels():
        uv, z = project(frame, T_cam, gt.tag_world_pose(label)[:3, 3])
        u, v = np.round(uv).astype(int)
        assert abs(frame.depth_m[v, u] * 1000.0 - z) < 2.0, label
    # Bare table: every table pixel's depth equals the ray's intersection with the table plane.
    _, depth, seg = simcam.render(c.handles.client, c.handles.renderer, frame.intrinsics, T_cam, segmentation=True)
    table = seg == c.handles.table_body
    vs, us = np.nonzero(table)
    pick = np.linspace(0, len(us) - 1, 400).astype(int)
    rays = np.linalg.inv(frame.intrinsics.matrix) @ np.vstack([us[pick], vs[pick], np.ones(len(pick))])
    R, t = T_cam[:3, :3], T_cam[:3, 3]
    top = gt.layout.library.table.top_z_mm
    expected = (top - t[2]) / (R[2] @ rays)           # z along the optical axis (rays have z = 1)
    measured = depth[vs[pick], us[pick]] * 1000.0
    assert np.median(np.abs(measured - expected)) < 0.3
    assert np.max(np.abs(measured - expected)) < 2.0


def test_depth_outside_the_configured_range_is_invalid(cell):
    short = dataclasses.replace(CONFIG.camera, depth=dataclasses.replace(CONFIG.camera.depth, max_m=0.30))
    robot = cell.handles.robot
    cam = simcam.SimCamera(cell.handles.client, short, lambda: robot.link_pose_mm(robot.flange_link),
                           cell.clock, renderer=cell.handles.renderer)
    frame = cam.capture()
    full = cell.camera.capture()
    far = full.depth_m > 0.30
    assert far.mean() > 0.5                           # the table is ~0.45 m away
    assert (frame.depth_m[far] == 0).all()
    near = (full.depth_m > 0) & ~far
    assert near.any() and (frame.depth_m[near] > 0).all()  # the bottle's cap is nearer


def test_noise_blurs_perturbs_and_drops_depth_repeatably(cell, detector):
    noise = simcam.CameraNoise(depth_sigma_m=0.004, depth_dropout=0.05, blur_sigma_px=1.0, colour_sigma=4.0, seed=7)

    def noisy_camera():
        return simcam.SimCamera(cell.handles.client, CONFIG.camera,
                                lambda: cell.handles.robot.link_pose_mm(cell.handles.robot.flange_link), cell.clock,
                                renderer=cell.handles.renderer, noise=noise)

    clean = cell.camera.capture()
    a, b = noisy_camera().capture(), noisy_camera().capture()
    np.testing.assert_array_equal(a.depth_m, b.depth_m)   # same seed, same noise
    np.testing.assert_array_equal(a.color, b.color)
    dropped = (a.depth_m == 0) & (clean.depth_m > 0)
    assert 0.03 < dropped.mean() < 0.07
    both = (a.depth_m > 0) & (clean.depth_m > 0)
    diff = (a.depth_m - clean.depth_m)[both]
    assert 0.2e-3 < np.std(diff) < 2e-3                  # 4 mm at 1 m -> ~0.8 mm at 0.45 m
    assert abs(np.median(diff)) < 2e-4
    assert np.abs(a.color.astype(int) - clean.color.astype(int)).mean() > 1.0
    # Mild noise keeps the tags readable.
    assert {2, 3, 10} <= {d.tag_id for d in detector.detect(grey(a.color))}
    with pytest.raises(ValueError, match="dropout"):
        simcam.CameraNoise(depth_dropout=1.5)


def test_edge_holes_follow_object_silhouettes(cell):
    cam = simcam.SimCamera(cell.handles.client, CONFIG.camera,
                           lambda: cell.handles.robot.link_pose_mm(cell.handles.robot.flange_link), cell.clock,
                           renderer=cell.handles.renderer, noise=simcam.CameraNoise(edge_jump_m=0.01, edge_band_px=2))
    clean, holed = cell.camera.capture(), cam.capture()
    lost = (clean.depth_m > 0) & (holed.depth_m == 0)
    assert 0.002 < lost.mean() < 0.08
    # every hole is within 2 px of a real depth jump, and flat regions keep their depth
    gy, gx = np.gradient(clean.depth_m.astype(np.float64))
    steep = np.hypot(gx, gy) > 0.004
    near_edge = cv2.dilate(steep.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    assert near_edge[lost].all()
    kept = holed.depth_m > 0
    np.testing.assert_array_equal(holed.depth_m[kept], clean.depth_m[kept])


def test_renderer_choice_is_checked(cell):
    with pytest.raises(ValueError, match="renderer"):
        simcam.load_renderer(cell.handles.client, "opengl")
    assert simcam.load_renderer(cell.handles.client, "tiny") == "tiny"


def test_projection_matrix_matches_the_pinhole_model():
    intr = simcam.intrinsics_of(CONFIG.camera)
    for renderer in ("tiny", "egl"):
        P = np.array(simcam.projection_matrix(intr, renderer)).reshape(4, 4).T
        du, dv = simcam.PIXEL_OFFSETS[renderer]
        p_cam = np.array([0.05, -0.03, 0.4])           # OpenCV camera frame, metres
        clip = P @ np.array([p_cam[0], -p_cam[1], -p_cam[2], 1.0])   # OpenGL camera: y up, z back
        ndc = clip[:3] / clip[3]
        u = (ndc[0] + 1) / 2 * intr.width - du
        v = (1 - ndc[1]) / 2 * intr.height - dv
        assert u == pytest.approx(intr.fx * p_cam[0] / p_cam[2] + intr.cx, abs=1e-6)
        assert v == pytest.approx(intr.fy * p_cam[1] / p_cam[2] + intr.cy, abs=1e-6)


def test_ground_truth_tag_pose_is_in_the_detectors_convention(cell, detector):
    """pose_R / pose_t from the detector match the true tag frame (x right, y down, z into the tag)."""
    frame = cell.camera.capture()
    i = frame.intrinsics
    T_cam = cell.camera.pose()
    gt = cell.ground_truth
    checked = 0
    for label in gt.labels():
        spec = gt.spec(label)
        size_m = tags.pose_tag_size_mm(spec.tag.size_mm) / 1000.0
        found = [d for d in detector.detect(grey(frame.color), estimate_tag_pose=True,
                                            camera_params=(i.fx, i.fy, i.cx + 0.5, i.cy + 0.5), tag_size=size_m)
                 if d.tag_id == spec.tag.id]
        assert len(found) == 1, label
        true = np.linalg.inv(T_cam) @ gt.tag_world_pose(label)
        R = found[0].pose_R
        yaw_err = np.degrees(np.arctan2(R[1, 0], R[0, 0]) - np.arctan2(true[1, 0], true[0, 0]))
        assert abs((yaw_err + 180) % 360 - 180) < 2.0, label
        assert kin.rotation_angle_deg(R, true[:3, :3]) < 15.0, label   # tilt is weakly observed top-down
        # the origin is the tag centre: same bearing; the range from a single small tag is a few % off
        t = found[0].pose_t[:, 0] * 1000.0
        cos = t @ true[:3, 3] / np.linalg.norm(t) / np.linalg.norm(true[:3, 3])
        bearing = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        assert bearing < 1.0, label
        assert np.linalg.norm(t) == pytest.approx(np.linalg.norm(true[:3, 3]), rel=0.04), label
        checked += 1
    assert checked == 4
