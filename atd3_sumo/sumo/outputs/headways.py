"""Time headways in car following: vehicles in SUMO against NGSIM's recorded drivers.

A macroscopic check of a driver model: the distribution of its time headways (here the
time gap, the bumper-to-bumper gap over the follower's speed, s) where it follows a leader
at 5-15 m/s, against the recorded drivers'. Both sides are sampled the same way: once per
``sample_every_s`` per follower, a headway counted only while the follower drives inside
``speed_range_mps`` and the leader is within ``max_headway_s`` of it (car following, not
free driving). The distance of two distributions is the Kolmogorov-Smirnov statistic (the
largest gap between their empirical CDFs, 0 to 1).

- :func:`episode_headways`: NGSIM episodes (the observed follower of every row);
- :class:`HeadwaySampler`: a running SUMO simulation, every vehicle, through libsumo's
  ``getLeader`` (gap = its distance + the follower's minGap, as the learned drivers see it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HeadwayConfig:
    """Which samples count as car following, and how often a follower is sampled."""

    speed_range_mps: tuple[float, float] = (5.0, 15.0)
    """Follower speeds sampled, m/s (inclusive)."""
    max_headway_s: float = 6.0
    """Longer time gaps are free driving, not following, s."""
    sample_every_s: float = 1.0
    """One sample per follower per this interval, s (successive 0.1 s rows are nearly the
    same headway)."""

    def __post_init__(self):
        lo, hi = self.speed_range_mps
        if not (0 <= lo < hi and self.max_headway_s > 0 and self.sample_every_s > 0):
            raise ValueError(f"bad headway settings: {self}")


def time_headways(gap_m, speed_mps, cfg: HeadwayConfig = HeadwayConfig()) -> np.ndarray:
    """The car-following time gaps, s, of samples (gap m bumper to bumper, NaN without a
    leader; follower speed m/s), flattened."""
    gap = np.asarray(gap_m, dtype=float).ravel()
    v = np.asarray(speed_mps, dtype=float).ravel()
    lo, hi = cfg.speed_range_mps
    keep = (v >= lo) & (v <= hi) & (gap > 0)
    h = gap[keep] / v[keep]
    return h[h <= cfg.max_headway_s]


def episode_headways(episodes, cfg: HeadwayConfig = HeadwayConfig()) -> np.ndarray:
    """Time gaps of the recorded followers of an EpisodeSet, one row per
    ``sample_every_s``."""
    stride = max(int(round(cfg.sample_every_s / episodes.dt_s)), 1)
    return time_headways(episodes.gap_m[:, ::stride], episodes.speed_mps[:, ::stride], cfg)


def ks_distance(a, b) -> float:
    """Kolmogorov-Smirnov distance of two samples' distributions (0 to 1)."""
    from scipy.stats import ks_2samp

    return float(ks_2samp(np.asarray(a, float), np.asarray(b, float)).statistic)


class HeadwaySampler:
    """Samples every vehicle's time gap in a running simulation; call :meth:`step` after
    every ``simulationStep()``."""

    def __init__(self, cfg: HeadwayConfig = HeadwayConfig(), sumo=None):
        if sumo is None:
            import libsumo as sumo
        self.sumo = sumo
        self.cfg = cfg
        self._every = max(int(round(cfg.sample_every_s / sumo.simulation.getDeltaT())), 1)
        self._steps = 0
        self._min_gap: dict[str, float] = {}
        self._rows: list[tuple[str, float, float]] = []  # (vehicle, gap m, speed m/s)

    def step(self) -> None:
        """Sample every vehicle once per ``sample_every_s``."""
        self._steps += 1
        if self._steps % self._every:
            return
        v, (lo, hi) = self.sumo.vehicle, self.cfg.speed_range_mps
        for vid in v.getIDList():
            speed = v.getSpeed(vid)
            if not lo <= speed <= hi:
                continue
            lead = v.getLeader(vid, self.cfg.max_headway_s * speed)
            if not lead or not lead[0]:
                continue
            gap = self._min_gap.get(vid)
            if gap is None:
                gap = self._min_gap[vid] = v.getMinGap(vid)
            self._rows.append((vid, lead[1] + gap, speed))

    def headways(self, vehicles=None, exclude=frozenset()) -> np.ndarray:
        """Time gaps sampled so far, s: of every vehicle (or of those in ``vehicles``) not
        in ``exclude``."""
        rows = [r for r in self._rows if (vehicles is None or r[0] in vehicles)
                and r[0] not in exclude]
        if not rows:
            return np.empty(0)
        gap, speed = np.array([r[1:] for r in rows], dtype=float).T
        return time_headways(gap, speed, self.cfg)


def plot_headways(samples: dict[str, np.ndarray], reference: str, path,
                  cfg: HeadwayConfig = HeadwayConfig()):
    """Empirical CDFs of the time gaps of every source, with each one's KS distance to
    ``reference``; ``cfg`` says which samples were taken (the axis label)."""
    from atd3_sumo.figures import new_figure, save_png

    fig, ax = new_figure(figsize=(6.5, 4))
    for name, h in samples.items():
        x = np.sort(h)
        label = name if name == reference else \
            f"{name}: KS {ks_distance(h, samples[reference]):.3f}"
        ax.step(x, np.arange(1, len(x) + 1) / len(x), where="post", label=f"{label} "
                f"(n={len(x)})", lw=2.5 if name == reference else 1.5)
    lo, hi = cfg.speed_range_mps
    ax.set_xlabel(f"time gap in car following at {lo:g}-{hi:g} m/s, s")
    ax.set_ylabel("share of samples at most")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return save_png(fig, path)
