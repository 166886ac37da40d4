"""Training windows cut from every recorded row of one split's drivers.

Episodes (:mod:`atd3_sumo.data.episodes`) are non-overlapping windows of 10 + 400 rows: the
unit of evaluation, and they drop every row after a segment's last full window and every
segment shorter than one window. Closed-loop training can use more: overlapping windows of
its own rollout length, cut every ``stride`` rows from every segment of the split's drivers
(the remainders included, and segments shorter than an episode when the window fits).

The split stays by driver: windows come only from drivers that the prepared split assigns
to it. Sources whose pairs make no episode at all (the raw Coifman extract: no pair reaches
410 rows) have no drivers in any split, so they give no windows; their vehicles may be the
same as the reconstructed I-80 ones under other ids, and taking them would risk putting a
test driver into training.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo.data.config import LoadConfig
from atd3_sumo.data.episode_set import STEP_ARRAYS, EpisodeSet
from atd3_sumo.data.formats.discover import discover
from atd3_sumo.data.paths import default_cache_dir
from atd3_sumo.data.table import IngestReport
from atd3_sumo.units import DT_S


def cut_windows(table: pd.DataFrame, rows: int, stride: int,
                drivers: set[str] | None = None) -> EpisodeSet:
    """Windows of ``rows`` consecutive rows every ``stride`` rows of each pair segment.

    Only segments of ``drivers`` (all when None) with at least ``rows`` rows contribute;
    window ids are '<pair_id>@<first row>'.
    """
    if rows < 2 or stride < 1:
        raise ValueError(f"windows need rows >= 2 and stride >= 1, got {rows}, {stride}")
    if drivers is not None:
        table = table[table["driver_id"].isin(drivers)]
    arrays = {name: [] for name in STEP_ARRAYS}
    meta = {"episode_id": [], "driver_id": [], "site": [], "source": [], "t0_s": []}
    for pair_id, seg in table.groupby("pair_id", sort=True):
        n = len(seg)
        if n < rows:
            continue
        starts = np.arange(0, n - rows + 1, stride)
        idx = starts[:, None] + np.arange(rows)[None, :]
        for name in STEP_ARRAYS:
            arrays[name].append(seg[name].to_numpy(dtype=np.float64)[idx])
        first = seg.iloc[0]
        meta["episode_id"] += [f"{pair_id}@{s}" for s in starts]
        meta["driver_id"] += [first["driver_id"]] * len(starts)
        meta["site"] += [first["site"]] * len(starts)
        meta["source"] += [first["source"]] * len(starts)
        meta["t0_s"].append(seg["t_s"].to_numpy(dtype=np.float64)[starts])
    if not meta["episode_id"]:
        raise ValueError(f"no segment of the selected drivers has {rows} rows for a window")
    return EpisodeSet(
        **{name: np.concatenate(parts) for name, parts in arrays.items()},
        episode_id=np.array(meta["episode_id"], dtype=str),
        driver_id=np.array(meta["driver_id"], dtype=str),
        site=np.array(meta["site"], dtype=str),
        source=np.array(meta["source"], dtype=str),
        t0_s=np.concatenate(meta["t0_s"]),
        dt_s=DT_S,
    )


def split_windows(split: str, rows: int, stride: int,
                  cache_dir: Path | None = None) -> EpisodeSet:
    """:func:`cut_windows` over every source of the prepared cache, for one split's drivers.

    Reads the sources named in the cache's manifest again (with the load settings the cache
    was built with); refuses when a source changed since, so windows and episodes always
    come from the same data.
    """
    from atd3_sumo.data.prepare import MANIFEST_FILE, _load_files, _sha256, load_split

    cache_dir = Path(cache_dir or default_cache_dir())
    manifest = json.loads((cache_dir / MANIFEST_FILE).read_text())
    paths = [Path(s["path"]) for s in manifest["sources"]]
    for entry, path in zip(manifest["sources"], paths, strict=True):
        if not path.is_file() or _sha256(path) != entry["sha256"]:
            raise FileNotFoundError(f"source {path} of the prepared cache is missing or has "
                                    "changed since: run `atd3-sumo data prepare` again")
    files = discover(paths)
    table = _load_files(files, LoadConfig(**manifest["config"]["load"]), IngestReport(), False,
                        {e["path"]: e["sha256"] for e in manifest["sources"]})
    drivers = set(load_split(split, cache_dir).driver_id)
    return cut_windows(table, rows, stride, drivers)
