"""Grasps from an object's shape: where the pads close, how wide the jaws must open to get there.

An object's ``grasp`` hint in ``config/objects.yaml`` says where a person would grasp it; this module checks
that hint against the gripper's fingers and proposes grasps of its own from the object's parts, so an object
without a hint, or one whose hint fails, can still be picked. A grasp is a TCP pose in the object frame,
pointing down, the jaws closing along the TCP y axis. For each one, from points sampled on the object's
surfaces:

- **width**: the object between the pads (the pads' height band and width along TCP x);
- **opening**: how wide the open jaws must be for both fingers (pad and plate, ``config/manipulation.yaml``
  ``fingers``) to pass outside everything they sweep past on the way down, allowing for the observed pose
  being off by ``position_uncertainty_mm`` and ``yaw_uncertainty_deg``, with ``descent_clearance_mm`` to
  spare on each side (the 62 mm box: the open fingers must clear it, not brush it);
- whether the gripper body clears the object's top at the grasp.

A grasp is feasible when the opening fits in the stroke. Candidates come from every part: across a box part's
horizontal faces, around an upright cylinder in ``yaw_step_deg`` steps, across a lying cylinder; a box or a
lying cylinder also every ``axial_step_mm`` along it while the pads stay on it (a handle held nearer either
end clears a can beside its middle); the pads at ``grasp_depth_mm`` under the part's top (or its middle, for a
part lower than that), and higher, over only ``high_overlap_mm`` of its top (the body then clears a neighbour
just taller than its height above the pads). They are ranked hint
first, then by the torque a grasp far from the centre of mass would have to resist.

**Pitched grasps.** Every candidate above points straight down. Beside or under a shelf's plate the gripper
body or the camera housing meets the plate though the fingers would fit, so each candidate is also offered
tilted about its jaw axis (the TCP y axis) by each of ``pitch_deg`` after 0, either way: the pads still close
across the same faces (the axis they close along stays horizontal), and the body leans out into free space.
They rank after every grasp of a smaller tilt, and their pads sit high enough for the tilted finger tips to
clear the table by ``descent_clearance_mm``. The hover, the descent and the way back up of any grasp run along
its tool axis (:func:`backed_off`); for a top-down grasp that is straight up.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from arrc_bt.config import Config
from arrc_bt.kinematics import pose
from arrc_bt.manipulation import FingerGeometry, GraspSettings, manipulation
from arrc_bt.objects import ObjectSpec, PartSpec

#: surface sampling pitch (mm): finer than any pad, finger or gap that matters
_PITCH_MM = 4.0
#: the jaw axis may tilt this far from level (deg): the objects rest level, so pads closing along a tilted axis
#: would bear on edges; a tool is pitched only about the jaw axis, which keeps it level
_LEVEL_DEG = 5.0


@dataclass(frozen=True)
class Grasp:
    """One top-down grasp of an object.

    Attributes:
        in_object: the TCP pose in the object frame (4x4, mm), pointing down, jaws along its y axis.
        width_mm: the object's width between the pads.
        opening_mm: the jaw opening the descent needs (both fingers pass outside what they sweep).
        source: ``hint`` (the objects.yaml grasp) or ``part N`` (from the geometry of part N).
        feasible: the opening fits the stroke, the pads grip the part, the body clears the object's top.
        why: why not, when not feasible.
    """

    in_object: np.ndarray
    width_mm: float
    opening_mm: float
    source: str
    feasible: bool = True
    why: str = ""
    pitch_deg: float = 0.0

    @property
    def height_mm(self) -> float:
        return float(self.in_object[2, 3])


def pitch_deg(T: np.ndarray) -> float:
    """How far a TCP pose's tool axis leans from straight down (deg)."""
    return math.degrees(math.acos(float(np.clip(-T[2, 2], -1.0, 1.0))))


def backed_off(T: np.ndarray, distance_mm: float) -> np.ndarray:
    """The TCP pose ``distance_mm`` back up the tool axis from ``T`` (straight up for a top-down pose): where a
    grasp's hover is, and the path its descent takes."""
    out = np.array(T, dtype=float, copy=True)
    out[:3, 3] -= distance_mm * out[:3, 2]
    return out


def grasps(spec: ObjectSpec, config: Config, pitched: bool = True) -> list[Grasp]:
    """Every grasp considered for ``spec``, feasible ones first, best first (see the module docstring); with
    ``pitched`` False the top-down ones only (the tilted ones are worked out only when asked for)."""
    m = manipulation(config)
    found: list[Grasp] = []
    for tilt in m.grasping.pitch_deg if pitched else (0.0,):
        found += _grasps(spec, m.fingers, m.grasping, tuple(config.gripper.stroke_mm),
                         float(config.gripper.finger_below_tcp_mm), _body_above_tcp(config, m.fingers), float(tilt))
    return sorted(found, key=lambda g: not g.feasible)          # stable: a smaller tilt first among the feasible


def best(spec: ObjectSpec, config: Config) -> Grasp | None:
    """The best feasible grasp of ``spec`` (top-down when one is feasible), or None when the gripper cannot hold
    it at all."""
    found = grasps(spec, config, pitched=False)
    if not (found and found[0].feasible):
        found = grasps(spec, config) or found
    return found[0] if found and found[0].feasible else None


def alternatives(spec: ObjectSpec, config: Config, after: np.ndarray, pitched: bool = True) -> list[Grasp]:
    """Feasible grasps other than ``after`` (an ``in_object`` pose tried already), the most different first:
    turned by at least ``regrasp_yaw_deg`` or moved by ``regrasp_offset_mm``; the pitched ones only with
    ``pitched``."""
    s = manipulation(config).grasping
    out = []
    for g in grasps(spec, config, pitched=pitched):
        if not g.feasible:
            continue
        turn = abs(math.degrees(math.remainder(_yaw(g.in_object) - _yaw(after), math.pi)))
        shift = float(np.linalg.norm(g.in_object[:3, 3] - after[:3, 3]))
        if turn >= s.regrasp_yaw_deg - 1e-6 or shift >= s.regrasp_offset_mm:
            out.append(g)
    return sorted(out, key=lambda g: (g.pitch_deg, -abs(math.remainder(_yaw(g.in_object) - _yaw(after), math.pi))))


def check(spec: ObjectSpec, in_object: np.ndarray, config: Config) -> Grasp:
    """Width, opening and feasibility of one grasp pose ``in_object`` (e.g. an observed pose's)."""
    m = manipulation(config)
    return _evaluate(spec, in_object, "given", m.fingers, m.grasping, tuple(config.gripper.stroke_mm),
                     float(config.gripper.finger_below_tcp_mm), _body_above_tcp(config, m.fingers))


def level_hold(in_tcp: np.ndarray, R_world_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A held object's frame ``in_tcp`` (TCP frame) as a top-down hold would have it, and the tilt back.

    Returns ``(in_level, tilt)``: the object in the frame at the TCP that points straight down and shares the
    tool's jaw axis, and the rotation (4x4) with ``TCP = level @ tilt``. The tilt is the tool's own pitch
    (``R_world_tcp``, its orientation now) about the jaw axis, not the object's: an object lying on its side in a
    top-down grasp stays as it is. For a top-down tool ``in_level`` is ``in_tcp`` and ``tilt`` the identity.
    Placement works out a down-pointing TCP pose from ``in_level``; the pose to command is that pose ``@ tilt``,
    which sets the object down as it was picked, however the grasp was pitched.
    """
    in_tcp = np.asarray(in_tcp, dtype=float)
    down = np.asarray(R_world_tcp, dtype=float).T @ np.array([0.0, 0.0, -1.0])   # world down, TCP frame
    tilt = np.eye(4)
    tilt[:3, :3] = _rot_y(-math.atan2(down[0], down[2]))       # the tool's pitch about its jaw axis, undone
    return tilt @ in_tcp, tilt


def pregrasp_opening_mm(grasp: Grasp, config: Config, jaw_margin_mm: float) -> float:
    """How wide the jaws open before the descent onto ``grasp``: what the fingers must pass outside (its
    ``opening_mm``) plus ``jaw_margin_mm``, within the stroke. No wider: every millimetre more is a finger
    nearer the neighbours (a can beside the screwdriver, a tray wall)."""
    return float(min(config.gripper.stroke_mm[1], grasp.opening_mm + jaw_margin_mm))


def descent_contact(spec: ObjectSpec, grasp: np.ndarray, T_obj: np.ndarray, world: Any,
                    tool_at: Callable[[float], Any], config: Config, jaw_margin_mm: float,
                    width_mm: float | None = None) -> Any:
    """What the gripper would touch coming along its tool axis onto ``grasp`` (base frame: straight down for a
    top-down grasp) from above the object's top (a :class:`~arrc_bt.safety.collision.Contact`), or None: the
    jaws at ``width_mm`` if that is at least the grasp's pre-grasp opening, else at that opening (the descent
    widens them to it).

    ``world`` is the known world with the object itself left out; ``tool_at(width)`` the tool model at a jaw
    opening. A cheap check of a candidate before any path is planned: the arm is left to the move's check."""
    from arrc_bt.safety.collision import tool_contact

    width = pregrasp_opening_mm(check(spec, np.linalg.inv(T_obj) @ grasp, config), config, jaw_margin_mm)
    if width_mm is not None:
        width = min(float(config.gripper.stroke_mm[1]), max(width, float(width_mm)))
    return tool_contact(descent_poses(spec, grasp, config), tool_at(width), world)


def descent_poses(spec: ObjectSpec, grasp: np.ndarray, config: Config) -> np.ndarray:
    """TCP poses (K x 4 x 4, about 8 mm apart) along the tool axis from where the finger tips are above the
    object's top down to ``grasp``: the path a descent onto it sweeps."""
    rise = (spec.height_mm() + config.gripper.finger_below_tcp_mm) / max(0.3, -float(grasp[2, 2]))
    return np.array([backed_off(grasp, d) for d in np.linspace(rise, 0.0, max(2, math.ceil(rise / 8.0) + 1))])


def describe(grasp: np.ndarray, T_obj: np.ndarray, source: str) -> str:
    """A grasp as a refusal names it: where on the object, how high and at which jaw yaw (base frame)."""
    local = np.linalg.inv(T_obj) @ grasp
    tilt = pitch_deg(grasp)
    return (f"{source} at ({local[0, 3]:.0f}, {local[1, 3]:.0f}) mm on the object, pads {local[2, 3]:.0f} mm up, "
            f"jaw yaw {math.degrees(_yaw(grasp)):.0f} deg" + (f", tool pitched {tilt:.0f} deg" if tilt > 0.5 else ""))


def summarise(tried: list[tuple[np.ndarray, str]], T_obj: np.ndarray) -> str:
    """Grasps tried (base frame) and what blocked each, grouped by what blocked them: ``12 grasps (at x -35..25
    mm along the object, pads 20/36 mm up, jaw yaw 174/-6 deg): the gripper body would meet the bottle``."""
    groups: dict[str, list[np.ndarray]] = {}
    for G, why in tried:
        groups.setdefault(why, []).append(np.linalg.inv(T_obj) @ G)
    parts = []
    for why, local in groups.items():
        xs = sorted({round(float(L[0, 3])) for L in local})
        zs = sorted({round(float(L[2, 3])) for L in local})
        yaws = sorted({round(math.degrees(_yaw(T_obj @ L))) for L in local})
        tilts = sorted({round(pitch_deg(T_obj @ L)) for L in local})
        at = f"x {xs[0]}" if len(xs) == 1 else f"x {xs[0]}..{xs[-1]}"
        pitched = f", pitch {'/'.join(map(str, tilts))} deg" if tilts != [0] else ""
        parts.append(f"{len(local)} grasp{'s' if len(local) > 1 else ''} (at {at} mm along the object, pads "
                     f"{'/'.join(map(str, zs))} mm up, jaw yaw {'/'.join(map(str, yaws))} deg{pitched}): {why}")
    return "; ".join(parts)


def common_obstacle(tried: list[tuple[np.ndarray, str]]) -> str | None:
    """What every grasp tried would meet, when that is one and the same obstacle (``the shelf``, an overhang
    seen in depth), else None: the refusal then says that nothing clears it, not only what blocked each."""
    met = {why.split(" would meet ", 1)[1] if " would meet " in why else None for _, why in tried}
    return met.pop() if len(met) == 1 and None not in met else None


def max_width_mm(config: Config) -> float:
    """The widest object the stroke admits: the stroke less the descent clearance on both sides."""
    s = manipulation(config).grasping
    return float(config.gripper.stroke_mm[1] - 2 * s.descent_clearance_mm)


# ----------------------------------------------------------------------------------------------- internals


def _body_above_tcp(config: Config, fingers: FingerGeometry) -> float:
    """How far above the TCP the gripper body's lower face is (the body hangs from the flange)."""
    return float(config.gripper.tcp_offset_mm[2] - fingers.body_size_mm[2])


@functools.lru_cache(maxsize=128)
def _grasps(spec: ObjectSpec, fingers: FingerGeometry, s: GraspSettings, stroke: tuple[float, float],
            finger_below: float, body_above: float, tilt: float) -> list[Grasp]:
    """The grasps of one tool tilt (``tilt`` deg about the jaw axis, either way; 0: top-down, the hint too)."""
    found: list[Grasp] = []
    if spec.grasp is not None and spec.tag is not None and tilt == 0.0:
        found.append(_evaluate(spec, spec.grasp_in_object(), "hint", fingers, s, stroke, finger_below, body_above))
    com = spec.center_of_mass_mm()
    geometric = []
    for i, part in enumerate(spec.all_parts()):
        for T, high in _part_candidates(part, s, finger_below, fingers.pad_width_mm):
            for P in _pitched(T, tilt, s, finger_below, fingers.pad_width_mm):
                source = f"part {i}" + (f", pitched {tilt:g} deg" if tilt else "") + (", pads high" if high else "")
                geometric.append(_evaluate(spec, P, source, fingers, s, stroke, finger_below, body_above))
    # the pads high on a part hold less of it: only when no grasp at the usual height will do
    geometric.sort(key=lambda g: (g.source.endswith("high"), float(np.linalg.norm(g.in_object[:2, 3] - com[:2])),
                                  g.opening_mm))
    found += geometric
    return sorted(found, key=lambda g: not g.feasible)          # stable: hint first among the feasible


def _part_candidates(part: PartSpec, s: GraspSettings, finger_below: float, pad_mm: float
                     ) -> list[tuple[np.ndarray, bool]]:
    """TCP poses (object frame) closing across one part: pads under its top, jaws across a horizontal axis; each
    with whether it is the higher one (the pads over only ``high_overlap_mm`` of the part's top)."""
    T = part.transform()
    lo, hi = part.corners_mm()[:, 2].min(), part.corners_mm()[:, 2].max()
    z = max(hi - min(s.grasp_depth_mm, (hi - lo) / 2.0), finger_below + 2.0)
    heights = [z]
    high = hi - s.high_overlap_mm + pad_mm / 2.0                         # the pads over the part's top only
    if high > z + 1.0:
        heights.append(high)
    centre = T[:3, 3]
    axes = [T[:3, k] for k in range(3)]
    directions: list[np.ndarray] = []
    upright = part.shape == "cylinder" and abs(axes[2][2]) > 0.99
    if upright:                                                          # any direction, at the axis only
        n = max(1, round(180.0 / s.yaw_step_deg))
        directions = [np.array([math.cos(math.pi * k / n), math.sin(math.pi * k / n), 0.0]) for k in range(n)]
    elif part.shape == "cylinder":                                       # lying: across its axis
        a = axes[2]
        directions = [np.array([-a[1], a[0], 0.0])]
    else:
        directions = [a for a in axes if abs(a[2]) < 0.01]               # a box's horizontal axes
    out = []
    for d in directions:
        d = d / np.linalg.norm(d)
        yaw = math.degrees(math.atan2(-d[0], d[1]))                      # jaws close along the TCP y axis
        along = np.array([d[1], -d[0], 0.0])
        for shift in [0.0] if upright else _shifts(part, along, s.axial_step_mm, pad_mm):
            at = centre + shift * along
            out += [(pose((at[0], at[1], h), (180.0, 0.0, yaw)), k > 0) for k, h in enumerate(heights)]
    return out


def _pitched(T: np.ndarray, tilt: float, s: GraspSettings, finger_below: float, pad_mm: float) -> list[np.ndarray]:
    """The top-down candidate ``T`` tilted about its jaw axis by ``tilt`` deg either way (``T`` itself at 0), its
    TCP raised where the tilted finger tips would come nearer the table (object z 0) than
    ``descent_clearance_mm``."""
    if tilt <= 0.0:
        return [T]
    a = math.radians(tilt)
    low = finger_below * math.cos(a) + pad_mm / 2.0 * math.sin(a) + s.descent_clearance_mm
    out = []
    for sign in (1.0, -1.0):
        P = T.copy()
        P[:3, :3] = T[:3, :3] @ _rot_y(sign * a)
        P[2, 3] = max(P[2, 3], low)
        out.append(P)
    return out


def _rot_y(a: float) -> np.ndarray:
    c, si = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, si], [0.0, 1.0, 0.0], [-si, 0.0, c]])


def _shifts(part: PartSpec, along: np.ndarray, step_mm: float, pad_mm: float) -> list[float]:
    """Offsets from a part's centre along the horizontal ``along`` (across the jaws) at which the pads still
    lie on the part: 0 first, then every ``step_mm`` out either way (a handle can be held nearer either end)."""
    c = part.corners_mm()
    extent = float(np.max((c - c.mean(axis=0)) @ along))
    room = extent - pad_mm / 2.0
    n = int(max(0.0, room) // step_mm)
    return [0.0, *(sign * k * step_mm for k in range(1, n + 1) for sign in (1.0, -1.0))]


@functools.lru_cache(maxsize=64)
def _surface(spec: ObjectSpec) -> np.ndarray:
    """Points on every part's surface (object frame, mm), about ``_PITCH_MM`` apart."""
    return np.concatenate([_part_surface(p) for p in spec.all_parts()])


def _part_surface(part: PartSpec) -> np.ndarray:
    if part.shape == "box":
        h = np.asarray(part.size_mm, float) / 2.0
        pts = []
        for k in range(3):
            a, b = [j for j in range(3) if j != k]
            ua = np.linspace(-h[a], h[a], max(2, math.ceil(2 * h[a] / _PITCH_MM) + 1))
            ub = np.linspace(-h[b], h[b], max(2, math.ceil(2 * h[b] / _PITCH_MM) + 1))
            ga, gb = np.meshgrid(ua, ub, indexing="ij")
            for sign in (-1.0, 1.0):
                face = np.zeros((ga.size, 3))
                face[:, a], face[:, b], face[:, k] = ga.ravel(), gb.ravel(), sign * h[k]
                pts.append(face)
        local = np.concatenate(pts)
    else:
        d, height = part.size_mm
        r = d / 2.0
        n = max(12, math.ceil(math.pi * d / _PITCH_MM))
        ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        zs = np.linspace(-height / 2, height / 2, max(2, math.ceil(height / _PITCH_MM) + 1))
        ring = np.c_[np.cos(ang), np.sin(ang)] * r
        side = np.concatenate([np.c_[ring, np.full(n, z)] for z in zs])
        radii = np.linspace(0.0, r, max(2, math.ceil(r / _PITCH_MM) + 1))
        disk = np.concatenate([np.c_[np.cos(ang) * q, np.sin(ang) * q] for q in radii])
        caps = np.concatenate([np.c_[disk, np.full(len(disk), z)] for z in (-height / 2, height / 2)])
        local = np.concatenate([side, caps])
    T = part.transform()
    return local @ T[:3, :3].T + T[:3, 3]


def _evaluate(spec: ObjectSpec, in_object: np.ndarray, source: str, fingers: FingerGeometry, s: GraspSettings,
              stroke: tuple[float, float], finger_below: float, body_above: float) -> Grasp:
    """Width at the pads, opening for the descent, and whether the grasp can work (see the module docstring)."""
    P = (_surface(spec) - in_object[:3, 3]) @ in_object[:3, :3]          # TCP frame: z down the tool
    half_pad = 24.0 / 2.0 if fingers is None else fingers.pad_width_mm / 2.0
    pad_h = fingers.pad_width_mm                                          # the pads are square
    at_pads = P[(np.abs(P[:, 0]) <= half_pad) & (np.abs(P[:, 2]) <= pad_h / 2.0)]
    width = float(at_pads[:, 1].max() - at_pads[:, 1].min()) if len(at_pads) else 0.0
    overlap = float(at_pads[:, 2].max() - at_pads[:, 2].min()) if len(at_pads) else 0.0
    reach = 0.0
    for turn in (-s.yaw_uncertainty_deg, 0.0, s.yaw_uncertainty_deg):
        c, si = math.cos(math.radians(turn)), math.sin(math.radians(turn))
        x, y = c * P[:, 0] - si * P[:, 1], si * P[:, 0] + c * P[:, 1]
        swept = (np.abs(x) <= half_pad + s.position_uncertainty_mm) & (P[:, 2] <= finger_below)
        if swept.any():
            reach = max(reach, float(np.abs(y[swept]).max()))
    opening = 2.0 * (reach + s.position_uncertainty_mm + s.descent_clearance_mm)
    why = ""
    off_level = math.degrees(math.asin(min(1.0, abs(float(in_object[2, 1])))))
    if off_level > _LEVEL_DEG:
        why = (f"the jaws close {off_level:.0f} deg off level (at most {_LEVEL_DEG:g}): the pads would meet the "
               "object's edges, not two faces across it")
    elif not len(at_pads) or overlap < min(s.min_pad_overlap_mm, pad_h) - 1e-6:
        why = f"the pads meet {overlap:.0f} mm of the object's height (need {s.min_pad_overlap_mm:g})"
    elif opening > stroke[1]:
        why = f"the descent needs the jaws open {opening:.0f} mm, the stroke is {stroke[1]:g} mm"
    elif width <= stroke[0]:
        why = "nothing between the pads"
    elif (P[:, 2] < -body_above).any() and _under_body(P, fingers, body_above):
        why = "the gripper body would meet the object's top"
    return Grasp(in_object, round(width, 1), round(min(max(opening, width), stroke[1]), 1), source, not why, why,
                 round(pitch_deg(in_object), 1))


def _under_body(P: np.ndarray, fingers: FingerGeometry, body_above: float) -> bool:
    bx, by, _ = fingers.body_size_mm
    high = P[P[:, 2] < -body_above]
    return bool(((np.abs(high[:, 0]) <= bx / 2) & (np.abs(high[:, 1]) <= by / 2)).any())


def _yaw(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


# ------------------------------------------------------------------------------ the yaw of a symmetric grasp


@dataclass(frozen=True)
class YawOption:
    """One of a parallel grasp's two yaws (180° apart, the same grasp for the object), as the choice sees it.

    Attributes:
        grasp: the TCP pose at the grasp (base frame).
        move_s: how long the arm takes to the hover above it at the joint speed cap (the slowest joint's
            travel, the wrist's turn included: :func:`arrc_bt.wrist.move_time_s`); None when the path leaves
            the joint limits.
        reads_tag: the look from the hover pose can read the object's tag (in the image, within range and
            tilt, line of sight clear over the height map).
        here: the TCP already holds this hover: its look has been taken, nothing is gained by turning now.
    """

    grasp: np.ndarray
    move_s: float | None
    reads_tag: bool
    here: bool = False


def choose_yaw(a: YawOption, b: YawOption, estimate_age_s: float, max_age_s: float) -> YawOption:
    """The yaw to grasp with: the nearer for the wrist, unless only the other's look can read the tag.

    What the camera's side buys is a confirming look from the hover pose (the vision gate): nothing when both
    looks read the tag, nothing when neither can (a tag under an overhang), nothing once the look has been
    taken. Turning the wrist up to half a turn for it is worth it only while the turn cannot outlast the
    estimate it starts from (``estimate_age_s`` plus its move within ``max_age_s``): should the look fail
    after all, the descent still has a fresh estimate. A yaw whose path leaves the joint limits is never chosen
    while the other is reachable.
    """
    for chosen, other in ((a, b), (b, a)):
        if other.move_s is None and chosen.move_s is not None:
            return chosen
        if chosen.here and not other.here:
            return chosen
    if a.move_s is None:                     # neither reachable: the first, which the motion gate then refuses
        return a
    nearer, farther = (a, b) if a.move_s <= b.move_s else (b, a)
    if farther.reads_tag and not nearer.reads_tag and estimate_age_s + farther.move_s <= max_age_s:
        return farther
    return nearer


def reads_tag(T_base_cam: np.ndarray, tag_xyz_mm: np.ndarray, config: Config, height_map: object | None = None,
              tag_normal: np.ndarray | None = None) -> bool:
    """Whether a camera at ``T_base_cam`` (optical frame, mm) can read a tag at ``tag_xyz_mm``.

    The search's own test (its centre in the image ``coverage.border_px`` inside the edges, within
    ``coverage.max_range_mm``, no more oblique than ``coverage.max_tilt_deg`` from the face's normal
    ``tag_normal``, default up), and nothing the height map has seen rising into the line of sight (a shelf
    plate over the tag)."""
    s = manipulation(config).coverage
    i = config.camera.intrinsics
    tag = np.asarray(tag_xyz_mm, dtype=float)
    ray = tag - T_base_cam[:3, 3]
    cam = ray @ T_base_cam[:3, :3]
    if cam[2] <= 1.0:
        return False
    u, v = i.fx * cam[0] / cam[2] + i.cx, i.fy * cam[1] / cam[2] + i.cy
    b = s.border_px
    dist = float(np.linalg.norm(ray))
    normal = np.array([0.0, 0.0, 1.0]) if tag_normal is None else np.asarray(tag_normal, dtype=float)
    tilt = math.degrees(math.acos(float(np.clip(-ray @ normal / max(dist, 1e-9), -1.0, 1.0))))
    if not (b <= u <= i.width - b and b <= v <= i.height - b) or dist > s.max_range_mm or tilt > s.max_tilt_deg:
        return False
    return height_map is None or _line_of_sight(height_map, tag, T_base_cam[:3, 3], config)


def _line_of_sight(height_map: Any, tag: np.ndarray, camera: np.ndarray, config: Config) -> bool:
    """No cell of the map under the segment tag -> camera tops out above it. The tag's own object tops out at
    the tag (or below), so the map's depth noise (``height_map.table_band_mm``) and the collision margin are
    allowed."""
    allow = manipulation(config).collision.margin_mm + height_map.settings.table_band_mm
    cell = float(height_map.cell_mm)
    d = camera - tag
    n = max(2, math.ceil(float(np.linalg.norm(d[:2])) / (cell / 2.0)))
    for k in range(n + 1):
        p = tag + d * k / n
        top = height_map.height_at(p[:2])
        if top is not None and top > p[2] + allow:
            return False
    return True
