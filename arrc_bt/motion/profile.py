"""1-DOF jerk-limited profiles: ruckig's on the path parameter, and the closed-form minimum time that checks it."""

from __future__ import annotations

import math
from itertools import chain

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig
from ruckig import Trajectory as RuckigTrajectory

from arrc_bt.motion.caps import MotionError


class Profile1D:
    """A 1-DOF ruckig profile on the path parameter, with its start offset."""

    def __init__(self, traj: RuckigTrajectory):
        self.traj = traj
        self.duration = float(traj.duration)
        self._sampled: tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    def at(self, t: float) -> tuple[float, float, float]:
        t = min(max(t, 0.0), self.duration)
        p, v, a = self.traj.at_time(t)
        return float(p[0]), float(v[0]), float(a[0])

    def sample(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed and acceleration at the times ``ts`` (clamped to the profile).

        The planner verifies a profile on its samples and then reads its peak speed on the same times: the
        last sampling is kept, so that second pass costs a comparison. The values are ruckig's own, read into
        one flat array (building an array from ruckig's nested lists cost as much as ruckig itself).
        """
        ts = np.asarray(ts, dtype=float)
        kept = self._sampled
        if kept is not None and np.array_equal(kept[0], ts):
            return kept[1]
        at = self.traj.at_time
        flat = np.fromiter(chain.from_iterable(map(chain.from_iterable, map(at, np.clip(ts, 0.0, self.duration)
                                                                            .tolist()))), float, 3 * len(ts))
        out = flat.reshape(-1, 3)
        s, sd, sdd = out[:, 0], out[:, 1], out[:, 2]
        for a in (s, sd, sdd):
            a.setflags(write=False)
        self._sampled = (ts.copy(), (s, sd, sdd))
        return s, sd, sdd


def ruckig_1d(s0: float, v0: float, a0: float, target: float | None, v: float, a: float, j: float
               ) -> Profile1D:
    """Time-optimal 1-DOF profile to rest at ``target`` (or, with ``target=None``, to zero velocity)."""
    otg, inp, out = Ruckig(1), InputParameter(1), RuckigTrajectory(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [s0], [v0], [a0]
    if target is None:
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    else:
        inp.target_position, inp.target_velocity, inp.target_acceleration = [target], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
    result = otg.calculate(inp, out)
    if result != Result.Working:
        raise MotionError(f"ruckig could not shape the path profile ({result}) from s={s0:.2f}, v={v0:.2f}, "
                          f"a={a0:.2f} with limits v={v:.2f}, a={a:.2f}, j={j:.2f}", limit="ruckig")
    return Profile1D(out)


def time_optimal_duration(length: float, v: float, a: float, j: float) -> float:
    """Closed-form minimum time of a rest-to-rest 1-DOF move of ``length`` under v, a, j limits.

    Independent of ruckig (used to check it): the optimal profile is symmetric; accelerating from rest to a
    peak speed ``vp`` takes ``vp/a + a/j`` when ``vp >= a²/j`` (a constant-acceleration phase exists), else
    ``2 sqrt(vp/j)``, covering ``vp * t_acc / 2``. With a cruise the time is ``2 t_acc + (L - 2 d_acc) / v``;
    otherwise ``vp`` is found by bisection so that ``2 d_acc(vp) = L``.
    """
    length = abs(length)
    if length == 0:
        return 0.0

    def t_acc(vp: float) -> float:
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)

    d = v * t_acc(v)   # distance to accelerate to v and brake back to rest
    if d <= length:
        return 2.0 * t_acc(v) + (length - d) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = (lo + hi) / 2
        if mid * t_acc(mid) > length:
            hi = mid
        else:
            lo = mid
    return 2.0 * t_acc((lo + hi) / 2)
