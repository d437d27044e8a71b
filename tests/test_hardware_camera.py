"""The RealSense camera adapter through the real pyrealsense2 pipeline, against a software device fed by the twin's
eye-in-hand camera (sim/emulators/realsense_device.py)."""

import shutil
import threading
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("pyrealsense2")

from arrc_bt import tags
from arrc_bt.config import DEFAULT_CONFIG_DIR, ConfigError, load_config
from arrc_bt.hardware.realsense import CameraError, RealSenseCamera, probe
from arrc_bt.perception import SafeDetector
from arrc_bt.sim.cell import make_sim_cell
from arrc_bt.sim.emulators.realsense_device import D435_DEPTH_TO_COLOR_M, RealSenseEmulator, depth_view

pytestmark = pytest.mark.sim

CONFIG = load_config()
DETECTOR = SafeDetector(families=tags.FAMILY, quad_decimate=1.0)


@pytest.fixture(scope="module")
def twin():
    cell = make_sim_cell(CONFIG, "default", renderer="tiny")
    yield cell, threading.RLock()
    cell.close()


@pytest.fixture(scope="module")
def camera(twin):
    cell, lock = twin
    with RealSenseEmulator(cell, lock, CONFIG, serial="EMU-435") as emu:
        # Renders take 0.1-0.6 s on a loaded machine; a fresh pair can need three of them.
        cam = RealSenseCamera.open(CONFIG, None, device=emu.device, timeout_s=5.0)
        yield cam, emu
        cam.close()


def grey(color: np.ndarray) -> np.ndarray:
    return (0.299 * color[..., 0] + 0.587 * color[..., 1] + 0.114 * color[..., 2]).astype(np.uint8)


def direct(cell, lock):
    with lock:
        return cell.camera.capture()


# ------------------------------------------------------------------------------------------------ presence


def test_probe_answers_in_milliseconds():
    t0 = time.monotonic()
    found = probe()
    assert time.monotonic() - t0 < 0.2
    if found:
        pytest.skip("a real RealSense is connected to this machine")
    assert found == []


def test_opening_an_absent_camera_fails_at_once_not_after_the_15_s_pipeline_wait():
    if probe():
        pytest.skip("a real RealSense is connected to this machine")
    t0 = time.monotonic()
    with pytest.raises(CameraError, match=r"no RealSense camera is connected \(checked in milliseconds"):
        RealSenseCamera.open(CONFIG, None)
    with pytest.raises(CameraError, match=r"no RealSense camera is connected"):
        RealSenseCamera.open(CONFIG, "123456789012")
    assert time.monotonic() - t0 < 0.5


# ------------------------------------------------------------------------------------------------ frames


def test_intrinsics_and_depth_scale_are_read_from_the_device_not_the_config(tmp_path):
    root = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, root)
    path = root / "camera.yaml"
    data = yaml.safe_load(path.read_text())
    data["intrinsics"].update(fx=590.0, fy=591.0, cx=322.5, cy=243.5)     # another unit of the D435
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    other = load_config(root)
    cell, lock = make_sim_cell(other, "default", renderer="tiny"), threading.RLock()
    try:
        with RealSenseEmulator(cell, lock, other, depth_scale=0.0001) as emu:
            cam = RealSenseCamera.open(CONFIG, None, device=emu.device, timeout_s=5.0)   # our config: fx 613.8
            try:
                frame = cam.capture()
                i = frame.intrinsics
                assert (i.width, i.height) == (640, 480)
                assert (i.fx, i.fy, i.cx, i.cy) == pytest.approx((590.0, 591.0, 322.5, 243.5), abs=1e-3)
                assert cam.depth_scale == pytest.approx(0.0001, rel=1e-4)
                truth = direct(cell, lock).depth_m
                valid = (truth > 0) & (frame.depth_m > 0)
                assert valid.mean() > 0.9
                # 0.1 mm units: the metric depth survives the scale the device reported.
                assert np.median(np.abs(frame.depth_m[valid] - truth[valid])) < 0.0002
            finally:
                cam.close()
    finally:
        cell.close()


def test_camera_yaml_device_settings_are_checked_and_reach_the_adapter(tmp_path, twin):
    """``camera.yaml: device`` (serial, fps, timeouts): a rate the D435 does not stream or a serial that is not one
    is refused naming the file and key; the hardware cell opens the camera with the configured waits."""
    from arrc_bt.hardware.cell import _open_camera

    root = tmp_path / "config"
    shutil.copytree(DEFAULT_CONFIG_DIR, root)
    path = root / "camera.yaml"
    text = path.read_text()
    for old, new, key in (("  fps: 30 ", "  fps: 25 ", "device.fps"), ("  serial: null ", "  serial: '12-3' ",
                                                                        "device.serial")):
        path.write_text(text.replace(old, new))
        with pytest.raises(ConfigError, match=rf"camera.yaml.*{key}"):
            load_config(root)
    path.write_text(text.replace("  timeout_s: 2.0 ", "  timeout_s: 0.7 "))
    cfg = load_config(root)
    cell, lock = twin
    with RealSenseEmulator(cell, lock, cfg, serial="EMU-CFG") as emu:
        class Running:                                               # what the cell's emulators offer
            camera_device = emu.device

            @staticmethod
            def expose() -> None:
                pass

        closers: list = []
        cam = _open_camera(cfg, "emulated", Running(), [], closers)
        try:
            assert cam.timeout_s == pytest.approx(0.7) and cam.info()["serial"] == "EMU-CFG"
        finally:
            cam.close()


def test_an_emulator_fed_on_demand_serves_one_pair_per_request(twin):
    cell, lock = twin
    emu = RealSenseEmulator(cell, lock, CONFIG, serial="EMU-OD")          # no feeder thread: pairs on request
    threading.Timer(0.2, emu.inject_pair).start()
    cam = RealSenseCamera.open(CONFIG, None, device=emu.device, timeout_s=5.0)
    try:
        assert emu.frames_sent == 1                                      # one complete pair was the warm-up
        threading.Timer(0.2, emu.inject_pair).start()
        frame = cam.capture()
        assert emu.frames_sent == 2 and np.array_equal(frame.color, direct(cell, lock).color)
    finally:
        cam.close()


def test_open_warms_up_and_reports_the_device(camera):
    cam, emu = camera
    assert cam.last_device_stamp_ms is not None and emu.frames_sent >= 1   # a full pair came through at open
    info = cam.info()
    assert info["serial"] == "EMU-435" and info["name"].startswith("Intel RealSense D435")
    assert info["depth_scale_m"] == pytest.approx(CONFIG.camera.depth.scale_m)


def test_colour_and_aligned_depth_match_the_twins_camera(twin, camera):
    cell, lock = twin
    cam, _ = camera
    frame = cam.capture()
    truth = direct(cell, lock)
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
    assert np.array_equal(frame.color, truth.color)
    valid = (truth.depth_m > 0) & (frame.depth_m > 0)
    err = np.abs(frame.depth_m[valid] - truth.depth_m[valid])
    assert valid.sum() > 0.9 * truth.depth_m.size
    assert np.median(err) < 0.001 and np.mean(err < 0.002) > 0.97
    assert frame.depth_m.max() <= CONFIG.camera.depth.max_m


def test_depth_from_the_imager_beside_the_colour_camera_is_aligned_with_the_devices_baseline(twin, camera):
    """The emulated D435 measures depth 15 mm beside its colour camera: its raw depth image disagrees with the
    colour view, and only aligning with the extrinsics the device reports gives the twin's depth back."""
    cell, lock = twin
    cam, emu = camera
    assert cam.info()["depth_to_color_m"] == pytest.approx(list(D435_DEPTH_TO_COLOR_M), abs=1e-6)
    truth = direct(cell, lock)
    raw = depth_view(truth.depth_m, cell.camera.intrinsics, emu.depth_to_color_m)    # what the imager sends
    both = (truth.depth_m > 0) & (raw > 0)
    assert np.mean(np.abs(raw[both] - truth.depth_m[both]) > 0.005) > 0.05            # unaligned: edges shifted
    assert np.mean(raw == 0) > np.mean(truth.depth_m == 0) + 0.005                    # and its occlusion shadow
    aligned = cam.capture().depth_m
    valid = (truth.depth_m > 0) & (aligned > 0)
    assert valid.sum() > 0.9 * truth.depth_m.size
    assert np.mean(np.abs(aligned[valid] - truth.depth_m[valid]) > 0.005) < 0.01


def test_tags_detected_through_the_device_are_the_twins(twin, camera):
    cell, lock = twin
    cam, _ = camera
    through = {d.tag_id: d for d in DETECTOR.detect(grey(cam.capture().color))}
    straight = {d.tag_id: d for d in DETECTOR.detect(grey(direct(cell, lock).color))}
    assert len(straight) >= 2 and set(through) == set(straight)
    for tag_id, d in straight.items():
        assert np.allclose(through[tag_id].corners, d.corners, atol=0.05), tag_id


def test_a_capture_is_fresh_and_stamped_on_the_cells_clock(twin, camera):
    cell, lock = twin
    cam, _ = camera
    before = cam.capture()
    q = cell.arm.joint_positions().copy()
    q_moved = q + np.radians([8.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    try:
        with lock:
            cell.handles.robot.reset_joints(q_moved)
        t0 = time.monotonic()
        after = cam.capture()
        t1 = time.monotonic()
        assert t0 - 0.005 <= after.stamp <= t1
        assert after.stamp > before.stamp
        assert np.array_equal(after.color, direct(cell, lock).color)        # the view after the move, not before
        assert not np.array_equal(after.color, before.color)
    finally:
        with lock:
            cell.handles.robot.reset_joints(q)


def test_a_dropout_is_a_clear_error_within_the_timeout_and_recovers(camera):
    cam, emu = camera
    cam.timeout_s = 0.5
    emu.drop()
    t0 = time.monotonic()
    with pytest.raises(CameraError, match=r"camera EMU-435: no colour/depth pair within 0.5 s at capture \(the "
                                          r"camera stopped streaming"):
        cam.capture()
    assert time.monotonic() - t0 < 1.0
    emu.drop(False)
    cam.timeout_s = 5.0
    assert cam.capture().color.shape == (480, 640, 3)


def test_a_busy_device_is_refused_and_a_closed_camera_refuses_to_capture(camera):
    cam, emu = camera                                        # (last: it closes the module's camera)
    with pytest.raises(CameraError, match=r"camera device: the pipeline did not start \(.*streaming"):
        RealSenseCamera.open(CONFIG, None, device=emu.device)
    cam.close()
    cam.close()
    with pytest.raises(CameraError, match="capture after close"):
        cam.capture()
