"""The training envelope: the range of observations a policy was trained on.

A learned driver is only as good as the data it saw. NGSIM I-80 and US-101 are congested
freeways (speeds under about 20 m/s); a driver asked to follow at 25 m/s extrapolates. Every
policy file carries the envelope of its training observations, and every deployment tests
each decision against it (:meth:`TrainingEnvelope.contains`), so that a user sees when the
learned driver is outside what it knows.

The envelope is per feature (speed, ΔV, gap; SI units, :data:`atd3_sumo.observation.FEATURES`):
the full range and a set of percentiles. A decision is *inside* when the newest observation
of its state lies within [low, high] for every feature, give or take a small margin, where
low and high are the ``bound_percentiles`` of the training observations (default 0.1 % and
99.9 %: a single outlier row does not widen what the driver "knows").
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from atd3_sumo.observation import FEATURES, N_FEATURES, make_observation

PERCENTILES = (0.1, 1.0, 5.0, 50.0, 95.0, 99.0, 99.9)
"""Percentiles stored per feature, %."""
BOUND_PERCENTILES = (0.1, 99.9)
"""Default (low, high) percentiles that bound the inside of the envelope, %."""


@dataclass(frozen=True)
class TrainingEnvelope:
    """Per-feature range and percentiles of the observations a policy was trained on."""

    minimum: tuple[float, float, float]
    """Smallest training value per feature (m/s, m/s, m)."""
    maximum: tuple[float, float, float]
    """Largest training value per feature (m/s, m/s, m)."""
    percentiles: dict[float, tuple[float, float, float]]
    """Percentile (%) -> value per feature, for :data:`PERCENTILES`."""
    bound_percentiles: tuple[float, float] = BOUND_PERCENTILES
    """(low, high) percentiles, %, that bound the inside of the envelope."""
    rows: int = 0
    """Observations the envelope was fitted on."""

    @classmethod
    def fit(cls, observations: np.ndarray,
            bound_percentiles: tuple[float, float] = BOUND_PERCENTILES) -> TrainingEnvelope:
        """Fit to observations of shape (..., 3); NaN rows are ignored."""
        flat = np.asarray(observations, dtype=np.float64).reshape(-1, N_FEATURES)
        flat = flat[np.isfinite(flat).all(axis=1)]
        if not len(flat):
            raise ValueError("cannot fit a training envelope to no finite observation")
        wanted = sorted(set(PERCENTILES) | set(bound_percentiles))
        values = np.percentile(flat, wanted, axis=0)
        return cls(
            minimum=_triple(flat.min(axis=0)),
            maximum=_triple(flat.max(axis=0)),
            percentiles={float(p): _triple(v) for p, v in zip(wanted, values, strict=True)},
            bound_percentiles=(float(bound_percentiles[0]), float(bound_percentiles[1])),
            rows=len(flat),
        )

    @classmethod
    def of(cls, episodes) -> TrainingEnvelope:
        """The envelope of every row of an :class:`~atd3_sumo.data.episode_set.EpisodeSet`."""
        return cls.fit(make_observation(episodes.speed_mps, episodes.leader_speed_mps,
                                        episodes.gap_m))

    @cached_property  # read at every SUMO step: computed once
    def low(self) -> np.ndarray:
        """Lower bound of the inside per feature, (3,)."""
        return np.asarray(self.percentiles[self.bound_percentiles[0]])

    @cached_property  # read at every SUMO step: computed once
    def high(self) -> np.ndarray:
        """Upper bound of the inside per feature, (3,)."""
        return np.asarray(self.percentiles[self.bound_percentiles[1]])

    @cached_property  # read at every SUMO step: computed once
    def margin(self) -> np.ndarray:
        """Tolerance beyond [low, high] per feature, (3,): 1 % of the central 98 % (p1..p99)
        of the training values, so that the very edge of the data counts as inside (SUMO
        stops a car at exactly 0 m/s where NGSIM's slowest 0.1 % move at 5e-5 m/s)."""
        return 0.01 * (np.asarray(self.percentiles[99.0]) - np.asarray(self.percentiles[1.0]))

    def contains(self, observations: np.ndarray) -> np.ndarray:
        """Whether each observation (..., 3) lies inside on every feature (within
        :attr:`margin` of [low, high]); NaN is outside."""
        obs = np.asarray(observations, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return ((obs >= self.low - self.margin)
                    & (obs <= self.high + self.margin)).all(axis=-1)

    def to_dict(self) -> dict:
        """JSON-able form (percentile keys as strings), with the feature names."""
        return {
            "features": list(FEATURES),
            "minimum": list(self.minimum),
            "maximum": list(self.maximum),
            "percentiles": {repr(p): list(v) for p, v in self.percentiles.items()},
            "bound_percentiles": list(self.bound_percentiles),
            "rows": self.rows,
        }

    @classmethod
    def from_dict(cls, d: dict) -> TrainingEnvelope:
        """Inverse of :meth:`to_dict`; refuses a different feature layout."""
        if list(d.get("features", [])) != list(FEATURES):
            raise ValueError(f"envelope features {d.get('features')} differ from {FEATURES}")
        percentiles = {float(p): _triple(v) for p, v in d["percentiles"].items()}
        bounds = (float(d["bound_percentiles"][0]), float(d["bound_percentiles"][1]))
        missing = [p for p in bounds if p not in percentiles]
        if missing:
            raise ValueError(f"envelope lacks its bound percentiles {missing}")
        return cls(_triple(d["minimum"]), _triple(d["maximum"]), percentiles, bounds,
                   int(d.get("rows", 0)))

    def describe(self) -> str:
        """One line per feature: the inside bounds and the full range, with units."""
        units = {"speed_mps": "m/s", "dv_mps": "m/s", "gap_m": "m"}
        lo_p, hi_p = self.bound_percentiles
        return "\n".join(
            f"{name:10s} inside {lo:7.2f} .. {hi:7.2f} {units[name]} (p{lo_p:g}..p{hi_p:g}); "
            f"range {mn:7.2f} .. {mx:7.2f}"
            for name, lo, hi, mn, mx in zip(FEATURES, self.low, self.high, self.minimum,
                                            self.maximum, strict=True))


def _triple(values) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in values)
    return (a, b, c)


@dataclass(frozen=True)
class SpreadThreshold:
    """Where an ensemble's members disagree more than they do on the data they learned.

    The spread of a decision is the standard deviation of the members' accelerations
    (m/s²). Members trained on different drivers and seeds agree where the data taught them
    all the same thing and part where each extrapolates in its own way, so a spread above a
    high percentile of the spread on held-out recorded states (the validation split) marks
    a state the policy does not know, whatever box it lies in.

    A driver-conditioned ensemble's members agree more on the unknown driver (z = 0, which
    every member drives alike) than on a training driver, whom one member of each fold never
    saw: the spread of a drawn driver's decision is measured against a threshold calibrated
    on drawn drivers (``drawn_threshold_mps2``) where the file has one.
    """

    threshold_mps2: float
    """Spread above which a decision counts as uncertain, m/s² (the unknown driver's, and
    every decision's where ``drawn_threshold_mps2`` is None)."""
    percentile: float
    """Percentile of the calibration states' spread the threshold is, %."""
    rows: int
    """Calibration states it was fitted on."""
    drawn_threshold_mps2: float | None = None
    """Spread above which a training driver's decision (drawn or named) counts as uncertain,
    m/s², the same percentile of the spread of validation rollouts driven by drawn training
    drivers; None (files before it): ``threshold_mps2`` for every driver."""

    def __post_init__(self):
        for what in (self.threshold_mps2, self.drawn_threshold_mps2):
            if what is not None and not (np.isfinite(what) and what > 0):
                raise ValueError(f"the spread threshold must be a finite positive m/s², got "
                                 f"{what}")
        if not 0 < self.percentile < 100 or self.rows < 1:
            raise ValueError(f"a spread threshold needs a percentile in (0, 100) and at "
                             f"least one calibration state, got {self.percentile} and "
                             f"{self.rows}")

    @classmethod
    def fit(cls, spread_mps2: np.ndarray, percentile: float,
            drawn_spread_mps2: np.ndarray | None = None) -> SpreadThreshold:
        """The ``percentile`` of the finite spreads (the unknown driver's), and of the drawn
        drivers' where given."""
        def at(spread):
            spread = np.asarray(spread, dtype=np.float64)
            spread = spread[np.isfinite(spread)]
            if not len(spread):
                raise ValueError("cannot calibrate a spread threshold on no finite spread")
            return float(np.percentile(spread, percentile)), len(spread)

        threshold, rows = at(spread_mps2)
        drawn = None if drawn_spread_mps2 is None else at(drawn_spread_mps2)[0]
        return cls(threshold, float(percentile), rows, drawn)

    def exceeds(self, spread_mps2: np.ndarray, drawn: np.ndarray | None = None) -> np.ndarray:
        """Whether each spread lies above its threshold (NaN does); ``drawn`` (bool, the
        same shape) marks the decisions of training drivers."""
        threshold = self.threshold_mps2
        if drawn is not None and self.drawn_threshold_mps2 is not None:
            threshold = np.where(drawn, self.drawn_threshold_mps2, threshold)
        with np.errstate(invalid="ignore"):
            return ~(np.asarray(spread_mps2) <= threshold)

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {"threshold_mps2": self.threshold_mps2, "percentile": self.percentile,
                "rows": self.rows, "drawn_threshold_mps2": self.drawn_threshold_mps2}

    @classmethod
    def from_dict(cls, d: dict) -> SpreadThreshold:
        """Inverse of :meth:`to_dict`; a missing or non-finite threshold is refused."""
        if "threshold_mps2" not in d:
            raise ValueError("the spread threshold has no threshold_mps2")
        drawn = d.get("drawn_threshold_mps2")
        return cls(float(d["threshold_mps2"]), float(d.get("percentile", 0.0)),
                   int(d.get("rows", 0)), None if drawn is None else float(drawn))
