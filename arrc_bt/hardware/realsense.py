"""The eye-in-hand RealSense D435 as a :class:`arrc_bt.ports.Camera`, over ``pyrealsense2``.

What it checks and why:

- **Presence first**: ``rs.pipeline().start()`` with no camera blocks for 15 s before it fails, and that
  timeout cannot be changed. :func:`probe` lists the connected devices through ``rs.context()`` in
  milliseconds, and :meth:`RealSenseCamera.open` refuses (naming the serials it did find) before any pipeline
  is started.
- **From the device, not the config**: the colour intrinsics (depth is aligned to colour, so they are the
  frame's) and the depth scale (metres per unit, from the depth sensor) are read from the running device;
  ``config/camera.yaml`` only gives the resolution asked for and the valid depth range.
- **Aligned pairs**: ``rs.align(rs.stream.color)`` maps depth onto the colour image; a frame set missing
  either stream is not a frame.
- **Warm-up**: the syncer lets out its first sets before it knows both streams (a colour-only set), so
  :meth:`open` waits for a complete pair before returning.
- **Fresh, stamped frames**: :meth:`capture` drops pairs queued before it was called and returns the first
  pair exposed after; ``Frame.stamp`` is the capture instant on the cell's clock (the device's system-time
  stamp, moved back from now by the frame's age), and the device's own stamp is kept in
  :attr:`RealSenseCamera.last_device_stamp_ms`.
- **Dropout**: no pair within ``timeout_s`` (``warmup_s`` at the start) raises :class:`CameraError` naming the
  serial and the wait.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from arrc_bt.config import Config
from arrc_bt.ports import Frame, Intrinsics


class CameraError(RuntimeError):
    """The camera cannot deliver what was asked; the message is one line naming the serial and reason."""


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # the wheel is missing, or libusb-1.0 (the one system library it links) is
        raise CameraError(f"pyrealsense2 cannot be imported ({exc}); pip install 'arrc-bt[hardware]' and the "
                          f"system package libusb-1.0-0") from None
    return rs


def probe() -> list[dict[str, str]]:
    """The RealSense devices connected now (name, serial, firmware, product line, USB type), in milliseconds.

    Never starts a pipeline, so an absent camera costs no 15 s wait.
    """
    rs = _rs()
    found = []
    for dev in rs.context().query_devices():
        info = {}
        for key in ("name", "serial_number", "firmware_version", "product_line", "usb_type_descriptor"):
            kind = getattr(rs.camera_info, key)
            info[key] = dev.get_info(kind) if dev.supports(kind) else ""
        found.append(info)
    return found


class RealSenseCamera:
    """The camera port over a running pipeline. Build it with :meth:`open`.

    Args:
        pipeline, profile: the started ``rs.pipeline`` and its active profile.
        config: the cell config (valid depth range).
        clock: the cell's clock, to stamp frames.
        joints: returns the arm's joint angles (rad) at capture, when the cell knows them.
        timeout_s: how long :meth:`capture` waits for a pair before it reports a dropout.
    """

    def __init__(self, pipeline: Any, profile: Any, config: Config, clock: Callable[[], float],
                 joints: Callable[[], np.ndarray] | None, timeout_s: float):
        rs = _rs()
        self._rs, self._pipe, self._profile = rs, pipeline, profile
        self._config, self._clock, self._joints, self.timeout_s = config, clock, joints, timeout_s
        device = profile.get_device()
        self.serial = device.get_info(rs.camera_info.serial_number)
        self.name = device.get_info(rs.camera_info.name)
        self.firmware = device.get_info(rs.camera_info.firmware_version)
        self.depth_scale = float(device.first_depth_sensor().get_depth_scale())
        i = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.intrinsics = Intrinsics(width=i.width, height=i.height, fx=i.fx, fy=i.fy, cx=i.ppx, cy=i.ppy)
        self.distortion = (str(i.model), list(i.coeffs))
        extr = profile.get_stream(rs.stream.depth).get_extrinsics_to(profile.get_stream(rs.stream.color))
        self.depth_to_color_m = [round(float(v), 6) for v in extr.translation]   # the baseline rs.align uses
        self._align = rs.align(rs.stream.color)
        self.last_device_stamp_ms: float | None = None
        self._closed = False

    @staticmethod
    def probe() -> list[dict[str, str]]:
        """:func:`probe`: the connected devices, in milliseconds."""
        return probe()

    @classmethod
    def open(cls, config: Config, serial: str | None, device: Any = None, clock: Callable[[], float] = time.monotonic,
             joints: Callable[[], np.ndarray] | None = None, fps: int = 30, timeout_s: float = 2.0,
             warmup_s: float = 5.0) -> RealSenseCamera:
        """Check the camera is there, start colour and depth at the configured resolution, warm up.

        Args:
            config: the cell config (resolution from ``camera.intrinsics``, depth range).
            serial: the camera to use; None takes the only one connected.
            device: a device to use instead of looking one up (the emulator's ``rs.software_device``).
            clock, joints: stamp frames and record the arm's joints at capture.
            fps: frame rate asked of a real camera (a given device streams at its own).
            timeout_s: the longest wait for a frame pair at every capture.
            warmup_s: the longest wait for the first complete pair after the start (a D435's first frames
                take a moment while auto-exposure settles).

        Raises:
            CameraError: no camera, not the asked serial, the streams cannot start, or no pair arrives.
        """
        rs = _rs()
        width, height = config.camera.intrinsics.width, config.camera.intrinsics.height
        cfg = rs.config()
        pipe = rs.pipeline()
        if device is None:
            serial = _choose(probe(), serial)
            cfg.enable_device(serial)
        else:
            pipe.set_device(device)
            fps = 0  # whatever the given device streams
        cfg.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        cfg.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        if device is None and not cfg.can_resolve(rs.pipeline_wrapper(pipe)):
            raise CameraError(f"camera {serial}: cannot stream colour and depth at {width}x{height} @ {fps} fps "
                              f"(camera.yaml intrinsics width/height)")
        try:
            profile = pipe.start(cfg)
        except RuntimeError as exc:
            raise CameraError(f"camera {serial or 'device'}: the pipeline did not start ({exc})") from None
        camera = cls(pipe, profile, config, clock, joints, timeout_s)
        try:
            camera._pair(-math.inf, "warm-up", warmup_s)  # any complete pair proves the streams run
        except BaseException:
            camera.close()
            raise
        return camera

    # ------------------------------------------------------------------------------------------- the port

    def capture(self) -> Frame:
        """The first aligned colour/depth pair exposed after this call, in metres and on the cell's clock.

        Raises:
            CameraError: no pair within ``timeout_s`` (a dropout), or the camera was closed.
        """
        if self._closed:
            raise CameraError(f"camera {self.serial}: capture after close")
        joints = None if self._joints is None else np.asarray(self._joints(), float).copy()
        color, depth, stamp_ms, domain = self._pair(time.time() * 1000.0, "capture")
        now_ms = time.time() * 1000.0
        wall_domains = (self._rs.timestamp_domain.system_time, self._rs.timestamp_domain.global_time)
        age_s = max(0.0, now_ms - stamp_ms) / 1000.0 if domain in wall_domains else 0.0
        d = self._config.camera.depth
        depth_m = depth.astype(np.float32) * np.float32(self.depth_scale)
        depth_m[(depth_m < d.min_m) | (depth_m > d.max_m)] = 0.0
        return Frame(color=color, depth_m=depth_m, intrinsics=self.intrinsics, stamp=self._clock() - age_s,
                     joints=joints)

    def close(self) -> None:
        """Stop the pipeline. Safe to call twice; never raises."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(RuntimeError):  # never started, or already stopped by librealsense
            self._pipe.stop()

    def info(self) -> dict[str, Any]:
        """What ``arrc doctor`` shows: the device, its intrinsics and depth scale, and the SDK version."""
        i = self.intrinsics
        return {"name": self.name, "serial": self.serial, "firmware": self.firmware,
                "sdk": getattr(self._rs, "__version__", "unknown"), "depth_scale_m": self.depth_scale,
                "intrinsics": {"width": i.width, "height": i.height, "fx": i.fx, "fy": i.fy, "cx": i.cx,
                               "cy": i.cy}, "distortion": self.distortion, "depth_to_color_m": self.depth_to_color_m}

    # ------------------------------------------------------------------------------------------- frames

    def _pair(self, after_ms: float, what: str, timeout_s: float | None = None
              ) -> tuple[np.ndarray, np.ndarray, float, Any]:
        """Colour (H, W, 3) and depth (H, W) units of the first complete pair stamped at or after ``after_ms``."""
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            ok, frames = self._pipe.try_wait_for_frames(max(1, int(left * 1000)))
            if not ok:
                break
            aligned = self._align.process(frames)
            color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
            if not color or not depth:
                continue  # the syncer's first sets carry one stream only
            stamp = color.get_timestamp()
            wall = color.get_frame_timestamp_domain() in (self._rs.timestamp_domain.system_time,
                                                          self._rs.timestamp_domain.global_time)
            if wall and stamp < after_ms:
                continue  # exposed before we were asked: stale
            self.last_device_stamp_ms = stamp
            return (np.asanyarray(color.get_data()).copy(), np.asanyarray(depth.get_data()).copy(), stamp,
                    color.get_frame_timestamp_domain())
        raise CameraError(f"camera {self.serial}: no colour/depth pair within {timeout_s:g} s at {what} "
                          f"(the camera stopped streaming: cable, USB bandwidth or power)")


def _choose(found: list[dict[str, str]], serial: str | None) -> str:
    serials = [d["serial_number"] for d in found]
    if not found:
        raise CameraError("no RealSense camera is connected (checked in milliseconds, before any pipeline start)")
    if serial is None:
        if len(found) > 1:
            raise CameraError(f"{len(found)} RealSense cameras are connected ({', '.join(serials)}); name one")
        return serials[0]
    if serial not in serials:
        raise CameraError(f"RealSense camera {serial} is not connected (connected: {', '.join(serials)})")
    return serial
