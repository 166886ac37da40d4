"""`atd3-sumo benchmark --quick` end to end, and the table's arithmetic."""


import json

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.evaluation.benchmark import METHODS, showcase_episode, summarise
from atd3_sumo.policy_file import load_policy
from atd3_sumo.scoring import evaluate


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A prepared-episode cache of synthetic drivers (train/validation/test)."""
    d = tmp_path_factory.mktemp("cache")
    for seed, split in enumerate(("train", "validation", "test")):
        synthetic_episodes(10, n_steps=160, seed=seed).save(d / f"{split}.npz")
    return d


def test_quick_benchmark_end_to_end(cache, tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["benchmark", "--quick", "--cache", str(cache), "--out", str(out),
                 "--no-progress"]) == 0
    table = pd.read_csv(out / "table1.csv")
    assert list(table.method) == list(METHODS)
    assert table.set_index("method").paper_rmspe_pct["ATD3-scratch"] == 7.55
    assert np.isnan(table.set_index("method").paper_rmspe_pct["ATD3"])
    assert table.set_index("method").follownet_spacing_mse_m2["RNN"] == 23.86
    # the table reports what the saved models do on the test episodes scored (--quick: the
    # first 4 of the split; one seed, so the mean is that run)
    runs = pd.read_csv(out / "runs.csv").set_index("method")
    rows = table.set_index("method")
    for method in ("ANN", "Attn-CL", "ATD3"):
        n = int(runs.test_episodes[method])
        assert n == 4
        test = EpisodeSet.load(cache / "test.npz").subset(np.arange(n))
        metrics = evaluate(load_policy(out / "models" / f"{method}-seed0.pt"), test)
        assert rows.rmspe_pct_mean[method] == pytest.approx(100 * metrics.rmspe, rel=1e-9)
        assert rows.spacing_rmse_m[method] == pytest.approx(metrics.spacing_rmse_m, rel=1e-9)
        assert rows.collision_rate_permille[method] == pytest.approx(1000 * metrics.collisions / n)
    md = (out / "table1.md").read_text()
    assert "| ATD3-scratch |" in md and "7.55" in md and "×IDM-CMA" in md
    assert "| ATD3 |" in capsys.readouterr().out
    # ATD3-pop under the three protocols, each beside its IDMs, in drivers.md / .json
    drivers = json.loads((out / "drivers.json").read_text())
    assert [(e["protocol"], e["model"]) for e in drivers] == [
        ("population", "IDM-CMA"), ("population", "ATD3-pop, z = prior mean"),
        ("population", "ATD3-pop, z drawn from the population"), ("personal", "IDM-CMA"),
        ("personal", "IDM personal"), ("personal", "ATD3-pop, z personal"),
        ("oracle", "IDM-oracle"), ("oracle", "ATD3-pop, z oracle")]
    pop = drivers[1]["sites"]["all"]["rmspe_pct"]
    assert pop == pytest.approx(rows.rmspe_pct_mean["ATD3-pop"], rel=1e-9)  # the table's row
    assert "| personal | IDM personal |" in (out / "drivers.md").read_text()
    for name in ("fig4_speed.png", "fig5_6_attention.png", "runs.csv"):
        assert (out / name).stat().st_size > 0
    assert len(list((out / "models").glob("*.pt"))) == len(METHODS) - 3  # IDMs are JSON
    # a second identical run reuses every (method, seed) and gives the same table
    written = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    assert main(["benchmark", "--quick", "--cache", str(cache), "--out", str(out),
                 "--no-progress", "--models", "IDM", "ATD3"]) == 0
    assert {p: p.stat().st_mtime_ns for p in written} == written  # nothing retrained
    again = pd.read_csv(out / "table1.csv").set_index("method")
    assert list(again.index) == ["IDM", "ATD3"]
    for m in again.index:
        assert again.rmspe_pct_mean[m] == table.set_index("method").rmspe_pct_mean[m]


def test_missing_cache_without_sources_is_a_clear_error(tmp_path, capsys, monkeypatch):
    # the cache is prepared on first use; with no NGSIM sources that fails, and says why
    monkeypatch.setenv("ATD3_NGSIM_DIR", str(tmp_path / "no-ngsim-here"))
    assert main(["benchmark", "--quick", "--cache", str(tmp_path / "cache"), "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no-ngsim-here" in err and "does not exist" in err


def test_summary_gives_mean_and_std_over_seeds():
    runs = pd.DataFrame({"method": ["ANN", "ANN", "IDM"], "seed": [0, 1, 0],
                         "rmspe_pct": [9.0, 11.0, 12.0], "spacing_rmse_m": [2.0, 4.0, 3.0],
                         "spacing_mse_m2": [4.0, 16.0, 9.0],
                         "rmspe_pct_I-80": [10.0, 12.0, 11.0],
                         "collision_rate_permille": [0.0, 10.0, 0.0], "collisions": [0, 1, 0],
                         "train_time_s": [1.0, 3.0, 5.0]})
    t = summarise(runs).set_index("method")
    assert t.rmspe_pct_mean["ANN"] == 10.0
    assert t.rmspe_pct_std["ANN"] == pytest.approx(np.sqrt(2.0))
    assert np.isnan(t.rmspe_pct_std["IDM"])
    assert (t.seeds["ANN"], t.collision_rate_permille["ANN"]) == (2, 5.0)
    assert t["rmspe_pct_I-80"]["ANN"] == 11.0 and t.collisions_max["ANN"] == 1
    assert np.isnan(t["x_idm_cma_I-80"]["ANN"])  # no IDM-CMA row to compare with


def test_showcase_episode_is_the_hardest_braking_leader():
    eps = synthetic_episodes(5, n_steps=200, seed=4)
    speed = eps.leader_speed_mps.copy()
    speed[3, 100:] -= 6.0  # a sudden 6 m/s drop of the leader, far beyond the others
    hard = type(eps)(**{**eps.__dict__, "leader_speed_mps": speed})
    assert showcase_episode(hard) == 3


def test_seeds_spread_over_runs_are_collected(cache, tmp_path):
    out = tmp_path / "bench"
    args = ["benchmark", "--quick", "--cache", str(cache), "--out", str(out),
            "--no-progress", "--models", "IDM"]
    assert main([*args, "--first-seed", "1", "--seeds", "1"]) == 0
    assert sorted(p.name for p in (out / "runs").glob("*.json")) == ["IDM-seed1.json"]
    seed1 = (out / "runs" / "IDM-seed1.json").stat().st_mtime_ns
    assert main([*args, "--seeds", "2"]) == 0
    assert (out / "runs" / "IDM-seed1.json").stat().st_mtime_ns == seed1  # reused
    assert list(pd.read_csv(out / "runs.csv").seed) == [0, 1]


def test_new_protocol_settings_rescore_the_trained_population_actor(cache, tmp_path):
    from dataclasses import replace

    from atd3_sumo.evaluation.benchmark import BenchmarkConfig, run_benchmark

    splits = [EpisodeSet.load(cache / f"{s}.npz") for s in ("train", "validation", "test")]
    config = BenchmarkConfig.quick(methods=("IDM-CMA", "ATD3-pop"))
    out = tmp_path / "bench"
    run_benchmark(config, *splits, out, progress=False, cache_dir=cache)
    model = out / "models" / "ATD3-pop-seed0.pt"
    trained = model.stat().st_mtime_ns
    more = replace(config, protocols=replace(config.protocols, population_samples=3))
    run_benchmark(more, *splits, out, progress=False, cache_dir=cache)
    assert model.stat().st_mtime_ns == trained  # scored again, not trained again
    drawn = json.loads((out / "drivers.json").read_text())[2]
    assert drawn["model"] == "ATD3-pop, z drawn from the population" and drawn["runs"] == 3
