"""Means over seeds with Student-t intervals, paired differences with an exact sign-flip
test, Holm adjustment across tests, verdicts and the seeds a study needs for power.

Seeds (in a zone study) or drivers (in an evaluation) are the unit of replication: each
seed's run is one observation of a measure. With
common random numbers a placement and the reference share their seed's arrivals and
vehicle draws, so the difference is taken per seed (paired). A study has ~10 seeds, where
a percentile bootstrap of the mean under-covers (about 0.91 for a nominal 0.95), so the
intervals are Student-t intervals. The p-value of a paired difference comes from the
sign-flip permutation test, which assumes only that each seed's difference is symmetric
about 0 under "no difference", not that it is normal; with n pairs its smallest possible
two-sided p is 2 / 2^n (0.0625 for 5 seeds, 0.002 for 10).

Everything is deterministic: the sign-flip test enumerates all patterns up to
``StatsConfig.exact_max_n`` pairs and otherwise draws them from a generator of fixed seed.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
from scipy import special, stats

BETTER, WORSE, NO_DIFFERENCE, UNDETERMINED = ("better", "worse", "no detectable difference",
                                              "undetermined")
"""Verdicts of a placement against the reference on one measure."""

POWER_MAX_N = 10_000
"""``seeds_for_power`` gives up (returns None) beyond this many seeds."""

_EXACT_CAP = 24
"""Largest ``exact_max_n`` accepted: 2^24 patterns already take seconds."""

_BLOCK = 1 << 16
"""Sign patterns evaluated per block (bounds memory to ~block × n floats)."""

_TIE_RTOL = 1e-10
"""Relative to the sum of |differences|: pattern sums this close to the observed one are
ties (summation order differs between patterns, so exact ties can differ by rounding)."""


@dataclass(frozen=True)
class StatsConfig:
    """Intervals, the sign-flip test and the power calculation of a study."""

    level: float = 0.95
    """Confidence level of the intervals; the tests' alpha is ``1 - level``."""
    exact_max_n: int = 16
    """Up to this many pairs the sign-flip test enumerates all 2^n sign patterns; above,
    it draws ``resamples`` random patterns."""
    resamples: int = 100_000
    """Random sign patterns of the Monte-Carlo sign-flip test."""
    seed: int = 20240917
    """Seed of the generator of the drawn patterns (fixed: p-values are reproducible)."""
    power: float = 0.8
    """Power the seed count of ``seeds_for_power`` is sized for."""
    power_effect: float = 0.2
    """Relative change (fraction of the reference mean) the power line is about."""

    def __post_init__(self):
        if not 0.0 < self.level < 1.0:
            raise ValueError(f"level must lie in (0, 1): {self.level}")
        if not 1 <= self.exact_max_n <= _EXACT_CAP:
            raise ValueError(f"exact_max_n must lie in [1, {_EXACT_CAP}]: {self.exact_max_n}")
        if self.resamples < 1000:
            raise ValueError(f"resamples must be >= 1000: {self.resamples}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative: {self.seed}")
        if not 0.0 < self.power < 1.0:
            raise ValueError(f"power must lie in (0, 1): {self.power}")
        if not (math.isfinite(self.power_effect) and self.power_effect > 0.0):
            raise ValueError(f"power_effect must be finite and > 0: {self.power_effect}")

    @property
    def alpha(self) -> float:
        """Two-sided significance level of the tests, ``1 - level``."""
        # rounded: 1 - 0.95 is 0.050000000000000044, which would count p = 0.05 as significant
        return round(1.0 - self.level, 12)


@dataclass(frozen=True)
class Estimate:
    """A mean over seeds (in the measure's units) with its confidence interval.

    ``lo``, ``hi`` and ``sd`` are NaN below 2 values, ``mean`` is NaN with none. ``p`` is
    the two-sided p-value of "the true mean is 0": the one-sample t-test for
    ``mean_ci``, the sign-flip test for ``paired_difference``; NaN when not computed.
    """

    mean: float
    lo: float
    hi: float
    n: int
    sd: float = math.nan
    """Sample standard deviation (ddof 1) of the values."""
    p: float = math.nan
    """Two-sided p-value of "the true mean is 0"."""


def _finite(values) -> np.ndarray:
    x = np.asarray(values, dtype=float).ravel()
    return x[np.isfinite(x)]


def _t_estimate(x: np.ndarray, level: float) -> Estimate:
    """Mean, Student-t interval, SD and one-sample t-test p of finite values ``x``."""
    n = len(x)
    if n == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    mean = float(x.mean())
    if n == 1:
        return Estimate(mean, math.nan, math.nan, 1)
    sd = float(x.std(ddof=1))
    if sd == 0.0:
        # no spread: the interval degenerates to the mean, and the test is decided
        return Estimate(mean, mean, mean, n, 0.0, 0.0 if mean != 0.0 else 1.0)
    se = sd / math.sqrt(n)
    # Student t quantile and CDF as the ufuncs behind scipy.stats.t, without its overhead
    half = float(special.stdtrit(n - 1, 0.5 + level / 2.0)) * se
    p = float(2.0 * special.stdtr(n - 1, -abs(mean) / se))
    return Estimate(mean, mean - half, mean + half, n, sd, p)


def mean_ci(values, cfg: StatsConfig = StatsConfig()) -> Estimate:
    """Mean of the finite values with its Student-t interval at ``cfg.level``; ``p`` is the
    one-sample t-test of mean == 0. Zero spread gives the interval [mean, mean] and p = 0
    (mean != 0) or 1 (mean == 0)."""
    return _t_estimate(_finite(values), cfg.level)


def _sign_blocks(n: int, cfg: StatsConfig) -> Iterator[np.ndarray]:
    """Blocks of ±1 sign patterns (rows) over n pairs: all 2^(n-1) patterns whose first
    sign is + when n <= exact_max_n (|sum| is symmetric under flipping every sign, so
    these count the same fraction as all 2^n), else ``cfg.resamples`` random ones."""
    if n <= cfg.exact_max_n:
        bits = np.arange(n - 1)  # bit k of a code is the sign of pair k + 1
        for start in range(0, 1 << (n - 1), _BLOCK):
            codes = np.arange(start, min(start + _BLOCK, 1 << (n - 1)))
            signs = 1.0 - 2.0 * ((codes[:, None] >> bits) & 1)
            yield np.hstack([np.ones((len(codes), 1)), signs])
        return
    rng = np.random.default_rng(cfg.seed)
    for start in range(0, cfg.resamples, _BLOCK):
        size = min(_BLOCK, cfg.resamples - start)
        yield rng.choice(np.array([-1.0, 1.0]), size=(size, n))


def sign_flip_p(diffs, cfg: StatsConfig = StatsConfig()) -> float:
    """Two-sided sign-flip permutation p-value of "the mean difference is 0", over the
    finite ``diffs``: the fraction of sign patterns whose |mean| is >= the observed |mean|
    (ties within a relative tolerance count), the observed pattern included. Exact up to
    ``cfg.exact_max_n`` values; above, (1 + hits) / (1 + resamples) over random patterns.
    NaN without values; 1 for a single value or all-zero differences."""
    d = _finite(diffs)
    if len(d) == 0:
        return math.nan
    # sums instead of means: n is the same for every pattern
    observed = abs(float(d.sum()))
    threshold = observed - _TIE_RTOL * float(np.abs(d).sum())
    hits = total = 0
    for signs in _sign_blocks(len(d), cfg):
        hits += int(np.count_nonzero(np.abs(signs @ d) >= threshold))
        total += len(signs)
    if len(d) <= cfg.exact_max_n:
        return hits / total
    return (1 + hits) / (1 + total)


def paired_difference(values, reference, cfg: StatsConfig = StatsConfig()) -> Estimate:
    """Mean of values − reference over the pairs where both are finite, with the paired
    t interval at ``cfg.level``; ``p`` is the sign-flip test (``sign_flip_p``).

    Raises ValueError when the two arrays differ in shape.
    """
    a, b = np.asarray(values, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired values differ in shape: {a.shape} vs {b.shape}")
    d = _finite(a - b)  # NaN or inf on either side drops the pair
    return replace(_t_estimate(d, cfg.level), p=sign_flip_p(d, cfg))


def holm(pvalues) -> np.ndarray:
    """Holm–Bonferroni adjusted p-values, in the input's order and shape: step-down over
    the m non-NaN p-values, made monotone and capped at 1. NaN entries stay NaN and do not
    count in m. Rejecting where adjusted p < alpha controls the family-wise error at alpha.

    Raises ValueError for a value outside [0, 1] other than NaN.
    """
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, math.nan)
    flat, keep = p.ravel(), ~np.isnan(p.ravel())
    if np.any((flat[keep] < 0.0) | (flat[keep] > 1.0)):
        raise ValueError(f"p-values must lie in [0, 1] or be NaN: {pvalues}")
    idx = np.flatnonzero(keep)
    order = idx[np.argsort(flat[idx], kind="stable")]
    m = len(order)
    adjusted = np.minimum(1.0, np.maximum.accumulate((m - np.arange(m)) * flat[order]))
    out.ravel()[order] = adjusted
    return out


def verdict(diff: Estimate, lower_is_better: bool | None, p_adjusted: float | None = None,
            cfg: StatsConfig = StatsConfig()) -> str:
    """Verdict on a paired difference (placement − reference).

    Better or worse when its interval excludes 0 and, if ``p_adjusted`` (e.g. the Holm
    adjusted p of the difference) is given, also ``p_adjusted < cfg.alpha``; otherwise no
    detectable difference. Undetermined without an interval or with a NaN ``p_adjusted``.
    For a measure without a better direction (``lower_is_better`` None), 'higher' or
    'lower' in place of better or worse.
    """
    if math.isnan(diff.lo) or math.isnan(diff.hi):
        return UNDETERMINED
    if p_adjusted is not None and math.isnan(p_adjusted):
        return UNDETERMINED
    if diff.lo <= 0.0 <= diff.hi or (p_adjusted is not None and p_adjusted >= cfg.alpha):
        return NO_DIFFERENCE
    lower = diff.hi < 0.0
    if lower_is_better is None:
        return "lower" if lower else "higher"
    return BETTER if lower == lower_is_better else WORSE


def seeds_for_power(sd_diff: float, effect: float,
                    cfg: StatsConfig = StatsConfig()) -> int | None:
    """Smallest number of seeds (pairs, >= 2) with which a two-sided paired t-test at
    ``cfg.alpha`` detects a true mean difference of ``effect`` (in the measure's units, e.g.
    ``cfg.power_effect`` × the reference mean; only its size matters) with probability
    ``cfg.power``, given the per-seed SD of the differences ``sd_diff`` (same units).

    Power from the noncentral t distribution. None when ``sd_diff`` is not finite and
    > 0, ``effect`` is not finite and non-zero, or more than ``POWER_MAX_N`` seeds are
    needed.
    """
    if not (math.isfinite(sd_diff) and sd_diff > 0.0 and math.isfinite(effect) and effect):
        return None
    # power grows with n: search the small counts a study has first, the rest only if needed
    for lo, hi in ((2, 128), (128, POWER_MAX_N + 1)):
        n = np.arange(lo, hi)
        crit = stats.t.ppf(1.0 - cfg.alpha / 2.0, n - 1)
        nc = abs(effect) / sd_diff * np.sqrt(n)
        power = stats.nct.sf(crit, n - 1, nc) + stats.nct.cdf(-crit, n - 1, nc)
        reached = np.flatnonzero(power >= cfg.power)
        if len(reached):
            return int(n[reached[0]])
    return None
