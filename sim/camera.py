"""The simulated eye-in-hand RGB-D camera (a D435 colour stream with depth aligned to it), and a fixed
scene camera for overview pictures.

Rendering is PyBullet's: the EGL plugin (Mesa software GL, ~3x faster: bench/bench_render.py) when it loads, else
TinyRenderer.
Both are driven by the same pinhole intrinsics as the real camera (``config/camera.yaml``), so perception
code cannot tell the twin's frames from the device's by their geometry. The OpenGL projection built from
the intrinsics needs a per-renderer sub-pixel shift (measured, docs/CELL.md §5: TinyRenderer du=0, dv=1;
EGL du=dv=0.5) so that a point projects to the pixel the OpenCV model predicts.

Depth is metric z along the optical axis (like the D435's aligned depth), 0 where invalid (outside the
configured range). Renders are aliased and noise-free; :class:`CameraNoise` adds what real frames have.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from arrc_bt.config import CameraConfig
from arrc_bt.kinematics import pose
from arrc_bt.ports import Clock, Frame, Intrinsics

log = logging.getLogger(__name__)

RENDERERS = ("auto", "egl", "tiny")
#: Sub-pixel offsets (du, dv) of each renderer's raster relative to the OpenCV pixel grid (measured).
PIXEL_OFFSETS = {"tiny": (0.0, 1.0), "egl": (0.5, 0.5)}
#: Clipping planes of the render (m). Depth outside config.camera.depth [min_m, max_m] is reported invalid.
NEAR_M, FAR_M = 0.01, 5.0

# ------------------------------------------------------------------------------------------- renderer


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level writes to stdout (PyBullet and the EGL plugin print banners there).

    Commands that print JSON on stdout must stay clean; stderr is left alone.
    """
    try:
        fd = os.dup(1)
    except OSError:  # no stdout at all
        yield
        return
    try:
        sys.stdout.flush()
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
        os.dup2(fd, 1)
        os.close(fd)


def load_renderer(client: int, renderer: str = "auto", gui: bool = False) -> str:
    """Make ``renderer`` available on ``client``; returns the one in use: ``"egl"``, ``"tiny"`` or ``"gui"``.

    ``auto`` tries the EGL plugin and falls back to TinyRenderer; ``egl`` raises if the plugin cannot load.

    Raises:
        ValueError: unknown renderer name.
        RuntimeError: ``egl`` was asked for and the plugin did not load.
    """
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {', '.join(RENDERERS)}, got {renderer!r}")
    if gui:
        return "gui"  # the GUI's own OpenGL context renders ER_BULLET_HARDWARE_OPENGL
    if renderer == "tiny":
        return "tiny"
    plugin = -1
    try:
        import pkgutil

        loader = pkgutil.get_loader("eglRenderer")
        if loader is not None:
            with quiet_stdout():
                plugin = pb.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=client)
    except Exception as exc:  # a broken GL stack must not stop a simulation that can use TinyRenderer
        log.info("EGL renderer plugin did not load: %s", exc)
        plugin = -1
    if plugin >= 0:
        return "egl"
    if renderer == "egl":
        raise RuntimeError("the eglRenderer plugin did not load (no EGL/GL library?); use renderer='tiny'")
    log.info("EGL renderer unavailable; using TinyRenderer")
    return "tiny"


def _pb_renderer(name: str) -> int:
    return pb.ER_TINY_RENDERER if name == "tiny" else pb.ER_BULLET_HARDWARE_OPENGL


# ------------------------------------------------------------------------------------------ matrices


def projection_matrix(intr: Intrinsics, renderer: str, near: float = NEAR_M, far: float = FAR_M) -> list[float]:
    """OpenGL projection (column-major, for PyBullet) reproducing the pinhole ``intr`` on ``renderer``."""
    du, dv = PIXEL_OFFSETS["egl" if renderer == "gui" else renderer]
    W, H = intr.width, intr.height
    P = np.array([
        [2 * intr.fx / W, 0.0, 1 - 2 * (intr.cx + du) / W, 0.0],
        [0.0, 2 * intr.fy / H, 2 * (intr.cy + dv) / H - 1, 0.0],
        [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
        [0.0, 0.0, -1.0, 0.0],
    ])
    return P.T.reshape(-1).tolist()


_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def view_matrix(T_world_cam_mm: np.ndarray) -> list[float]:
    """OpenGL view matrix (column-major) of a camera whose OpenCV optical frame is ``T_world_cam_mm``."""
    T = np.asarray(T_world_cam_mm, float).copy()
    T[:3, 3] /= 1000.0
    V = np.linalg.inv(T @ _CV_TO_GL)
    return V.T.reshape(-1).tolist()


def depth_from_buffer(buf: np.ndarray, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """Depth-buffer values in [0, 1] -> metric z (m) along the optical axis.

    ``far * near / (far - (far - near) * d)`` in float64, in place on one copy of the buffer: a frame's
    temporaries are fresh megabytes each, whose first touch costs more than the arithmetic. ``far + (-(far -
    near) * d)`` is the same sum, to the bit.
    """
    d = np.array(buf, dtype=np.float64)
    d *= -(far - near)
    d += far
    np.divide(far * near, d, out=d)
    return d.astype(np.float32)


def render(client: int, renderer: str, intr: Intrinsics, T_world_cam_mm: np.ndarray, near: float = NEAR_M,
           far: float = FAR_M, segmentation: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Render colour (H, W, 3 uint8), metric depth (H, W float32, m) and, when asked, the body-id mask.

    The mask costs ~30 % of an EGL frame, so frames for perception skip it.
    """
    flags = 0 if segmentation else pb.ER_NO_SEGMENTATION_MASK
    # The EGL plugin prints to stdout on its first frame: keep stdout clean for JSON-printing commands.
    with quiet_stdout() if renderer == "egl" else contextlib.nullcontext():
        _, _, rgba, dbuf, seg = pb.getCameraImage(
            intr.width, intr.height, viewMatrix=view_matrix(T_world_cam_mm),
            projectionMatrix=projection_matrix(intr, renderer, near, far), renderer=_pb_renderer(renderer),
            shadow=0, lightDirection=[0.3, 0.2, 1.0], flags=flags, physicsClientId=client)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(intr.height, intr.width, 4)[:, :, :3].copy()
    depth = depth_from_buffer(np.asarray(dbuf).reshape(intr.height, intr.width), near, far)
    mask = np.asarray(seg).reshape(intr.height, intr.width) if segmentation else None
    return rgb, depth, mask


# --------------------------------------------------------------------------------------------- noise


@dataclass(frozen=True)
class CameraNoise:
    """Imperfections added to rendered frames so perception is tested on something like real data.

    Attributes:
        depth_sigma_m: standard deviation of depth noise at 1 m; grows with z² as stereo depth error does.
        depth_dropout: fraction of depth pixels reported invalid (0), at random.
        blur_sigma_px: Gaussian blur of the colour image (optics, motion), in pixels.
        colour_sigma: Gaussian noise on colour values (0..255 units).
        edge_jump_m: where depth jumps by more than this between neighbouring pixels (an object's silhouette),
            a band of ``edge_band_px`` pixels is reported invalid, like the holes stereo leaves at occlusion
            edges; 0 turns it off.
        edge_band_px: width of that band.
        seed: the random stream; frames differ from one capture to the next but repeat per seed.
    """

    depth_sigma_m: float = 0.0
    depth_dropout: float = 0.0
    blur_sigma_px: float = 0.0
    colour_sigma: float = 0.0
    edge_jump_m: float = 0.0
    edge_band_px: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("depth_sigma_m", "blur_sigma_px", "colour_sigma", "edge_jump_m", "edge_band_px"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"CameraNoise.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.depth_dropout < 1:
            raise ValueError(f"CameraNoise.depth_dropout must be in [0, 1), got {self.depth_dropout}")

    @classmethod
    def realistic(cls, seed: int = 0) -> CameraNoise:
        """Roughly a D435 at short range: ~2 mm depth noise at 1 m, 1 % holes, slight blur and sensor noise."""
        return cls(depth_sigma_m=0.002, depth_dropout=0.01, blur_sigma_px=0.7, colour_sigma=3.0, seed=seed)

    def apply(self, rgb: np.ndarray, depth: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if self.blur_sigma_px > 0:
            import cv2

            rgb = cv2.GaussianBlur(rgb, (0, 0), self.blur_sigma_px)
        if self.colour_sigma > 0:
            noise = rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(self.colour_sigma)
            rgb = np.clip(rgb + noise, 0, 255).astype(np.uint8)
        if self.depth_sigma_m > 0:
            valid = depth > 0
            noise = rng.standard_normal(depth.shape, dtype=np.float32) * np.float32(self.depth_sigma_m)
            depth = depth + noise * depth * depth
            depth[~valid] = 0.0
        if self.edge_jump_m > 0 and self.edge_band_px > 0:
            import cv2

            jump = np.zeros(depth.shape, bool)
            jump[:, 1:] |= np.abs(np.diff(depth, axis=1)) > self.edge_jump_m
            jump[1:, :] |= np.abs(np.diff(depth, axis=0)) > self.edge_jump_m
            k = 2 * self.edge_band_px - 1
            band = cv2.dilate(jump.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
            depth = np.where(band, np.float32(0.0), depth)
        if self.depth_dropout > 0:
            depth = depth.copy()
            depth[rng.random(depth.shape) < self.depth_dropout] = 0.0
        return rgb, depth


# -------------------------------------------------------------------------------------------- cameras


def hand_eye_transform(config: CameraConfig) -> np.ndarray:
    """The camera optical frame in the flange frame (4x4, mm) from ``config.hand_eye``."""
    return pose(config.hand_eye.xyz_mm, config.hand_eye.rpy_deg)


def intrinsics_of(config: CameraConfig) -> Intrinsics:
    i = config.intrinsics
    return Intrinsics(width=i.width, height=i.height, fx=i.fx, fy=i.fy, cx=i.cx, cy=i.cy)


class SimCamera:
    """The eye-in-hand camera. Implements :class:`arrc_bt.ports.Camera`.

    Args:
        client: PyBullet client.
        config: ``config.camera`` (intrinsics, depth range, hand-eye transform).
        flange_pose: returns the flange pose in the world (4x4, mm) as the simulator has it now (the true
            physical pose, not the kinematic model's guess).
        clock: stamps each frame.
        joints: returns the arm's joint angles (rad) at capture, or None.
        renderer: ``"egl"``, ``"tiny"`` or ``"gui"`` as returned by :func:`load_renderer`.
        noise: optional imperfections.
    """

    def __init__(self, client: int, config: CameraConfig, flange_pose: Callable[[], np.ndarray], clock: Clock,
                 joints: Callable[[], np.ndarray] | None = None, renderer: str = "tiny",
                 noise: CameraNoise | None = None):
        if renderer not in PIXEL_OFFSETS and renderer != "gui":
            raise ValueError(f"renderer must be 'egl', 'tiny' or 'gui' (see load_renderer), got {renderer!r}")
        self.client = client
        self.config = config
        self.intrinsics = intrinsics_of(config)
        self.T_flange_cam = hand_eye_transform(config)
        self.renderer = renderer
        self.noise = noise
        self._flange_pose = flange_pose
        self._clock = clock
        self._joints = joints
        self._rng = np.random.default_rng(noise.seed if noise else 0)

    def pose(self) -> np.ndarray:
        """The camera optical frame in the world now (4x4, mm)."""
        return np.asarray(self._flange_pose(), float) @ self.T_flange_cam

    def capture(self) -> Frame:
        joints = None if self._joints is None else np.asarray(self._joints(), float).copy()
        stamp = self._clock.now()
        rgb, depth, _ = render(self.client, self.renderer, self.intrinsics, self.pose())
        d = self.config.depth
        depth[(depth < d.min_m) | (depth > d.max_m)] = 0.0
        if self.noise is not None:
            rgb, depth = self.noise.apply(rgb, depth, self._rng)
        return Frame(color=rgb, depth_m=depth.astype(np.float32, copy=False), intrinsics=self.intrinsics, stamp=stamp,
                     joints=joints)


def look_at(eye_mm: np.ndarray, target_mm: np.ndarray, up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """The OpenCV optical frame (z forward, y down) at ``eye_mm`` looking at ``target_mm`` (4x4, mm)."""
    eye, target = np.asarray(eye_mm, float), np.asarray(target_mm, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


class SceneCamera:
    """A fixed camera for overview pictures (``arrc scene show``, ``--video``): not part of the cell's ports.

    Args:
        client: PyBullet client.
        renderer: as returned by :func:`load_renderer`.
        eye_mm, target_mm: where it stands and what it looks at (world, mm).
        width, height: image size (px).
        fov_deg: horizontal field of view.
    """

    def __init__(self, client: int, renderer: str, eye_mm: tuple[float, float, float] = (1250.0, -750.0, 800.0),
                 target_mm: tuple[float, float, float] = (380.0, 0.0, 60.0), width: int = 960, height: int = 720,
                 fov_deg: float = 50.0):
        f = width / 2 / math.tan(math.radians(fov_deg) / 2)
        self.client, self.renderer = client, renderer
        self.intrinsics = Intrinsics(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2)
        self.T_world_cam = look_at(np.asarray(eye_mm), np.asarray(target_mm))

    def render(self) -> np.ndarray:
        """One RGB image (H, W, 3 uint8)."""
        rgb, _, _ = render(self.client, self.renderer, self.intrinsics, self.T_world_cam)
        return rgb
