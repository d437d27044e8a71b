"""AprilTag + depth perception: one RGB-D :class:`~arrc_bt.ports.Frame` in, base-frame observations out.

Every approach and grasp depends on where the system believes objects are, so the pipeline takes each
quantity from the sensor that measures it best (docs/CELL.md §4):

- **Which object**: the tagStandard41h12 code found by libapriltag (pupil-apriltags) in the colour image.
- **Where**: the depth camera. The valid depth pixels inside the tag's quad are fitted robustly (MAD gating,
  then a plane in inverse depth, which is exact for a planar tag seen at any angle and reduces to the
  median for a fronto-parallel one), evaluated on the tag centre's ray and back-projected with the
  frame's intrinsics. A tag pose from four corners is only good to a few millimetres in range and its tilt
  is poorly determined looking straight down; depth is good to a fraction of a millimetre.
- **Which way**: the tag's in-plane rotation, from its four corners lifted onto that depth plane.
- **In the base frame**: ``P_base = fk(θ at capture) · H_flange_cam · P_cam`` with ``H_flange_cam`` the
  hand-eye mount of ``config/camera.yaml`` (camera optical frame in the *flange* frame, so FK is taken with
  no TCP offset).

When the tag region has no usable depth (holes, dropout) the tag's own pose (``tag_size`` = 5/9 of the
printed width) is used with a lower confidence, or the tag is dropped (``perception.fallback`` in
``config/perception.yaml``, where every threshold of this module is set); when depth and the tag pose disagree
about the range the observation's confidence is cut, so a bad depth patch can never become a confident wrong
position.

Pixel conventions: :class:`~arrc_bt.ports.Intrinsics` follow OpenCV (pixel centres at integer coordinates);
libapriltag puts pixel centres at +0.5. Detected centres and corners are shifted by -0.5 on the way in,
and the pose estimate is given ``(cx + 0.5, cy + 0.5)``.

Nothing here knows which camera produced a frame: the sim camera and the RealSense adapter both produce
``Frame``; perception reads only its arrays, intrinsics, stamp and joints.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pupil_apriltags import Detector
from pupil_apriltags.bindings import _ApriltagDetector, _ApriltagFamily

from arrc_bt import kinematics as kin
from arrc_bt.config import Config, ConfigError, MountConfig, PerceptionOptions, read_yaml
from arrc_bt.ports import Frame, Intrinsics
from arrc_bt.tags import FAMILY, _library_path, pose_tag_size_mm, tag_corners_mm

#: libapriltag's pixel centres sit at +0.5 relative to OpenCV's.
APRILTAG_PIXEL_OFFSET = 0.5

# ------------------------------------------------------------------------------------------ data types


@dataclass(frozen=True)
class TagSpec:
    """What perception must know about one physical tag.

    Attributes:
        tag_id: tagStandard41h12 id.
        label: the object it marks (what plans and behaviours call it).
        printed_mm: printed width of the whole 9x9 tag (what a ruler measures).
    """

    tag_id: int
    label: str
    printed_mm: float

    @property
    def pose_size_mm(self) -> float:
        """Edge of the square the detector's corners and pose refer to (5/9 of the printed width)."""
        return pose_tag_size_mm(self.printed_mm)


@dataclass(frozen=True)
class TagDetection:
    """One decoded tag in image space, in OpenCV pixel convention.

    Attributes:
        corners_px: (4, 2) bottom-left, bottom-right, top-right, top-left of the tag as printed
            (the order of :func:`arrc_bt.tags.tag_corners_mm`).
        T_cam_tag: the tag's pose from its corners (mm; tag frame of :mod:`arrc_bt.tags`: x right, y up as
            printed, z out of the tag) or None when its size is unknown.
    """

    tag_id: int
    hamming: int
    decision_margin: float
    center_px: np.ndarray
    corners_px: np.ndarray
    T_cam_tag: np.ndarray | None = None

    @property
    def side_px(self) -> float:
        """Side of the detected square (px): the square root of the quad's area."""
        return math.sqrt(abs(_polygon_area(self.corners_px)))

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        """``(u_min, v_min, u_max, v_max)`` of the quad (px, OpenCV convention)."""
        lo, hi = self.corners_px.min(axis=0), self.corners_px.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


@dataclass(frozen=True)
class DepthEstimate:
    """The robust depth of a tag region.

    Attributes:
        z_mm: depth along the optical axis on the tag centre's ray.
        spread_mm: robust sigma (1.4826 * MAD) of the inlier residuals: the depth noise in the region.
        stderr_mm: approximate standard error of ``z_mm`` (spread over the square root of the inlier count,
            capped at ``depth_effective_pixels``).
        n_inliers, n_region: pixels used / pixels in the region.
        plane: ``(a, b, c)`` with ``1/z = a*x + b*y + c`` in normalised image coordinates (1/mm), or None
            when only the median could be used.
    """

    z_mm: float
    spread_mm: float
    stderr_mm: float
    n_inliers: int
    n_region: int
    plane: tuple[float, float, float] | None

    @property
    def valid_fraction(self) -> float:
        return self.n_inliers / self.n_region if self.n_region else 0.0

    def depth_at(self, xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
        """Depth (mm) of the fitted surface on the rays through normalised coordinates ``(xn, yn)``."""
        if self.plane is None:
            return np.full(np.shape(xn), self.z_mm)
        a, b, c = self.plane
        return 1.0 / (a * np.asarray(xn) + b * np.asarray(yn) + c)


@dataclass(frozen=True)
class Observation:
    """One tag seen in one frame, placed in the robot base frame.

    Attributes:
        tag_id, label: which tag and the object it marks.
        bbox: ``(u_min, v_min, u_max, v_max)`` px of the detected quad.
        position_mm: tag centre in the base frame (mm).
        yaw_deg: in-plane rotation of the tag: the angle of its x axis (right as printed) in the base XY
            plane, (-180, 180].
        confidence: in [0, 1]; the product of the decision-margin, hamming, pixel-size, depth-quality,
            source and consistency factors (see :meth:`TagPerception.observe`).
        stamp: the frame's clock time.
        pixel_size: black-ring side (px).
        depth_spread_mm: depth noise in the tag region (NaN when no depth was used).
        source: ``"depth"`` or ``"tag_pose"`` (fallback with no usable depth).
        consistent: False when depth and the tag pose disagree about the range.
        hamming, decision_margin: the detector's.
        R_base_tag: full orientation of the tag (3x3) in the base frame.
        camera_xyz_mm: where the camera was (base frame), for diagnostics and view planning.
    """

    tag_id: int
    label: str
    bbox: tuple[float, float, float, float]
    position_mm: tuple[float, float, float]
    yaw_deg: float
    confidence: float
    stamp: float
    pixel_size: float
    depth_spread_mm: float
    source: str
    consistent: bool
    hamming: int
    decision_margin: float
    R_base_tag: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.eye(3))
    camera_xyz_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.position_mm, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (for run records)."""
        return {
            "tag_id": self.tag_id, "label": self.label, "bbox": [round(v, 1) for v in self.bbox],
            "position_mm": [round(v, 2) for v in self.position_mm], "yaw_deg": round(self.yaw_deg, 2),
            "confidence": round(self.confidence, 3), "stamp": self.stamp, "pixel_size": round(self.pixel_size, 1),
            "depth_spread_mm": None if math.isnan(self.depth_spread_mm) else round(self.depth_spread_mm, 2),
            "source": self.source, "consistent": self.consistent,
        }


# -------------------------------------------------------------------------------------- tag catalogue


def tag_specs_from_objects(path: str | Path) -> dict[int, TagSpec]:
    """Read the tag catalogue (id -> label, printed width) from ``config/objects.yaml``.

    Only what perception needs is read: ``objects.<label>.tag.id`` and ``.tag.size_mm`` (the printed
    width), and the same of each rest pose's tag (``objects.<label>.rests[i].tag``: the same label). The
    simulator's loader checks the rest of the file (shapes, masses); reading these keys here keeps perception
    independent of simulation code. Objects without a tag are skipped.

    Raises:
        ConfigError: naming the file and key when a tag id or size is missing, bad or duplicated.
    """
    path = Path(path)
    data = read_yaml(path)
    objects = data.get("objects") if isinstance(data, dict) else None
    if not isinstance(objects, dict):
        raise ConfigError(path, [("objects", f"expected a mapping label -> object, got {objects!r}")])
    problems: list[tuple[str, str]] = []
    specs: dict[int, TagSpec] = {}
    for label, entry in objects.items():
        key = f"objects.{label}"
        if not isinstance(entry, dict):
            problems.append((key, f"expected a mapping, got {entry!r}"))
            continue
        rests = entry.get("rests") or []                  # a tag per rest pose: the same object, lying otherwise
        tagged = [(f"{key}.tag", entry.get("tag"))] + [
            (f"{key}.rests[{i}].tag", r.get("tag") if isinstance(r, dict) else r) for i, r in enumerate(rests)]
        for where, tag in tagged:
            _tag_entry(where, tag, str(label), specs, problems)
    if problems:
        raise ConfigError(path, problems)
    return specs


def _tag_entry(key: str, tag: Any, label: str, specs: dict[int, TagSpec], problems: list[tuple[str, str]]) -> None:
    """One tag of ``objects.yaml`` into ``specs`` (id -> label, printed width), or its problem."""
    if tag is None:
        return  # an untagged object (clutter, furniture) is invisible to perception
    if not isinstance(tag, dict):
        problems.append((key, f"expected a mapping with id and size_mm, got {tag!r}"))
        return
    tag_id, size = tag.get("id"), tag.get("size_mm")
    if isinstance(tag_id, bool) or not isinstance(tag_id, int) or tag_id < 0:
        problems.append((f"{key}.id", f"expected a non-negative integer, got {tag_id!r}"))
        return
    if isinstance(size, bool) or not isinstance(size, (int, float)) or not size > 0:
        problems.append((f"{key}.size_mm", f"expected the printed tag width in mm (> 0), got {size!r}"))
        return
    if tag_id in specs:
        problems.append((f"{key}.id", f"tag id {tag_id} already used by {specs[tag_id].label!r}"))
        return
    specs[tag_id] = TagSpec(tag_id, label, float(size))


# ------------------------------------------------------------------------------------------- geometry


def hand_eye_matrix(mount: MountConfig | np.ndarray) -> np.ndarray:
    """``H_flange_cam`` (4x4, mm) from the config's mount (or a 4x4 passed through)."""
    if isinstance(mount, np.ndarray):
        if mount.shape != (4, 4):
            raise ValueError(f"hand-eye matrix must be 4x4, got shape {mount.shape}")
        return mount.astype(float)
    return kin.pose(mount.xyz_mm, mount.rpy_deg)


def camera_pose(joints: np.ndarray, H_flange_cam: np.ndarray) -> np.ndarray:
    """``T_base_cam`` (4x4, mm) at joint angles ``joints`` (rad): FK to the flange, then the mount."""
    return kin.fk(joints) @ H_flange_cam


def normalised(u: np.ndarray | float, v: np.ndarray | float, intr: Intrinsics) -> tuple[Any, Any]:
    """Normalised image coordinates of OpenCV-convention pixel coordinates."""
    return (np.asarray(u, dtype=float) - intr.cx) / intr.fx, (np.asarray(v, dtype=float) - intr.cy) / intr.fy


def backproject(u: float, v: float, z_mm: float, intr: Intrinsics) -> np.ndarray:
    """The camera-frame point (mm) at depth ``z_mm`` on the ray through pixel ``(u, v)`` (OpenCV convention)."""
    xn, yn = normalised(u, v, intr)
    return np.array([float(xn) * z_mm, float(yn) * z_mm, float(z_mm)])


def from_apriltag_px(points: np.ndarray) -> np.ndarray:
    """libapriltag pixel coordinates -> OpenCV pixel coordinates."""
    return np.asarray(points, dtype=float) - APRILTAG_PIXEL_OFFSET


def _polygon_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def region_pixels(corners_px: np.ndarray, center_px: np.ndarray, shape: tuple[int, int],
                  shrink: float) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the pixels whose centres lie in the quad shrunk about its centre."""
    poly = center_px + shrink * (np.asarray(corners_px, dtype=float) - center_px)
    h, w = shape
    lo = np.maximum(np.floor(poly.min(axis=0)).astype(int) - 1, 0)
    hi = np.minimum(np.ceil(poly.max(axis=0)).astype(int) + 2, [w, h])
    if np.any(hi <= lo):
        return np.empty(0, int), np.empty(0, int)
    mask = np.zeros((hi[1] - lo[1], hi[0] - lo[0]), np.uint8)
    shift = 4  # sub-pixel vertices: fillPoly takes fixed point with this many fractional bits
    pts = np.round((poly - lo) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 1, lineType=cv2.LINE_8, shift=shift)
    rr, cc = np.nonzero(mask)
    return rr + lo[1], cc + lo[0]


def _mad_sigma(x: np.ndarray) -> float:
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def robust_region_depth(depth_m: np.ndarray, corners_px: np.ndarray, center_px: np.ndarray,
                        intr: Intrinsics, options: PerceptionOptions | None = None,
                        depth_range_m: tuple[float, float] = (0.05, 10.0)) -> DepthEstimate | None:
    """The robust depth (mm) of a tag region on the ray through its centre, or None when there is none.

    Zeros, non-finite values and values outside ``depth_range_m`` are holes. Of the rest, pixels more than
    ``mad_k`` robust sigmas from the median are rejected, a plane ``1/z = a*x + b*y + c`` (exact for a planar
    tag under perspective) is fitted to the inliers and re-gated on its residuals (``plane_iterations``
    rounds). With too few pixels for a stable plane the inlier median is used, which is exact for a
    fronto-parallel tag. ``options`` default to the code's (a run passes ``config.perception``).
    """
    options = options or PerceptionOptions()
    rr, cc = region_pixels(corners_px, center_px, depth_m.shape, options.region_shrink)
    n_region = int(rr.size)
    if n_region == 0:
        return None
    z = depth_m[rr, cc].astype(float) * 1000.0
    lo, hi = depth_range_m[0] * 1000.0, depth_range_m[1] * 1000.0
    ok = np.isfinite(z) & (z > lo) & (z < hi)
    if int(ok.sum()) < options.min_depth_pixels:
        return None
    z, rr, cc = z[ok], rr[ok], cc[ok]
    floor = options.mad_floor_mm
    med = float(np.median(z))
    keep = np.abs(z - med) <= options.mad_k * max(_mad_sigma(z), floor)
    xn, yn = normalised(cc, rr, intr)
    xc, yc = normalised(center_px[0], center_px[1], intr)
    keep, plane, resid = _fit_inverse_depth_plane(z, xn, yn, keep, options)
    n_in = int(keep.sum())
    if n_in < options.min_depth_pixels or n_in < options.min_valid_fraction * n_region:
        return None
    if plane is not None:
        z_c = 1.0 / (plane[0] * xc + plane[1] * yc + plane[2])
        zin = z[keep]
        # The centre lies inside the region: a fitted value outside the inliers' range means a bad fit.
        if not (np.isfinite(z_c) and zin.min() - 3 * floor <= z_c <= zin.max() + 3 * floor):
            plane, z_c = None, float(np.median(zin))
            resid = zin - z_c
    else:
        z_c = float(np.median(z[keep]))
        resid = z[keep] - z_c
    spread = _mad_sigma(resid) if resid.size > 1 else 0.0
    # Real depth noise is spatially correlated (speckle, stereo matching windows), so the pixels are not
    # independent: cap the effective sample size rather than trusting sqrt(n) of a few hundred pixels.
    stderr = 1.2533 * max(spread, 1e-3) / math.sqrt(min(n_in, options.depth_effective_pixels))
    return DepthEstimate(float(z_c), float(spread), float(stderr), n_in, n_region, plane)


def _fit_inverse_depth_plane(z: np.ndarray, xn: np.ndarray, yn: np.ndarray, keep: np.ndarray,
                             options: PerceptionOptions
                             ) -> tuple[np.ndarray, tuple[float, float, float] | None, np.ndarray]:
    """Fit ``1/z = a*x + b*y + c`` to the inliers, re-gating on the residuals each round.

    Returns the final inlier mask, the plane (None when there were too few inliers to fit one, or a round
    would leave too few) and the inliers' residuals (mm).
    """
    plane: tuple[float, float, float] | None = None
    resid = z[keep] - float(np.median(z[keep]))
    if int(keep.sum()) < max(options.min_depth_pixels, options.plane_min_pixels):
        return keep, plane, resid
    for _ in range(options.plane_iterations):
        A = np.column_stack([xn[keep], yn[keep], np.ones(int(keep.sum()))])
        coef, *_ = np.linalg.lstsq(A, 1.0 / z[keep], rcond=None)
        r_all = z - 1.0 / (xn * coef[0] + yn * coef[1] + coef[2])
        sigma = max(_mad_sigma(r_all[keep]), options.mad_floor_mm)
        new_keep = np.abs(r_all) <= options.mad_k * sigma
        if int(new_keep.sum()) < options.min_depth_pixels:
            break
        keep = new_keep
        plane = (float(coef[0]), float(coef[1]), float(coef[2]))
        resid = r_all[keep]
    return keep, plane, resid


def fit_rotation(model: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """The rotation R minimising ``|R @ (model - mean) - (measured - mean)|`` (Kabsch), proper (det +1)."""
    a = model - model.mean(axis=0)
    b = measured - measured.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def yaw_of(R_base_tag: np.ndarray) -> float:
    """In-plane yaw (deg) of a tag: the direction of its x axis projected on the base XY plane."""
    return math.degrees(math.atan2(R_base_tag[1, 0], R_base_tag[0, 0]))


# ------------------------------------------------------------------------------------- the perceiver


class SafeDetector(Detector):
    """pupil-apriltags' Detector with its teardown in the right order, and a decode table no larger than used.

    ``Detector.__del__`` (1.0.4) destroys the tag family *before* the detector, whose destructor then
    clears the family's quick-decode table through the freed family: a use-after-free that segfaults now
    and then when a detector is garbage-collected (seen here in about one test run in five). Destroying
    the detector first, then the family, is libapriltag's documented order.

    ``Detector.__init__`` always builds the quick-decode table for 2 corrected bits: for tagStandard41h12
    that is ~1.8 M entries and ~0.17 CPU-s, paid inside the first look of a run. ``corrected_bits`` (at
    most 2, pupil's) builds it for fewer: a run that accepts at most 1 corrected bit (``max_hamming``) gets
    the same accepted detections from a table built in ~5 ms. The two tables decode every code within one
    bit of a codeword to the same id (the family's codewords are 12 bits apart, so each such code has one
    nearest codeword), and a candidate only the bigger table decodes has 2 corrected bits: dropped by the
    ``max_hamming`` gate, and never preferred over an overlapping detection with fewer (libapriltag keeps
    the one with the lower hamming).

    Args:
        families: one tag family name (pupil's own names).
        nthreads, quad_decimate, quad_sigma, refine_edges, decode_sharpening, debug: as pupil's, set the same
            way (pupil stores ``decode_sharpening`` truncated to an integer; so does this).
        corrected_bits: the decode table's reach in corrected bits (0..2).
    """

    def __init__(self, families: str = "tag36h11", nthreads: int = 1, quad_decimate: float = 2.0,
                 quad_sigma: float = 0.0, refine_edges: int = 1, decode_sharpening: float = 0.25, debug: int = 0,
                 corrected_bits: int = 2):
        if not 0 <= corrected_bits <= 2:
            raise ValueError(f"corrected_bits must be in [0, 2] (pupil-apriltags builds 2), got {corrected_bits}")
        names = families.split()
        if len(names) != 1:
            raise ValueError(f"one tag family, got {families!r}")
        self.params = {"families": names, "nthreads": nthreads, "quad_decimate": quad_decimate,
                       "quad_sigma": quad_sigma, "refine_edges": refine_edges,
                       "decode_sharpening": decode_sharpening, "debug": debug}
        self.tag_detector_ptr = None
        self.tag_families: dict = {}
        self.libc = _libapriltag()
        create = getattr(self.libc, f"{names[0]}_create", None)
        if create is None:
            raise ValueError(f"unknown tag family {names[0]!r} (libapriltag has no {names[0]}_create)")
        self.libc.apriltag_detector_create.restype = ctypes.POINTER(_ApriltagDetector)
        self.tag_detector_ptr = self.libc.apriltag_detector_create()
        create.restype = ctypes.POINTER(_ApriltagFamily)
        self.tag_families[names[0]] = create()
        self.libc.apriltag_detector_add_family_bits.restype = None
        self.libc.apriltag_detector_add_family_bits(self.tag_detector_ptr, self.tag_families[names[0]],
                                                    int(corrected_bits))
        td = self.tag_detector_ptr.contents
        td.nthreads, td.quad_decimate, td.quad_sigma = int(nthreads), float(quad_decimate), float(quad_sigma)
        td.refine_edges, td.decode_sharpening, td.debug = int(refine_edges), int(decode_sharpening), int(debug)

    def __del__(self) -> None:
        ptr = getattr(self, "tag_detector_ptr", None)
        if ptr is None:
            return
        self.tag_detector_ptr = None
        self.libc.apriltag_detector_destroy.restype = None
        self.libc.apriltag_detector_destroy(ptr)
        for family, tf in self.tag_families.items():
            destroy = getattr(self.libc, f"{family}_destroy")
            destroy.restype = None
            destroy(tf)
        self.tag_families = {}


@functools.cache
def _libapriltag() -> ctypes.CDLL:
    """libapriltag as pupil-apriltags ships it (the file ``arrc_bt.tags`` draws the bitmaps with)."""
    return ctypes.CDLL(str(_library_path()))


def make_detector(options: PerceptionOptions) -> Detector:
    """A tagStandard41h12 detector with ``options``' settings (safe to garbage-collect), its decode table
    built for the corrected bits ``options.max_hamming`` accepts (pupil's 2 at most)."""
    return SafeDetector(families=FAMILY, nthreads=options.nthreads, quad_decimate=options.quad_decimate,
                        quad_sigma=options.quad_sigma, refine_edges=int(options.refine_edges),
                        decode_sharpening=options.decode_sharpening,
                        corrected_bits=min(options.max_hamming, 2))


# pupil-apriltags' pose frame has y down and z into the tag; ours (arrc_bt.tags) has y up, z out.
_APRILTAG_TO_TAG = np.diag([1.0, -1.0, -1.0])


class TagPerception:
    """Detects tags in frames and turns them into base-frame :class:`Observation` s.

    One libapriltag detector is built once and reused (building one costs milliseconds and memory, and the
    detector is not safe to share between threads: give each thread its own ``TagPerception``).

    Example:
        >>> perception = TagPerception.from_config(config)          # doctest: +SKIP
        >>> for obs in perception.observe(cell.camera.capture()):     # doctest: +SKIP
        ...     world.update(obs)

    Args:
        hand_eye: ``H_flange_cam`` as the config's mount or a 4x4 (mm).
        tags: tag id -> :class:`TagSpec`; tags not in it are detected but not observed.
        options: detector settings and gates (``config.perception``; None = the code's defaults, for
            library use: :meth:`from_config` is what a run uses).
        depth_range_m: valid depth range of the sensor (``config.camera.depth``).
    """

    def __init__(self, hand_eye: MountConfig | np.ndarray, tags: Mapping[int, TagSpec],
                 options: PerceptionOptions | None = None,
                 depth_range_m: tuple[float, float] = (0.1, 3.0)):
        options = (options or PerceptionOptions()).validated()
        self.H_flange_cam = hand_eye_matrix(hand_eye)
        self.tags = dict(tags)
        self.options = options
        self.depth_range_m = depth_range_m
        self._built: Detector | None = None
        #: ids decoded in the last frame that are not in ``tags`` (a mislabelled scene shows up here).
        self.unknown_ids: list[int] = []

    @property
    def _detector(self) -> Detector:
        """The detector, built at the first detection, which a run need not spend before its first tick (its
        first look comes later): ~5 ms for the 1-bit decode table the shipped ``max_hamming`` needs, a few
        tenths of a second for 2 bits."""
        if self._built is None:
            self._built = make_detector(self.options)
        return self._built

    @classmethod
    def from_config(cls, config: Config, tags: Mapping[int, TagSpec] | None = None,
                    options: PerceptionOptions | None = None) -> TagPerception:
        """Build from ``config/camera.yaml`` (hand-eye, depth range), ``config/objects.yaml`` (tags) and
        ``config/perception.yaml`` (``options``, unless given: a benchmark trying other settings)."""
        if tags is None:
            tags = tag_specs_from_objects(config.objects_file)
        d = config.camera.depth
        return cls(config.camera.hand_eye, tags, config.perception if options is None else options,
                   (d.min_m, d.max_m))

    # -------------------------------------------------------------------------------- image space

    def detect(self, frame: Frame, sizes_mm: Mapping[int, float] | None = None) -> list[TagDetection]:
        """Decode the tags in ``frame.color`` (OpenCV pixel convention, poses for tags of known size).

        Args:
            frame: any RGB-D frame.
            sizes_mm: printed width per tag id for the pose; default: the catalogue's.
        """
        color = np.asarray(frame.color)
        if color.ndim == 3:
            gray = cv2.cvtColor(color, cv2.COLOR_RGB2GRAY)
        elif color.ndim == 2:
            gray = color
        else:
            raise ValueError(f"frame.color must be (H, W, 3) RGB or (H, W) grey, got shape {color.shape}")
        gray = np.ascontiguousarray(gray, dtype=np.uint8)
        intr = frame.intrinsics
        params = (intr.fx, intr.fy, intr.cx + APRILTAG_PIXEL_OFFSET, intr.cy + APRILTAG_PIXEL_OFFSET)
        if sizes_mm is None:
            sizes_mm = {i: s.printed_mm for i, s in self.tags.items()}
        raw = self._detector.detect(gray, estimate_tag_pose=False)
        out: list[TagDetection] = []
        for d in raw:
            if d.hamming > self.options.max_hamming or d.decision_margin < self.options.min_decision_margin:
                continue
            T = None
            size = sizes_mm.get(int(d.tag_id))
            if size is not None:
                T = _pose_from_corners(d.corners, params, pose_tag_size_mm(size))
            out.append(TagDetection(int(d.tag_id), int(d.hamming), float(d.decision_margin),
                                    from_apriltag_px(d.center), from_apriltag_px(d.corners), T))
        return out

    # -------------------------------------------------------------------------------- base frame

    def observe(self, frame: Frame, T_base_cam: np.ndarray | None = None) -> list[Observation]:
        """Observations (base frame) of the catalogued tags in ``frame``.

        Args:
            frame: an RGB-D frame with ``joints`` (the arm's angles at capture), unless ``T_base_cam`` is given.
            T_base_cam: camera pose (mm) overriding FK, e.g. for a fixed camera or a synthetic test.

        Raises:
            ValueError: the frame has no joints and no camera pose was given, or its depth is not aligned.

        Confidence = margin · hamming · size · depth quality · source · consistency, each in [0, 1]:
        ``min(1, margin / good_decision_margin)``; ``hamming_confidence`` by corrected bits; the black-ring
        side ramped from ``min_side_px`` to ``good_side_px``; ``1 / (1 + (stderr / depth_sigma_mm)^2) · min(1,
        valid fraction / full_valid_fraction)``; for a tag-pose fallback instead ``fallback_confidence`` scaled
        by its expected range error (see :class:`PerceptionOptions`); ``inconsistent_confidence`` when depth
        and tag pose disagree by more than ``range_tolerance``.
        """
        if T_base_cam is None:
            if frame.joints is None:
                raise ValueError("frame.joints is None: perception needs the arm's joint angles at capture "
                                 "(or an explicit T_base_cam) to place the camera")
            T_base_cam = camera_pose(np.asarray(frame.joints, dtype=float), self.H_flange_cam)
        intr = frame.intrinsics
        depth = np.asarray(frame.depth_m)
        if depth.shape != (intr.height, intr.width):
            raise ValueError(f"frame.depth_m has shape {depth.shape}, intrinsics say "
                             f"{(intr.height, intr.width)}: depth must be aligned to colour")
        dets = self.detect(frame)
        self.unknown_ids = sorted({d.tag_id for d in dets if d.tag_id not in self.tags})
        out: list[Observation] = []
        for det in dets:
            spec = self.tags.get(det.tag_id)
            if spec is None or det.side_px < self.options.min_side_px:
                continue
            placed = self._in_camera(det, spec, depth, intr)
            if placed is not None:
                out.append(self._in_base(det, spec, placed, T_base_cam, float(frame.stamp)))
        return out

    def _in_camera(self, det: TagDetection, spec: TagSpec, depth: np.ndarray, intr: Intrinsics
                   ) -> _Placement | None:
        """Where the tag is in the camera frame: from depth when there is some, else (maybe) its own pose."""
        opts = self.options
        dz = robust_region_depth(depth, det.corners_px, det.center_px, intr, opts, self.depth_range_m)
        if dz is None:
            if opts.fallback == "drop" or det.T_cam_tag is None:
                return None
            p_cam = det.T_cam_tag[:3, 3].copy()
            sigma = opts.fallback_size_px * float(np.linalg.norm(p_cam)) / det.side_px
            f_source = opts.fallback_confidence / (1.0 + (sigma / opts.fallback_sigma_mm) ** 2)
            return _Placement(p_cam, det.T_cam_tag[:3, :3], f_source, "tag_pose", math.nan, True)
        p_cam = backproject(det.center_px[0], det.center_px[1], dz.z_mm, intr)
        xn, yn = normalised(det.corners_px[:, 0], det.corners_px[:, 1], intr)
        zc = dz.depth_at(xn, yn)
        corners_cam = np.column_stack([xn * zc, yn * zc, zc])
        if dz.plane is not None and np.all(np.isfinite(corners_cam)) and np.all(zc > 0):
            R_ct = fit_rotation(tag_corners_mm(spec.printed_mm), corners_cam)
        elif det.T_cam_tag is not None:
            R_ct = det.T_cam_tag[:3, :3]
        else:
            R_ct = np.eye(3)
        f_source = (1.0 / (1.0 + (dz.stderr_mm / opts.depth_sigma_mm) ** 2)
                    * min(1.0, dz.valid_fraction / opts.full_valid_fraction))
        consistent = True
        if det.T_cam_tag is not None:
            r_tag = float(np.linalg.norm(det.T_cam_tag[:3, 3]))
            consistent = abs(float(np.linalg.norm(p_cam)) - r_tag) <= opts.range_tolerance * r_tag
        return _Placement(p_cam, R_ct, f_source, "depth", dz.spread_mm, consistent)

    def _in_base(self, det: TagDetection, spec: TagSpec, placed: _Placement, T_base_cam: np.ndarray,
                 stamp: float) -> Observation:
        """The observation in the base frame, with its confidence (see :meth:`observe`)."""
        opts = self.options
        f_margin = min(1.0, det.decision_margin / opts.good_decision_margin)
        f_ham = opts.hamming_confidence[min(det.hamming, len(opts.hamming_confidence) - 1)]
        f_size = float(np.clip((det.side_px - opts.min_side_px) / (opts.good_side_px - opts.min_side_px),
                               opts.min_size_factor, 1.0))
        conf = (f_margin * f_ham * f_size * placed.f_source
                * (1.0 if placed.consistent else opts.inconsistent_confidence))
        R_bc, t_bc = T_base_cam[:3, :3], T_base_cam[:3, 3]
        p_base = R_bc @ placed.p_cam + t_bc
        R_bt = R_bc @ placed.R_cam_tag
        return Observation(
            tag_id=det.tag_id, label=spec.label, bbox=det.bbox,
            position_mm=(float(p_base[0]), float(p_base[1]), float(p_base[2])),
            yaw_deg=yaw_of(R_bt), confidence=float(np.clip(conf, 0.0, 1.0)), stamp=stamp,
            pixel_size=det.side_px, depth_spread_mm=float(placed.spread_mm), source=placed.source,
            consistent=placed.consistent, hamming=det.hamming, decision_margin=det.decision_margin, R_base_tag=R_bt,
            camera_xyz_mm=(float(t_bc[0]), float(t_bc[1]), float(t_bc[2])),
        )


@dataclass(frozen=True)
class _Placement:
    """A tag placed in the camera frame, before confidence and the base frame.

    ``f_source`` is the depth-quality factor (or the fallback's factor); ``spread_mm`` is NaN for a fallback.
    """

    p_cam: np.ndarray
    R_cam_tag: np.ndarray
    f_source: float
    source: str
    spread_mm: float
    consistent: bool


def _pose_from_corners(corners_apriltag_px: np.ndarray, params: tuple[float, float, float, float],
                       pose_size_mm: float) -> np.ndarray:
    """The tag pose (mm, our tag frame) from its four corners: OpenCV's IPPE for squares.

    IPPE_SQUARE is the analytic planar-square solution (the same problem libapriltag's estimator solves),
    run on libapriltag-convention corners with the +0.5 principal point so no conversion is needed.
    """
    fx, fy, cx, cy = params
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    h = pose_size_mm / 2.0
    # IPPE_SQUARE wants the model corners in this order: (-h, h), (h, h), (h, -h), (-h, -h); ours are
    # BL, BR, TR, TL with y up, i.e. (-h,-h), (h,-h), (h,h), (-h,h): feed the image corners reordered.
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    img = np.asarray(corners_apriltag_px, dtype=float)[[3, 2, 1, 0]]
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise RuntimeError("solvePnP(IPPE_SQUARE) failed on a decoded tag")
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def labels_of(observations: Iterable[Observation]) -> list[str]:
    """The labels seen, in order of first appearance (for event logs)."""
    seen: dict[str, None] = {}
    for o in observations:
        seen.setdefault(o.label, None)
    return list(seen)
