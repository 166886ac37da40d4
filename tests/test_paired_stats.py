"""Statistics of the zone-placement study: t intervals, sign-flip test, Holm, verdicts, power."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from atd3_sumo.paired_stats import (
    BETTER,
    NO_DIFFERENCE,
    UNDETERMINED,
    WORSE,
    Estimate,
    StatsConfig,
    holm,
    mean_ci,
    paired_difference,
    seeds_for_power,
    sign_flip_p,
    verdict,
)


def test_t_interval_by_hand():
    e = mean_ci([1.0, 2.0, 3.0, 4.0])
    # sd = sqrt(5/3); half-width = t_{0.975,3} * sd / 2 = 3.182446 * 1.290994 / 2
    assert (e.mean, e.n) == (2.5, 4)
    assert e.sd == pytest.approx(1.290994, abs=1e-6)
    assert e.hi - e.mean == pytest.approx(2.054260, abs=1e-6)
    assert e.mean - e.lo == pytest.approx(2.054260, abs=1e-6)
    # t = 2.5 / (sd / 2) = 3.872983 on 3 df
    assert e.p == pytest.approx(0.030466, abs=1e-6)
    narrow = mean_ci([1.0, 2.0, 3.0, 4.0], StatsConfig(level=0.5))
    assert narrow.lo > e.lo and narrow.hi < e.hi
    x = np.random.default_rng(0).normal(3.0, 2.0, size=7)  # against scipy's own
    e = mean_ci(x, StatsConfig(level=0.9))
    lo, hi = stats.t.interval(0.9, 6, loc=x.mean(), scale=stats.sem(x))
    assert (e.lo, e.hi) == (pytest.approx(lo), pytest.approx(hi))
    assert e.p == pytest.approx(stats.ttest_1samp(x, 0.0).pvalue)


def test_mean_ci_nan_few_values_and_no_spread():
    assert mean_ci([1.0, np.nan, 3.0, np.inf]) == mean_ci([1.0, 3.0])  # non-finite dropped
    empty = mean_ci([np.nan])
    assert empty.n == 0 and all(math.isnan(v) for v in (empty.mean, empty.lo, empty.sd, empty.p))
    single = mean_ci([3.0])
    assert (single.mean, single.n) == (3.0, 1)
    assert all(math.isnan(v) for v in (single.lo, single.hi, single.sd, single.p))
    flat = mean_ci([2.0, 2.0, np.nan])
    assert (flat.lo, flat.hi, flat.sd, flat.p) == (2.0, 2.0, 0.0, 0.0)
    assert mean_ci([0.0, 0.0]).p == 1.0


def test_estimate_keeps_four_positional_fields():
    e = Estimate(1.0, 0.5, 1.5, 0)  # how the report rebuilds one from its table
    assert math.isnan(e.sd) and math.isnan(e.p)


def _by_enumeration(ints) -> float:
    """Sign-flip p over integer differences, exactly (no floating point ties)."""
    observed = abs(sum(ints))
    patterns = list(itertools.product((1, -1), repeat=len(ints)))
    return sum(abs(sum(s * d for s, d in zip(signs, ints, strict=True))) >= observed
               for signs in patterns) / len(patterns)


def test_sign_flip_exact_by_hand():
    # [1, 2, 3]: pattern sums ±6, ±0, ±4, ±2 (|means| 2, 0, 4/3, 2/3): only ±6 reach 6
    assert sign_flip_p([1.0, 2.0, 3.0]) == 2 / 8
    # [1, -2, 3]: observed sum 2; |sums| 6, 0, 2, 4 twice each: 6 of 8 reach 2
    assert sign_flip_p([1.0, -2.0, 3.0]) == 6 / 8
    assert sign_flip_p([1.0, 2.0, 3.0, 4.0, 5.0]) == 2 / 32
    assert sign_flip_p([-1.0, -2.0, -3.0, -4.0, -5.0]) == 2 / 32
    assert sign_flip_p([4.0]) == 1.0
    assert sign_flip_p([0.0, 0.0, 0.0]) == 1.0
    assert math.isnan(sign_flip_p([np.nan]))
    rng = np.random.default_rng(3)
    ints = [int(v) for v in rng.integers(-9, 10, size=9)]
    assert sign_flip_p(np.array(ints, dtype=float)) == _by_enumeration(ints)


@pytest.mark.parametrize("tenths", [[8, -4, 6, 3, -9], [-8, -4, 0, -1, -2],
                                    [6, 4, -5, 5, -9, 1]])
def test_sign_flip_float_ties(tenths):
    # in tenths, patterns that tie exactly differ by rounding (without the tolerance the
    # second case even misses its own observed pattern and gives p = 0)
    assert sign_flip_p(np.array(tenths) / 10.0) == _by_enumeration(tenths)


def test_sign_flip_monte_carlo_reproducible_and_close_to_exact():
    d = np.random.default_rng(1).normal(0.5, 1.0, size=12)
    exact = sign_flip_p(d)
    assert exact * 2**12 == pytest.approx(round(exact * 2**12))  # a count of 4096 patterns
    drawn = StatsConfig(exact_max_n=11, resamples=50_000)
    p = sign_flip_p(d, drawn)
    assert p == sign_flip_p(d, drawn)  # fixed generator
    assert p != exact and p == pytest.approx(exact, abs=4 * math.sqrt(exact / 50_000) + 1e-4)
    assert p * (1 + 50_000) == pytest.approx(round(p * (1 + 50_000)))  # (1 + hits) / (1 + draws)
    assert sign_flip_p(d, StatsConfig(exact_max_n=11, resamples=50_000, seed=7)) != p
    assert sign_flip_p(np.full(30, 1.0)) == 1 / (1 + 100_000)  # only the observed pattern


def test_paired_difference():
    ref = np.array([10.0, 12.0, 11.0, 13.0, np.nan])
    d = paired_difference(ref + np.array([1.0, 2.0, 3.0, 4.0, 0.0]), ref)
    assert (d.n, d.mean) == (4, 2.5)
    assert d.hi - d.mean == pytest.approx(2.054260, abs=1e-6)  # the same t interval as above
    assert d.p == 2 / 16  # sign flip, not the t-test's 0.0305
    assert paired_difference([1.0, np.inf, 3.0], [0.0, 1.0, np.nan]).n == 1
    with pytest.raises(ValueError, match="differ in shape"):
        paired_difference([1.0, 2.0], [1.0])


def test_paired_t_interval_coverage():
    rng = np.random.default_rng(20240917)
    true = 0.7
    covered = 0
    for _ in range(2000):
        ref = rng.normal(5.0, 1.0, size=10)
        d = paired_difference(ref + true + rng.normal(0.0, 1.0, size=10), ref)
        covered += d.lo <= true <= d.hi
    assert 0.93 <= covered / 2000 <= 0.97


def test_holm_textbook():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03, 0.005]), [0.03, 0.06, 0.06, 0.02])
    # NaN stays and does not count in m: m = 2 here
    np.testing.assert_allclose(holm([np.nan, 0.01, 0.04, np.nan]), [np.nan, 0.02, 0.04, np.nan])
    np.testing.assert_allclose(holm([0.5, 0.6, 0.9]), [1.0, 1.0, 1.0])  # capped at 1
    assert holm([]).shape == (0,)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        holm([0.1, 1.5])


def _diff(lo: float, hi: float) -> Estimate:
    return Estimate((lo + hi) / 2, lo, hi, 10)


def test_verdicts():
    up = _diff(0.5, 1.5)
    assert verdict(up, lower_is_better=True) == WORSE
    assert verdict(up, lower_is_better=False) == BETTER
    assert verdict(up, lower_is_better=None) == "higher"
    assert verdict(_diff(-2.0, -1.0), lower_is_better=None) == "lower"
    assert verdict(_diff(-1.0, 1.0), True) == NO_DIFFERENCE
    assert verdict(mean_ci([1.0]), True) == UNDETERMINED
    # with an adjusted p the interval must exclude 0 and p < alpha = 1 - level
    assert verdict(up, True, p_adjusted=0.01) == WORSE
    assert verdict(up, True, p_adjusted=0.05) == NO_DIFFERENCE
    assert verdict(up, True, p_adjusted=0.08, cfg=StatsConfig(level=0.9)) == WORSE
    assert verdict(_diff(-1.0, 1.0), True, p_adjusted=0.001) == NO_DIFFERENCE
    assert verdict(up, True, p_adjusted=math.nan) == UNDETERMINED


def test_seeds_for_power():
    # d = 1, alpha 0.05, power 0.8: power 0.748 with 9 pairs, 0.803 with 10
    assert seeds_for_power(1.0, 1.0) == 10
    assert seeds_for_power(1.0, -1.0) == 10  # two-sided: only the size counts
    assert seeds_for_power(2.0, 1.0) == 34  # d = 0.5
    assert seeds_for_power(1.0, 1.0, StatsConfig(power=0.9)) == 13
    assert seeds_for_power(1.0, 0.01) is None  # ~78 500 seeds, past the search
    for sd, effect in [(0.0, 1.0), (math.nan, 1.0), (-1.0, 1.0), (1.0, 0.0), (1.0, math.inf)]:
        assert seeds_for_power(sd, effect) is None


@pytest.mark.parametrize("kwargs", [{"level": 1.0}, {"level": 0.0}, {"exact_max_n": 0},
                                    {"exact_max_n": 40}, {"resamples": 10}, {"seed": -1},
                                    {"power": 1.0}, {"power_effect": 0.0},
                                    {"power_effect": math.nan}])
def test_config_rejects(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        StatsConfig(**kwargs)
