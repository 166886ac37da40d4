"""Means with bootstrap confidence intervals over seeds, paired differences, verdicts.

Seeds are the unit of replication: each seed's run is one observation of a measure. With
common random numbers a placement and the reference share their seed's arrivals and
vehicle draws, so the difference is taken per seed (paired) and then resampled.
The bootstrap uses a fixed generator: the same values always give the same interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BETTER, WORSE, NO_DIFFERENCE, UNDETERMINED = ("better", "worse", "no detectable difference",
                                              "undetermined")
"""Verdicts of a placement against the reference on one measure."""


@dataclass(frozen=True)
class BootstrapConfig:
    """Percentile bootstrap of a mean."""

    resamples: int = 10_000
    """Bootstrap resamples."""
    level: float = 0.95
    """Confidence level of the interval."""
    seed: int = 20240917
    """Seed of the resampling generator (fixed: intervals are reproducible)."""

    def __post_init__(self):
        if self.resamples < 100 or not 0 < self.level < 1:
            raise ValueError(f"bootstrap needs >= 100 resamples and a level in (0, 1): {self}")


@dataclass(frozen=True)
class Estimate:
    """A mean over seeds and its confidence interval (NaN bounds below 2 values)."""

    mean: float
    lo: float
    hi: float
    n: int


def mean_ci(values, cfg: BootstrapConfig = BootstrapConfig()) -> Estimate:
    """Mean of the finite values and its percentile-bootstrap interval."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    if len(x) == 1:
        return Estimate(float(x[0]), math.nan, math.nan, 1)
    rng = np.random.default_rng(cfg.seed)
    means = x[rng.integers(0, len(x), size=(cfg.resamples, len(x)))].mean(axis=1)
    alpha = (1.0 - cfg.level) / 2.0
    lo, hi = np.quantile(means, [alpha, 1.0 - alpha])
    return Estimate(float(x.mean()), float(lo), float(hi), len(x))


def paired_difference(values, reference, cfg: BootstrapConfig = BootstrapConfig()) -> Estimate:
    """Mean of values − reference over the pairs where both are finite, with its interval."""
    a, b = np.asarray(values, dtype=float), np.asarray(reference, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired values differ in shape: {a.shape} vs {b.shape}")
    return mean_ci(a - b, cfg)


def verdict(diff: Estimate, lower_is_better: bool | None) -> str:
    """Better or worse when the interval of the difference excludes 0, else no detectable
    difference; undetermined without an interval; for a measure without a better direction,
    'higher' or 'lower'."""
    if math.isnan(diff.lo) or math.isnan(diff.hi):
        return UNDETERMINED
    if diff.lo <= 0.0 <= diff.hi:
        return NO_DIFFERENCE
    lower = diff.hi < 0.0
    if lower_is_better is None:
        return "lower" if lower else "higher"
    return BETTER if lower == lower_is_better else WORSE
