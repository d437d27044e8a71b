"""SIGTERM and SIGHUP stop a run the way Ctrl-C does: the arm holds, the record is finished as ``interrupted``.

A service manager, a closed terminal or ``kill`` end a process with SIGTERM or SIGHUP; by default Python
dies at once, leaving the arm mid-move and the record without a summary. Here the first such signal:

* while the tree is ticking, requests a stop through the runner's :class:`~arrc_bt.runner.StopRequest`
  (checked before every tick, so the stop lands within one control period and the runner stops the tree and
  holds the arm, exactly as on Ctrl-C);
* before ticking starts (loading, planning), raises ``KeyboardInterrupt``, the path Ctrl-C takes there;
* after ticking ended (judging, writing the summary), only records the request, so the record is finished.

Later signals are ignored while the first is handled, so a second ``kill`` cannot cut the summary short.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from typing import Any

from arrc_bt.runner import StopRequest

#: The signals that mean "stop", besides SIGINT (which Python already turns into KeyboardInterrupt).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


class SignalStop(StopRequest):
    """A stop request that knows whether the runner is polling it (the tree is ticking)."""

    def __init__(self) -> None:
        super().__init__()
        self.polled = False          # set once the runner has checked it: from then on it takes stops itself
        self.signal_name = ""

    def is_set(self) -> bool:
        self.polled = True
        return super().is_set()

    def on_signal(self, signum: int, frame: Any) -> None:
        """The handler: the first signal stops the run, the later ones are ignored."""
        if super().is_set():
            return
        self.signal_name = signal.Signals(signum).name
        self.request(f"stopped by {self.signal_name}")
        if not self.polled:
            raise KeyboardInterrupt(self.reason)


@contextlib.contextmanager
def stop_on_signals(stop: SignalStop) -> Iterator[SignalStop]:
    """Route SIGTERM and SIGHUP to ``stop`` for the duration (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.signal(s, stop.on_signal) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
