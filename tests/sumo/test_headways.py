"""Time headways: the car-following filter by hand, NGSIM sampling, SUMO's own gaps."""

from __future__ import annotations

import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.sumo.outputs.headways import (
    HeadwayConfig,
    HeadwaySampler,
    episode_headways,
    ks_distance,
    time_headways,
)
from tests.sumo_roads import build_road, drive_at, start_sumo


def test_time_headways_keep_car_following_in_the_speed_range():
    # 20 m at 10 m/s: 2 s; too slow; no leader; 10 s is free driving; too fast; 6 s kept
    h = time_headways([20.0, 10.0, np.nan, 100.0, 5.0, 60.0],
                      [10.0, 4.0, 10.0, 10.0, 16.0, 10.0])
    np.testing.assert_allclose(h, [2.0, 6.0])
    with pytest.raises(ValueError):
        HeadwayConfig(speed_range_mps=(15.0, 5.0))


def test_episode_headways_sample_once_a_second():
    eps = synthetic_episodes(3, 60, seed=4)
    got = episode_headways(eps)
    want = time_headways(eps.gap_m[:, ::10], eps.speed_mps[:, ::10])
    np.testing.assert_array_equal(got, want)
    assert len(got) <= 3 * 6


def test_ks_distance():
    assert ks_distance([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == 0.0
    assert ks_distance([1.0, 2.0], [5.0, 6.0]) == 1.0


@pytest.mark.sumo
def test_sampler_reads_sumos_gap_plus_the_min_gap(tmp_path):
    """Two cars held at 10 m/s, 30 m apart bumper to bumper: a 3 s time gap, sampled once
    a second for the follower only (the leader has none ahead)."""
    net = build_road(tmp_path, '<node id="a" x="0" y="0"/><node id="b" x="1000" y="0"/>',
                     '<edge id="a_b" from="a" to="b" numLanes="1" speed="30"/>')
    sumo = start_sumo(net, '<route id="r" edges="a_b"/>'
                      '<vehicle id="lead" type="car" route="r" depart="0" departPos="40" '
                      'departSpeed="10"/>'
                      '<vehicle id="follow" type="car" route="r" depart="0" departPos="5" '
                      'departSpeed="10"/>')
    try:
        sumo.simulationStep()
        drive_at(sumo, {"lead": 10.0, "follow": 10.0})
        sampler = HeadwaySampler()
        for _ in range(50):
            sumo.simulationStep()
            sampler.step()
    finally:
        sumo.close()
    # fronts at 40 and 5 m, the leader 5 m long: 30 m bumper to bumper
    np.testing.assert_allclose(sampler.headways(), [3.0] * 5, atol=1e-9)
    assert len(sampler.headways(exclude={"follow"})) == 0
