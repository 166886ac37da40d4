"""Real SUMO runs of the highway scenario: outputs, trace schema, completeness, determinism."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from atd3_sumo.cli import main
from atd3_sumo.sumo.outputs import trace_columns
from atd3_sumo.sumo.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario import load_scenario

pytestmark = pytest.mark.sumo

DURATION_S = 40.0


@pytest.fixture(scope="module")
def highway_run(policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("hw") / "run"
    summary = run_scenario(load_scenario("highway"), policy, out,
                           RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False))
    return out, summary


def test_outputs_and_summary(highway_run):
    out, summary = highway_run
    for name in ("traces.parquet", "fcd.parquet", "ssm.xml", "ssm_conflicts.csv",
                 "collisions.xml", "collisions.csv", "summary.json"):
        assert (out / name).is_file(), name
    assert json.loads((out / "summary.json").read_text()) == summary
    assert summary["steps"] == int(DURATION_S / 0.1)
    assert 0 < summary["learned_vehicles"] < summary["vehicles"]
    assert summary["real_time_factor"] > 0
    assert summary["learned_control_steps"] > 0
    assert summary["collisions"] == 0


def test_trace_schema_and_no_vehicle_dropped(highway_run):
    out, _ = highway_run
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


def test_same_seed_same_traces(highway_run, policy, tmp_path):
    out, _ = highway_run
    again = tmp_path / "again"
    run_scenario(load_scenario("highway"), policy, again,
                 RunConfig(seed=5, share=0.5, duration_s=DURATION_S, progress=False))
    pd.testing.assert_frame_equal(pd.read_parquet(out / "traces.parquet"),
                                  pd.read_parquet(again / "traces.parquet"))


def test_cli_run_csv_and_bad_input(policy_path, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["run", "ring", "--policy", str(policy_path), "--duration", "5",
               "--seed", "1", "--csv", "--no-progress", "--out", str(out)])
    assert rc == 0
    assert (out / "traces.csv").is_file() and (out / "summary.json").is_file()
    assert main(["run", "ring", "--policy", str(tmp_path / "none.pt"), "--out",
                 str(tmp_path / "x")]) == 1
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "ring", "--share", "1.5", "--out", str(tmp_path / "y")])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["cli"]  # no half-written folders
