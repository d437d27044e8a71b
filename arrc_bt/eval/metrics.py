"""The statistics of an evaluation: rates with Wilson intervals, paired comparisons, distributions.

Why these: with tens of trials a bare percentage says little (10 trials give a 95 % interval about 28 points
wide), so every rate is reported with its Wilson score interval, which behaves at 0 % and 100 % where the normal
approximation does not. Conditions run on the same scenes and seeds, so two conditions are compared trial by
trial: the discordant pairs (one succeeded, the other failed) decide, and the exact McNemar test is the two-sided
binomial test on them (no continuity fudge, exact at any count).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Rate:
    """``successes`` of ``n`` with the Wilson 95 % interval."""

    successes: int
    n: int

    @property
    def value(self) -> float | None:
        return self.successes / self.n if self.n else None

    @property
    def interval(self) -> tuple[float, float] | None:
        return wilson(self.successes, self.n) if self.n else None

    def to_json(self) -> dict[str, Any]:
        lo_hi = self.interval
        return {"successes": self.successes, "n": self.n,
                "rate": None if self.value is None else round(self.value, 4),
                "ci95": None if lo_hi is None else [round(lo_hi[0], 4), round(lo_hi[1], 4)]}

    def text(self) -> str:
        if not self.n:
            return "n/a"
        lo, hi = wilson(self.successes, self.n)
        pct = 100 * self.successes / self.n
        return f"{pct:.1f} % ({self.successes}/{self.n}; 95 % CI {100 * lo:.1f}–{100 * hi:.1f})"


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion.

    Raises:
        ValueError: ``n`` < 1 or ``successes`` outside [0, n].
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"wilson: need 0 <= successes <= n and n >= 1, got {successes}/{n}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def mcnemar_exact(wins: int, losses: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pairs (``wins``: only A succeeded, ``losses``: only B).

    Under the null each discordant pair is a fair coin: p = min(1, 2 * P[Binomial(w + l, 1/2) <= min(w, l)]).
    """
    n = wins + losses
    if n == 0:
        return 1.0
    k = min(wins, losses)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


@dataclass(frozen=True)
class Paired:
    """Condition A against B over the trials both ran (matched by trial key)."""

    a: str
    b: str
    pairs: int
    both: int
    wins: int          # A succeeded, B failed
    losses: int        # A failed, B succeeded
    neither: int

    @property
    def p_value(self) -> float:
        return mcnemar_exact(self.wins, self.losses)

    def to_json(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "pairs": self.pairs, "both": self.both, "wins": self.wins,
                "losses": self.losses, "neither": self.neither, "mcnemar_p": round(self.p_value, 6)}


def paired(a_name: str, a: Mapping[str, bool], b_name: str, b: Mapping[str, bool]) -> Paired:
    """Pair two conditions' outcomes by trial key (only keys both have count)."""
    keys = sorted(set(a) & set(b))
    both = sum(1 for k in keys if a[k] and b[k])
    wins = sum(1 for k in keys if a[k] and not b[k])
    losses = sum(1 for k in keys if b[k] and not a[k])
    return Paired(a_name, b_name, len(keys), both, wins, losses, len(keys) - both - wins - losses)


def percentile(values: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile (0..100) by linear interpolation between order statistics; None when empty."""
    xs = sorted(float(v) for v in values)
    if not xs:
        return None
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def distribution(values: Iterable[float | None]) -> dict[str, Any]:
    """n, median, p95, mean and max of the values that are not None (rounded for the report)."""
    xs = [float(v) for v in values if v is not None]
    if not xs:
        return {"n": 0}
    r = lambda v: None if v is None else round(v, 3)  # noqa: E731
    return {"n": len(xs), "median": r(percentile(xs, 50)), "p95": r(percentile(xs, 95)),
            "mean": r(sum(xs) / len(xs)), "max": r(max(xs))}


def rate(flags: Iterable[bool | None]) -> Rate:
    """The rate of True among the flags that are not None (None: not measured in that trial)."""
    vals = [bool(f) for f in flags if f is not None]
    return Rate(sum(vals), len(vals))
