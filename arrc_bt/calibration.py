"""Eye-in-hand calibration: where the camera sits on the flange (``config/camera.yaml`` ``hand_eye``).

Procedure: the arm visits N poses that look at one fixed tag from different directions; at each, the
measured joints give ``T_base_flange`` by forward kinematics and the frame gives ``T_cam_tag``. Every pose
must then agree on the tag's place in the base frame, ``T_base_flange_i · X · T_cam_tag_i = T_base_tag``,
which is the classic ``AX = XB`` problem solved by OpenCV's ``cv2.calibrateHandEye``.

Target pose per view, two sources (both reported):

- ``"apriltag"``: the full tag pose from pupil-apriltags (``tag_size`` = 5/9 of the printed width). Its
  range is good to ~1 % and its tilt, near fronto-parallel, only to several degrees (docs/CELL.md §4).
- ``"depth"`` (default): position from the robust depth plane and orientation from the four corners lifted
  onto that plane (:mod:`arrc_bt.perception`), good to a fraction of a millimetre and a few tenths of a
  degree, because the depth map measures exactly what the corners alone determine poorly.

Solver: ``cv2.calibrateHandEye`` (method chosen by comparison, see :data:`DEFAULT_METHOD`) gives the
closed-form estimate; an optional refinement then minimises the spread of the tag's four corners in the base
frame over all views (12 parameters: the mount and the tag's pose) by Levenberg-Marquardt, which weights the
views by what they actually measured instead of by the relative motions between pairs of them.

Residuals: per view, the distance (mm) of the tag centre mapped into the base frame from the consensus, and
the angle (deg) of the mapped tag orientation from the consensus. They are the honest quality figure on
hardware, where the true mount is unknown.

``write_hand_eye`` updates ``config/camera.yaml`` only when asked, keeping its comments.
"""

from __future__ import annotations

import itertools
import math
import os
import re
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import CameraConfig, Config, ConfigError, MountConfig, config_dir, load_dataclass, read_yaml
from arrc_bt.perception import (
    APRILTAG_PIXEL_OFFSET,
    PerceptionOptions,
    TagPerception,
    TagSpec,
    hand_eye_matrix,
    make_detector,
    tag_specs_from_objects,
)
from arrc_bt.ports import Cell, Frame
from arrc_bt.tags import pose_tag_size_mm, tag_corners_mm

#: OpenCV's hand-eye solvers by name.
METHODS: dict[str, int] = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
#: See :func:`compare_methods` and the module report: PARK (rotation by a least-squares fit on the Lie
#: algebra, then translation by linear least squares) was as accurate as any on the simulated views and,
#: unlike DANIILIDIS's dual quaternions, never diverged with noisy target poses.
DEFAULT_METHOD = "park"
#: Views the hand-eye solvers need: at least three motion pairs, whose rotation axes must not all be parallel.
MIN_POSES = 4


# ---------------------------------------------------------------------------------------- data types


@dataclass(frozen=True)
class CalibrationSample:
    """One view of the calibration tag.

    Attributes:
        joints: measured joint angles (rad) at capture.
        T_base_flange: FK of ``joints`` (mm).
        T_cam_tag: tag pose in the camera (mm, :mod:`arrc_bt.tags` frame) from the chosen source.
        T_cam_tag_apriltag: pupil-apriltags' own pose (with the correct tag size), for comparison.
        corners_cam_mm: (4, 3) tag corners in the camera frame from the depth plane, or None.
        source: ``"depth"`` or ``"apriltag"``.
        decision_margin, pixel_size: detection quality.
    """

    joints: np.ndarray
    T_base_flange: np.ndarray
    T_cam_tag: np.ndarray
    T_cam_tag_apriltag: np.ndarray
    corners_cam_mm: np.ndarray | None
    source: str
    decision_margin: float
    pixel_size: float


@dataclass(frozen=True)
class HandEyeResult:
    """A solved mount with its quality figures.

    Attributes:
        T_flange_cam: the camera optical frame in the flange frame (4x4, mm).
        xyz_mm, rpy_deg: the same as ``config/camera.yaml`` writes it.
        method: OpenCV method used (``+refine`` when refined).
        residual_mm: per-view distance of the tag centre (base frame) from the consensus.
        residual_deg: per-view angle of the tag orientation (base frame) from the consensus.
        T_base_tag: the consensus tag pose.
        methods: every OpenCV method's answer on the same views: name -> {xyz_mm, rpy_deg,
            residual_mm_median, [error_mm, error_deg]}.
        reference_error_mm, reference_error_deg: distance from a known mount (the sim's), when given.
        samples: the views used.
        tag: the calibration tag, when known.
        skipped: views that were planned but not used, and why.
        written_to: the file updated, when written.
    """

    T_flange_cam: np.ndarray
    xyz_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    method: str
    residual_mm: np.ndarray
    residual_deg: np.ndarray
    T_base_tag: np.ndarray
    methods: dict[str, dict[str, Any]] = field(default_factory=dict)
    reference_error_mm: float | None = None
    reference_error_deg: float | None = None
    samples: tuple[CalibrationSample, ...] = ()
    tag: TagSpec | None = None
    skipped: tuple[str, ...] = ()
    written_to: Path | None = None

    @property
    def n_samples(self) -> int:
        return len(self.residual_mm)

    def report(self) -> str:
        """A human-readable summary for the CLI."""
        lines = [
            f"hand-eye ({self.method}, {self.n_samples} views): xyz_mm "
            f"[{', '.join(f'{v:.2f}' for v in self.xyz_mm)}]  rpy_deg [{', '.join(f'{v:.3f}' for v in self.rpy_deg)}]",
            f"  residuals: tag position median {np.median(self.residual_mm):.2f} mm, max "
            f"{np.max(self.residual_mm):.2f} mm; orientation median {np.median(self.residual_deg):.2f} deg, "
            f"max {np.max(self.residual_deg):.2f} deg",
        ]
        if self.reference_error_mm is not None:
            lines.append(f"  vs reference mount: {self.reference_error_mm:.2f} mm, {self.reference_error_deg:.3f} deg")
        if self.methods:
            lines.append("  method      residual med (mm)" + ("   error (mm)  error (deg)"
                                                            if self.reference_error_mm is not None else ""))
            for name, m in self.methods.items():
                row = f"  {name:<11} {m['residual_mm_median']:>17.2f}"
                if "error_mm" in m:
                    row += f"   {m['error_mm']:>10.2f}  {m['error_deg']:>11.3f}"
                lines.append(row)
        for note in self.skipped:
            lines.append(f"  skipped {note}")
        if self.written_to is not None:
            lines.append(f"  written to {self.written_to}")
        return "\n".join(lines)


# ------------------------------------------------------------------------------------ target poses


class TagPoseEstimator:
    """The calibration tag's pose in one frame, from pupil-apriltags and from depth.

    Args:
        tag: the calibration tag (id and printed width).
        options: perception options (the depth gates).
        depth_range_m: valid depth range.
    """

    def __init__(self, tag: TagSpec, options: PerceptionOptions | None = None,
                 depth_range_m: tuple[float, float] = (0.1, 3.0)):
        options = options or PerceptionOptions()
        self.tag = tag
        self._perception = TagPerception(np.eye(4), {tag.tag_id: tag}, options, depth_range_m)
        self._detector = make_detector(options)

    def estimate(self, frame: Frame) -> dict[str, Any] | None:
        """``{"apriltag": T, "depth": T | None, "corners_cam_mm", "decision_margin", "pixel_size"}`` or None."""
        intr = frame.intrinsics
        gray = cv2.cvtColor(np.asarray(frame.color), cv2.COLOR_RGB2GRAY) if frame.color.ndim == 3 else frame.color
        params = (intr.fx, intr.fy, intr.cx + APRILTAG_PIXEL_OFFSET, intr.cy + APRILTAG_PIXEL_OFFSET)
        dets = [d for d in self._detector.detect(np.ascontiguousarray(gray, np.uint8), True, params,
                                                 pose_tag_size_mm(self.tag.printed_mm) / 1000.0)
                if d.tag_id == self.tag.tag_id and d.hamming == 0]
        if len(dets) != 1:
            return None
        d = dets[0]
        T_apr = np.eye(4)
        T_apr[:3, :3] = d.pose_R @ np.diag([1.0, -1.0, -1.0])   # libapriltag: y down, z into the tag
        T_apr[:3, 3] = np.asarray(d.pose_t).ravel() * 1000.0
        out: dict[str, Any] = {"apriltag": T_apr, "depth": None, "corners_cam_mm": None,
                               "decision_margin": float(d.decision_margin),
                               "pixel_size": math.sqrt(abs(cv2.contourArea(d.corners.astype(np.float32))))}
        obs = [o for o in self._perception.observe(frame, T_base_cam=np.eye(4)) if o.tag_id == self.tag.tag_id]
        if len(obs) == 1 and obs[0].source == "depth" and obs[0].consistent:
            o = obs[0]
            T = np.eye(4)
            T[:3, :3] = o.R_base_tag          # with T_base_cam = I these are camera-frame quantities
            T[:3, 3] = o.position
            out["depth"] = T
            out["corners_cam_mm"] = (T @ np.c_[tag_corners_mm(self.tag.printed_mm), np.ones(4)].T)[:3].T
        return out


def make_sample(joints: np.ndarray, frame: Frame, estimator: TagPoseEstimator,
                source: str = "depth") -> CalibrationSample | None:
    """A sample from one (joints, frame) pair, or None when the tag (or its depth) was not measured."""
    if source not in ("depth", "apriltag"):
        raise ValueError(f"target pose source must be 'depth' or 'apriltag', got {source!r}")
    est = estimator.estimate(frame)
    if est is None or (source == "depth" and est["depth"] is None):
        return None
    q = np.asarray(joints, dtype=float)
    corners = est["corners_cam_mm"] if source == "depth" else None  # "apriltag" means: no depth anywhere
    return CalibrationSample(q, kin.fk(q), est[source], est["apriltag"], corners, source,
                             est["decision_margin"], est["pixel_size"])


# -------------------------------------------------------------------------------------------- solving


def _cv_solve(samples: Sequence[CalibrationSample], method: str) -> np.ndarray:
    if method not in METHODS:
        raise ValueError(f"unknown hand-eye method {method!r} (known: {', '.join(METHODS)})")
    R_g = [s.T_base_flange[:3, :3] for s in samples]
    t_g = [s.T_base_flange[:3, 3].reshape(3, 1) for s in samples]
    R_t = [s.T_cam_tag[:3, :3] for s in samples]
    t_t = [s.T_cam_tag[:3, 3].reshape(3, 1) for s in samples]
    R, t = cv2.calibrateHandEye(R_g, t_g, R_t, t_t, method=METHODS[method])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = np.asarray(t).ravel()
    return X


def _project_rotation(R: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(R)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


#: What :func:`consensus` returns: the mean tag pose, and each view's distance (mm) and angle (deg) from it.
Fit = tuple[np.ndarray, np.ndarray, np.ndarray]


def consensus(samples: Sequence[CalibrationSample], X: np.ndarray) -> Fit:
    """The mean tag pose in the base frame under mount ``X``, and each view's distance / angle from it."""
    Ts = [s.T_base_flange @ X @ s.T_cam_tag for s in samples]
    P = np.array([T[:3, 3] for T in Ts])
    T_mean = np.eye(4)
    T_mean[:3, 3] = P.mean(axis=0)
    T_mean[:3, :3] = _project_rotation(sum(T[:3, :3] for T in Ts))
    res_mm = np.linalg.norm(P - T_mean[:3, 3], axis=1)
    res_deg = np.array([kin.rotation_angle_deg(T[:3, :3], T_mean[:3, :3]) for T in Ts])
    return T_mean, res_mm, res_deg


def _exp_so3(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, dtype=float).reshape(3, 1))[0]


def refine(samples: Sequence[CalibrationSample], X0: np.ndarray, printed_mm: float,
           iterations: int = 30) -> np.ndarray:
    """Levenberg-Marquardt on the tag corners: minimise ``sum |T_bf_i · X · c_ik - T_bt · m_k|^2``.

    ``c_ik`` are the corners measured in view i (from the depth plane when available, else from the
    sample's tag pose), ``m_k`` the tag's model corners; the unknowns are ``X`` and ``T_bt`` (6 + 6).
    """
    model = tag_corners_mm(printed_mm)
    meas = [s.corners_cam_mm if s.corners_cam_mm is not None else (s.T_cam_tag @ np.c_[model, np.ones(4)].T)[:3].T
            for s in samples]
    T_bt0, _, _ = consensus(samples, X0)

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _perturb(X0, p[0:6]), _perturb(T_bt0, p[6:12])

    def residuals(p: np.ndarray) -> np.ndarray:
        X, T = unpack(p)
        target = model @ T[:3, :3].T + T[:3, 3]
        out = []
        for s, c in zip(samples, meas):
            M = s.T_base_flange @ X
            out.append((c @ M[:3, :3].T + M[:3, 3]) - target)
        return np.concatenate(out).ravel()

    X, _ = unpack(_levenberg_marquardt(residuals, 12, iterations))
    return X


def _perturb(T0: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``T0`` turned by the rotation vector ``p[:3]`` (on the left) and shifted by ``p[3:6]`` (mm)."""
    T = T0.copy()
    T[:3, :3] = _exp_so3(p[0:3]) @ T0[:3, :3]
    T[:3, 3] = T0[:3, 3] + p[3:6]
    return T


def _levenberg_marquardt(residuals: Any, n: int, iterations: int) -> np.ndarray:
    """Minimise ``|residuals(p)|^2`` from ``p = 0`` with a forward-difference Jacobian.

    Parameters come in blocks of six (rotation vector, then translation in mm), so the difference step is
    small for the angles and larger for the millimetres.
    """
    p = np.zeros(n)
    r = residuals(p)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(iterations):
        J = np.empty((r.size, n))
        for k in range(n):
            dp = np.zeros(n)
            h = 1e-6 if k % 6 < 3 else 1e-4
            dp[k] = h
            J[:, k] = (residuals(p + dp) - r) / h
        A, g = J.T @ J, J.T @ r
        improved = False
        for _ in range(10):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
            r_new = residuals(p + step)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                p, r, cost = p + step, r_new, c_new
                lam = max(lam / 10, 1e-12)
                improved = True
                break
            lam *= 10
        if not improved or float(np.abs(step).max()) < 1e-10:
            break
    return p


def mount_error(X: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Translation (mm) and rotation (deg) distance between two mounts."""
    return (float(np.linalg.norm(X[:3, 3] - reference[:3, 3])),
            kin.rotation_angle_deg(X[:3, :3], reference[:3, :3]))


def solve_hand_eye(samples: Sequence[CalibrationSample], method: str = DEFAULT_METHOD, refine_corners: bool = True,
                   printed_mm: float | None = None, reference: MountConfig | np.ndarray | None = None,
                   compare: bool = True) -> HandEyeResult:
    """Solve the eye-in-hand mount from views of one fixed tag.

    Args:
        samples: at least 3 views, from rotations about different axes.
        method: OpenCV method for the closed-form solution (:data:`METHODS`).
        refine_corners: refine by Levenberg-Marquardt on the tag corners (needs ``printed_mm``).
        printed_mm: the tag's printed width (for the refinement's model corners).
        reference: a known mount to measure the error against (simulation).
        compare: also run every OpenCV method and record its answer.

    Raises:
        ValueError: too few views, or views that do not rotate the camera enough to determine the mount.
    """
    samples = list(samples)
    _check_views(samples)
    ref = None if reference is None else hand_eye_matrix(reference)
    methods: dict[str, dict[str, Any]] = {}
    solved: dict[str, tuple[np.ndarray, Fit]] = {}
    for name in (METHODS if compare else [method]):
        try:
            X = _cv_solve(samples, name)
        except cv2.error as exc:  # a degenerate configuration for that method
            methods[name] = {"error": str(exc).strip().splitlines()[-1]}
            continue
        solved[name] = X, consensus(samples, X)
        methods[name] = _method_entry(*solved[name], ref)
    # the chosen method's answer from above; solving it again raises its error when it failed there
    X, fit = solved[method] if method in solved else (_cv_solve(samples, method), None)
    label = method
    if refine_corners:
        if printed_mm is None:
            raise ValueError("refine_corners needs the tag's printed width (printed_mm)")
        X = refine(samples, X, printed_mm)
        label = f"{method}+refine"
        fit = consensus(samples, X)
        methods[label] = _method_entry(X, fit, ref)
    T_bt, res_mm, res_deg = fit if fit is not None else consensus(samples, X)
    xyz, rpy = kin.xyz_rpy(X)
    err = mount_error(X, ref) if ref is not None else (None, None)
    return HandEyeResult(X, tuple(float(v) for v in xyz), tuple(float(v) for v in rpy), label, res_mm, res_deg,
                         T_bt, methods, err[0], err[1], tuple(samples))


def _check_views(samples: Sequence[CalibrationSample]) -> None:
    if len(samples) < 3:
        raise ValueError(f"hand-eye calibration needs at least 3 views of the tag, got {len(samples)}")
    rel = [kin.rotation_angle_deg(a.T_base_flange[:3, :3], b.T_base_flange[:3, :3])
           for a, b in itertools.pairwise(samples)]
    if max(rel) < 5.0:
        raise ValueError(f"the views barely rotate the flange (largest step {max(rel):.1f} deg): "
                         "hand-eye needs rotations of 10+ deg about different axes")


def _method_entry(X: np.ndarray, fit: Fit, ref: np.ndarray | None) -> dict[str, Any]:
    """One solver's answer for the report: the mount, its residual and, with a reference, its error.

    ``fit`` is :func:`consensus` under ``X``, passed in because the caller needs it too.
    """
    _, res, _ = fit
    xyz, rpy = kin.xyz_rpy(X)
    entry: dict[str, Any] = {"xyz_mm": xyz.tolist(), "rpy_deg": rpy.tolist(),
                             "residual_mm_median": float(np.median(res))}
    if ref is not None:
        entry["error_mm"], entry["error_deg"] = mount_error(X, ref)
    return entry


# -------------------------------------------------------------------------------------- arm motion


def view_poses(target_mm: Sequence[float], H_flange_cam: np.ndarray, n: int, seed: int, q_seed: np.ndarray,
               tcp_offset_mm: Sequence[float], workspace: Any, distance_mm: tuple[float, float] = (300.0, 430.0),
               max_tilt_deg: float = 35.0, max_roll_deg: float = 60.0,
               max_aim_offset_mm: float = 40.0) -> list[np.ndarray]:
    """``n`` joint configurations whose camera looks at ``target_mm`` from varied directions.

    Directions: tilt from vertical up to ``max_tilt_deg``, all azimuths, a roll about the optical axis up to
    ``±max_roll_deg`` (hand-eye needs rotations about different axes), aimed up to ``max_aim_offset_mm``
    beside the tag so it is seen off the optical axis too (which ties down the roll about that axis). Each
    is solved by IK from the
    previous one (short moves), kept only when the TCP stays inside the workspace box, and the list is
    ordered by azimuth so consecutive moves stay small.
    """
    rng = np.random.default_rng(seed)
    target = np.asarray(target_mm, dtype=float)
    H_inv = np.linalg.inv(H_flange_cam)
    tries = []
    for i in range(n * 6):
        az = 2 * math.pi * (i + rng.uniform(0, 1)) / (n * 1.0)
        tilt = math.radians(rng.uniform(0.25, 1.0) * max_tilt_deg) if i % 5 else math.radians(rng.uniform(0, 8))
        roll = math.radians(rng.uniform(-max_roll_deg, max_roll_deg))
        d = rng.uniform(*distance_mm)
        aim = np.append(rng.uniform(-max_aim_offset_mm, max_aim_offset_mm, 2), 0.0)
        tries.append((az % (2 * math.pi), tilt, roll, d, aim))
    tries.sort(key=lambda t: t[0])
    out: list[np.ndarray] = []
    q = np.asarray(q_seed, dtype=float)
    for az, tilt, roll, d, aim in tries:
        view_dir = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)])
        eye = target + aim - d * view_dir
        z = view_dir
        x0 = np.cross(z, (0.0, 0.0, 1.0)) if tilt > 1e-3 else np.array([0.0, -1.0, 0.0])
        if np.linalg.norm(x0) < 1e-9:
            x0 = np.array([0.0, -1.0, 0.0])
        x0 /= np.linalg.norm(x0)
        y0 = np.cross(z, x0)
        x = math.cos(roll) * x0 + math.sin(roll) * y0
        T_cam = np.eye(4)
        T_cam[:3, :3] = np.column_stack([x, np.cross(z, x), z])
        T_cam[:3, 3] = eye
        T_flange = T_cam @ H_inv
        res = kin.ik(T_flange, q, pos_tol_mm=0.5, rot_tol_deg=0.2)
        if not res.ok:
            continue
        tcp = kin.fk(res.q, tcp_offset_mm)[:3, 3]
        if not workspace.contains(tcp, pad_mm=5.0):
            continue
        if np.max(np.abs(res.q - q)) > math.radians(120):
            continue   # a wrist flip: skip rather than swing the arm round
        out.append(res.q)
        q = res.q
        if len(out) == n:
            break
    return out


def move_joints(cell: Cell, q_goal: np.ndarray, config: Config, speed_deg_s: float | None = None,
                settle_s: float = 0.3, timeout_s: float = 60.0) -> np.ndarray:
    """Move the arm to ``q_goal`` through the safety gate and settle there; returns the measured joints.

    The move is planned by :func:`arrc_bt.safety.gate_joint` (joint and TCP caps, jerk-limited, the whole
    path checked against the workspace fence and the single-move limit), exactly as an arc-scan view is,
    and followed with one setpoint per control tick, so calibration is as safe on hardware as a run.

    Raises:
        arrc_bt.safety.Refusal: the gate refuses the move (naming the limit).
        RuntimeError: an arm fault, or the arm does not settle within ``timeout_s``.
    """
    from arrc_bt.safety import gate_joint

    period = config.robot.control.period_s
    q0 = np.asarray(cell.arm.joint_positions(), dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    traj = gate_joint(q0, q_goal, config, speed_deg_s)
    t = 0.0
    while t < traj.duration:
        t = min(t + period, traj.duration)
        cell.arm.command_joints(traj.joints_at(t))
        cell.advance(period)
        fault = cell.arm.fault()
        if fault:
            cell.arm.stop()
            raise RuntimeError(f"arm fault while moving to a calibration pose: {fault}")
    t_end = cell.clock.now() + timeout_s
    settled = 0.0
    while settled < settle_s:
        cell.arm.command_joints(q_goal)
        cell.advance(period)
        err = float(np.max(np.abs(np.asarray(cell.arm.joint_positions()) - q_goal)))
        settled = settled + period if err < math.radians(0.05) else 0.0
        if cell.clock.now() > t_end:
            raise RuntimeError(f"arm did not settle at the calibration pose (joint error {math.degrees(err):.2f} deg)")
    return np.asarray(cell.arm.joint_positions(), dtype=float)


def collect_samples(cell: Cell, joint_configs: Iterable[np.ndarray], estimator: TagPoseEstimator,
                    config: Config, source: str = "depth", speed_deg_s: float | None = None,
                    frames_per_pose: int = 1) -> tuple[list[CalibrationSample], list[str]]:
    """Visit each joint configuration, capture, and keep the views where the tag (and its depth) was seen.

    Returns the samples and a note per view that was skipped (refused by the gate, or the tag not measured).
    """
    from arrc_bt.safety import Refusal

    out: list[CalibrationSample] = []
    skipped: list[str] = []
    for i, q in enumerate(joint_configs):
        try:
            move_joints(cell, q, config, speed_deg_s)
        except Refusal as err:
            skipped.append(f"view {i}: move refused: {err}")
            continue
        for _ in range(frames_per_pose):
            frame = cell.camera.capture()
            joints = frame.joints if frame.joints is not None else cell.arm.joint_positions()
            s = make_sample(np.asarray(joints, float), frame, estimator, source)
            if s is None:
                skipped.append(f"view {i}: tag {estimator.tag.tag_id} not measured")
            else:
                out.append(s)
    return out, skipped


# ------------------------------------------------------------------------------------------ entry points


def calibrate_hand_eye(cell: Cell, config: Config, tag: TagSpec, n_poses: int = 12, seed: int = 0,
                       method: str = DEFAULT_METHOD, source: str = "depth", refine_corners: bool = True,
                       reference: MountConfig | np.ndarray | None = None,
                       start_joints: np.ndarray | None = None) -> HandEyeResult:
    """Calibrate on a cell: find the tag, visit ``n_poses`` views around it, solve.

    The views are aimed with the *configured* mount, which only needs to be roughly right; the solution
    does not use it.

    Args:
        cell: a sim or hardware cell (every move goes through :func:`arrc_bt.safety.gate_joint`).
        config: the cell's config (limits, TCP offset, nominal mount, control period).
        tag: the calibration tag.
        n_poses: views to visit (>= 4; 10-15 is plenty).
        start_joints: where to look for the tag first (default: the home pose).

    Raises:
        RuntimeError: the tag is not visible from the start pose, or too few views saw it.
    """
    speed = min(config.robot.scan.arc.joint_speed_deg_s, config.robot.limits.max_joint_speed_deg_s)
    d = config.camera.depth
    estimator = TagPoseEstimator(tag, config.perception, depth_range_m=(d.min_m, d.max_m))
    H_nom = hand_eye_matrix(config.camera.hand_eye)
    q_start = np.radians(config.robot.poses.home_joints_deg) if start_joints is None else np.asarray(start_joints)
    q = move_joints(cell, q_start, config, speed)
    est = estimator.estimate(cell.camera.capture())
    if est is None:
        raise RuntimeError(f"calibration tag {tag.tag_id} ({tag.label!r}) is not visible from the start pose")
    T_cam_tag = est["depth"] if est["depth"] is not None else est["apriltag"]
    target = (kin.fk(q) @ H_nom @ T_cam_tag)[:3, 3]
    configs = view_poses(target, H_nom, n_poses, seed, q, config.gripper.tcp_offset_mm,
                         config.robot.limits.workspace_mm)
    if len(configs) < min(n_poses, MIN_POSES):
        raise RuntimeError(f"only {len(configs)} reachable views of the tag at {np.round(target)} mm")
    samples, skipped = collect_samples(cell, configs, estimator, config, source, speed)
    if len(samples) < MIN_POSES:
        raise RuntimeError(f"the tag was measured in only {len(samples)} of {len(configs)} views: "
                           + "; ".join(skipped))
    result = solve_hand_eye(samples, method, refine_corners, tag.printed_mm, reference)
    return replace(result, tag=tag, skipped=tuple(skipped))


def calibration_tag(config: Config, label: str | None = None, among: Iterable[str] | None = None) -> TagSpec:
    """The tag to calibrate on: ``label``'s from ``config/objects.yaml``, else the largest one (of ``among``).

    A bigger tag gives better corner geometry; on hardware pass the label of the tag you fixed to the table.

    Raises:
        ValueError: ``label`` has no tag, or there is no tagged object to choose from.
    """
    specs = list(tag_specs_from_objects(config.objects_file).values())
    if among is not None:
        allowed = set(among)
        specs = [s for s in specs if s.label in allowed]
    if label is not None:
        hit = [s for s in specs if s.label == label]
        if not hit:
            known = ", ".join(sorted(s.label for s in specs)) or "none"
            raise ValueError(f"no tagged object {label!r} to calibrate on (tagged objects: {known})")
        return hit[0]
    if not specs:
        raise ValueError(f"no tagged object to calibrate on ({config.objects_file})")
    return max(specs, key=lambda s: s.printed_mm)


# ------------------------------------------------------------------------------------------- writing

_NUM = r"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"


def write_hand_eye(config_dir_: str | Path | None, xyz_mm: Sequence[float], rpy_deg: Sequence[float],
                   decimals: int = 2) -> Path:
    """Replace ``hand_eye.xyz_mm`` and ``hand_eye.rpy_deg`` in ``camera.yaml``, keeping everything else.

    The two value lists are edited in place (comments, key order and other keys untouched); the result is
    re-read and checked before it atomically replaces the file.

    Raises:
        ConfigError: the file has no ``hand_eye`` block with both keys on one line each, or the edited file
            does not load.
    """
    path = config_dir(config_dir_) / "camera.yaml"
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if not text:
        raise ConfigError(path, [("", "file not found or empty")])
    values = {"xyz_mm": [float(v) for v in xyz_mm], "rpy_deg": [float(v) for v in rpy_deg]}
    for key, v in values.items():
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            raise ValueError(f"hand_eye.{key} needs 3 finite numbers, got {v}")
    block = re.search(r"^hand_eye:[^\n]*\n((?:[ \t]+[^\n]*\n?|[ \t]*#[^\n]*\n?|[ \t]*\n)*)", text, re.M)
    if block is None:
        raise ConfigError(path, [("hand_eye", "no top-level hand_eye block to update")])
    body = block.group(1)
    for key, v in values.items():
        pat = re.compile(rf"^([ \t]+{key}:[ \t]*)\[[^\]\n]*\]", re.M)
        if not pat.search(body):
            raise ConfigError(path, [(f"hand_eye.{key}", "not found as a one-line [x, y, z] list")])
        nd = decimals if key == "xyz_mm" else decimals + 1
        body = pat.sub(lambda m, v=v, nd=nd: m.group(1) + "[" + ", ".join(f"{x:.{nd}f}" for x in v) + "]", body,
                       count=1)
    new = text[: block.start(1)] + body + text[block.end(1):]
    fd, tmp = tempfile.mkstemp(prefix=".camera.", suffix=".yaml", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(new)
        load_dataclass(CameraConfig, path, read_yaml(tmp))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
