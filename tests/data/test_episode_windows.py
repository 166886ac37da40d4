"""Windows beyond the prepared episodes: short events (rewindow) and training windows cut from
every recorded row of a split's drivers (cut_windows, split_windows)."""

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.data.config import EpisodeConfig
from atd3_sumo.data.episodes import rewindow
from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.data.windows import cut_windows


def test_rewindow_cuts_non_overlapping_events_from_each_episode():
    eps = synthetic_episodes(3, n_steps=410, seed=1)
    short = rewindow(eps, EpisodeConfig(warmup_steps=10, sim_steps=140))
    assert short.n_steps == 150 and len(short) == 3 * 2  # 410 // 150 = 2, 110 rows dropped
    np.testing.assert_array_equal(short.speed_mps[1], eps.speed_mps[0, 150:300])
    assert short.t0_s[1] == pytest.approx(eps.t0_s[0] + 15.0)
    assert list(short.driver_id[:2]) == [eps.driver_id[0]] * 2
    assert rewindow(eps, EpisodeConfig()) is eps
    with pytest.raises(ValueError, match="cannot be cut"):
        rewindow(eps, EpisodeConfig(sim_steps=500))


def _table(n_rows: dict[str, int]) -> pd.DataFrame:
    parts = []
    for k, (pair, n) in enumerate(n_rows.items()):
        parts.append(pd.DataFrame({
            "pair_id": pair, "driver_id": pair.split(">")[0], "site": "I-80", "source": "s",
            "t_s": np.arange(n) * 0.1, "speed_mps": np.arange(n) + 100.0 * k,
            "leader_speed_mps": 1.0, "gap_m": 2.0, "accel_mps2": 0.0, "position_m": 0.0,
            "leader_position_m": 0.0}))
    return pd.concat(parts, ignore_index=True)


def test_cut_windows_takes_every_stride_of_long_enough_segments_of_chosen_drivers():
    table = _table({"a>x": 25, "b>y": 9, "c>z": 20})
    w = cut_windows(table, rows=10, stride=5, drivers={"a", "b"})
    # a: starts 0, 5, 10, 15; b is shorter than a window; c is not a chosen driver
    assert list(w.episode_id) == ["a>x@0", "a>x@5", "a>x@10", "a>x@15"]
    np.testing.assert_array_equal(w.speed_mps[2], np.arange(10, 20))
    np.testing.assert_allclose(w.t0_s, [0.0, 0.5, 1.0, 1.5])
    with pytest.raises(ValueError, match="no segment"):
        cut_windows(table, rows=30, stride=5)
