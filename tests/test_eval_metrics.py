"""The eval's statistics against values computed by hand or published (Wilson; exact McNemar; percentiles)."""

from __future__ import annotations

import math

import pytest

from arrc_bt.eval.metrics import Rate, distribution, mcnemar_exact, paired, percentile, rate, wilson


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [
    (8, 10, 0.4902, 0.9433),        # the paper's 80 % over 10 trials: about 45 points wide
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (97, 100, 0.9154, 0.9897),
    (1, 2, 0.0945, 0.9055),
])
def test_wilson_matches_known_intervals(k, n, lo, hi):
    got = wilson(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-4)


def test_wilson_refuses_impossible_counts():
    for k, n in ((1, 0), (-1, 5), (6, 5)):
        with pytest.raises(ValueError, match="successes"):
            wilson(k, n)


@pytest.mark.parametrize(("wins", "losses", "p"), [
    (0, 0, 1.0),
    (5, 5, 1.0),
    (1, 7, 2 * (1 + 8) / 256),              # 2 * P[Bin(8, 1/2) <= 1]
    (0, 6, 2 / 64),
    (10, 0, 2 / 1024),
    (3, 12, 2 * sum(math.comb(15, i) for i in range(4)) / 2 ** 15),
])
def test_mcnemar_exact_is_the_two_sided_binomial_on_discordant_pairs(wins, losses, p):
    assert mcnemar_exact(wins, losses) == pytest.approx(p, rel=1e-12)
    assert mcnemar_exact(losses, wins) == pytest.approx(p, rel=1e-12)


def test_paired_counts_only_trials_both_conditions_ran():
    a = {"t1": True, "t2": True, "t3": False, "t4": False, "t5": True}
    b = {"t1": True, "t2": False, "t3": True, "t4": False, "t6": False}
    p = paired("A", a, "B", b)
    assert (p.pairs, p.both, p.wins, p.losses, p.neither) == (4, 1, 1, 1, 1)
    assert p.p_value == 1.0


def test_percentiles_and_distribution():
    xs = [1.0, 2.0, 3.0, 4.0, 5.0]
    assert percentile(xs, 50) == 3.0
    assert percentile(xs, 95) == pytest.approx(4.8)
    assert percentile([], 50) is None
    d = distribution([2.0, None, 4.0])
    assert d == {"n": 2, "median": 3.0, "p95": 3.9, "mean": 3.0, "max": 4.0}
    assert distribution([None]) == {"n": 0}


def test_rate_ignores_unmeasured_trials():
    r = rate([True, None, False, True])
    assert (r.successes, r.n) == (2, 3)
    assert Rate(0, 0).text() == "n/a"
    assert r.to_json()["ci95"] == [round(v, 4) for v in wilson(2, 3)]
