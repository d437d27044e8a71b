"""The servo stream: one joint setpoint to the controller every control period, from a thread of its own.

In servo mode (xArm mode 1) the controller follows each setpoint at once and ignores speed arguments, so a
steady stream of our ruckig-shaped setpoints *is* the motion. The tree cannot promise that steadiness: a look
(capture, AprilTag detection) takes longer than a period. So the stream owns the wire: the tree only leaves
its latest setpoint in a slot (:meth:`ServoStream.command`), and every period the stream reads the joints
and sends whatever is there (the held setpoint when the tree is busy looking). The cell's ``advance`` waits
for the send (:meth:`ServoStream.wait_tick`), which paces the tree to the stream instead of the stream to
the tree, and hands each tick the joint reading to measure with.

A send or read that fails is a fault (the message names the call, the SDK code and the controller's error);
reply timeouts are tolerated for ``silent_after_s`` in a row. After a fault nothing more is sent.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import numpy as np

log = logging.getLogger(__name__)

#: The shortest time between two sends, in periods: a late send is not followed by a quick one (in servo mode
#: the arm would then cover two steps in little more than the time of one, faster than our shaping allows).
MIN_SPACING = 0.95

#: While the arm moves, how long past its time a send waits for the tree's next setpoint (in periods) before
#: it resends the last one: a tick a little late then costs a slightly longer period, not a held step (which
#: the arm would spend catching up its lag, then lag again: a hold-and-go the monitor measures as speed).
GRACE = 0.5

#: ``send(q) -> code`` and ``read() -> (code, q)``: one SDK call each (0 = ok).
Send = Callable[[np.ndarray], int]
Read = Callable[[], tuple[int, np.ndarray]]


class ServoStream:
    """Sends the latest setpoint every ``period_s`` and keeps the latest joint reading.

    Args:
        send, read: the two SDK calls of a period.
        period_s: the control period.
        q0: the joints at start (the first setpoint: hold).
        explain: ``explain(call, code) -> str`` the fault text for a failed call.
        health: called each period; returns a fault text when something outside the calls is wrong
            (the report stream gone, a controller error reported), else None.
        silent_after_s: how long replies may time out (SDK code 3) in a row before the controller counts as
            silent: a busy machine can hold a reply back for a while, a dead controller holds it for good.
    """

    def __init__(self, send: Send, read: Read, period_s: float, q0: np.ndarray,
                 explain: Callable[[str, int], str], health: Callable[[], str | None] = lambda: None,
                 silent_after_s: float = 2.0):
        self._send, self._read, self._explain, self._health = send, read, explain, health
        self.period = float(period_s)
        self.silent_after_s = float(silent_after_s)
        self._lock = threading.Condition()
        self._target = np.asarray(q0, dtype=float).copy()
        self._measured = self._target.copy()
        self._fault: str | None = None
        self._missed = 0
        self._missing_since: float | None = None
        self._paused = False
        self.cycles = 0
        self.read_at: float | None = None        # monotonic time of the last good joint reading
        self._target_seq = self._sent_seq = 0     # setpoints commanded / the latest one sent
        self._last_send = time.monotonic()
        self._step_reading: tuple[np.ndarray, float | None] = (self._target.copy(), None)
        self._tick_seq = 0
        self._held_seq = 0                        # the last setpoint that was sent more than once
        self.sent_at: list[float] = []           # monotonic time of each send (the stream's own view)
        self._run = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------------------------ the arm's side

    def command(self, q: np.ndarray) -> None:
        with self._lock:
            if self._fault is None:
                self._target = np.asarray(q, dtype=float).copy()
                self._target_seq += 1
                self._lock.notify_all()

    def hold(self) -> None:
        """Setpoint := the last measured joints."""
        with self._lock:
            self._target = self._measured.copy()

    def measured(self) -> np.ndarray:
        with self._lock:
            return self._measured.copy()

    @property
    def fault(self) -> str | None:
        return self._fault

    def set_fault(self, reason: str) -> None:
        with self._lock:
            if self._fault is None:
                log.warning("xArm servo stream stopped: %s", reason)
                self._fault = reason
            self._lock.notify_all()

    def reset(self, q: np.ndarray) -> None:
        """After a recovery: no fault, hold at ``q``."""
        with self._lock:
            self._fault, self._missed, self._missing_since = None, 0, None
            self._target = np.asarray(q, dtype=float).copy()
            self._measured = self._target.copy()

    def pause(self, on: bool) -> None:
        """Stop (or resume) using the wire, e.g. while a recovery sequence talks to the controller."""
        with self._lock:
            self._paused = on

    def wait_tick(self, timeout: float) -> tuple[np.ndarray, float] | None:
        """Wait for this tick's setpoint to go out; return the joint reading the tick should measure with.

        After a tick that commanded a new setpoint: the reading taken just before that setpoint's first send
        (where the previous setpoint brought the arm). After a tick that commanded nothing: the next
        period's reading. Successive ticks thus see the arm one setpoint further each time, whether a tick
        was late or not, which is what the safety monitor's finite differences need. None on timeout or fault.
        """
        with self._lock:
            start, want = self.cycles, self._target_seq
            if want > self._tick_seq:
                self._tick_seq = want
                ok = self._lock.wait_for(lambda: self._sent_seq >= want or self._fault is not None, timeout)
                reading = self._step_reading
            else:
                ok = self._lock.wait_for(lambda: self.cycles > start or self._fault is not None, timeout)
                reading = (self._measured, self.read_at)
            if not ok or self._fault is not None or reading[1] is None:
                return None
            return reading[0].copy(), float(reading[1])

    # ------------------------------------------------------------------------------------------ the loop

    def start(self) -> ServoStream:
        self._run.set()
        self._thread = threading.Thread(target=self._loop, name="xarm-servo-stream", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._run.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            self._lock.notify_all()

    def _loop(self) -> None:
        next_t = time.monotonic()
        while self._run.is_set():
            with self._lock:
                active = self._fault is None and not self._paused
                if active and self._sent_seq > self._held_seq:       # moving: give a late tick a moment
                    self._lock.wait_for(lambda: self._target_seq > self._sent_seq, GRACE * self.period)
            if active:
                self._cycle()
            with self._lock:
                self.cycles += 1
                self._lock.notify_all()
            next_t = max(next_t + self.period, self._last_send + MIN_SPACING * self.period)
            time.sleep(max(0.0, next_t - time.monotonic()))

    def _cycle(self) -> None:
        """Read the joints, then send the latest setpoint (the reading is where the last setpoint brought the arm)."""
        code, q = self._read()
        if not self._ok("get_servo_angle", code):
            return
        with self._lock:
            self._measured = np.asarray(q, dtype=float)[:6].copy()
            self.read_at = time.monotonic()
            target, seq = self._target.copy(), self._target_seq
        problem = self._health()
        if problem:
            self.set_fault(problem)
            return
        with self._lock:                          # released to the tree as the send goes out, not after its
            if seq != self._sent_seq:             # reply: the tick gets the whole period (a failed send is a
                self._step_reading = (self._measured.copy(), self.read_at)     # fault, which it then sees)
            else:
                self._held_seq = seq              # the same one again: holding (or the tree is late)
            self._sent_seq = seq
            self._last_send = time.monotonic()
            self._lock.notify_all()
        self.sent_at.append(self._last_send)
        self._ok("set_servo_angle_j", self._send(target))

    def _ok(self, call: str, code: int) -> bool:
        if code == 0:
            self._missed, self._missing_since = 0, None
            return True
        if code == 3:                            # no reply in time: tolerated for silent_after_s
            now = time.monotonic()
            self._missed += 1
            if self._missing_since is None:
                self._missing_since = now
            if now - self._missing_since < self.silent_after_s:
                return False
            self.set_fault(f"the controller stopped answering: {self._explain(call, code)} for "
                           f"{now - self._missing_since:.1f} s ({self._missed} calls in a row)")
            return False
        self.set_fault(self._explain(call, code))
        return False
