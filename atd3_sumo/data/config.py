"""Typed, frozen configuration of NGSIM ingestion (loaders, episodes, split).

Every field is part of the cache key: changing any of them rebuilds the prepared episodes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Literal

from atd3_sumo.units import DT_S, FT_TO_M

PAIR_UNIT_SCALE_M = {"ft": FT_TO_M, "m": 1.0}
"""Metres per length unit a pair-column file may be in (:attr:`LoadConfig.pair_units`)."""


@dataclass(frozen=True)
class LoadConfig:
    """How sources are read, which pairs are kept and what counts as invalid."""

    default_leader_length_m: float = 4.5
    """Leader length subtracted from front-to-front spacing where the source gives none, m."""
    max_gap_m: float = 120.0
    """Raw NGSIM pairs: the bumper-to-bumper gap must stay below this, m (paper: 120 m)."""
    max_lateral_offset_m: float = 2.5
    """Raw NGSIM pairs: |Local_X leader - Local_X follower| must stay below this, m."""
    min_pair_duration_s: float = 15.0
    """Raw NGSIM pairs: a follower-leader run must last at least this long, s (paper: 15 s)."""
    max_position_residual_m: float = 2.0
    """A step whose Δposition differs from the trapezoid of its speeds by more than this, m,
    is a splice (two recordings glued together) and the segment is split there; measured
    residuals of clean NGSIM steps stay below 0.7 m (Coifman raw) and 0.14 m (the others)."""
    speed_ratio_tolerance: float = 0.05
    """Allowed relative deviation of median speed / (Δposition/Δt) from 1 before the file's
    speed units are declared inconsistent with its positions."""
    dt_s: float = DT_S
    """Sampling interval every source must have, s."""
    on_invalid: Literal["reject", "raise"] = "reject"
    """'reject': drop an invalid pair (or file) and list it in the report; 'raise': stop."""
    pair_units: Literal["m", "ft"] | None = None
    """Length unit (m or ft; speeds per s, accelerations per s²) of pair-column files
    (t, x_follower, ...) whose manifest.csv declares none; None: ft, NGSIM's I-80 unit."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Fixed-length windows cut from each continuous pair segment."""

    warmup_steps: int = 10
    """Leading rows replayed from the data to fill the model's history (T = 10)."""
    sim_steps: int = 400
    """Rows after the warm-up that the simulation produces (paper: 400)."""

    @property
    def rows(self) -> int:
        """Rows per episode: warm-up plus simulated steps (410 by default)."""
        return self.warmup_steps + self.sim_steps


@dataclass(frozen=True)
class SplitConfig:
    """Train/validation/test split by driver, stratified by site."""

    fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)
    """Share of each site's drivers in train, validation and test (sums to 1)."""
    seed: int = 0
    """Seed of the driver shuffle; the same seed and drivers give the same split."""


@dataclass(frozen=True)
class PrepareConfig:
    """Everything `prepare` needs besides the source paths."""

    load: LoadConfig = field(default_factory=LoadConfig)
    """Loader and validation settings."""
    episodes: EpisodeConfig = field(default_factory=EpisodeConfig)
    """Episode window settings."""
    split: SplitConfig = field(default_factory=SplitConfig)
    """Split settings."""

    def to_dict(self) -> dict:
        """JSON form, as stored in (and read back from) the cache manifest. Settings left at
        None are left out: an optional setting added later keeps the digests of caches
        built before it."""
        groups = json.loads(json.dumps(asdict(self)))
        return {name: {k: v for k, v in group.items() if v is not None}
                for name, group in groups.items()}
