"""Episodes: fixed windows, split by driver, and replay of real episodes through the physics."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.data.config import EpisodeConfig, PrepareConfig, SplitConfig
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.episodes import SPLITS, cut_episodes, split_by_driver
from atd3_sumo.data.formats import sample_files
from atd3_sumo.data.formats.raw_ngsim import load_raw_ngsim
from atd3_sumo.data.formats.reconstructed import load_reconstructed
from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.prepare import prepare
from atd3_sumo.data.table import IngestReport
from atd3_sumo.physics import kinematic_step, observed_accel

NGSIM = default_source_dir()
needs_ngsim = pytest.mark.skipif(
    not NGSIM.is_dir(), reason=f"NGSIM sources not found at {NGSIM} (set ATD3_NGSIM_DIR)"
)


def test_windows_are_fixed_non_overlapping_and_drop_the_rest(tmp_path):
    write = sample_files.write_reconstructed
    long = load_reconstructed(write(tmp_path / "i80_1600-1615_f1_l2_t0.csv", n_rows=1000))
    short = load_reconstructed(write(tmp_path / "i80_1600-1615_f3_l4_t0.csv", n_rows=300))
    report = IngestReport()
    es = cut_episodes(pd.concat([long, short]), EpisodeConfig(), report)
    assert es.speed_mps.shape == (2, 410)
    assert list(es.episode_id) == [f"{long.pair_id[0]}#0", f"{long.pair_id[0]}#1"]
    assert es.t0_s == pytest.approx([10.0, 51.0])  # rows 0 and 410; t starts at 10 s
    assert es.speed_mps[1] == pytest.approx(long.speed_mps.to_numpy()[410:820])
    (short_issue,) = report.of_kind("short_pair")
    assert "300 rows < 410" in short_issue.message
    (note,) = report.of_kind("note")
    assert note.message.startswith("2 segments -> 2 episodes of 410 rows; 480 rows")  # 180 + 300
    assert cut_episodes(long, EpisodeConfig(warmup_steps=5, sim_steps=95), report).n_steps == 100


def _episodes(drivers_per_site: dict[str, int]) -> EpisodeSet:
    """Two episodes per driver, as an EpisodeSet with tiny per-step arrays."""
    sites = [s for s, n in drivers_per_site.items() for _ in range(2 * n)]
    drivers = [
        f"{s}:p:{i}" for s, n in drivers_per_site.items() for i in range(n) for _ in range(2)
    ]
    n = len(drivers)
    step = np.zeros((n, 3))
    return EpisodeSet(
        step, step, step, step, step, step,
        episode_id=np.array([f"e{i}" for i in range(n)]), driver_id=np.array(drivers),
        site=np.array(sites), source=np.array(["x"] * n), t0_s=np.zeros(n),
    )  # fmt: skip


def test_split_by_driver_is_disjoint_stratified_and_seeded():
    es = _episodes({"I-80": 244, "US-101": 30})
    splits = split_by_driver(es, SplitConfig(seed=3))
    drivers = {name: set(s.driver_id) for name, s in splits.items()}
    assert not drivers["train"] & drivers["validation"]
    assert not drivers["train"] & drivers["test"]
    assert not drivers["validation"] & drivers["test"]
    assert sum(len(s) for s in splits.values()) == len(es)
    for name in SPLITS:
        assert set(splits[name].site) == {"I-80", "US-101"}
    us = [len(set(splits[n].where_site("US-101").driver_id)) for n in SPLITS]
    assert us == [20, 5, 5]  # 0.7/0.15/0.15 of 30, 0.15 × 30 = 4.5 rounds up
    again = split_by_driver(es, SplitConfig(seed=3))
    assert all(list(again[n].episode_id) == list(splits[n].episode_id) for n in SPLITS)
    other = split_by_driver(es, SplitConfig(seed=4))
    assert set(other["test"].driver_id) != drivers["test"]
    # A site's split does not depend on which other sites are present.
    alone = split_by_driver(_episodes({"US-101": 30}), SplitConfig(seed=3))
    assert set(alone["test"].driver_id) == set(splits["test"].where_site("US-101").driver_id)


def test_split_refuses_bad_fractions():
    with pytest.raises(ValueError, match="sum to 1"):
        split_by_driver(_episodes({"I-80": 5}), SplitConfig(fractions=(0.7, 0.2, 0.2)))


@pytest.fixture(scope="module")
def real(tmp_path_factory) -> dict[str, EpisodeSet]:
    """Real episodes of every source: the prepared splits, and raw Coifman pairs cut into
    150-row episodes (its trajectories are too short for 410 rows)."""
    if not NGSIM.is_dir():
        pytest.skip(f"NGSIM sources not found at {NGSIM} (set ATD3_NGSIM_DIR)")
    prepared = prepare([NGSIM], tmp_path_factory.mktemp("cache") / "cache", PrepareConfig())
    es = EpisodeSet.concat([prepared.split(name) for name in SPLITS])
    raw = load_raw_ngsim(NGSIM / "i80_raw_coifman_li_2017.csv")
    return {
        "i80_reconstructed": es.subset(es.source == "i80_reconstructed"),
        "us101_atd3_reference": es.subset(es.source == "us101_atd3_reference"),
        "ngsim_raw": cut_episodes(raw, EpisodeConfig(10, 140), IngestReport()),
        "splits": prepared,
    }


@needs_ngsim
def test_real_split_has_no_shared_driver_and_both_sites(real):
    splits = {name: real["splits"].split(name) for name in SPLITS}
    seen: dict[str, str] = {}
    for name, es in splits.items():
        assert set(es.site) == {"I-80", "US-101"}, name
        for driver in set(es.driver_id):
            assert seen.setdefault(driver, name) == name, f"{driver} in {seen[driver]} and {name}"


# Largest per-step position residual |Δx - (V(t) + V(t+1))/2·dt| measured on each source's
# episodes (follower or leader), m: 0.072 (reconstructed), 0.130 (US-101), 0.331 (raw).
# A unit slip would give ~1 m per step (12 m/s × 0.1 s × (2.237 - 1)).
MAX_STEP_RESIDUAL_M = {"i80_reconstructed": 0.1, "us101_atd3_reference": 0.15, "ngsim_raw": 0.5}
# Largest |replayed gap - recorded gap| measured over an episode, m: 0.178 (reconstructed,
# 410 rows), 0.342 (US-101, 410 rows), 0.998 (raw, 150 rows).
MAX_GAP_DRIFT_M = {"i80_reconstructed": 0.3, "us101_atd3_reference": 0.5, "ngsim_raw": 1.5}


@needs_ngsim
@pytest.mark.parametrize("source", list(MAX_GAP_DRIFT_M))
def test_replaying_observed_accel_reproduces_the_episode(real, source):
    """Replay a(t) = (V(t+1) - V(t))/dt through kinematic_step from the first row.

    Speed: V(t) + a·dt = V(t+1) exactly (up to rounding). Gap: the model integrates ΔV by
    the trapezoid rule, the data's gap is x_L - x_F - len (len constant within a pair), so

        gap_sim(n) - gap_obs(n) = -Σ_{k<n} (r_L(k) - r_F(k)),
        r(k) = x(k+1) - x(k) - (V(k) + V(k+1))/2·dt,

    the part of each recorded position step that is not the trapezoid of its recorded
    speeds. Hence |error(n)| <= Σ_{k<n} |r_L(k)| + |r_F(k)| <= 2 n max|r|: the bound is
    a property of the recorded data alone, checked here with measured max|r| per source.
    """
    es = real[source]
    assert len(es) > 0
    dt = es.dt_s
    accel = observed_accel(es.speed_mps, dt)
    v, gap, dv = es.speed_mps[:, 0], es.gap_m[:, 0], es.dv_mps[:, 0]
    speeds, gaps = [v], [gap]
    for k in range(es.n_steps - 1):
        v, gap, dv = kinematic_step(v, gap, dv, es.leader_speed_mps[:, k + 1], accel[:, k], dt)
        speeds.append(v)
        gaps.append(gap)
    speeds, gaps = np.stack(speeds, 1), np.stack(gaps, 1)
    assert np.abs(speeds - es.speed_mps).max() < 1e-9

    def residual(x, vel):
        return np.diff(x, axis=1) - 0.5 * (vel[:, 1:] + vel[:, :-1]) * dt

    r_l = residual(es.leader_position_m, es.leader_speed_mps)
    r_f = residual(es.position_m, es.speed_mps)
    zero = np.zeros((len(es), 1))
    error = gaps - es.gap_m
    assert error == pytest.approx(-np.hstack([zero, np.cumsum(r_l - r_f, 1)]), abs=1e-9)
    bound = np.hstack([zero, np.cumsum(np.abs(r_l) + np.abs(r_f), 1)])
    assert (np.abs(error) <= bound + 1e-9).all()
    assert max(np.abs(r_l).max(), np.abs(r_f).max()) <= MAX_STEP_RESIDUAL_M[source]
    assert np.abs(error).max() <= MAX_GAP_DRIFT_M[source]
