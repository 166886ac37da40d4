"""The deceleration-zone placement study on a user's own SUMO configuration plus an
overlay: saved-state starts (common random numbers), SUMO's measurements, the cache,
resume, a run stopped inside its worker, a two-node Ray cluster, bad input, the report
(real SUMO runs through Ray, on a motorway merge built here with netconvert)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.cli.sumo_cmd import SHIPPED_POLICY
from atd3_sumo.policy_file import load_policy
from atd3_sumo.studies.ray_runs import ParallelConfig
from atd3_sumo.studies.zone_placement import (
    NO_ZONE,
    StudyConfig,
    code_digest,
    grid,
    placement_overlay,
    placement_study,
    study_sites,
    warm_up,
)
from atd3_sumo.sumo.binaries import sumo_binary
from atd3_sumo.sumo.outputs.measurement_outputs import read_summary, read_tripinfo
from atd3_sumo.sumo.run.runner import RunConfig
from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles

ROOT = Path(__file__).resolve().parents[2]
SMALL = StudyConfig(offsets_s=(0.3,), seeds=(0, 1), warmup_s=60.0, settle_s=10.0,
                    measured_s=40.0, detector_period_s=10.0, occupancy_period_s=1.0)
"""2 placements (no zone, 0.3 s) x 2 seeds; 60 s of warm-up, 10 s settling, 40 s measured."""
TIMING = {"wall_time_s"}  # the only columns allowed to differ between executions

NODES = """<nodes>
    <node id="a" x="0" y="0"/><node id="b" x="800" y="0"/><node id="c" x="1100" y="0"/>
    <node id="d" x="1500" y="0"/><node id="r" x="500" y="-150"/>
</nodes>"""
EDGES = """<edges>
    <edge id="a_b" from="a" to="b" numLanes="2" speed="15"/>
    <edge id="r_b" from="r" to="b" numLanes="1" speed="12"/>
    <edge id="b_c" from="b" to="c" numLanes="3" speed="15"/>
    <edge id="c_d" from="c" to="d" numLanes="2" speed="15"/>
</edges>"""
CONNECTIONS = """<connections>
    <connection from="r_b" to="b_c" fromLane="0" toLane="0"/>
    <connection from="a_b" to="b_c" fromLane="0" toLane="1"/>
    <connection from="a_b" to="b_c" fromLane="1" toLane="2"/>
    <connection from="b_c" to="c_d" fromLane="1" toLane="0"/>
    <connection from="b_c" to="c_d" fromLane="2" toLane="1"/>
</connections>"""
ROUTES = """<routes>
    <vType id="car" carFollowModel="IDM" accel="1.5" decel="3.0" emergencyDecel="9.0"
           minGap="2.0" length="4.5" maxSpeed="30" speedFactor="normc(1,0.1,0.2,2)"/>
    <route id="main" edges="a_b b_c c_d"/>
    <route id="in" edges="r_b b_c c_d"/>
    <flow id="main" type="car" route="main" begin="0" end="3600" vehsPerHour="2400"
          departLane="free" departSpeed="max"/>
    <flow id="in" type="car" route="in" begin="0" end="3600" vehsPerHour="500"
          departLane="0" departSpeed="max"/>
</routes>"""

@pytest.fixture(scope="module")
def merge(tmp_path_factory) -> ScenarioFiles:
    """A user's folder: the network under net/, the demand under demand/, a .cfg naming them
    relatively (and an output of its own into out/), and an overlay beside it."""
    d = tmp_path_factory.mktemp("merge")
    (d / "net").mkdir()
    (d / "demand").mkdir()
    for name, text in (("m.nod.xml", NODES), ("m.edg.xml", EDGES), ("m.con.xml", CONNECTIONS)):
        (d / "net" / name).write_text(text)
    subprocess.run([sumo_binary("netconvert"), "-n", "m.nod.xml", "-e", "m.edg.xml",
                    "-x", "m.con.xml", "-o", "merge.net.xml", "--no-turnarounds", "true"],
                   cwd=d / "net", check=True, capture_output=True)
    (d / "demand" / "merge.rou.xml").write_text(ROUTES)
    (d / "merge.cfg").write_text("""<configuration>
    <input><net-file value="net/merge.net.xml"/><route-files value="demand/merge.rou.xml"/>
    </input>
    <time><begin value="0"/><end value="100"/><step-length value="0.1"/></time>
    <processing><collision.mingap-factor value="0"/><step-method.ballistic value="true"/>
        <time-to-teleport value="-1"/></processing>
    <output><vehroute-output value="out/routes.xml"/></output>
</configuration>""")
    overlay = {"corridor": ["a_b", "b_c", "c_d"],
               "hotspot": {"edge": "b_c", "pos_m": 0.0, "length_m": 299.0, "kind": "merge"},
               "zones": [{"edge": "a_b", "pos_m": 400.0, "length_m": 200.0, "speed_mps": 8.33}]}
    (d / "merge.overlay.json").write_text(json.dumps(overlay))
    return ScenarioFiles.resolve(d / "merge.cfg", d / "merge.overlay.json")


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray with 2 CPUs for the studies of this module (a study reuses a running
    Ray; its `workers` caps the runs in flight)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


def _study(scenario, out, cfg=SMALL, workers=2, **parallel):
    return placement_study(scenario, SHIPPED_POLICY, out, cfg,
                           ParallelConfig(workers=workers, progress=False, **parallel))


def _measures(runs: pd.DataFrame) -> pd.DataFrame:
    return runs.drop(columns=sorted(TIMING)).reset_index(drop=True).astype(
        {c: float for c in runs.columns if runs[c].dtype.kind in "iu" and c != "seed"})


@pytest.fixture(scope="module")
def kept(merge, tmp_path_factory, ray_session):
    """The small study on the user's files, every run's SUMO outputs kept."""
    return _study(merge, tmp_path_factory.mktemp("zones") / "kept",
                  replace(SMALL, keep_outputs=True))


def test_grid_and_config_checks(merge):
    cfg = StudyConfig(offsets_s=(5.0, 2.0), seeds=(0, 1))
    assert cfg.placements_s == (None, 0.3, 2.0, 5.0)
    assert [s.placement for s in grid(cfg)[:4]] == [NO_ZONE, "0.3 s", "2 s", "5 s"]
    assert cfg.measured_s >= 20 * 60  # steady state by default: 20 minutes measured
    for bad in (dict(seeds=()), dict(seeds=(1, 1)), dict(offsets_s=(-1.0,)),
                dict(demand_scales=(0.0,)), dict(shares=(1.5,)), dict(settle_s=15.0),
                dict(measured_s=0.0), dict(warmup_s=0.0)):
        with pytest.raises(ValueError):
            StudyConfig(**bad)
    with pytest.raises(ValueError, match="section"):
        study_sites(merge.read().layout, StudyConfig(offsets_s=(2.0,), section_upstream_m=100.0))


@pytest.mark.sumo
@pytest.mark.slow
def test_every_placement_starts_from_the_seeds_saved_state(kept):
    runs = kept.runs
    assert kept.executed == 2 + 4 and list(runs["status"]) == ["ok"] * 4
    assert (runs["start_s"] == SMALL.warmup_s).all() and (runs["initial_vehicles"] > 20).all()
    assert (runs.groupby("seed")["initial_vehicles"].nunique() == 1).all()
    # the same vehicles at the same places (the hotspot's FCD), then the zone makes them
    # drive otherwise
    first = {}
    for r in runs[runs["seed"] == 0].itertuples():
        fcd = pd.read_parquet(kept.out_dir / "runs" / r.key / "fcd.parquet")
        assert not (kept.out_dir / "runs" / r.key / "time_space.png").exists()  # none drawn
        assert fcd["timestep_time"].min() == pytest.approx(SMALL.warmup_s)
        assert set(fcd["vehicle_lane"].str.rsplit("_", n=1).str[0]) <= {"b_c", ":c_0"}
        first[r.placement] = fcd.set_index(["timestep_time", "vehicle_id"])["vehicle_pos"]
    t0 = first[NO_ZONE].index.get_level_values(0).min()
    assert len(first[NO_ZONE].loc[t0]) >= 2
    pd.testing.assert_series_equal(first[NO_ZONE].loc[t0], first["0.3 s"].loc[t0])
    joined = pd.concat(first, axis=1, join="inner")
    assert (joined[NO_ZONE] - joined["0.3 s"]).abs().max() > 1.0
    assert runs.loc[runs["seed"] == 0, "veh_km"].nunique() == 2


@pytest.mark.sumo
@pytest.mark.slow
def test_measures_by_hand(kept):
    start = SMALL.warmup_s + SMALL.settle_s
    end = start + SMALL.measured_s
    for r in kept.runs.itertuples():
        run_dir = kept.out_dir / "runs" / r.key
        # veh-km (SUMO's edge data) against SUMO's summary output: vehicles on the road x
        # their mean speed, every second
        summary = read_summary(run_dir / "measurements" / "summary.xml")
        inside = (summary["time_s"] >= start) & (summary["time_s"] < end)
        by_summary = (summary["running"] * summary["mean_speed_mps"])[inside].sum() / 1000
        assert r.veh_km == pytest.approx(by_summary, rel=0.02)
        conflicts = pd.read_csv(run_dir / "ssm_conflicts.csv")
        late = conflicts[(conflicts["begin_s"] >= start) & (conflicts["begin_s"] < end)]
        n = int(((late["min_ttc_s"] < 3) | (late["max_drac_mps2"] > 3)).sum())
        assert r.any_conflicts == n and r.tet_s == pytest.approx(late["tet_s"].sum())
        assert r.any_conflicts_per_1e6_veh_km == pytest.approx(n / r.veh_km * 1e6)
        trace = pd.read_parquet(run_dir / "traces.parquet")
        tr = trace[(trace["time_s"] >= start - 1e-9) & (trace["time_s"] < end - 1e-9)]
        assert r.learned_control_share == pytest.approx((tr["control"] == "learned").mean())
        assert 0 < r.learned_control_share < 1
        # throughput: vehicles whose front crosses the hotspot's end (b_c at 299 m) in the
        # window, from the FCD, against SUMO's induction loops (a vehicle on the loop at a
        # window edge may fall on either side)
        fcd = pd.read_parquet(run_dir / "fcd.parquet")
        on = fcd[fcd["vehicle_lane"].str.startswith("b_c_")]
        crossed = on[on["vehicle_pos"] >= 299.0 - 0.2].groupby("vehicle_id")["timestep_time"].min()
        by_hand = ((crossed >= start) & (crossed < end)).sum() * 3600 / (end - start)
        assert abs(r.throughput_veh_per_h - by_hand) <= 2 * 3600 / (end - start)
        trips = read_tripinfo(run_dir / "measurements" / "tripinfo.xml")
        ended = trips[(trips["arrival_s"] >= start) & (trips["arrival_s"] < end)]
        assert r.trips_ended == len(ended) > 0
        assert r.trip_delay_s == pytest.approx((ended["time_loss_s"]
                                                + ended["depart_delay_s"]).mean())
    summary = kept.summary
    assert list(summary["placement"]) == [NO_ZONE, "0.3 s"]
    zoned = summary.iloc[1]
    for col in ("any_conflicts_per_1e6_veh_km_p", "any_conflicts_per_1e6_veh_km_p_holm",
                "trip_delay_s_diff", "learned_control_share"):
        assert col in summary
    # one placement compared: Holm changes nothing; 2 seeds: the sign-flip p is 0.5 or 1
    assert zoned["throughput_veh_per_h_p_holm"] == zoned["throughput_veh_per_h_p"]
    assert zoned["throughput_veh_per_h_p"] in (0.5, 1.0)
    for name in ("placement.csv", "occupancy.csv", "summary.csv", "summary.md",
                 "placement.png", "tradeoff.png", "occupancy.png"):
        assert (kept.out_dir / name).is_file()
    md = (kept.out_dir / "summary.md").read_text()
    assert "4 of 4 runs finished" in md and "warmed up once for 60 s" in md
    assert "Exploratory only" in md.splitlines()[-1]  # 2 seeds never survive Holm
    occupancy = pd.read_csv(kept.out_dir / "occupancy.csv")
    assert set(occupancy["placement"]) == {NO_ZONE, "0.3 s"}
    assert occupancy["time_s"].min() == pytest.approx(SMALL.warmup_s)


@pytest.mark.sumo
def test_a_study_and_each_of_its_runs_read_the_configuration_once(merge, kept,
                                                                    config_reads):
    """The study's set-up reads the user's configuration once (every run of this one is
    cached: nothing else runs), and so does a run on a worker, from the files it receives;
    each placement's zone is derived from that reading, not read again."""
    again = _study(merge, kept.out_dir, replace(SMALL, keep_outputs=True))
    assert again.executed == 0
    assert [Path(c) for c in config_reads] == [merge.config]
    config_reads.clear()
    read = merge.read()
    overlay = placement_overlay(read.layout, 0.3)
    bundle = read.bundle()
    summary = warm_up(bundle, overlay, RunConfig(seed=0, share=0.2, duration_s=5.0,
                                                 progress=False, ssm=None),
                      1.0, code_digest(), load_policy(SHIPPED_POLICY))
    assert summary["complete"] and len(config_reads) == 2  # merge.read() above, the run's


@pytest.mark.sumo
@pytest.mark.slow
def test_more_seeds_run_only_what_is_new(merge, kept, ray_session):
    more = _study(merge, kept.out_dir, replace(SMALL, seeds=(0, 1, 2), keep_outputs=True))
    assert more.executed == 1 + 2 and len(more.runs) == 6
    pd.testing.assert_frame_equal(_measures(more.runs[more.runs["seed"] < 2]),
                                  _measures(kept.runs))


@pytest.mark.sumo
@pytest.mark.slow
def test_a_run_stopped_inside_its_worker_is_not_cached(merge, ray_session, tmp_path):
    """SIGTERM to the worker process running a placement: the run stops at its next step,
    is reported as failed and is not cached; the next invocation runs it again."""
    import ray

    cfg = replace(SMALL, seeds=(0,), measured_s=400.0)
    out = tmp_path / "z"
    stopped = []
    # this module's own Ray: its workers are children of its raylet (another Ray on the
    # machine, another study's workers, are left alone)
    raylet = ray._private.worker._global_node.all_processes["raylet"][0].process.pid

    def stop_the_run():
        hung = time.monotonic() + 600
        while time.monotonic() < hung and not stopped:
            found = subprocess.run(["pgrep", "-P", str(raylet), "-f", "ray::measure_run"],
                                   capture_output=True, text=True).stdout.split()
            if found:
                time.sleep(3.0)  # well into the run
                os.kill(int(found[0]), signal.SIGTERM)
                stopped.append(int(found[0]))
            time.sleep(0.2)

    killer = threading.Thread(target=stop_the_run)
    killer.start()
    first = _study(merge, out, cfg, workers=1)
    killer.join()
    assert stopped
    failed = first.failed
    assert len(failed) == 1 and "stopped after" in failed["error"].iloc[0]
    assert not (out / "runs" / f"{failed['key'].iloc[0]}.json").exists()
    assert (first.runs["status"] == "ok").sum() == 1
    again = _study(merge, out, cfg, workers=1)
    assert again.executed == 1 and (again.runs["status"] == "ok").all()


@pytest.mark.sumo
@pytest.mark.slow
def test_a_two_node_cluster_gives_the_local_results(merge, kept, tmp_path):
    """A real Ray cluster of two nodes on this machine (separate `ray start` processes),
    reached by its address: the same measures as the local study."""
    import ray

    from tests.ray_cluster import two_node_cluster

    ray.shutdown()  # the module's local Ray; the cluster is joined by address
    try:
        with two_node_cluster(tmp_path) as address:
            remote = _study(merge, tmp_path / "cluster", SMALL, workers=None, address=address)
    finally:
        ray.init(num_cpus=2, include_dashboard=False)  # back for the module's other tests
    pd.testing.assert_frame_equal(_measures(remote.runs).drop(columns="key"),
                                  _measures(kept.runs).drop(columns="key"))


def test_cli_rejects_bad_study_input(merge, tmp_path, capsys):
    out = str(tmp_path / "a")
    assert main(["zones", str(merge.config), "--out", out]) == 2
    assert "needs --overlay" in capsys.readouterr().err
    # 200 s of driving at the zone speed before the merge lies before the road's start
    assert main(["zones", "highway", "--offsets", "200", "--out", out]) == 2
    assert "before the start of the road" in capsys.readouterr().err
    assert main(["zones", "highway", "--settle", "15", "--out", out]) == 2
    assert "multiple of the detector period" in capsys.readouterr().err
    # an overlay that names its policy: the study says so before it checks
    named = merge.config.parent / "named.overlay.json"
    named.write_text(json.dumps({**json.loads(merge.overlay.read_text()),
                                 "policy": str(SHIPPED_POLICY.with_name("atd3_ngsim.pt"))}))
    assert main(["zones", str(merge.config), "--overlay", str(named), "--offsets", "200",
                 "--out", out]) == 2
    err = capsys.readouterr().err
    assert "learned drivers: " in err and "atd3_ngsim.pt (named by" in err
    assert "before the start of the road" in err
    assert main(["zones", "nowhere.sumocfg", "--out", out]) == 2
    assert "no scenario" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # an option value out of range: argparse refuses it
        main(["zones", "highway", "--seeds", "0", "--out", out])
    assert list(tmp_path.iterdir()) == []


def test_a_study_whose_every_run_failed_still_reports_them(merge, tmp_path):
    from atd3_sumo.studies.zone_report import summarise, write_report

    layout = merge.read().layout
    runs = pd.DataFrame([{"placement": s.placement, "offset_s": s.offset_s,
                          "demand_scale": s.demand_scale, "share": s.share, "seed": s.seed,
                          "status": "failed", "error": "RuntimeError: no SUMO", "key": str(k)}
                         for k, s in enumerate(grid(SMALL))])
    write_report(tmp_path, layout, SMALL, study_sites(layout, SMALL), runs, pd.DataFrame(),
                 summarise(runs, SMALL.stats, SMALL.thresholds), "p.pt")
    md = (tmp_path / "summary.md").read_text()
    assert "0 of 4 runs finished (4 failed)" in md and md.count("RuntimeError: no SUMO") == 4
    assert "No placement finished a run" in md
    assert not (tmp_path / "placement.png").exists()  # nothing to plot


def test_shipped_scenario_is_a_config_plus_overlay():
    shipped = ScenarioFiles.resolve("highway")
    assert shipped.config.name == "highway.sumocfg"
    assert shipped.overlay.name == "highway.overlay.json"
    bundle = shipped.read().bundle()
    assert {rel for rel, _ in bundle.files} == {"highway.sumocfg", "highway.net.xml",
                                                "highway.rou.xml"}
    assert bundle.overlay["hotspot"]["kind"] == "merge"


def test_a_bundle_runs_elsewhere(merge, tmp_path):
    """The files a worker receives keep their layout: the configuration's relative names
    resolve in the new folder."""
    bundle = merge.read().bundle()
    assert {rel for rel, _ in bundle.files} == {"merge.cfg", "net/merge.net.xml",
                                                "demand/merge.rou.xml"}
    assert bundle.output_folders == ("out",)  # made on unpacking: SUMO does not make it
    moved = bundle.unpack(tmp_path / "elsewhere")
    assert (tmp_path / "elsewhere" / "out").is_dir()
    layout = moved.read().layout
    assert layout.net_path == (tmp_path / "elsewhere" / "net" / "merge.net.xml").resolve()
    assert layout.hotspot == merge.read().layout.hotspot
    assert moved.read().bundle().digest() == bundle.digest()


@pytest.mark.sumo
def test_interrupted_cli_study_resumes(merge, tmp_path):
    out = tmp_path / "z"
    args = ["zones", str(merge.config), "--overlay", str(merge.overlay), "--offsets", "0.3",
            "--seeds", "1", "--warmup", "30", "--settle", "0", "--measure", "120",
            "--workers", "1", "--no-progress", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    code = "import sys, atd3_sumo.cli as c; sys.exit(c.main(sys.argv[1:]))"
    err_path = tmp_path / "interrupted.err"
    with err_path.open("w") as err_file:
        p = subprocess.Popen([sys.executable, "-c", code, *args], env=env, cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=err_file)
        hung = time.monotonic() + 1800
        while not list((out / "runs").glob("*.json")):  # the first placement is cached
            assert p.poll() is None, err_path.read_text()
            assert time.monotonic() < hung, "no run finished in 30 min"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        p.wait()
    err = err_path.read_text()
    assert p.returncode == 130, err
    assert "run the same command again to resume" in err
    assert not (out / "summary.md").exists()
    again = subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=ROOT,
                           capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert "1 runs executed" in again.stdout
    assert np.isfinite(pd.read_csv(out / "placement.csv")["veh_km"]).all()
