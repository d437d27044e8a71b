"""The pacer holds a simulated run to the wall clock (``arrc serve``, ``arrc run --pace``/``--gui``).

The wall clock is a fake here (``time.perf_counter`` and ``time.sleep`` patched in the runner module), so the
tests check what the pacer asks for, not how long a busy machine took to honour it.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from arrc_bt import runner as runner_module
from arrc_bt.ports import ManualClock
from arrc_bt.runner import Pacer


class FakeWall:
    def __init__(self) -> None:
        self.t, self.slept = 100.0, []

    def perf_counter(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


@pytest.fixture
def wall(monkeypatch: pytest.MonkeyPatch) -> FakeWall:
    w = FakeWall()
    monkeypatch.setattr(runner_module, "time", SimpleNamespace(perf_counter=w.perf_counter, sleep=w.sleep))
    return w


def _runner(clock: ManualClock) -> SimpleNamespace:
    return SimpleNamespace(context=SimpleNamespace(clock=clock))


def test_a_fast_twin_is_held_to_the_pace(wall: FakeWall) -> None:
    clock, pace = ManualClock(), Pacer(2.0)
    r = _runner(clock)
    pace(r)                                        # the first tick anchors the pace
    for _ in range(50):
        clock.advance(0.02)                        # a tick of simulated time that took the machine 1 ms
        wall.t += 0.001
        pace(r)
    assert wall.t - 100.0 == pytest.approx(50 * 0.02 / 2.0)      # 1 simulated second in 0.5 wall seconds
    assert all(s == pytest.approx(0.009) for s in wall.slept)


def test_after_a_long_hold_it_takes_the_pace_from_there_instead_of_rushing(wall: FakeWall) -> None:
    clock, pace = ManualClock(), Pacer(1.0)
    r = _runner(clock)
    pace(r)
    clock.advance(0.02)
    wall.t += 5.0                                  # a confirmation held the tick for five seconds
    pace(r)
    assert wall.slept == []
    for _ in range(10):
        clock.advance(0.02)
        pace(r)
    assert wall.slept == pytest.approx([0.02] * 10)           # real time again, not a burst to make up 5 s


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan")])
def test_a_pace_that_is_not_positive_is_refused(rate: float) -> None:
    with pytest.raises(ValueError, match="must be > 0"):
        Pacer(rate)
