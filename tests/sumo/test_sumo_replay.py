"""The NGSIM replay scenario in SUMO reproduces the offline closed-loop replay."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from atd3_sumo.envs.rollout import rollout
from atd3_sumo.sumo.control.controller import ControllerConfig
from atd3_sumo.sumo.run.replay import FOLLOWER, ReplayHook, load_replay_episode
from atd3_sumo.sumo.run.runner import RunConfig, run_scenario
from atd3_sumo.sumo.scenario.description import load_scenario

pytestmark = pytest.mark.sumo

SPEED_TOLERANCE_MPS = 1e-4
"""Both sides compute the same trapezoid kinematics in float64 from the same float32
observations; what differs is rounding: the start state enters SUMO through departPos /
departSpeed strings with 6 decimals (<= 1e-6 m, m/s), SUMO derives the gap from positions
and lengths (about 1e-12 m), and a float32 observation may round the other way, moving the
actor's output by ~1e-7 m/s². The car-following loop damps such differences (measured:
< 1e-6 m/s over 400 steps), so 1e-4 m/s leaves a margin of 100 and still fails on any
one-step offset, wrong gap definition or lost acceleration (those give > 1e-2 m/s)."""


def test_replay_scenario_matches_offline_closed_loop(policy, tmp_path):
    scenario = load_scenario("ngsim_replay")
    episodes = load_replay_episode(scenario)
    hook = ReplayHook(scenario, episodes, policy.history_steps)
    summary = run_scenario(scenario, policy, tmp_path / "out",
                           RunConfig(seed=0, duration_s=hook.duration_s, progress=False,
                                     controller=ControllerConfig(envelope="allow")), hook)
    trace = pd.read_parquet(tmp_path / "out" / "traces.parquet")
    follower = trace[trace["vehicle"] == FOLLOWER]
    offline = rollout(policy, episodes, policy.history_steps)

    assert not any(summary["interventions_vehicle_steps"].values())
    assert summary["collisions"] == 0
    assert (follower["control"] == "learned").all()  # warm-up came from the record
    # trace row 0 is episode row T-1 (the start); rows 1.. are the simulated rows T..L-1
    sumo_speed = follower["speed_mps"].to_numpy()[1:]
    assert sumo_speed.shape == offline.speed_mps[0].shape
    np.testing.assert_allclose(sumo_speed, offline.speed_mps[0], rtol=0,
                               atol=SPEED_TOLERANCE_MPS)
    np.testing.assert_allclose(follower["gap_m"].to_numpy()[1:], offline.gap_m[0], rtol=0,
                               atol=10 * SPEED_TOLERANCE_MPS)
    beta = follower[[f"beta_{j}" for j in range(1, 11)]].to_numpy()[:-1]
    np.testing.assert_allclose(beta, offline.attention[0], atol=1e-4)
