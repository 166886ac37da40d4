"""The deceleration-zone placement study: grid, common random numbers, Ray runs, cache,
resume, failures, report (real SUMO runs through Ray)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.cli.sumo_cmd import SHIPPED_POLICY
from atd3_sumo.studies.ray_runs import ParallelConfig
from atd3_sumo.studies.zone_placement import (
    NO_ZONE,
    RunSpec,
    StudyConfig,
    grid,
    placement_study,
    placement_variant,
    run_key,
    study_sites,
)
from atd3_sumo.sumo.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario import load_scenario, write_demand

ROOT = Path(__file__).resolve().parents[1]
SMALL = StudyConfig(offsets_s=(0.3,), seeds=(0, 1), duration_s=30.0, warmup_s=5.0)
"""2 placements (no zone, 0.3 s) x 2 seeds x 30 s."""
TIMING = {"wall_time_s"}  # the only columns allowed to differ between executions


def test_grid_always_has_no_zone_and_the_papers_placement():
    cfg = StudyConfig(offsets_s=(5.0, 2.0), seeds=(0, 1))
    assert cfg.placements_s == (None, 0.3, 2.0, 5.0)
    specs = grid(cfg)
    assert len(specs) == 8 and [s.placement for s in specs[:4]] == [NO_ZONE, "0.3 s", "2 s",
                                                                      "5 s"]
    highway = load_scenario("highway")
    v = placement_variant(highway, RunSpec(2.0, 1.2, 0.2, 0))
    zone, hotspot = highway.zones[0], highway.hotspot
    # the zone ends 2 s of driving at its own speed before the hotspot
    assert v.zones[0].end_m == pytest.approx(hotspot.position_m - 2 * zone.speed_mps)
    assert v.zones[0].length_m == zone.length_m
    assert v.demand_scale == 1.2 and placement_variant(highway, specs[0]).zones == ()
    for bad in (dict(seeds=()), dict(seeds=(1, 1)), dict(offsets_s=(-1.0,)),
                dict(demand_scales=(0.0,)), dict(shares=(1.5,)),
                dict(duration_s=30.0, warmup_s=60.0)):
        with pytest.raises(ValueError):
            StudyConfig(**bad)
    with pytest.raises(ValueError, match="section"):
        study_sites(highway, StudyConfig(offsets_s=(2.0,), section_upstream_m=100.0))


def test_cache_key_names_what_decides_a_run():
    highway = load_scenario("highway")
    sites = study_sites(highway, SMALL)
    spec = RunSpec(0.3, 1.0, 0.2, 0)

    def key(s=spec, cfg=SMALL, policy="p", code="c"):
        return run_key(highway, s, cfg, sites, policy, code)

    assert key() == key() and key().startswith("offset0.3s-demand1-share0.2-seed0-")
    others = {key(replace(spec, seed=1)), key(replace(spec, demand_scale=1.2)),
              key(replace(spec, share=0.5)), key(replace(spec, offset_s=None)),
              key(policy="q"), key(code="d"), key(cfg=replace(SMALL, warmup_s=10.0))}
    assert key() not in others and len(others) == 7
    assert key(cfg=replace(SMALL, seeds=(0, 1, 2), offsets_s=(0.3, 5.0))) == key()  # kept


def test_demand_scale_scales_every_flow(tmp_path):
    highway = load_scenario("highway")
    text = write_demand(replace(highway, demand_scale=1.5), 0.2, tmp_path / "d.rou.xml",
                        60.0).read_text()
    rates = [float(f.get("vehsPerHour")) for f in ET.fromstring(text).iter("flow")]
    assert rates == [f.vehs_per_hour * 1.5 for f in highway.flows]


@pytest.mark.sumo
def test_common_random_numbers(policy, tmp_path):
    """The same seed gives the same vehicles (arrival, type, depart lane and speed, so the
    speed factor) in every placement, although the zone changes how they drive."""
    highway = load_scenario("highway")
    cfg = RunConfig(duration_s=80.0, progress=False)

    def first_rows(offset, seed):
        out = tmp_path / f"{offset}-{seed}"
        run_scenario(placement_variant(highway, RunSpec(offset, 1.0, 0.2, seed)), policy, out,
                     replace(cfg, seed=seed))
        fcd = pd.read_parquet(out / "fcd.parquet")
        first = fcd.groupby("vehicle_id").first()[["timestep_time", "vehicle_type",
                                                    "vehicle_lane", "vehicle_speed"]]
        return first.sort_index(), fcd

    none0, fcd_none = first_rows(None, 0)
    zone0, fcd_zone = first_rows(10.0, 0)
    pd.testing.assert_frame_equal(none0, zone0)
    joined = fcd_none.merge(fcd_zone, on=["timestep_time", "vehicle_id"])
    assert (joined["vehicle_speed_x"] - joined["vehicle_speed_y"]).abs().max() > 1.0
    other = first_rows(None, 1)[0]
    common = none0.index.intersection(other.index)
    assert not none0.loc[common].equals(other.loc[common])  # another seed draws otherwise


def _study(out, cfg=SMALL, workers=1):
    return placement_study(load_scenario("highway"), SHIPPED_POLICY, out, cfg,
                           ParallelConfig(workers=workers, progress=False))


def _measures(runs: pd.DataFrame) -> pd.DataFrame:
    return runs.drop(columns=sorted(TIMING)).reset_index(drop=True).astype(
        {c: float for c in runs.columns if runs[c].dtype.kind in "iu" and c != "seed"})


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray with 2 CPUs for the studies of this module (a study reuses a running
    Ray; its `workers` caps the runs in flight)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory, ray_session):
    """The small study on one worker, every run's SUMO outputs kept."""
    out = tmp_path_factory.mktemp("zones") / "one"
    return _study(out, replace(SMALL, keep_outputs=True), workers=1)


@pytest.mark.sumo
@pytest.mark.slow
def test_study_numbers_by_hand(one_worker):
    runs = one_worker.runs
    assert one_worker.executed == 4 and list(runs["status"]) == ["ok"] * 4
    assert list(runs["placement"]) == [NO_ZONE, "0.3 s", NO_ZONE, "0.3 s"]
    for r in runs.itertuples():
        run_dir = one_worker.out_dir / "runs" / r.key
        # veh-km from the positions SUMO reports: each vehicle's steps into the window
        fcd = pd.read_parquet(run_dir / "fcd.parquet").sort_values(
            ["vehicle_id", "timestep_time"])
        same = fcd["vehicle_id"].eq(fcd["vehicle_id"].shift())
        step_m = np.hypot(fcd["vehicle_x"].diff(), fcd["vehicle_y"].diff())
        km = step_m[same & (fcd["timestep_time"] >= 5.0 - 1e-9)].sum() / 1000
        conflicts = pd.read_csv(run_dir / "ssm_conflicts.csv")
        late = conflicts[conflicts["begin_s"] >= 5.0]
        n = int(((late["min_ttc_s"] < 3) | (late["max_drac_mps2"] > 3)
                 | (late["pet_s"] < 2)).sum())
        # within 1 %: a lane change is a sideways jump, an insertion a row not yet driven
        assert r.veh_km == pytest.approx(km, rel=0.01) and r.any_conflicts == n
        assert r.any_conflicts_per_1e6_veh_km == pytest.approx(n / km * 1e6, rel=0.01)
        assert r.any_conflicts_per_h == pytest.approx(n / (25 / 3600))
        assert 0 <= r.envelope_inside_share <= 1
    summary = one_worker.summary
    assert list(summary["placement"]) == [NO_ZONE, "0.3 s"]
    assert summary.loc[0, "veh_km"] == pytest.approx(runs.loc[[0, 2], "veh_km"].sum())
    for name in ("placement.csv", "summary.csv", "summary.md", "placement.png",
                 "tradeoff.png"):
        assert (one_worker.out_dir / name).is_file()
    md = (one_worker.out_dir / "summary.md").read_text()
    assert "4 of 4 runs finished" in md and "first 5 s are dropped as warm-up" in md
    # with 2 seeds, the 95 % bootstrap interval of a paired difference spans the two seeds'
    # differences exactly: 0.3 s has fewer conflicts than no zone iff both are negative
    rate = runs.set_index(["placement", "seed"])["any_conflicts_per_1e6_veh_km"]
    diff = rate["0.3 s"] - rate[NO_ZONE]
    closing = md.rstrip().splitlines()[-1]
    assert ("the zone ending 0.3 s before the hotspot" in closing) == (diff.max() < 0)
    word = ("confirmed" if diff.max() < 0 else "refuted" if diff.min() > 0
            else "neither confirmed nor refuted")
    assert f"The paper's advice (a zone ending 0.3 s before the hotspot) is **{word}" in md


@pytest.mark.sumo
@pytest.mark.slow
def test_two_workers_give_identical_results_and_resume(one_worker, tmp_path, ray_session):
    two = _study(tmp_path / "two", SMALL, workers=2)
    pd.testing.assert_frame_equal(_measures(one_worker.runs), _measures(two.runs))
    pd.testing.assert_frame_equal(one_worker.summary, two.summary)
    # a third seed later: only its two runs are executed, the others come from the cache
    more = _study(tmp_path / "two", replace(SMALL, seeds=(0, 1, 2)), workers=2)
    assert more.executed == 2 and len(more.runs) == 6
    pd.testing.assert_frame_equal(_measures(more.runs[more.runs["seed"] < 2]),
                                  _measures(two.runs))


@pytest.mark.sumo
@pytest.mark.slow
def test_a_failing_run_is_reported_and_the_others_kept(one_worker):
    # SUMO refuses a seed beyond its integer range: those runs fail (after their retry)
    bad = _study(one_worker.out_dir, replace(SMALL, seeds=(0, 2**31)), workers=2)
    assert bad.executed == 2
    failed = bad.failed
    assert list(failed["seed"]) == [2**31] * 2
    # SUMO's own message, passed on
    assert all("SUMO could not load" in e and "seed" in e for e in failed["error"])
    kept = bad.runs[bad.runs["status"] == "ok"]
    pd.testing.assert_frame_equal(_measures(kept),
                                  _measures(one_worker.runs[one_worker.runs["seed"] == 0]))
    assert not any(str(2**31) in p.name for p in (one_worker.out_dir / "runs").glob("*.json"))
    md = (one_worker.out_dir / "summary.md").read_text()
    assert "2 of 4 runs finished (2 failed)" in md and "Failed runs" in md


def test_a_study_whose_every_run_failed_still_reports_them(tmp_path):
    from atd3_sumo.studies.zone_report import summarise, write_report

    highway = load_scenario("highway")
    runs = pd.DataFrame([{"placement": s.placement, "offset_s": s.offset_s,
                          "demand_scale": s.demand_scale, "share": s.share, "seed": s.seed,
                          "status": "failed", "error": "RuntimeError: no SUMO", "key": str(k)}
                         for k, s in enumerate(grid(SMALL))])
    write_report(tmp_path, highway, SMALL, study_sites(highway, SMALL), 30.0, runs,
                 summarise(runs, SMALL.bootstrap, SMALL.thresholds), "p.pt")
    md = (tmp_path / "summary.md").read_text()
    assert "0 of 4 runs finished (4 failed)" in md and md.count("RuntimeError: no SUMO") == 4
    assert "No placement has fewer conflicts" in md
    assert not (tmp_path / "placement.png").exists()  # nothing to plot


def test_cli_rejects_bad_study_input(tmp_path, capsys):
    # 200 s of driving at the zone speed before the merge lies before the road's start
    assert main(["zones", "highway", "--offsets", "200", "--out", str(tmp_path / "a")]) == 2
    assert "before the start of the road" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # an option value out of range: argparse refuses it
        main(["zones", "highway", "--seeds", "0", "--out", str(tmp_path / "b")])
    assert main(["zones", "highway", "--duration", "30", "--out", str(tmp_path / "c")]) == 2
    assert "warm-up" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["zones", "highway", "--demand-scale", "0", "--out", str(tmp_path / "d")])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sumo
@pytest.mark.slow
def test_interrupted_study_keeps_finished_runs_and_resumes(tmp_path):
    out = tmp_path / "z"
    args = ["zones", "highway", "--offsets", "0.3", "--seeds", "2", "--duration", "30",
            "--warmup", "5", "--workers", "1", "--no-progress", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "import sys, atd3_sumo.cli as c; sys.exit(c.main(sys.argv[1:]))"
    err_path = tmp_path / "interrupted.err"  # a file, not a pipe nobody reads while waiting
    with err_path.open("w") as err_file:
        p = subprocess.Popen([sys.executable, "-c", code, *args], env=env, cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=err_file)
        # the event: the first run's result in the cache (written whole, then renamed into
        # place); the three runs to go take seconds each, a poll 50 ms. The limit only
        # keeps a hung study from hanging the suite.
        hung = time.monotonic() + 1800
        while not list((out / "runs").glob("*.json")):
            assert p.poll() is None, err_path.read_text()
            assert time.monotonic() < hung, "no run finished in 30 min"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        p.wait()
    err = err_path.read_text()
    assert p.returncode == 130, err
    assert "run the same command again to resume" in err
    done = len(list((out / "runs").glob("*.json")))
    assert 1 <= done < 4 and not (out / "summary.md").exists()
    again = subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=ROOT,
                           capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert f"{4 - done} runs executed, {done} from the cache" in again.stdout
    assert np.isfinite(pd.read_csv(out / "placement.csv")["veh_km"]).all()
