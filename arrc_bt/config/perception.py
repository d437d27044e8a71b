"""``config/perception.yaml``: how tag detections become observations and observations a world model.

The option classes carry defaults so that library callers (calibration, benchmarks, tests) can build a
perceiver or a world model without a config; a run loads every value from the file
(:func:`arrc_bt.config.load_config` requires each key there). They sit apart from the rest of the config so
that :mod:`arrc_bt.perception` and :mod:`arrc_bt.world` import them without pulling in robot or planning types.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

from arrc_bt.config.loader import _non_negative, _positive

_O = TypeVar("_O", bound="_SelfChecked")


class _SelfChecked:
    """Options a library caller may build in code: :meth:`validated` applies the checks the loader applies."""

    def check(self) -> list[tuple[str, str]]:
        raise NotImplementedError

    def validated(self: _O) -> _O:
        """``self``, or ValueError naming every bad value (checked where the options are used)."""
        problems = self.check()
        if problems:
            raise ValueError(f"{type(self).__name__}: " + "; ".join(f"{k}: {r}" for k, r in problems))
        return self


@dataclass(frozen=True)
class PerceptionOptions(_SelfChecked):
    """Detector settings and the gates that turn detections into observations (``perception:``).

    The shipped values, and the measurements behind them, are in ``config/perception.yaml``; the defaults
    here serve library callers that build a perceiver without a config (calibration, benchmarks, tests).

    Attributes:
        quad_decimate: image decimation before quad detection (1 = full resolution; decimation costs both
            detections and corner accuracy on small tags).
        quad_sigma: Gaussian blur (px) before quad detection only (edges are refined on the original image).
        refine_edges, decode_sharpening, nthreads: passed to the libapriltag detector.
        max_hamming: corrected bits accepted (tagStandard41h12 has minimum distance 12; 0-1 is safe).
        min_decision_margin: detections below this are dropped as likely false positives.
        good_decision_margin: margin at and above which it no longer lowers confidence.
        min_side_px, good_side_px: black-ring side (px) below which a tag is dropped / above which its size
            no longer lowers confidence.
        min_size_factor: the smallest factor the pixel-size ramp gives a tag that is kept.
        hamming_confidence: confidence factor for 0, 1 and 2 (or more) corrected bits.
        region_shrink: the depth region is the detected quad scaled about its centre by this factor, keeping
            clear of the tag's edge where depth pixels mix with the background.
        mad_k: inliers are within ``mad_k`` robust sigmas (1.4826 * MAD) of the median / the plane.
        mad_floor_mm: lower bound of the robust sigma (clean synthetic depth has MAD 0).
        min_depth_pixels: fewer valid depth pixels than this in the region means "no depth".
        min_valid_fraction: fewer valid-and-inlier pixels than this fraction of the region means "no depth".
        full_valid_fraction: the valid-and-inlier fraction at and above which depth coverage no longer
            lowers confidence.
        plane_min_pixels: inliers needed to fit a plane (fewer: the median depth is used).
        plane_iterations: fit-and-regate rounds of the plane fit.
        range_tolerance: relative disagreement between the depth range and the tag-pose range beyond which
            the observation is marked inconsistent and its confidence cut to ``inconsistent_confidence``.
        fallback: ``"tag_pose"`` uses the tag's own pose when depth is missing; ``"drop"`` drops the tag.
        fallback_confidence: factor applied to the confidence of a tag-pose fallback, further scaled by
            ``1 / (1 + (sigma / fallback_sigma_mm)^2)`` with the expected range error
            ``sigma = fallback_size_px * range / side_px``: a tag pose gets its range from the tag's apparent
            size, so its error grows with range over pixel size. Close up a fallback can still be fused; far
            away it is reported but not believed.
        inconsistent_confidence: factor applied when depth and tag pose disagree.
        depth_sigma_mm: standard error (mm) of the fitted centre depth at which confidence halves.
        depth_effective_pixels: cap on the independent samples assumed in a region (correlated noise).
    """

    quad_decimate: float = 1.0
    quad_sigma: float = 0.8
    refine_edges: bool = True
    decode_sharpening: float = 0.25
    nthreads: int = 1
    max_hamming: int = 1
    min_decision_margin: float = 20.0
    good_decision_margin: float = 60.0
    min_side_px: float = 8.0
    good_side_px: float = 20.0
    min_size_factor: float = 0.05
    hamming_confidence: tuple[float, float, float] = (1.0, 0.6, 0.3)
    region_shrink: float = 0.8
    mad_k: float = 3.5
    mad_floor_mm: float = 0.5
    min_depth_pixels: int = 12
    min_valid_fraction: float = 0.25
    full_valid_fraction: float = 0.6
    plane_min_pixels: int = 12
    plane_iterations: int = 3
    range_tolerance: float = 0.12
    fallback: str = "tag_pose"
    fallback_confidence: float = 0.5
    fallback_size_px: float = 0.3
    fallback_sigma_mm: float = 3.0
    inconsistent_confidence: float = 0.2
    depth_sigma_mm: float = 1.5
    depth_effective_pixels: int = 25

    def check(self) -> list[tuple[str, str]]:
        """Value problems as ``(key, reason)``: usable by :func:`load_dataclass` from a YAML."""
        problems = []
        if self.fallback not in ("tag_pose", "drop"):
            problems.append(("fallback", f"must be 'tag_pose' or 'drop', got {self.fallback!r}"))
        if not 0.1 <= self.region_shrink <= 1.0:
            problems.append(("region_shrink", f"must be in [0.1, 1], got {self.region_shrink}"))
        if self.quad_decimate < 1.0:
            problems.append(("quad_decimate", f"must be >= 1, got {self.quad_decimate}"))
        if not self.good_side_px > self.min_side_px > 0:
            problems.append(("good_side_px", f"needs good_side_px > min_side_px > 0, got {self.good_side_px}, "
                                             f"{self.min_side_px}"))
        if not self.good_decision_margin > 0:
            problems.append(("good_decision_margin", f"must be > 0, got {self.good_decision_margin}"))
        if not 0 <= self.max_hamming <= 3:
            problems.append(("max_hamming", f"must be in [0, 3] (libapriltag corrects at most 3 bits), "
                                            f"got {self.max_hamming}"))
        problems += _positive(self, "mad_k", "mad_floor_mm", "depth_sigma_mm", "fallback_sigma_mm", "range_tolerance",
                              "fallback_size_px", "nthreads", "min_depth_pixels", "depth_effective_pixels",
                              "plane_iterations")
        if self.plane_min_pixels < 3:
            problems.append(("plane_min_pixels", f"a plane needs at least 3 pixels, got {self.plane_min_pixels}"))
        if not all(0 <= f <= 1 for f in self.hamming_confidence) or list(self.hamming_confidence) != sorted(
                self.hamming_confidence, reverse=True):
            problems.append(("hamming_confidence", f"factors in [0, 1], not rising with corrected bits, got "
                                                   f"{list(self.hamming_confidence)}"))
        for name in ("min_size_factor", "min_valid_fraction", "fallback_confidence", "inconsistent_confidence"):
            if not 0 <= getattr(self, name) <= 1:
                problems.append((name, f"must be in [0, 1], got {getattr(self, name)}"))
        if not 0 < self.full_valid_fraction <= 1:
            problems.append(("full_valid_fraction", f"must be in (0, 1], got {self.full_valid_fraction}"))
        return problems


@dataclass(frozen=True)
class WorldOptions(_SelfChecked):
    """The world model's filter and reachability knobs (``world:``; values in ``config/perception.yaml``).

    Attributes:
        window: accepted observations kept per track (median over them).
        gate_mm: an observation farther than this from the estimate is a candidate move, not fused.
        yaw_gate_deg: same for the in-plane yaw.
        confirm_n: consecutive, mutually consistent candidates that make a genuine move.
        confirm_spread_mm: candidates must all lie within this of their own median to confirm.
        min_confidence: observations below it are ignored.
        max_age_s: default staleness threshold (clock seconds since the last fused capture).
        grasp_depth_mm: how far below the object's top (its tag) a top-down grasp puts the TCP.
        reach_pad_mm: the x/y workspace box is shrunk by this for the reachability check.
        max_below_floor_mm: how far an object's top may lie under the TCP floor ``z_min`` and still count as
            reachable (a tray floor, a flat part on the table); lower means it is not on the table.
        check_ik: also require an IK solution for a top-down TCP pose at the grasp point.
    """

    window: int = 5
    gate_mm: float = 12.0
    yaw_gate_deg: float = 20.0
    confirm_n: int = 3
    confirm_spread_mm: float = 12.0
    min_confidence: float = 0.3
    max_age_s: float = 10.0
    grasp_depth_mm: float = 15.0
    reach_pad_mm: float = 0.0
    max_below_floor_mm: float = 40.0
    check_ik: bool = True

    def check(self) -> list[tuple[str, str]]:
        """Value problems as ``(key, reason)``: usable by :func:`load_dataclass` from a YAML."""
        problems = [(n, f"must be >= 1, got {getattr(self, n)}") for n in ("window", "confirm_n")
                    if getattr(self, n) < 1]
        problems += _positive(self, "gate_mm", "yaw_gate_deg", "confirm_spread_mm", "max_age_s")
        if not 0 <= self.min_confidence <= 1:
            problems.append(("min_confidence", f"must be in [0, 1], got {self.min_confidence}"))
        problems += _non_negative(self, "grasp_depth_mm", "reach_pad_mm", "max_below_floor_mm")
        return problems


@dataclass(frozen=True)
class PerceptionConfig:
    """``config/perception.yaml``: how tags become observations, and observations a world model."""

    perception: PerceptionOptions
    world: WorldOptions

