"""The two trivial drivers on real NGSIM files of both episode-yielding sources."""

import numpy as np
import pytest

from atd3_sumo.data.paths import default_source_dir
from atd3_sumo.data.prepare import load_episodes
from atd3_sumo.evaluation.bracket_drivers import ConstantSpeedDriver, ObservedReplayDriver
from atd3_sumo.scoring import evaluate

NGSIM = default_source_dir()
pytestmark = pytest.mark.skipif(not NGSIM.is_dir(), reason=f"no NGSIM data at {NGSIM}")


@pytest.fixture(scope="module")
def episodes():
    files = sorted((NGSIM / "i80_reconstructed").glob("i80_*.csv"))[:6]
    files += sorted((NGSIM / "us101_atd3_reference").glob("train*.csv"))[:4]
    eps = load_episodes(files)
    assert set(eps.site) == {"I-80", "US-101"}
    return eps


def test_observed_replay_is_exact(episodes):
    m = evaluate(ObservedReplayDriver(episodes), episodes)
    assert m.rmspe < 1e-12 and m.collisions == 0


def test_constant_speed_is_far_off(episodes):
    assert evaluate(ConstantSpeedDriver(), episodes).rmspe > 0.05


def test_replay_driver_refuses_other_episodes(episodes):
    driver = ObservedReplayDriver(episodes)
    with pytest.raises(ValueError):
        driver(np.zeros((1, 10, 3)))
