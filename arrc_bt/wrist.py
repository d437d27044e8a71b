"""Which way round the wrist turns on a level move, and how long a move to a pose takes at the joint speed cap.

A line move slerps the TCP's orientation the short way, and the joints follow it by continuity. When the base
turns too (J1 swings 80° across the table), the short way for the TCP can be the long way for the last joint:
from the arc scan's RIGHT view to a grasp above the shelf, J6 went 221° (+33° to +254°) where the same pose was
139° away the other way round (−106°: J6 turns ±360°, so a pose has two J6 angles a full turn apart). The move
took 12.2 s at the 30 °/s cap (8.7 s the nearer way round), while the estimate the grasp depends on aged.

:func:`vias` finds the J6 angle the move should end at (the nearer of the two, inside the limits; the other
way round when the short slerp would run J6 into its limit, as a carry did after earlier turns had wound the
wrist near +-360 deg: "joint limit at J6 blocks the target") and, when the short TCP slerp would not get
there, gives the level move orientation waypoints taken from the joint-space interpolation to it, each leg
turning at most ``_LEG_TURN_DEG``: each leg's short slerp is then the way round the joints take.
:func:`move_time_s` is the time of a move at the joint speed cap, along the way it will take.
"""

from __future__ import annotations

import math

import numpy as np

from arrc_bt import kinematics as kin

#: a leg of a level move turns the TCP at most this much, so its short slerp follows the joints' interpolation
#: (under the half turn where the short way becomes ambiguous; each leg is checked to end where it should)
_LEG_TURN_DEG = 150.0
#: legs added at most for the orientation waypoints
_MAX_EXTRA_LEGS = 4
#: the chained IK along a slerp steps the orientation at most this much
_PATH_STEP_DEG = 10.0
#: the other J6 branch is taken only when it saves more than this much turning (deg)
_SAVING_DEG = 1.0


def along_slerp(q_now: np.ndarray, goal: np.ndarray, tcp_offset_mm: tuple[float, float, float]
                ) -> np.ndarray | None:
    """The joints a straight line move from ``q_now`` to ``goal`` ends at (IK chained along the TCP's line and
    short slerp, as the line planner does); None when the path leaves the joint limits."""
    here = kin.fk(q_now, tcp_offset_mm)
    w = kin.rotation_log(goal[:3, :3] @ here[:3, :3].T)
    n = max(2, math.ceil(math.degrees(float(np.linalg.norm(w))) / _PATH_STEP_DEG))
    q = np.asarray(q_now, dtype=float)
    for k in range(1, n + 1):
        T = np.eye(4)
        T[:3, :3] = _so3_exp(w * k / n) @ here[:3, :3]
        T[:3, 3] = here[:3, 3] + (goal[:3, 3] - here[:3, 3]) * k / n
        res = kin.ik(T, q, tcp_offset_mm)
        if not res.ok:
            return None
        q = res.q
    return q


def nearer_end(q_now: np.ndarray, goal: np.ndarray, tcp_offset_mm: tuple[float, float, float],
               short: np.ndarray | None = None) -> np.ndarray | None:
    """The joints at ``goal`` the travel should end at: the line move's (``short``, when known), with J6 a full
    turn the other way when that is nearer ``q_now``'s J6 and inside the limits; None when ``goal`` is not
    reachable on the way."""
    q = along_slerp(q_now, goal, tcp_offset_mm) if short is None else short
    if q is None:
        q = _other_way(np.asarray(q_now, dtype=float), goal, tcp_offset_mm)
    if q is None:
        return None
    lo, hi = kin.JOINT_LIMITS_RAD[5]
    for turn in (-2 * math.pi, 2 * math.pi):
        alt = q.copy()
        alt[5] += turn
        if lo <= alt[5] <= hi and abs(alt[5] - q_now[5]) < abs(q[5] - q_now[5]) - math.radians(_SAVING_DEG):
            return alt
    return q


def _other_way(q_now: np.ndarray, goal: np.ndarray, tcp_offset_mm: tuple[float, float, float]
               ) -> np.ndarray | None:
    """The joints at ``goal`` with J6 the other way round, for when the short slerp runs J6 into its limit (J6
    wound near +-360 deg by earlier turns, a carry turning it further): IK at ``goal`` seeded from ``q_now``
    with J6 a full turn back (the same TCP pose), so the wrist unwinds instead; None when that fails too."""
    lo, hi = kin.JOINT_LIMITS_RAD[5]
    best = None
    for turn in (-2 * math.pi, 2 * math.pi):
        seed = q_now.copy()
        seed[5] += turn
        if not lo <= seed[5] <= hi:
            continue
        res = kin.ik(goal, seed, tcp_offset_mm)
        if res.ok and (best is None or abs(res.q[5] - q_now[5]) < abs(best[5] - q_now[5])):
            best = res.q
    return best


def vias(q_now: np.ndarray, goal: np.ndarray, tcp_offset_mm: tuple[float, float, float], legs: int
         ) -> list[np.ndarray]:
    """TCP orientations (3x3) at the ends of a level move's legs, the last one ``goal``'s: ``goal``'s for each
    of the ``legs`` legs (the first turns the short way) when the short slerp ends at the nearer J6 angle, else
    taken from the joint-space interpolation to that angle, in as many legs as it needs to turn the TCP at
    most ``_LEG_TURN_DEG`` each."""
    q0 = np.asarray(q_now, dtype=float)
    short = along_slerp(q0, goal, tcp_offset_mm)
    end = nearer_end(q0, goal, tcp_offset_mm, short)          # the other way round when short leaves the limits
    if end is None or (short is not None and np.allclose(end, short)):
        return [goal[:3, :3].copy() for _ in range(legs)]
    start = kin.fk(q0, tcp_offset_mm)
    for n in range(max(2, legs), legs + _MAX_EXTRA_LEGS + 1):
        out = [*(kin.fk(q0 + (end - q0) * k / n, tcp_offset_mm)[:3, :3] for k in range(1, n)), goal[:3, :3].copy()]
        if _ends_at(q0, start, goal, out, end[5], tcp_offset_mm):
            return out
    return [goal[:3, :3].copy() for _ in range(legs)]


def _ends_at(q0: np.ndarray, start: np.ndarray, goal: np.ndarray, turns: list[np.ndarray], j6: float,
             tcp_offset_mm: tuple[float, float, float]) -> bool:
    """Whether legs ending at ``turns`` (positions along the line) bring J6 to ``j6``, each turning at most
    ``_LEG_TURN_DEG``."""
    q, R = q0, start[:3, :3]
    for k, Rk in enumerate(turns, start=1):
        if _angle_deg(Rk @ R.T) > _LEG_TURN_DEG:
            return False
        leg = np.eye(4)
        leg[:3, :3], leg[:3, 3] = Rk, start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / len(turns)
        q = along_slerp(q, leg, tcp_offset_mm)
        if q is None:
            return False
        R = Rk
    return abs(float(q[5]) - j6) < math.radians(_SAVING_DEG)


def move_time_s(q_now: np.ndarray, goal: np.ndarray, tcp_offset_mm: tuple[float, float, float],
                max_joint_speed_deg_s: float) -> float | None:
    """Time to ``goal`` (TCP pose) from joints ``q_now`` at the joint speed cap, the slowest joint's travel on
    the way the travel takes (:func:`nearer_end`); None when the path leaves the joint limits."""
    end = nearer_end(np.asarray(q_now, dtype=float), goal, tcp_offset_mm)
    if end is None:
        return None
    return float(np.degrees(np.max(np.abs(end - np.asarray(q_now, dtype=float)))) / max_joint_speed_deg_s)


def _angle_deg(R: np.ndarray) -> float:
    return math.degrees(float(np.linalg.norm(kin.rotation_log(R))))


def _so3_exp(w: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * K @ K
