"""The observation normaliser: by hand, weighted, and its refusals."""

import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.observation import ObsNormalizer, fit_normalizer


def _same(a: ObsNormalizer, b: ObsNormalizer) -> None:
    assert np.allclose(a.mean, b.mean) and np.allclose(a.std, b.std)


def test_weights_count_as_repeated_rows():
    obs = np.array([[0.0, 1.0, 2.0], [2.0, 1.0, 6.0], [4.0, -2.0, 10.0]])
    weighted = ObsNormalizer.fit(obs, np.array([2.0, 1.0, 1.0]))
    repeated = ObsNormalizer.fit(np.concatenate([obs[:1], obs]))
    _same(weighted, repeated)
    # by hand: speeds 0, 0, 2, 4 -> mean 1.5, variance (2.25 + 2.25 + 0.25 + 6.25) / 4
    assert weighted.mean[0] == pytest.approx(1.5)
    assert weighted.std[0] == pytest.approx(np.sqrt(11 / 4))
    _same(ObsNormalizer.fit(obs, np.ones(3)), ObsNormalizer.fit(obs))


@pytest.mark.parametrize("weights", [np.ones(2), -np.ones(3), np.zeros(3),
                                     np.array([1.0, np.nan, 1.0])])
def test_bad_weights_are_refused(weights):
    with pytest.raises(ValueError, match="weights"):
        ObsNormalizer.fit(np.ones((3, 3)), weights)


def test_episode_weights_weigh_every_row_of_an_episode():
    eps = synthetic_episodes(3, n_steps=40, seed=2)
    _same(fit_normalizer(eps, np.array([0.0, 1.0, 1.0])), fit_normalizer(eps.subset([1, 2])))
    _same(fit_normalizer(eps, np.ones(3)), fit_normalizer(eps))
    with pytest.raises(ValueError, match="one per episode"):
        fit_normalizer(eps, np.ones(2))
