"""The world model: per-object tracks fused from observations, with staleness and reachability.

Behaviours read object positions from here (``get``) and the planner's environment summary is built from
here (``summary``), so it must be hard to fool:

- **One bad frame cannot move an object.** Each label has a short window of accepted observations; the
  estimate is their component-wise median. A new observation farther than ``gate_mm`` (or ``yaw_gate_deg``)
  from the estimate is held as a *candidate* instead of being fused. Only ``confirm_n`` consecutive
  candidates that agree with each other replace the window (a genuine move); any in-gate observation in
  between discards the candidates.
- **Doubt is reported.** While candidates are held the estimate is *disputed*: it has not moved, but the
  latest evidence says it may be wrong, so ``get`` withholds it until an in-gate observation clears the
  doubt or enough candidates agree to move it. Re-observing (a few frames) resolves either way.
- **Weak evidence is not fused.** Observations below ``min_confidence`` (e.g. depth and tag disagreeing)
  are counted and ignored.
- **Old news is flagged.** Age is clock time since the last fused observation's capture stamp; ``get``
  returns nothing for a stale track, so a behaviour re-observes instead of acting on memory.
- **Unreachable positions are flagged, not used.** The workspace box bounds the *TCP*, not the object:
  an object (a tray's floor, a flat part) may well lie below ``z_min``. An object is reachable when its
  x/y lie inside the box, its interaction point (``top - grasp_depth_mm`` clamped into ``[z_min, z_max]``:
  where a top-down grasp or a release above it would put the TCP) has an IK solution pointing down
  (optional), its top is at most ``max_below_floor_mm`` under ``z_min`` (lower means it fell off the
  table) and the interaction point is not clamped down from above ``z_max``. Whether a particular grasp
  height is allowed stays the validator's and the executor's business (they know the object's hints).

Time comes only from the stamps and the ``now`` arguments (the cell's :class:`~arrc_bt.ports.Clock`).
The knobs named here are the ``world:`` section of ``config/perception.yaml``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from arrc_bt import kinematics as kin
from arrc_bt.config import Config, Workspace, WorldOptions
from arrc_bt.perception import Observation


@dataclass(frozen=True)
class ObjectEstimate:
    """What the world believes about one object at a given clock time.

    Attributes:
        position_mm: fused tag centre (the object's top) in the base frame.
        yaw_deg: fused in-plane yaw, (-180, 180].
        confidence: median confidence of the fused window.
        last_seen: capture stamp of the newest fused observation.
        age_s: ``now - last_seen``.
        n_obs: observations in the fused window.
        stale: older than the threshold asked for.
        reachable: see the module docstring; ``reason`` says why not.
        disputed: newer observations, not fused, put the object elsewhere (``pending_mm`` away).
        pending: how many such observations are held.
    """

    label: str
    tag_id: int
    position_mm: tuple[float, float, float]
    yaw_deg: float
    confidence: float
    last_seen: float
    age_s: float
    n_obs: int
    stale: bool
    reachable: bool
    reason: str | None = None
    disputed: bool = False
    pending: int = 0
    pending_mm: float = 0.0

    @property
    def usable(self) -> bool:
        """Fresh, reachable and undisputed: the only estimates a behaviour may act on."""
        return not self.stale and self.reachable and not self.disputed

    @property
    def position(self) -> np.ndarray:
        return np.asarray(self.position_mm, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        """The planner-facing summary of one object."""
        return {
            "label": self.label,
            "position_mm": [round(v, 1) for v in self.position_mm],
            "yaw_deg": round(self.yaw_deg, 1),
            "confidence": round(self.confidence, 2),
            "age_s": round(self.age_s, 2),
            "stale": self.stale,
            "reachable": self.reachable,
            **({"disputed": True} if self.disputed else {}),
            **({"reason": self.reason} if self.reason else {}),
        }


@dataclass(frozen=True)
class UpdateResult:
    """What became of one observation: ``new``, ``fused``, ``candidate``, ``moved`` or ``ignored``."""

    label: str
    outcome: str
    detail: str = ""


@dataclass
class _Track:
    tag_id: int
    window: deque = field(default_factory=deque)       # of Observation
    pending: list = field(default_factory=list)        # candidate Observations
    rejected: int = 0
    ignored: int = 0
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    yaw_deg: float = math.nan
    reach: tuple[bool, str | None] | None = None       # cached for the current estimate

    def refresh(self) -> None:
        pos = np.array([o.position_mm for o in self.window], dtype=float)
        self.position = np.median(pos, axis=0)
        self.yaw_deg = circular_mean_deg([o.yaw_deg for o in self.window])
        self.reach = None


def circular_mean_deg(angles_deg: Sequence[float], weights: Sequence[float] | None = None) -> float:
    """Mean direction (deg, (-180, 180]) of angles, robust to wrap-around."""
    a = np.radians(np.asarray(angles_deg, dtype=float))
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=float)
    return math.degrees(math.atan2(float(np.sum(w * np.sin(a))), float(np.sum(w * np.cos(a)))))


def angle_diff_deg(a: float, b: float) -> float:
    """Smallest signed difference ``a - b`` (deg) in (-180, 180]."""
    return (a - b + 180.0) % 360.0 - 180.0


class WorldModel:
    """Per-label tracks of observed objects.

    Example:
        >>> world = WorldModel.from_config(config)                     # doctest: +SKIP
        >>> world.update(perception.observe(frame))                     # doctest: +SKIP
        >>> est = world.get("screwdriver", clock.now())                 # None if unknown/stale/unreachable
        >>> world.summary(clock.now())                                  # for the planner's prompt

    Args:
        workspace: the TCP box (``config.robot.limits.workspace_mm``).
        options: filter and reachability knobs (``config.world``; None = the code's defaults, for library use:
            :meth:`from_config` is what a run uses).
        tcp_offset_mm: the gripper's TCP in the flange frame (for the IK reachability check).
        ik_seed: joint angles (rad) to seed the IK check from (e.g. the home pose).
    """

    def __init__(self, workspace: Workspace, options: WorldOptions | None = None,
                 tcp_offset_mm: Sequence[float] = (0.0, 0.0, 0.0), ik_seed: Sequence[float] | None = None):
        self.workspace = workspace
        self.options = (options or WorldOptions()).validated()
        self.tcp_offset_mm = tuple(float(v) for v in tcp_offset_mm)
        self.ik_seed = np.zeros(6) if ik_seed is None else np.asarray(ik_seed, dtype=float)
        self._tracks: dict[str, _Track] = {}
        #: the depth height map of the table (:class:`arrc_bt.height_map.HeightMap`), built by the looks of a run
        #: (None until the first): what untagged things stand where
        self.height_map: Any = None

    @classmethod
    def from_config(cls, config: Config, options: WorldOptions | None = None) -> WorldModel:
        """Workspace, TCP offset and IK seed (home pose) from the cell's config; the filter's knobs from
        ``config/perception.yaml`` (``world:``) unless ``options`` are given (a test's shorter max age)."""
        return cls(config.robot.limits.workspace_mm, config.world if options is None else options,
                   config.gripper.tcp_offset_mm, np.radians(config.robot.poses.home_joints_deg))

    # ---------------------------------------------------------------------------------------- input

    def update(self, observations: Observation | Iterable[Observation]) -> list[UpdateResult]:
        """Fuse observations (one or many, e.g. a frame's worth) in stamp order; returns each one's fate."""
        if isinstance(observations, Observation):
            observations = [observations]
        return [self._update_one(o) for o in sorted(observations, key=lambda o: o.stamp)]

    def _update_one(self, obs: Observation) -> UpdateResult:
        opts = self.options
        track = self._tracks.get(obs.label)
        p = obs.position
        if not np.all(np.isfinite(p)) or not math.isfinite(obs.yaw_deg):
            if track is not None:
                track.ignored += 1
            return UpdateResult(obs.label, "ignored", "non-finite position or yaw")
        if obs.confidence < opts.min_confidence:
            if track is not None:
                track.ignored += 1
            return UpdateResult(obs.label, "ignored",
                                f"confidence {obs.confidence:.2f} < min_confidence {opts.min_confidence}")
        if track is None or not track.window:
            track = track or _Track(obs.tag_id)
            track.window = deque([obs], maxlen=opts.window)
            track.pending = []
            track.refresh()
            self._tracks[obs.label] = track
            return UpdateResult(obs.label, "new")
        if track.window and obs.stamp < track.window[-1].stamp:
            track.ignored += 1
            return UpdateResult(obs.label, "ignored", "older than the newest fused observation")
        d = float(np.linalg.norm(p - track.position))
        dyaw = abs(angle_diff_deg(obs.yaw_deg, track.yaw_deg))
        if d <= opts.gate_mm and dyaw <= opts.yaw_gate_deg:
            track.window.append(obs)
            track.pending = []
            track.refresh()
            return UpdateResult(obs.label, "fused", f"{d:.1f} mm from the estimate")
        track.pending.append(obs)
        track.pending = track.pending[-opts.confirm_n:]
        if len(track.pending) >= opts.confirm_n and self._consistent(track.pending):
            track.window = deque(track.pending, maxlen=opts.window)
            track.pending = []
            track.refresh()
            return UpdateResult(obs.label, "moved", f"{opts.confirm_n} consistent observations {d:.0f} mm away")
        track.rejected += 1
        return UpdateResult(obs.label, "candidate",
                            f"{d:.1f} mm / {dyaw:.0f} deg from the estimate (gate {opts.gate_mm} mm / "
                            f"{opts.yaw_gate_deg} deg): held until {opts.confirm_n} agree")

    def _consistent(self, obs: list[Observation]) -> bool:
        pos = np.array([o.position_mm for o in obs])
        med = np.median(pos, axis=0)
        yaw = circular_mean_deg([o.yaw_deg for o in obs])
        return bool(np.all(np.linalg.norm(pos - med, axis=1) <= self.options.confirm_spread_mm)
                    and all(abs(angle_diff_deg(o.yaw_deg, yaw)) <= self.options.yaw_gate_deg for o in obs))

    def forget(self, label: str) -> None:
        """Drop a track, e.g. once the object is in the gripper: its old position is no longer true."""
        self._tracks.pop(label, None)

    def clear(self) -> None:
        self._tracks.clear()

    # ---------------------------------------------------------------------------------------- output

    def labels(self) -> list[str]:
        """Every label with a track, sorted."""
        return sorted(self._tracks)

    def estimate(self, label: str, now: float, max_age_s: float | None = None) -> ObjectEstimate | None:
        """Everything known about ``label`` (stale, unreachable or disputed included), or None if never seen."""
        track = self._tracks.get(label)
        if track is None or not track.window:
            return None
        max_age = self.options.max_age_s if max_age_s is None else max_age_s
        last = track.window[-1].stamp
        age = float(now) - last
        if track.reach is None:
            track.reach = self._reachable(track.position, track.yaw_deg)
        reachable, why = track.reach
        stale = age > max_age
        reasons = [why] if why else []
        if stale:
            reasons.insert(0, f"last seen {age:.1f} s ago (max {max_age:g} s)")
        pending_mm = 0.0
        if track.pending:
            pend = np.median(np.array([o.position_mm for o in track.pending]), axis=0)
            pending_mm = float(np.linalg.norm(pend - track.position))
            reasons.append(f"{len(track.pending)} newer observation(s) put it {pending_mm:.0f} mm away: "
                           f"re-observe to confirm ({self.options.confirm_n} agreeing move it)")
        return ObjectEstimate(
            label=label, tag_id=track.tag_id,
            position_mm=(float(track.position[0]), float(track.position[1]), float(track.position[2])),
            yaw_deg=float(track.yaw_deg), confidence=float(np.median([o.confidence for o in track.window])),
            last_seen=last, age_s=age, n_obs=len(track.window), stale=stale, reachable=reachable,
            reason="; ".join(reasons) or None, disputed=bool(track.pending), pending=len(track.pending),
            pending_mm=pending_mm,
        )

    def get(self, label: str, now: float, max_age_s: float | None = None) -> ObjectEstimate | None:
        """The estimate a behaviour may act on: None when ``label`` is unknown, stale, unreachable or disputed.

        Use :meth:`estimate` (``.reason``) to say why in a failure message.
        """
        est = self.estimate(label, now, max_age_s)
        return est if est is not None and est.usable else None

    def is_stale(self, label: str, now: float, max_age_s: float | None = None) -> bool:
        """True when ``label`` was never seen or not fused for longer than ``max_age_s`` of clock time."""
        est = self.estimate(label, now, max_age_s)
        return est is None or est.stale

    def summary(self, now: float, max_age_s: float | None = None) -> list[dict[str, Any]]:
        """One dict per known object: label, position_mm, yaw_deg, confidence, age_s, stale, reachable
        [, disputed, reason]."""
        out = []
        for label in self.labels():
            est = self.estimate(label, now, max_age_s)
            if est is not None:
                out.append(est.to_dict())
        return out

    def stats(self, label: str) -> dict[str, int]:
        """Counters of a track: fused window size, held candidates, rejected and ignored observations."""
        t = self._tracks.get(label)
        if t is None:
            return {}
        return {"window": len(t.window), "pending": len(t.pending), "rejected": t.rejected, "ignored": t.ignored}

    # ---------------------------------------------------------------------------------- reachability

    def reachable(self, position_mm: Sequence[float], yaw_deg: float = 0.0) -> tuple[bool, str | None]:
        """Whether a top-down grasp of an object whose top is at ``position_mm`` is possible, and why not."""
        return self._reachable(np.asarray(position_mm, dtype=float), yaw_deg)

    def _reachable(self, p: np.ndarray, yaw_deg: float) -> tuple[bool, str | None]:
        ws, pad = self.workspace, self.options.reach_pad_mm
        x, y, z = (float(v) for v in p)
        for name, v, (lo, hi) in (("x", x, ws.x), ("y", y, ws.y)):
            if not lo + pad <= v <= hi - pad:
                return False, f"{name}={v:.0f} mm is outside the workspace {name} [{lo:g}, {hi:g}] mm"
        z_lo, z_hi = ws.z
        below = self.options.max_below_floor_mm
        if z < z_lo - below:
            return False, (f"top at z={z:.0f} mm is more than {below:g} mm under the TCP floor z_min={z_lo:g} mm "
                           "(not on the table?)")
        grasp_z = z - self.options.grasp_depth_mm
        if grasp_z > z_hi:
            return False, f"grasp point z={grasp_z:.0f} mm is above the workspace z_max={z_hi:g} mm"
        grasp_z = max(grasp_z, z_lo)
        if self.options.check_ik:
            # A gripper is symmetric: either of the two yaws half a turn apart will do.
            for yaw in (yaw_deg, yaw_deg + 180.0, 0.0):
                res = kin.ik(kin.down_pose((x, y, grasp_z), yaw), self.ik_seed, self.tcp_offset_mm)
                if res.ok:
                    return True, None
            return False, f"no IK solution pointing down at ({x:.0f}, {y:.0f}, {grasp_z:.0f}) mm: {res.reason}"
        return True, None
