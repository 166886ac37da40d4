"""Cut validated pair tables into fixed-length episodes and split them by driver.

Windows are non-overlapping and start at each segment's first row; rows after the last
full window are dropped, and a segment shorter than one window gives no episode (both are
reported). Overlapping windows would put near-copies of one stretch of driving into the
data, and the split must stay by driver anyway.
"""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd

from atd3_sumo.data.config import EpisodeConfig, SplitConfig
from atd3_sumo.data.episode_set import STEP_ARRAYS, EpisodeSet
from atd3_sumo.data.table import IngestReport
from atd3_sumo.units import DT_S

SPLITS = ("train", "validation", "test")


def cut_episodes(table: pd.DataFrame, cfg: EpisodeConfig, report: IngestReport) -> EpisodeSet:
    """Episodes of ``cfg.rows`` rows (warm-up + simulated steps) from every pair segment.

    Episode ids are '<pair_id>#<k>' with k counting windows from 0 within the segment.
    """
    length = cfg.rows
    sizes = table.groupby("pair_id", sort=False).size()
    first = table.groupby("pair_id", sort=False).first()
    for pair_id, n in sizes[sizes < length].items():
        report.add(
            "short_pair",
            first.at[pair_id, "file"],
            f"{first.at[pair_id, 'source']}: {n} rows < {length} for one episode",
            pair_id,
        )
    for source, part in sizes.groupby(first["source"]):
        dropped = int((part % length).sum())
        report.add(
            "note",
            source,
            f"{len(part)} segments -> {int((part // length).sum())} episodes of {length} rows; "
            f"{dropped} rows after the last full window (or in short segments) dropped",
        )
    index = table.groupby("pair_id", sort=False).cumcount().to_numpy()
    n = table["pair_id"].map(sizes).to_numpy()
    rows = table[index < (n // length) * length]
    k = index[index < (n // length) * length] // length
    n_ep = len(rows) // length
    starts = rows.iloc[::length]
    return EpisodeSet(
        **{
            name: rows[name].to_numpy(dtype=np.float64).reshape(n_ep, length)
            for name in STEP_ARRAYS
        },
        episode_id=np.array(
            [f"{p}#{w}" for p, w in zip(starts["pair_id"], k[::length], strict=True)], dtype=str
        ),
        driver_id=starts["driver_id"].to_numpy(dtype=str),
        site=starts["site"].to_numpy(dtype=str),
        source=starts["source"].to_numpy(dtype=str),
        t0_s=starts["t_s"].to_numpy(dtype=np.float64),
        dt_s=DT_S,
    )


def split_by_driver(episodes: EpisodeSet, cfg: SplitConfig) -> dict[str, EpisodeSet]:
    """Train/validation/test sets with every driver on exactly one side, per site.

    Each site's drivers (sorted, then shuffled by a generator seeded with the seed and the
    site name, so one site's split does not depend on the others) are dealt out by
    ``cfg.fractions``; a site with at least three drivers gets at least one in each split
    (with the default 0.7/0.15/0.15: 3 drivers 1/1/1, 4 drivers 2/1/1, 8 drivers 6/1/1), a
    site with one or two puts them all in train.
    """
    if not np.isclose(sum(cfg.fractions), 1.0) or min(cfg.fractions) < 0:
        raise ValueError(f"split fractions {cfg.fractions} must be >= 0 and sum to 1")
    side = {}
    for site in sorted(set(episodes.site)):
        drivers = np.array(sorted(set(episodes.driver_id[episodes.site == site])))
        rng = np.random.default_rng([cfg.seed, zlib.crc32(site.encode())])
        drivers = drivers[rng.permutation(len(drivers))]
        n = len(drivers)
        n_val, n_test = (int(np.floor(f * n + 0.5)) for f in cfg.fractions[1:])
        if n >= 3:
            n_val, n_test = max(n_val, 1), max(n_test, 1)
        n_train = max(n - n_val - n_test, 0)
        bounds = (0, n_train, n_train + n_val, n)
        for j, name in enumerate(SPLITS):
            side.update(dict.fromkeys(drivers[bounds[j] : bounds[j + 1]], name))
    assignment = np.array([side[d] for d in episodes.driver_id], dtype=str)
    return {name: episodes.subset(assignment == name) for name in SPLITS}


def rewindow(episodes: EpisodeSet, cfg: EpisodeConfig) -> EpisodeSet:
    """Episodes of ``cfg.rows`` rows cut from longer prepared ones (non-overlapping, from
    each episode's first row, the remainder dropped), e.g. short car-following events.

    Ids become '<episode_id>/<k>'. The same length gives the episodes back unchanged.
    """
    length = cfg.rows
    if length == episodes.n_steps:
        return episodes
    if length > episodes.n_steps:
        raise ValueError(f"episodes of {length} rows cannot be cut from prepared ones of "
                         f"{episodes.n_steps} rows")
    k = episodes.n_steps // length
    pick = np.repeat(np.arange(len(episodes)), k)
    sub = episodes.subset(pick)
    offset = np.tile(np.arange(k) * length, len(episodes))
    idx = offset[:, None] + np.arange(length)[None, :]
    rows = np.arange(len(pick))[:, None]
    return EpisodeSet(
        **{name: getattr(sub, name)[rows, idx] for name in STEP_ARRAYS},
        episode_id=np.array([f"{e}/{j}" for e, j in zip(sub.episode_id, offset // length,
                                                        strict=True)], dtype=str),
        driver_id=sub.driver_id, site=sub.site, source=sub.source,
        t0_s=sub.t0_s + offset * episodes.dt_s, dt_s=episodes.dt_s,
    )
