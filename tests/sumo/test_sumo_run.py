"""Real SUMO runs of the highway scenario: outputs, trace schema, completeness, determinism."""

from __future__ import annotations

import json
import time

import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.evaluation.envelope_share import envelope_share, read_trace
from atd3_sumo.sumo.control.controller import ControllerConfig
from atd3_sumo.sumo.outputs.traces import trace_columns
from atd3_sumo.sumo.run.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario.description import load_scenario

pytestmark = pytest.mark.sumo

DURATION_S = 40.0


@pytest.fixture(scope="module")
def highway_run(policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "run"
    start = time.perf_counter()
    summary = run_scenario(load_scenario("highway"), policy, out, ALLOW)
    return out, summary, time.perf_counter() - start


ALLOW = RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False,
                  controller=ControllerConfig(envelope="allow", envelope_rule="box"))
"""Learned drivers keep control where a decision leaves their training envelope (it is
counted, not handed to SUMO), so that every decision they would make is in the trace."""


def test_outputs_and_summary(highway_run):
    out, summary, wall = highway_run
    for name in ("traces.parquet", "fcd.parquet", "ssm_conflicts.csv",
                 "collisions.xml", "collisions.csv", "summary.json"):
        assert (out / name).is_file(), name
    assert summary["ssm"]["engine"] == "following"  # the flat-memory meter by default
    assert not (out / "ssm.xml").exists()
    assert json.loads((out / "summary.json").read_text()) == summary
    assert summary["steps"] == int(DURATION_S / 0.1)
    assert 0 < summary["learned_vehicles"] < summary["vehicles"]
    # simulated seconds per second of stepping, a part of the run's wall time (the rest:
    # starting SUMO, the first policy pass, writing the outputs)
    assert 0 < DURATION_S / summary["real_time_factor"] <= wall
    assert summary["learned_control_steps"] > 0
    assert summary["collisions"] == 0


def test_learned_drivers_stay_inside_their_training_envelope(highway_run, policy):
    """The highway is NGSIM's congested regime: >= 90 % of learned decisions inside."""
    out, summary, _ = highway_run
    share = envelope_share(read_trace(out), policy.envelope)
    assert share["decisions"] > 1000
    assert share["inside_share"] >= 0.9
    assert summary["collisions_involving_learned"] == 0


def test_cli_demand_scale_scales_the_inserted_vehicles(highway_run, policy_path, tmp_path):
    out, _, _ = highway_run
    half = tmp_path / "half"
    assert main(["run", "highway", "--policy", str(policy_path), "--duration", "30",
                 "--demand-scale", "0.5", "--no-progress", "--out", str(half)]) == 0
    fcd = pd.read_parquet(out / "fcd.parquet", columns=["timestep_time", "vehicle_id"])
    full = fcd.loc[fcd["timestep_time"] < 30.0, "vehicle_id"].nunique()
    assert json.loads((half / "summary.json").read_text())["vehicles"] / full == \
        pytest.approx(0.5, abs=0.08)
    with pytest.raises(SystemExit):
        main(["run", "highway", "--demand-scale", "0", "--out", str(tmp_path / "bad")])
    assert not (tmp_path / "bad").exists()


def test_trace_schema_and_no_vehicle_dropped(highway_run):
    out, _, _ = highway_run
    trace = pd.read_parquet(out / "traces.parquet")
    assert list(trace.columns) == trace_columns(10)
    fcd = pd.read_parquet(out / "fcd.parquet")
    # a capped vehicle's type becomes 'learned@<id>'
    learned_fcd = fcd[fcd["vehicle_type"].str.split("@").str[0] == "learned"]
    assert len(trace) == len(learned_fcd)
    joined = trace.merge(fcd, left_on=["vehicle", "time_s"],
                         right_on=["vehicle_id", "timestep_time"], how="left", validate="1:1")
    assert joined["vehicle_id"].notna().all()
    assert (joined["lane"] == joined["vehicle_lane"]).all()
    assert (joined["speed_mps"] - joined["vehicle_speed"]).abs().max() < 1e-3  # FCD: float32
    learned = trace[trace["control"] == "learned"]
    assert learned[[f"beta_{j}" for j in range(1, 11)]].sum(axis=1).sub(1).abs().max() < 1e-5
    assert learned["accel_applied_mps2"].notna().all()
    sumo_driven = trace[trace["control"] == "sumo"]
    assert sumo_driven["reason"].isin(["warmup", "no_leader", "lane_end"]).all()
    assert sumo_driven["accel_cmd_mps2"].isna().all()
    assert summary_counts_match(out, trace)


def summary_counts_match(out, trace) -> bool:
    """The streamed summary counts equal those recounted from the trace on disk."""
    from atd3_sumo.sumo.control.run_tally import tally_trace

    summary = json.loads((out / "summary.json").read_text())
    again = tally_trace(trace).reasons()
    return (summary["trace_rows"] == len(trace)
            and all(summary[k] == v for k, v in again.items()))


def test_same_seed_same_traces(highway_run, policy, tmp_path):
    out, _, _ = highway_run
    again = tmp_path / "again"
    run_scenario(load_scenario("highway"), policy, again, ALLOW)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "traces.parquet"),
                                  pd.read_parquet(again / "traces.parquet"))


def _narrow_box():
    """A training envelope that ends at 12 m/s: the highway's drivers leave it."""
    import numpy as np

    from atd3_sumo.envelope import TrainingEnvelope

    return TrainingEnvelope.fit(np.stack([np.linspace(0, 12, 100), np.linspace(-2, 2, 100),
                                          np.linspace(2, 60, 100)], axis=-1))


def test_envelope_handover_and_allow(policy, tmp_path):
    """By default a decision outside the box is SUMO's for that step (reason
    out_of_envelope); 'allow' keeps learned control and counts the same decisions as
    outside."""
    from dataclasses import replace

    boxed = replace(policy, envelope=_narrow_box())
    allowed, handed = (run_scenario(
        load_scenario("highway"), boxed, tmp_path / mode,
        RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False,
                  controller=ControllerConfig(envelope=mode, envelope_rule="box")))
        for mode in ("allow", "handover"))
    a, h = allowed["envelope"], handed["envelope"]
    assert (a["in_force"], h["in_force"]) == ("allow", "handover")
    assert a["decisions_outside"] > 0 and a["decisions_tested"] == allowed["learned_control_steps"]
    assert allowed["handovers_to_sumo_vehicle_steps"]["out_of_envelope"] == 0
    trace = pd.read_parquet(tmp_path / "handover" / "traces.parquet")
    out = trace[trace["reason"] == "out_of_envelope"]
    assert len(out) == h["decisions_outside"] == \
        handed["handovers_to_sumo_vehicle_steps"]["out_of_envelope"] > 0
    assert (out["control"] == "sumo").all() and out["accel_cmd_mps2"].isna().all()
    assert handed["learned_control_steps"] == h["decisions_inside"]
    assert h["share_inside"] == pytest.approx(h["decisions_inside"] / h["decisions_tested"])


def test_the_spread_rule_hands_uncertain_decisions_to_sumo(policy, tmp_path):
    """Under the spread rule a decision whose members disagree beyond the policy's threshold
    is SUMO's for that step (reason uncertain), the box untested; 'both' tests both."""
    from dataclasses import replace

    from atd3_sumo.envelope import SpreadThreshold

    assert policy.members > 1 and policy.spread_threshold is not None  # the default
    # a low threshold, and a box that ends at 12 m/s: both tests bite on the highway
    tight = replace(policy, spread_threshold=SpreadThreshold(0.05, 50.0, 1),
                    envelope=_narrow_box())
    runs = {}
    for rule in ("spread", "both"):
        runs[rule] = run_scenario(
            load_scenario("highway"), tight, tmp_path / rule,
            RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False,
                      controller=ControllerConfig(envelope_rule=rule)))
    s, trace = runs["spread"], pd.read_parquet(tmp_path / "spread" / "traces.parquet")
    unsure = trace[trace["reason"] == "uncertain"]
    assert (s["envelope"]["rule"], s["envelope"]["spread_threshold_mps2"]) == ("spread", 0.05)
    assert "low" not in s["envelope"] and \
        s["handovers_to_sumo_vehicle_steps"]["out_of_envelope"] == 0
    assert len(unsure) == s["handovers_to_sumo_vehicle_steps"]["uncertain"] == \
        s["envelope"]["decisions_outside"] > 0
    assert (unsure["control"] == "sumo").all() and unsure["accel_cmd_mps2"].isna().all()
    assert s["learned_control_steps"] == s["envelope"]["decisions_inside"] > 0
    both = runs["both"]["handovers_to_sumo_vehicle_steps"]
    assert both["uncertain"] > 0 and both["out_of_envelope"] > 0
    assert runs["both"]["envelope"]["decisions_outside"] == \
        both["uncertain"] + both["out_of_envelope"]


def test_training_drivers_meet_their_own_spread_threshold_and_the_unknown_driver_its(
        policy, tmp_path):
    """A file with a drawn drivers' threshold tests a drawn driver's decision against it and
    the unknown driver's (--drivers mean) against the other."""
    from dataclasses import replace

    from atd3_sumo.envelope import SpreadThreshold

    split = replace(policy, spread_threshold=SpreadThreshold(10.0, 50.0, 1,
                                                             drawn_threshold_mps2=0.05))
    handed = {}
    for drivers in ("population", "mean"):
        s = run_scenario(load_scenario("highway"), split, tmp_path / drivers,
                         RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False,
                                   drivers=drivers))
        handed[drivers] = s["handovers_to_sumo_vehicle_steps"]["uncertain"]
        assert s["envelope"]["drawn_spread_threshold_mps2"] == 0.05
    assert handed["population"] > 0 and handed["mean"] == 0


def test_policy_without_envelope_keeps_learned_control(policy, tmp_path):
    from dataclasses import replace

    bare = replace(policy, envelope=None, spread_threshold=None)
    s = run_scenario(load_scenario("ring"), bare, tmp_path / "r",
                     RunConfig(seed=0, share=1.0, duration_s=5.0, progress=False))
    assert s["envelope"] == {"in_force": "no envelope", "decisions_tested": 0}
    assert s["learned_control_steps"] > 0


def test_cli_run_csv_and_bad_input(policy_path, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["run", "ring", "--policy", str(policy_path), "--duration", "5",
               "--seed", "1", "--csv", "--no-progress", "--out", str(out)])
    assert rc == 0
    assert (out / "traces.csv").is_file() and (out / "summary.json").is_file()
    assert main(["run", "ring", "--policy", str(tmp_path / "none.pt"), "--out",
                 str(tmp_path / "x")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "ring", "--share", "1.5", "--out", str(tmp_path / "y")])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["cli"]  # no half-written folders


def test_ssm_range_and_no_ssm(policy_path, tmp_path):
    """Long congested runs can shrink SUMO's SSM device or leave it out (its pair histories
    are most of their memory); the traces do not change, the SSM outputs do."""
    runs = {}
    for name, extra in (("full", []), ("short", ["--ssm-range", "20"]), ("off", ["--no-ssm"])):
        out = tmp_path / name
        assert main(["run", "ring", "--duration", "20", "--policy", str(policy_path),
                     "--out", str(out), "--no-progress", *extra]) == 0
        runs[name] = (json.loads((out / "summary.json").read_text()),
                      pd.read_parquet(out / "traces.parquet"))
    assert runs["short"][0]["run_config"]["ssm"]["range_m"] == 20.0
    assert runs["off"][0]["ssm"].startswith("off") and runs["off"][0]["run_config"]["ssm"] is None
    assert not (tmp_path / "off" / "ssm.xml").exists()
    assert (tmp_path / "short" / "ssm_conflicts.csv").is_file()
    for name in ("short", "off"):
        pd.testing.assert_frame_equal(runs["full"][1], runs[name][1])


SAVE_TWICE = """
import gzip, re, sys, warnings
from pathlib import Path
from atd3_sumo.policy_file import load_policy
from atd3_sumo.sumo.run.runner import RunConfig, run_sumocfg
out, cfg = Path(sys.argv[1]), sys.argv[2]
policy = load_policy(sys.argv[3])
for k in range(2):
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always")
        run_sumocfg(cfg, policy, out / f"run{k}", RunConfig(seed=3, duration_s=20.0, share=0.2,
                    progress=False, ssm=None), save_state=out / f"state{k}.xml.gz")
    counts = re.search(r"<rngState[^>]*>", gzip.open(out / f"state{k}.xml.gz", "rt").read())
    print(k, any("ran a simulation before" in str(w.message) for w in said), counts.group(0))
"""


@pytest.mark.sumo
def test_a_state_saved_after_an_earlier_simulation_is_flagged(policy_path, tmp_path):
    """libsumo counts the random draws of every simulation of a process: the same run saved
    second in a process carries more draws than saved first, and the runner warns."""
    import subprocess
    import sys

    from atd3_sumo.shipped import NETWORKS_DIR

    cfg = NETWORKS_DIR / "highway" / "highway.sumocfg"
    lines = subprocess.run([sys.executable, "-c", SAVE_TWICE, str(tmp_path), str(cfg),
                            str(policy_path)], capture_output=True, text=True,
                           check=True).stdout.splitlines()
    (_, warned_first, counts_first), (_, warned_second, counts_second) = (
        line.split(" ", 2) for line in lines[-2:])
    assert (warned_first, warned_second) == ("False", "True")
    assert counts_first != counts_second  # the same run, other generator counts
