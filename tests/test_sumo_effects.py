"""Deceleration zones and advertisement segments change behaviour in the expected direction.

- zone: inside it, learned and SUMO-driven vehicles drive at most the zone speed, far
  slower than without it (the learned ones through the zone_limit fail-safe, the SUMO ones
  through their capped maximum speed);
- ad segment: glancing learned drivers decide from stale observations, so their following
  degrades: on a ring covered by an advertisement, the smallest gap shrinks and
  accelerations grow more erratic (larger SD) than on the same ring without one.
"""

from __future__ import annotations

from dataclasses import replace

import pandas as pd
import pytest

from atd3_sumo.sumo.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario import AdSegment, DecelerationZone, load_scenario

pytestmark = pytest.mark.sumo

ZONE = DecelerationZone(start_m=350.0, length_m=250.0, speed_mps=15.0)


def _zone_speeds(out):
    trace = pd.read_parquet(out / "traces.parquet")
    fcd = pd.read_parquet(out / "fcd.parquet")
    inside = (ZONE.start_m + 50, ZONE.end_m)  # past the first 50 m, settled at the limit
    learned = trace[trace["chainage_m"].between(*inside) & trace["edge"].eq("A_B")]
    # main-line edge A_B starts at x = 0 and runs along x: there, x is the chainage
    sumo = fcd[fcd["vehicle_type"].str.startswith("sumo")
               & fcd["vehicle_lane"].str.startswith("A_B_") & fcd["vehicle_x"].between(*inside)]
    return learned["speed_mps"], sumo["vehicle_speed"]


def test_deceleration_zone_slows_both_kinds(stand_in_policy, tmp_path):
    base = load_scenario("highway")
    cfg = RunConfig(seed=3, share=0.5, duration_s=45.0, progress=False)
    with_zone = run_scenario(base.with_zones([ZONE]), stand_in_policy, tmp_path / "z", cfg)
    run_scenario(base.with_zones([]), stand_in_policy, tmp_path / "n", cfg)
    zl, zs = _zone_speeds(tmp_path / "z")
    nl, ns = _zone_speeds(tmp_path / "n")
    assert len(zl) > 50 and len(zs) > 50 and len(nl) > 50 and len(ns) > 50
    assert zl.max() <= ZONE.speed_mps + 0.5 and zs.max() <= ZONE.speed_mps + 0.5
    assert nl.mean() > ZONE.speed_mps + 5 and ns.mean() > ZONE.speed_mps + 5
    assert with_zone["interventions"].get("zone_limit", 0) > 0


def test_ad_segment_degrades_following(stand_in_policy, tmp_path):
    ring = load_scenario("ring")
    ad = AdSegment(start_m=0.0, length_m=270.0, glances_per_passage=5.0)
    cfg = RunConfig(seed=2, share=1.0, duration_s=50.0, progress=False)
    plain = run_scenario(ring, stand_in_policy, tmp_path / "plain", cfg)
    distracted = run_scenario(replace(ring, ad_segments=(ad,)), stand_in_policy,
                              tmp_path / "ad", cfg)
    a = pd.read_parquet(tmp_path / "plain" / "traces.parquet")
    b = pd.read_parquet(tmp_path / "ad" / "traces.parquet")
    assert plain["glances"]["learned"] == 0 and distracted["glances"]["learned"] > 10
    assert not a["glancing"].any() and b["glancing"].any() and b["in_ad"].all()
    # while glancing the window is stale, so consecutive commands of a glance are identical
    g = b[b["glancing"] & (b["control"] == "learned")].sort_values(["vehicle", "time_s"])
    same = g.groupby("vehicle")["accel_cmd_mps2"].diff().dropna()
    assert (same.abs() < 1e-9).mean() > 0.5
    late_a, late_b = a[a["time_s"] > 15], b[b["time_s"] > 15]
    assert late_b["gap_m"].min() < late_a["gap_m"].min()
    assert late_b["accel_applied_mps2"].std() > late_a["accel_applied_mps2"].std()
