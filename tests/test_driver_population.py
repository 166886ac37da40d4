"""A population of drivers: the driver-conditioned actor, its policy file, the auto-decoder
training, the fit of z to observed driving, and the three protocols."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.driver_population import MEAN_DRIVER, DriverPopulation
from atd3_sumo.evaluation.driver_protocols import (
    ProtocolConfig,
    format_protocol_table,
    protocol_table,
    run_protocol,
)
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import ObsNormalizer, fit_normalizer
from atd3_sumo.physics import IDMParams
from atd3_sumo.policy_file import Policy, load_policy
from atd3_sumo.training.closed_loop import ClosedLoopConfig, episode_windows, train_closed_loop
from atd3_sumo.training.driver_fit import DriverFitConfig, fit_driver_vectors
from atd3_sumo.training.idm_calibration import CMAConfig

SPEC = ActorSpec(architecture="attention-driver", hidden_size=8, driver_dim=3)


def _population(n=4, dim=3, seed=0) -> DriverPopulation:
    rng = np.random.default_rng(seed)
    return DriverPopulation(tuple(f"I-80:p:{i}" for i in range(n)), ("I-80",) * n,
                            rng.normal(size=(n, dim)))


def _policy(seed=0) -> Policy:
    torch.manual_seed(seed)
    return Policy(build_actor(SPEC), SPEC, fit_normalizer(synthetic_episodes(4, 60, seed=1)),
                  drivers=_population())


def test_spec_names_the_driver_vector_for_the_driver_architecture_only():
    with pytest.raises(ValueError, match="driver_dim must be at least 1"):
        ActorSpec(architecture="attention-driver")
    with pytest.raises(ValueError, match="and 0 for any other"):
        ActorSpec(architecture="attention", driver_dim=2)


def test_zero_z_is_the_unknown_driver_and_z_changes_the_decision():
    policy = _policy()
    states = np.random.default_rng(0).normal([8, 0, 15], [2, 1, 4], size=(5, 10, 3))
    plain = policy.act(states)
    zero = policy.act(states, np.zeros((5, 3)))
    np.testing.assert_allclose(plain.accel_mps2, zero.accel_mps2)
    other = policy.act(states, np.full((5, 3), 2.0))
    assert not np.allclose(other.accel_mps2, plain.accel_mps2)
    np.testing.assert_allclose(other.attention.sum(1), 1.0, rtol=1e-5)
    with pytest.raises(ValueError, match=r"z must be \(B, D\)"):
        policy.act(states, np.zeros((5, 2)))
    spec = ActorSpec(hidden_size=8)
    shared = Policy(build_actor(spec), spec, ObsNormalizer.identity())
    with pytest.raises(ValueError, match="not driver-conditioned"):
        shared.act(states, np.zeros((5, 3)))


def test_policy_file_round_trip_keeps_the_drivers(tmp_path):
    policy = _policy()
    policy.save(tmp_path / "p.pt")
    back = load_policy(tmp_path / "p.pt")
    assert back.drivers.driver_ids == policy.drivers.driver_ids
    np.testing.assert_array_equal(back.drivers.z, policy.drivers.z)
    states = np.random.default_rng(1).normal([8, 0, 15], [2, 1, 4], size=(4, 10, 3))
    z = policy.drivers.z
    np.testing.assert_array_equal(back.act(states, z).accel_mps2,
                                  policy.act(states, z).accel_mps2)


def test_population_draws_depend_on_seed_and_vehicle_only():
    pop = _population(n=50)
    first = [pop.draw(3, f"veh{i}") for i in range(200)]
    assert first == [pop.draw(3, f"veh{i}") for i in range(200)]
    assert first != [pop.draw(4, f"veh{i}") for i in range(200)]
    assert len(set(first)) > 30  # uniform over 50 drivers: ~49 distinct of 200 draws
    np.testing.assert_array_equal(pop.vector(MEAN_DRIVER), np.zeros(3))
    np.testing.assert_array_equal(pop.vector("I-80:p:7"), pop.z[7])
    with pytest.raises(ValueError, match="unknown driver 'nobody'.*'mean'"):
        pop.vector("nobody")
    back = DriverPopulation.from_dict(pop.to_dict())
    assert back.driver_ids == pop.driver_ids and np.array_equal(back.z, pop.z)
    with pytest.raises(ValueError, match="one row per driver"):
        DriverPopulation(("a", "b"), ("I-80", "I-80"), np.zeros((3, 2)))


class _ZIsTheAcceleration(torch.nn.Module):
    """An 'actor' whose acceleration is z[0], m/s²: a fit of z must find the driver's."""

    def forward(self, states, z=None):
        z = states.new_zeros(states.shape[0], 1) if z is None else z
        return z[:, 0], None


def _constant_accel_episodes(accels, rows=40) -> EpisodeSet:
    """One episode per entry: the follower accelerates at that rate, the leader far ahead."""
    n = len(accels)
    t = np.arange(rows) * 0.1
    speed = 10.0 + np.asarray(accels)[:, None] * t
    pos = 10.0 * t + 0.5 * np.asarray(accels)[:, None] * t**2
    lead_pos = np.broadcast_to(200.0 + 10.0 * t, (n, rows))
    return EpisodeSet(speed, np.full((n, rows), 10.0), lead_pos - pos - 5.0,
                      np.broadcast_to(np.asarray(accels)[:, None], (n, rows)).copy(), pos,
                      lead_pos.copy(), np.array([f"e{i}" for i in range(n)]),
                      np.array([f"d{i}" for i in range(n)]), np.array(["I-80"] * n),
                      np.array(["synthetic"] * n), np.zeros(n))


def test_fit_recovers_each_groups_own_driver_vector():
    spec = ActorSpec(architecture="attention-driver", hidden_size=4, driver_dim=1)
    policy = Policy(_ZIsTheAcceleration(), spec, ObsNormalizer.identity())
    episodes = _constant_accel_episodes([0.8, -0.5, 0.3])
    fitted = fit_driver_vectors(policy, episodes, episodes.driver_id,
                                DriverFitConfig(iterations=200, learning_rate=0.05,
                                                prior_weight=0.0))
    for driver, accel in zip(episodes.driver_id, [0.8, -0.5, 0.3], strict=True):
        assert fitted[driver][0] == pytest.approx(accel, abs=0.02)
    # the prior pulls z towards 0 (the unknown driver): a heavy one shrinks every fit
    shrunk = fit_driver_vectors(policy, episodes, episodes.driver_id,
                                DriverFitConfig(iterations=200, learning_rate=0.05,
                                                prior_weight=1.0))
    assert all(abs(shrunk[d][0]) < abs(fitted[d][0]) for d in fitted)


def test_fit_refuses_a_policy_without_a_driver_vector():
    spec = ActorSpec(hidden_size=4)
    policy = Policy(build_actor(spec), spec, ObsNormalizer.identity())
    episodes = _constant_accel_episodes([0.1])
    with pytest.raises(ValueError, match="not driver-conditioned"):
        fit_driver_vectors(policy, episodes, episodes.driver_id)


def _tiny_config(seed=0) -> ClosedLoopConfig:
    return ClosedLoopConfig(actor=SPEC, phases=((20, 6),), batch_size=8, all_rows=False,
                            eval_every_updates=3, seed=seed, driver_lr=0.05)


@pytest.fixture(scope="module")
def episodes():
    eps = synthetic_episodes(6, n_steps=110, seed=5)
    return eps.subset(np.arange(6))


def test_auto_decoder_learns_one_vector_per_training_driver_deterministically(episodes):
    first = train_closed_loop(_tiny_config(), episode_windows(episodes, 10), episodes,
                              episodes, progress=False).policy
    again = train_closed_loop(_tiny_config(), episode_windows(episodes, 10), episodes,
                              episodes, progress=False).policy
    pop = first.drivers
    assert pop.driver_ids == tuple(sorted(set(episodes.driver_id)))
    assert pop.dim == SPEC.driver_dim and np.abs(pop.z).max() > 0.02  # moved off the init
    np.testing.assert_array_equal(pop.z, again.drivers.z)
    for a, b in zip(first.actor.state_dict().values(), again.actor.state_dict().values(),
                    strict=True):
        torch.testing.assert_close(a, b)


def test_auto_decoder_resumes_exactly(episodes, tmp_path):
    import atd3_sumo.training.closed_loop as cl

    whole = train_closed_loop(_tiny_config(), episode_windows(episodes, 10), episodes,
                              episodes, progress=False).policy
    asked = []

    def stop_once():
        asked.append(1)
        return len(asked) == 1

    with pytest.raises(cl.Interrupted):
        train_closed_loop(_tiny_config(), episode_windows(episodes, 10), episodes, episodes,
                          progress=False, out_dir=tmp_path, stop=stop_once)
    resumed = train_closed_loop(_tiny_config(), episode_windows(episodes, 10), episodes,
                                episodes, progress=False, out_dir=tmp_path, resume=True).policy
    np.testing.assert_array_equal(resumed.drivers.z, whole.drivers.z)


def test_protocols_score_the_same_steps_beside_their_idms(episodes):
    policy = _policy()
    test = episodes
    idm = IDMParams()
    config = ProtocolConfig(observe_s=3.0, population_samples=2,
                            fit=DriverFitConfig(iterations=3),
                            idm_cma=CMAConfig(population=4, iterations=2))
    population = run_protocol("population", policy, test, idm, config)
    assert [r.model for r in population] == ["IDM-CMA", "ATD3-pop, z = prior mean",
                                             "ATD3-pop, z drawn from the population"]
    assert population[2].sq_err.shape[0] == 2  # one run per draw
    personal = run_protocol("personal", policy, test, idm, config)
    assert [r.model for r in personal] == ["IDM-CMA", "IDM personal", "ATD3-pop, z personal"]
    observed = 30
    assert {r.scored_steps for r in personal} == {test.n_steps - observed}
    for r in personal[1:]:  # the same scored steps: the same observed speeds
        np.testing.assert_array_equal(r.sq_obs, personal[0].sq_obs)
    expected = (test.speed_mps[:, observed:] ** 2).sum()
    assert personal[0].sq_obs.sum() == pytest.approx(expected)
    oracle = run_protocol("oracle", policy, test, idm, config)
    assert [r.model for r in oracle] == ["IDM-oracle", "ATD3-pop, z oracle"]
    table = protocol_table(population + personal + oracle)
    assert table[0]["sites"]["all"]["x_idm_cma"] == pytest.approx(1.0)
    personal_idm = next(e for e in table if e["protocol"] == "personal"
                        and e["model"] == "IDM-CMA")
    assert personal_idm["sites"]["all"]["x_idm_cma"] == pytest.approx(1.0)
    text = format_protocol_table(table)
    assert "IDM personal" in text and "z oracle" in text
    with pytest.raises(ValueError, match="more than the 10 warm-up rows"):
        run_protocol("personal", policy, test, idm, replace(config, observe_s=0.5))
    spec = ActorSpec(hidden_size=4)
    shared = Policy(build_actor(spec), spec, fit_normalizer(test))
    with pytest.raises(ValueError, match="not driver-conditioned"):
        run_protocol("oracle", shared, test, idm, config)
    assert len(run_protocol("population", shared, test, idm, config)) == 2


def _sumo_drivers(tmp_path, policy, drivers="population", seed=3):
    """Ten learned cars on a straight road (one of them, and a vType, pin a driver), driven
    for 20 s (SUMO's Euler update: what is checked here is who drives); returns
    (learned_vehicles, the z each vehicle was registered with, the summary)."""
    from sumo_roads import CAR, build_road, start_sumo

    from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers

    tmp_path.mkdir(parents=True, exist_ok=True)
    net = build_road(tmp_path, '<node id="a" x="0" y="0"/><node id="b" x="2000" y="0"/>',
                     '<edge id="a_b" from="a" to="b" numLanes="1" speed="15"/>')
    pin = policy.drivers.driver_ids[2] if policy.drivers is not None else "I-80:p:2"
    sumo = start_sumo(net, f'<vType id="pinned" {CAR}><param key="atd3.driver" '
                      f'value="{pin}"/></vType><route id="r" edges="a_b"/>'
                      + "".join(f'<vehicle id="f.{i}" type="car" route="r" depart="0" '
                                f'departPos="{300 - 30 * i}" departSpeed="10"/>'
                                for i in range(8))
                      + '<vehicle id="p" type="pinned" route="r" depart="0" departPos="40" '
                      'departSpeed="10"/><vehicle id="own" type="car" route="r" depart="0" '
                      'departPos="10" departSpeed="10"><param key="atd3.driver" '
                      'value="mean"/></vehicle>')
    try:
        learned = LearnedDrivers(policy, vtypes=["car", "pinned"], seed=seed,
                                 device_param=False, drivers=drivers)
        z = {}
        for _ in range(200):
            sumo.simulationStep()
            learned.step()
            c = learned.controller
            z.update({v: c.driver_z[c._slot[v]].copy() for v in c.vehicles if v not in z})
        table = learned.learned_vehicles()
        summary = learned.summary()
        learned.close()
    finally:
        sumo.close()
    return table, z, summary


@pytest.mark.sumo
def test_each_learned_vehicle_drives_as_a_drawn_or_pinned_driver(tmp_path):
    policy = _policy()
    pop = policy.drivers
    table, z, summary = _sumo_drivers(tmp_path / "a", policy)
    by_vehicle = table.set_index("vehicle")
    assert len(table) == 10
    for vid, row in by_vehicle.iterrows():
        if vid == "p":
            assert (row.driver, row.driver_by) == (pop.driver_ids[2], "vtype")
        elif vid == "own":
            assert (row.driver, row.driver_by) == (MEAN_DRIVER, "vehicle")
        else:  # drawn from the run's seed and the vehicle id alone
            assert (row.driver, row.driver_by) == (pop.draw(3, vid), "drawn")
        np.testing.assert_array_equal(z[vid], pop.vector(row.driver))
    assert summary["learned_drivers"]["chosen_by"] == {"drawn": 8, "vtype": 1, "vehicle": 1}
    again, _, _ = _sumo_drivers(tmp_path / "b", policy)
    assert again.driver.tolist() == table.driver.tolist()
    mean, z_mean, _ = _sumo_drivers(tmp_path / "c", policy, drivers="mean")
    flows = mean[mean.vehicle.str.startswith("f.")]
    assert set(flows.driver) == {MEAN_DRIVER} and set(flows.driver_by) == {"mean"}
    assert not np.any([z_mean[v] for v in flows.vehicle])


@pytest.mark.sumo
def test_a_pinned_driver_needs_a_driver_conditioned_policy(tmp_path):
    from atd3_sumo.sumo.scenario.sumocfg import SumoConfigError

    spec = ActorSpec(hidden_size=4)
    shared = Policy(build_actor(spec), spec, ObsNormalizer.identity())
    with pytest.raises(SumoConfigError, match="pins driver '.*not driver-conditioned"):
        _sumo_drivers(tmp_path, shared)
