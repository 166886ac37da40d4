"""The training envelope: fitted by hand-checkable percentiles, tested per feature, saved."""

import numpy as np
import pytest

from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import ObsNormalizer
from atd3_sumo.policy_file import Policy, load_policy
from atd3_sumo.units import MPH_TO_MPS


def _grid():
    # speeds 0..10, dv -1..1, gap 5..25 on 1001 rows: percentiles are exact grid points
    t = np.linspace(0.0, 1.0, 1001)
    return np.stack([10 * t, 2 * t - 1, 5 + 20 * t], axis=-1)


def test_fit_range_percentiles_and_bounds():
    env = TrainingEnvelope.fit(_grid(), bound_percentiles=(1.0, 99.0))
    assert env.minimum == (0.0, -1.0, 5.0) and env.maximum == (10.0, 1.0, 25.0)
    np.testing.assert_allclose(env.percentiles[50.0], (5.0, 0.0, 15.0))
    np.testing.assert_allclose(env.low, (0.1, -0.98, 5.2))
    np.testing.assert_allclose(env.high, (9.9, 0.98, 24.8))
    assert env.rows == 1001


def test_contains_every_feature_and_nan_is_outside():
    env = TrainingEnvelope.fit(_grid(), bound_percentiles=(1.0, 99.0))
    # margin: 1 % of p1..p99 = (0.098, 0.0196, 0.196)
    np.testing.assert_allclose(env.margin, (0.098, 0.0196, 0.196))
    obs = np.array([[5.0, 0.0, 15.0],     # inside
                    [9.99, 0.0, 15.0],    # speed above p99 (9.9) but within the margin
                    [10.1, 0.0, 15.0],    # speed beyond p99 + margin
                    [5.0, -1.0, 15.0],    # dv below p1 (-0.98) + margin (-0.9996)
                    [5.0, 0.0, 30.0],     # gap beyond the range
                    [np.nan, 0.0, 15.0]])
    assert env.contains(obs).tolist() == [True, True, False, False, False, False]
    assert env.contains(obs.reshape(6, 1, 3)).shape == (6, 1)


def test_fit_ignores_nan_rows_and_refuses_no_data():
    grid = _grid()
    with_nan = np.concatenate([grid, np.full((3, 3), np.nan)])
    assert TrainingEnvelope.fit(with_nan) == TrainingEnvelope.fit(grid)
    with pytest.raises(ValueError, match="no finite observation"):
        TrainingEnvelope.fit(np.full((4, 3), np.nan))


def test_policy_file_round_trip(tmp_path):
    env = TrainingEnvelope.fit(_grid())
    spec = ActorSpec()
    policy = Policy(build_actor(spec), spec, ObsNormalizer.identity(), envelope=env)
    policy.save(tmp_path / "p.pt")
    assert load_policy(tmp_path / "p.pt").envelope == env
    policy.envelope = None
    policy.save(tmp_path / "old.pt")
    assert load_policy(tmp_path / "old.pt").envelope is None


def test_dict_refuses_other_features():
    d = TrainingEnvelope.fit(_grid()).to_dict()
    d["features"] = ["a", "b", "c"]
    with pytest.raises(ValueError, match="features"):
        TrainingEnvelope.from_dict(d)


def test_shipped_policy_carries_the_envelope_of_its_training_drivers():
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.shipped import POLICY_PATH

    # the default knows OpenACC's motorway speeds; NGSIM is congested: what the NGSIM-only
    # file knows ends below both freeways' 65 mph limit
    assert load_policy(POLICY_PATH).envelope.high[0] > 120 / 3.6
    policy = load_policy(POLICY_PATH.with_name("atd3_ngsim.pt"))
    env = policy.envelope
    assert env.high[0] < 65 * MPH_TO_MPS
    assert env.contains(np.array([0.0, 0.0, 5.0]))  # standing still in a queue is known
    try:
        train = load_split("train")
    except FileNotFoundError:
        pytest.skip("no prepared cache (run `atd3-sumo data prepare`)")
    if train.digest() != policy.metadata.get("train_digest"):
        pytest.skip("the prepared training split is not the NGSIM policy's")
    # every feature within [p0.1, p99.9] of the training rows: at most 0.6 % fall outside
    obs = np.stack([train.speed_mps, train.leader_speed_mps - train.speed_mps, train.gap_m],
                   axis=-1).reshape(-1, 3)
    assert env.contains(obs).mean() >= 0.994
    np.testing.assert_allclose(env.maximum, obs.max(axis=0), rtol=1e-6)
    np.testing.assert_allclose(env.minimum, obs.min(axis=0), rtol=1e-6)


def test_the_envelope_share_counts_every_decision_handed_over_for_the_envelope():
    """Learned rows and the rows handed to SUMO for the envelope (outside the box, or
    uncertain) are decisions; SUMO's warm-up and junction rows are not."""
    import pandas as pd

    from atd3_sumo.evaluation.envelope_share import envelope_share

    env = TrainingEnvelope.fit(np.repeat(np.linspace(0.0, 10.0, 1001)[:, None], 3, axis=1))
    trace = pd.DataFrame({
        "control": ["learned", "sumo", "sumo", "learned", "sumo", "sumo"],
        "reason": ["", "out_of_envelope", "uncertain", "speed_limit", "warmup", "junction_foe"],
        "speed_mps": [5.0, 12.0, 5.0, 5.0, 5.0, 5.0], "dv_mps": [1.0] * 6,
        "gap_m": [5.0, 5.0, 5.0, 5.0, 50.0, 50.0]})
    share = envelope_share(trace, env)
    assert share["decisions"] == 4 and share["inside_share"] == pytest.approx(0.75)
    assert share["speed_mps_above"] == pytest.approx(0.25) and share["gap_m_above"] == 0.0
