"""The hardware cell's clock: control time, one control period per tick, with the wall clock beside it.

The tree samples its trajectories at "now", and the safety monitor divides the change between two joint
readings by the change in "now". On the real cell both must follow the setpoints, not the wall clock:

- after a stall (a slow look, a busy machine) a trajectory sampled on the wall clock would jump ahead by the
  stall and send the arm a step longer than our shaping allows; on control time the motion resumes where it
  was, a little later, never faster;
- each tick measures with the reading taken just before its previous setpoint went out
  (:meth:`arrc_bt.hardware.stream.ServoStream.wait_tick`), i.e. one setpoint step per tick, so the step divided
  by one period is the speed the shaping commanded plus whatever the arm did on its own. Dividing by
  wall-clock reading intervals instead would turn every irregular tick into a false speed (measured: 30 %).

The servo stream never sends two setpoints less than 0.95 periods apart, so the arm's wall-clock speed is at
most 5 % above what the monitor measures. :meth:`ControlClock.wall` is the elapsed wall time; the difference
(:attr:`ControlClock.lag_s`) is how far stalls set the run back. Without a stream (a dry run)
:meth:`ControlClock.sleep_to_next` sleeps to absolute deadlines, so the rate does not drift.
"""

from __future__ import annotations

import time


class ControlClock:
    """Seconds of control time since the cell opened. Implements :class:`arrc_bt.ports.Clock`."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()
        self._t = 0.0
        self._next: float | None = None
        self.overruns = 0

    def now(self) -> float:
        return self._t

    def tick(self, dt: float) -> None:
        """One tick on."""
        self._t += dt

    def wall(self) -> float:
        """Wall-clock seconds since the cell opened."""
        return time.monotonic() - self._t0

    @property
    def lag_s(self) -> float:
        """How far control time is behind the wall clock (stalls)."""
        return self.wall() - self._t

    def sleep_to_next(self, period_s: float) -> None:
        """Sleep until the next period boundary (``period_s`` after the previous one)."""
        now = time.monotonic()
        self._next = (now if self._next is None else self._next) + period_s
        delay = self._next - now
        if delay < -period_s:
            self.overruns += 1
            self._next = now
            return
        if delay > 0:
            time.sleep(delay)
