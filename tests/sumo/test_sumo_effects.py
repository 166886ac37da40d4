"""Deceleration zones and advertisement segments change behaviour in the expected direction.

- zone: inside it, learned and SUMO-driven vehicles drive at most the zone speed, far
  slower than without it (the learned ones through the zone_limit fail-safe, the SUMO ones
  through their capped maximum speed);
- ad segment: glancing learned drivers decide from stale observations, so their following
  degrades: behind a recorded NGSIM leader (the replay scenario, the same policy, episode
  and seed), a follower passing an advertisement drives otherwise, comes closer to its
  leader and has to brake harder than one without it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.sumo.control.controller import ControllerConfig
from atd3_sumo.sumo.run.replay import FOLLOWER, ReplayHook, load_replay_episode
from atd3_sumo.sumo.run.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario.description import AdSegment, DecelerationZone, load_scenario

pytestmark = pytest.mark.sumo

ZONE = DecelerationZone(start_m=350.0, length_m=250.0, speed_mps=6.0)
ALLOW = ControllerConfig(envelope="allow")
"""Learned control kept outside the training envelope: these tests are about the effects."""


def _zone_speeds(out):
    trace = pd.read_parquet(out / "traces.parquet")
    fcd = pd.read_parquet(out / "fcd.parquet")
    inside = (ZONE.start_m + 50, ZONE.end_m)  # past the first 50 m, settled at the limit
    learned = trace[trace["chainage_m"].between(*inside) & trace["edge"].eq("A_B")]
    # main-line edge A_B starts at x = 0 and runs along x: there, x is the chainage
    sumo = fcd[fcd["vehicle_type"].str.startswith("sumo")
               & fcd["vehicle_lane"].str.startswith("A_B_") & fcd["vehicle_x"].between(*inside)]
    return learned["speed_mps"], sumo["vehicle_speed"]


def test_deceleration_zone_slows_both_kinds(policy, tmp_path):
    base = load_scenario("highway")
    cfg = RunConfig(seed=3, share=0.5, duration_s=45.0, progress=False, controller=ALLOW)
    with_zone = run_scenario(base.with_zones([ZONE]), policy, tmp_path / "z", cfg)
    run_scenario(base.with_zones([]), policy, tmp_path / "n", cfg)
    zl, zs = _zone_speeds(tmp_path / "z")
    nl, ns = _zone_speeds(tmp_path / "n")
    assert len(zl) > 50 and len(zs) > 50 and len(nl) > 50 and len(ns) > 50
    assert zl.max() <= ZONE.speed_mps + 0.5 and zs.max() <= ZONE.speed_mps + 0.5
    assert nl.mean() > ZONE.speed_mps + 3 and ns.mean() > ZONE.speed_mps + 3
    assert with_zone["interventions_vehicle_steps"]["zone_limit"] > 0


def test_ad_segment_degrades_following(policy, tmp_path):
    replay = load_scenario("ngsim_replay")
    episode = load_replay_episode(replay)
    ad = AdSegment(start_m=0.0, length_m=400.0, glances_per_passage=20.0)
    runs = {}
    for name, scenario in (("plain", replay), ("ad", replace(replay, ad_segments=(ad,)))):
        hook = ReplayHook(scenario, episode, policy.history_steps)
        summary = run_scenario(scenario, policy, tmp_path / name,
                               RunConfig(seed=1, duration_s=hook.duration_s, progress=False,
                                         controller=ALLOW), hook)
        trace = pd.read_parquet(tmp_path / name / "traces.parquet")
        runs[name] = (summary, trace[trace["vehicle"] == FOLLOWER])
    (plain, a), (distracted, b) = runs["plain"], runs["ad"]
    assert plain["glances"]["learned"] == 0 and distracted["glances"]["learned"] > 5
    assert not a["glancing"].any() and b["glancing"].mean() > 0.1
    # while glancing the window is stale, so consecutive commands of a glance are identical
    g = b[b["glancing"] & (b["control"] == "learned")]
    assert (g["accel_cmd_mps2"].diff().dropna().abs() < 1e-9).mean() > 0.5
    # a driver acting on stale observations drives differently, closes in on the leader
    # more and then brakes harder (whether it also strays further from the recorded speed
    # depends on the episode: with the closed-loop-trained actor it does not, on this one)
    n = min(len(a), len(b))
    assert np.abs(b["speed_mps"].to_numpy()[:n] - a["speed_mps"].to_numpy()[:n]).mean() > 0.05
    assert b["gap_m"].min() < a["gap_m"].min() - 0.5
    assert b["accel_applied_mps2"].min() < a["accel_applied_mps2"].min() - 0.05
