"""Ensembles: one batched pass equals each member's own, a file keeps members, spread and
threshold, and bad ensembles are refused with the reason."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.driver_population import DriverPopulation
from atd3_sumo.envelope import SpreadThreshold, TrainingEnvelope
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import ObsNormalizer
from atd3_sumo.policy_file import Policy, ensemble_policy, load_policy
from atd3_sumo.sumo.control.controller import envelope_rule

RNG = np.random.default_rng(0)
STATES = np.stack([RNG.uniform(0, 20, (64, 10)), RNG.normal(0, 1, (64, 10)),
                   RNG.uniform(1, 60, (64, 10))], axis=-1)


def _member(seed, architecture="attention-driver", ids=("a", "b", "c"), hidden=12):
    torch.manual_seed(seed)
    d = 3 if architecture == "attention-driver" else 0
    spec = ActorSpec(architecture=architecture, hidden_size=hidden, driver_dim=d)
    drivers = (DriverPopulation(ids, ("I-80",) * len(ids),
                                RNG.normal(0, 1, (len(ids), d))) if d else None)
    return Policy(build_actor(spec), spec, ObsNormalizer.identity(),
                  envelope=TrainingEnvelope.fit(STATES), drivers=drivers)


@pytest.mark.parametrize("architecture", ["attention", "attention-driver", "mlp"])
def test_one_batched_pass_is_every_member_deciding_alone(architecture):
    members = [_member(s, architecture) for s in range(3)]
    ensemble = ensemble_policy(members)
    z = (None if architecture != "attention-driver"
         else RNG.normal(0, 1, (len(STATES), ensemble.driver_dim)).astype(np.float32))
    each = [m.act(STATES, None if z is None else z[:, 3 * k:3 * (k + 1)])
            for k, m in enumerate(members)]
    out = ensemble.act(STATES, z)
    accel = np.stack([o.accel_mps2 for o in each])
    np.testing.assert_allclose(out.accel_mps2, accel.mean(axis=0), atol=1e-5)
    np.testing.assert_allclose(out.spread_mps2, accel.std(axis=0), atol=1e-5)
    if architecture.startswith("attention"):
        np.testing.assert_allclose(out.attention, np.mean([o.attention for o in each], 0),
                                   atol=1e-6)
        np.testing.assert_allclose(out.attention.sum(axis=1), 1.0, atol=1e-6)
    ensemble.combine = "median"
    np.testing.assert_allclose(ensemble.act(STATES, z).accel_mps2, np.median(accel, axis=0),
                               atol=1e-5)
    assert members[0].act(STATES, None if z is None else z[:, :3]).spread_mps2 is None



def test_the_median_of_an_even_number_of_members_is_the_lower_middle_one():
    # the shipped four-member files were chosen and measured with this median: of four
    # accelerations, the second lowest (not the mean of the two middle ones)
    members = [_member(s, "attention") for s in range(4)]
    ensemble = ensemble_policy(members, combine="median")
    accel = np.sort(np.stack([m.act(STATES).accel_mps2 for m in members]), axis=0)
    np.testing.assert_allclose(ensemble.act(STATES).accel_mps2, accel[1], atol=1e-5)
    assert np.any(accel[1] < np.median(accel, axis=0) - 1e-4)

def test_drivers_are_the_union_and_a_member_that_never_saw_one_drives_it_as_unknown():
    a, b = _member(0, ids=("x", "y")), _member(1, ids=("y", "z"))
    ensemble = ensemble_policy([a, b])
    assert ensemble.drivers.driver_ids == ("x", "y", "z")
    z = ensemble.drivers.z
    np.testing.assert_array_equal(z[0], np.r_[a.drivers.vector("x"), np.zeros(3)])
    np.testing.assert_array_equal(z[2], np.r_[np.zeros(3), b.drivers.vector("z")])
    # a member alone, with its own slice of the table
    np.testing.assert_allclose(ensemble.member(1).act(STATES[:4], np.tile(z[2, 3:], (4, 1)))
                               .accel_mps2, b.act(STATES[:4], np.tile(b.drivers.vector("z"),
                                                                      (4, 1))).accel_mps2,
                               atol=1e-6)


def test_file_round_trip_keeps_members_combination_drivers_and_threshold(tmp_path):
    ensemble = ensemble_policy([_member(s) for s in range(3)], combine="median")
    ensemble.spread_threshold = SpreadThreshold.fit(ensemble.act(STATES).spread_mps2, 99.0)
    ensemble.metadata = {"members": [{"held_out_drivers": ["a"]}] * 3}
    ensemble.save(tmp_path / "e.pt")
    back = load_policy(tmp_path / "e.pt")
    assert (back.members, back.combine, back.driver_dim) == (3, "median", 9)
    assert back.spread_threshold == ensemble.spread_threshold
    assert back.drivers.driver_ids == ensemble.drivers.driver_ids
    np.testing.assert_array_equal(back.drivers.z, ensemble.drivers.z)
    z = np.tile(ensemble.drivers.z[1], (len(STATES), 1))
    np.testing.assert_array_equal(back.act(STATES, z).accel_mps2,
                                  ensemble.act(STATES, z).accel_mps2)


def test_bad_ensembles_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="at least 2 members"):
        ensemble_policy([_member(0)])
    other = _member(1)
    other.normalizer = ObsNormalizer(np.ones(3), 2 * np.ones(3))
    with pytest.raises(ValueError, match="member 1 differs from member 0 in its normaliser"):
        ensemble_policy([_member(0), other])
    with pytest.raises(ValueError, match="in its spec"):
        ensemble_policy([_member(0), _member(1, hidden=8)])
    with pytest.raises(ValueError, match="single network has no spread"):
        replace(_member(0), spread_threshold=SpreadThreshold(0.1, 99.0, 10))
    for bad in (float("nan"), float("inf"), 0.0, -1.0):
        with pytest.raises(ValueError, match="finite positive"):
            SpreadThreshold(bad, 99.0, 10)
    with pytest.raises(ValueError, match="no threshold_mps2"):
        SpreadThreshold.from_dict({"percentile": 99.0, "rows": 3})
    # a file whose threshold was damaged names the file and the reason
    ensemble = ensemble_policy([_member(s) for s in range(2)])
    ensemble.spread_threshold = SpreadThreshold(0.2, 99.0, 10)
    ensemble.save(tmp_path / "e.pt")
    payload = torch.load(tmp_path / "e.pt", weights_only=True)
    payload["spread_threshold"]["threshold_mps2"] = float("nan")
    torch.save(payload, tmp_path / "nan.pt")
    with pytest.raises(ValueError, match="nan.pt: incompatible policy contents.*finite"):
        load_policy(tmp_path / "nan.pt")


def test_the_spread_rule_needs_a_threshold_and_auto_takes_it_where_there_is_one():
    single = _member(0)
    assert envelope_rule("auto", single) == "box"
    with pytest.raises(ValueError, match="single network has no spread"):
        envelope_rule("spread", single)
    ensemble = ensemble_policy([_member(s) for s in range(2)])
    with pytest.raises(ValueError, match="written without a spread threshold"):
        envelope_rule("both", ensemble)
    ensemble.spread_threshold = SpreadThreshold(0.2, 99.0, 10)
    assert [envelope_rule(r, ensemble) for r in ("auto", "box", "spread", "both")] == \
        ["spread", "box", "spread", "both"]
    assert list(ensemble.spread_threshold.exceeds(np.array([0.1, 0.3, np.nan]))) == \
        [False, True, True]


def test_a_training_driver_s_decision_meets_the_drawn_drivers_threshold_where_there_is_one():
    spread = np.array([0.1, 0.3, 0.3, 0.5, np.nan])
    drawn = np.array([False, False, True, True, True])
    one = SpreadThreshold(0.2, 99.0, 10)
    assert list(one.exceeds(spread, drawn)) == [False, True, True, True, True]
    two = SpreadThreshold(0.2, 99.0, 10, drawn_threshold_mps2=0.4)
    assert list(two.exceeds(spread, drawn)) == [False, True, False, True, True]
    assert list(two.exceeds(spread)) == [False, True, True, True, True]  # no kinds: the first
    assert SpreadThreshold.from_dict(two.to_dict()) == two
    # files before the second threshold load with one threshold for every driver
    assert SpreadThreshold.from_dict({"threshold_mps2": 0.2, "percentile": 99.0,
                                      "rows": 10}).drawn_threshold_mps2 is None
    for bad in (float("nan"), 0.0, -1.0):
        with pytest.raises(ValueError, match="finite positive"):
            SpreadThreshold(0.2, 99.0, 10, drawn_threshold_mps2=bad)
    # each is the same percentile of its own rollouts' spreads
    fitted = SpreadThreshold.fit(np.arange(101.0), 90.0, np.arange(101.0) * 2)
    assert (fitted.threshold_mps2, fitted.drawn_threshold_mps2, fitted.rows) == \
        (90.0, 180.0, 101)
