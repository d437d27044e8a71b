"""A RealSense D435 as an ``rs.software_device`` fed by the twin's eye-in-hand camera.

The real ``pyrealsense2`` pipeline runs on it unchanged (``pipeline.set_device(emulator.device)`` then
``start(config)``): stream profiles, the syncer, ``rs.align``, intrinsics, the depth sensor's depth scale and
frame timestamps all come out of librealsense. The device advertises the twin's intrinsics (colour and
depth) and a depth scale in metres per unit (``config.camera.depth.scale_m`` unless given), and a feeder
thread renders the twin's camera under ``lock`` and injects each colour/depth pair, stamped with the
wall-clock time the render began (system-time domain, as a D435 with global time on).

Baseline: a D435 measures depth from its left imager, about 15 mm beside the colour camera, and reports that
offset as the depth-to-colour extrinsics, which ``rs.align`` uses to map depth onto colour. The twin renders
both images from the colour camera's viewpoint, so the emulator re-projects its depth into the depth
imager's viewpoint (``depth_to_color_m``, a D435's by default; the nearest surface wins, and what the imager
cannot see from there has no depth, as on the device) and registers the same extrinsics: aligned depth is
then the twin's again only if the adapter aligns with the device's extrinsics.

A software device does not appear in ``rs.context().query_devices()``; the adapter is handed
:attr:`RealSenseEmulator.device` instead (``RealSenseCamera.open(..., device=emulator.device)``).

Without :meth:`start`, nothing is fed until :meth:`inject_pair` is called: a driver that renders only when a
frame is wanted (``Exposure`` in this package) calls it instead of the feeder thread.

Fault: :meth:`drop` stops the frames (a camera dropout: unplugged cable, USB bandwidth, power) while the
device stays "open", as librealsense sees it.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import numpy as np

#: What the emulated device says it is.
DEVICE_INFO = {"name": "Intel RealSense D435 (emulated)", "product_line": "D400", "firmware_version": "5.16.0.1"}
#: A D435's depth origin to its colour camera (m, depth frame; the imagers are side by side along x, ~15 mm).
D435_DEPTH_TO_COLOR_M = (0.015, 0.0, 0.0)


class RealSenseEmulator:
    """An emulated D435 whose frames are the twin's camera.

    Args:
        cell: the twin (a ``SimCell``); ``cell.camera`` renders the frames.
        lock: held around every call into the twin.
        config: the cell config (its camera section gives the depth scale and range).
        serial: the serial number the device reports.
        fps: the advertised and fed frame rate; a render takes longer than a frame at 30 fps with the
            TinyRenderer, so pairs then come as fast as the twin renders them.
        depth_scale: metres per depth unit (default ``config.camera.depth.scale_m``).
        max_duty: the largest share of the time the feeder holds the twin's lock rendering, so a thread
            stepping physics is never starved by a camera that renders slower than its frame rate.
        depth_to_color_m: where the colour camera is in the depth imager's frame (m); zeros: one viewpoint.
    """

    def __init__(self, cell: Any, lock: Any, config: Any, serial: str = "emulated-d435", fps: int = 30,
                 depth_scale: float | None = None, max_duty: float = 0.5,
                 depth_to_color_m: tuple[float, float, float] = D435_DEPTH_TO_COLOR_M):
        if not 0 < max_duty <= 1:
            raise ValueError(f"max_duty must be in (0, 1], got {max_duty}")
        self.max_duty = max_duty
        import pyrealsense2 as rs

        self._rs, self._cell, self._lock = rs, cell, lock
        self.serial, self.fps = serial, fps
        self.depth_scale = float(depth_scale if depth_scale is not None else config.camera.depth.scale_m)
        self.intrinsics = cell.camera.intrinsics
        self.device = rs.software_device()
        for key, value in {**DEVICE_INFO, "serial_number": serial}.items():
            self.device.register_info(getattr(rs.camera_info, key), value)
        self._depth_sensor = self.device.add_sensor("Stereo Module")
        self._color_sensor = self.device.add_sensor("RGB Camera")
        self._depth_profile = self._add_stream(self._depth_sensor, rs.stream.depth, 0, rs.format.z16, 2)
        self._color_profile = self._add_stream(self._color_sensor, rs.stream.color, 1, rs.format.rgb8, 3)
        self._depth_sensor.add_read_only_option(rs.option.depth_units, self.depth_scale)
        self.depth_to_color_m = tuple(float(v) for v in depth_to_color_m)
        extrinsics = rs.extrinsics()
        extrinsics.rotation, extrinsics.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], list(self.depth_to_color_m)
        self._depth_profile.register_extrinsics_to(self._color_profile, extrinsics)
        self.device.create_matcher(rs.matchers.dlr_c)
        self._dropped = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._keep: collections.deque = collections.deque(maxlen=8)  # pixel buffers librealsense may still read
        self.frames_sent = 0

    def _add_stream(self, sensor: Any, kind: Any, uid: int, fmt: Any, bpp: int) -> Any:
        rs, i = self._rs, self.intrinsics
        intr = rs.intrinsics()
        intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = i.width, i.height, i.fx, i.fy, i.cx, i.cy
        intr.model, intr.coeffs = rs.distortion.brown_conrady, [0.0] * 5
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height = kind, 0, uid, i.width, i.height
        vs.fps, vs.bpp, vs.fmt, vs.intrinsics = self.fps, bpp, fmt, intr
        return sensor.add_video_stream(vs, True)

    # ------------------------------------------------------------------------------------------- lifecycle

    def start(self) -> RealSenseEmulator:
        """Feed frames in a daemon thread until :meth:`stop`."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._feed, name="realsense-feed", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def __enter__(self) -> RealSenseEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def dropped(self) -> bool:
        """Whether the dropout fault is on (an exposure driver should then inject nothing)."""
        return self._dropped.is_set()

    def drop(self, dropped: bool = True) -> None:
        """Stop (or resume) the frames: a camera dropout."""
        if dropped:
            self._dropped.set()
        else:
            self._dropped.clear()

    # ------------------------------------------------------------------------------------------- frames

    def _feed(self) -> None:
        period = 1.0 / self.fps
        while not self._stop.is_set():
            t0 = time.monotonic()
            if not self._dropped.is_set():
                self.inject_pair()
            busy = time.monotonic() - t0
            self._stop.wait(max(period - busy, busy * (1.0 / self.max_duty - 1.0)))

    def inject_pair(self) -> None:
        """Render the twin's camera once and inject the colour/depth pair, stamped when the render began."""
        stamp_ms = time.time() * 1000.0  # the exposure: the scene as it is when the render starts
        with self._lock:
            frame = self._cell.camera.capture()
        depth_m = depth_view(frame.depth_m, self.intrinsics, self.depth_to_color_m)
        depth = np.round(depth_m / self.depth_scale).clip(0, 65535).astype(np.uint16)
        color = np.ascontiguousarray(frame.color, dtype=np.uint8)
        self._keep.extend((depth, color))
        n = self.frames_sent
        for sensor, profile, pixels, bpp in ((self._depth_sensor, self._depth_profile, depth, 2),
                                             (self._color_sensor, self._color_profile, color, 3)):
            f = self._rs.software_video_frame()
            f.pixels, f.stride, f.bpp = pixels, pixels.shape[1] * bpp, bpp
            f.timestamp, f.domain, f.frame_number = stamp_ms, self._rs.timestamp_domain.system_time, n
            f.profile = profile.as_video_stream_profile()
            if bpp == 2:
                f.depth_units = self.depth_scale
            sensor.on_video_frame(f)
        self.frames_sent = n + 1


def depth_view(depth_m: np.ndarray, intrinsics: Any, depth_to_color_m: tuple[float, float, float]) -> np.ndarray:
    """The colour camera's depth image (m, 0 = none) as the depth imager sees it from ``-depth_to_color_m``.

    Each pixel's point moves into the depth imager's frame and is projected with the same intrinsics; where
    several land on one pixel the nearest wins, and pixels nothing lands on (the imager's occlusion shadow)
    stay 0, as a D435 reports them.
    """
    if not any(depth_to_color_m):
        return depth_m
    i = intrinsics
    v, u = np.nonzero(depth_m > 0)
    z = depth_m[v, u].astype(np.float64)
    tx, ty, tz = depth_to_color_m
    x, y, zd = (u - i.cx) / i.fx * z - tx, (v - i.cy) / i.fy * z - ty, z - tz
    keep = zd > 0
    ud = np.round(x[keep] / zd[keep] * i.fx + i.cx).astype(np.int64)
    vd = np.round(y[keep] / zd[keep] * i.fy + i.cy).astype(np.int64)
    zd = zd[keep]
    inside = (ud >= 0) & (ud < depth_m.shape[1]) & (vd >= 0) & (vd < depth_m.shape[0])
    ud, vd, zd = ud[inside], vd[inside], zd[inside]
    order = np.argsort(-zd, kind="stable")       # far first: the nearest surface is written last and stays
    out = np.zeros_like(depth_m)
    out[vd[order], ud[order]] = zd[order]
    return out
