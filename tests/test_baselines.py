"""The seven baselines: IDM calibration (GA, CMA-ES), supervised networks, per-method configs."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.evaluation.benchmark import (
    METHODS,
    RL_ACTORS,
    SUPERVISED_ACTORS,
    BenchmarkConfig,
    method_config,
)
from atd3_sumo.evaluation.closed_loop import evaluate
from atd3_sumo.models.actors import build_actor
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import IDMParams, idm_accel
from atd3_sumo.training import idm_calibration
from atd3_sumo.training.idm_calibration import (
    IDM_BOUNDS,
    CMAConfig,
    GAConfig,
    IDMDriver,
    calibrate_cma,
    calibrate_ga,
    params_from_unit,
    population_rmspe,
    unit_from_params,
)
from atd3_sumo.training.supervised import SupervisedConfig, decision_samples, train_supervised
from atd3_sumo.training.td3 import TD3Config

TRUE_IDM = IDMParams(desired_speed_mps=22.0, time_headway_s=1.0, min_gap_m=3.0,
                     max_accel_mps2=1.6, comfort_decel_mps2=2.0, delta=4.0)


@pytest.fixture(scope="module")
def tiny_split():
    """Four short episodes of an IDM driver whose parameters are not the defaults."""
    return synthetic_episodes(4, n_steps=110, seed=3, idm=TRUE_IDM)


def test_idm_driver_reads_the_newest_observation():
    states = np.random.default_rng(0).uniform([5, -2, 5], [20, 2, 40], (7, HISTORY_STEPS, 3))
    out = IDMDriver(IDMParams())(states)
    assert out.shape == (7,)
    np.testing.assert_allclose(out, idm_accel(states[:, -1, 0], states[:, -1, 1],
                                              states[:, -1, 2], IDMParams()))


def test_unit_coordinates_round_trip_and_stay_in_bounds():
    p = IDMParams()
    back = params_from_unit(unit_from_params(p))
    np.testing.assert_allclose(back.as_array(), p.as_array())
    corner = params_from_unit(np.full(len(IDM_BOUNDS), 2.0)).as_array()
    np.testing.assert_allclose(corner, [hi for _, hi in IDM_BOUNDS.values()])


def test_population_fitness_is_the_closed_loop_rmspe(tiny_split, monkeypatch):
    # a small row cap forces several chunks: chunking must not change the numbers
    monkeypatch.setattr(idm_calibration, "MAX_ROWS_PER_REPLAY", 9)
    units = np.random.default_rng(1).random((5, len(IDM_BOUNDS)))
    fitness = population_rmspe(units, tiny_split)
    expected = [evaluate(IDMDriver(params_from_unit(u)), tiny_split).rmspe for u in units]
    np.testing.assert_allclose(fitness, expected, rtol=1e-10)
    assert population_rmspe(unit_from_params(TRUE_IDM), tiny_split)[0] < 1e-6  # float32 states


def test_ga_improves_on_its_initial_population(tiny_split):
    result = calibrate_ga(tiny_split, GAConfig(population=8, generations=6, seed=0))
    assert result.rmspe < result.initial_best_rmspe
    assert np.all(np.diff(result.history) <= 0)  # elitist: the best never gets worse
    assert result.evaluations > 8
    assert evaluate(result.driver, tiny_split).rmspe == pytest.approx(result.rmspe)
    again = calibrate_ga(tiny_split, GAConfig(population=8, generations=6, seed=0))
    assert again.params == result.params  # seeded


def test_cma_improves_on_the_default_idm(tiny_split):
    result = calibrate_cma(tiny_split, CMAConfig(population=8, iterations=8))
    assert result.initial_best_rmspe == pytest.approx(evaluate(IDMDriver(IDMParams()),
                                                               tiny_split).rmspe)
    assert result.rmspe < 0.5 * result.initial_best_rmspe
    for name, (lo, hi) in IDM_BOUNDS.items():
        assert lo <= getattr(result.params, name) <= hi


def test_decision_samples_replay_the_observed_speed(tiny_split):
    states, accel = decision_samples(tiny_split)
    per_episode = tiny_split.n_steps - HISTORY_STEPS
    assert states.shape == (len(tiny_split) * per_episode, HISTORY_STEPS, 3)
    speed_now = states[:per_episode, -1, 0]
    np.testing.assert_allclose(speed_now[1:], speed_now[:-1] + accel[: per_episode - 1] * 0.1,
                               atol=1e-4)


@pytest.mark.parametrize("method", [m for m in METHODS
                                    if m in SUPERVISED_ACTORS or m in RL_ACTORS])
def test_every_network_method_maps_states_to_one_accel_each(method):
    cfg = method_config(BenchmarkConfig(), method, seed=0)
    spec = cfg.actor
    assert spec.hidden_size == 100
    arch, history = {**SUPERVISED_ACTORS, **RL_ACTORS}[method][:2]
    assert (spec.architecture, spec.history_steps) == (arch, history)
    accel, beta = build_actor(spec)(torch.zeros(5, HISTORY_STEPS, 3))
    assert accel.shape == (5,)
    assert (beta is not None) == (arch == "attention")
    if beta is not None:
        assert beta.shape == (5, HISTORY_STEPS)


def test_ddpg_is_a_configuration_of_the_td3_base():
    base = BenchmarkConfig(td3=TD3Config(epochs=7, actor_lr=3e-4))
    atd3, ddpg, ddpgrt = (method_config(base, m, seed=2)
                          for m in ("ATD3-scratch", "DDPG", "DDPGRT"))
    assert atd3 == replace(base.td3, seed=2)
    assert TD3Config.ddpg(epochs=7) == replace(TD3Config(epochs=7), n_critics=1, policy_delay=1,
                                               target_noise_std_mps2=0.0)
    for cfg in (ddpg, ddpgrt):
        assert (cfg.n_critics, cfg.policy_delay, cfg.target_noise_std_mps2) == (1, 1, 0.0)
        assert (cfg.epochs, cfg.actor_lr, cfg.seed) == (7, 3e-4, 2)  # the rest is shared
    assert (ddpg.actor.history_steps, ddpgrt.actor.history_steps) == (1, HISTORY_STEPS)


@pytest.mark.parametrize("method", list(SUPERVISED_ACTORS))
def test_supervised_training_is_seeded_and_keeps_its_best_epoch(method, tiny_split):
    cfg = replace(method_config(BenchmarkConfig(), method, seed=1), epochs=2,
                  max_batches_per_epoch=3, batch_size=16)
    a, b = (train_supervised(cfg, tiny_split, tiny_split) for _ in range(2))
    for pa, pb in zip(a.policy.actor.parameters(), b.policy.actor.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert a.best_val_rmspe == min(h["val_rmspe"] for h in a.history)
    assert evaluate(a.policy, tiny_split).rmspe == pytest.approx(a.best_val_rmspe)
    out = a.policy(np.zeros((6, HISTORY_STEPS, 3)))
    assert out.accel_mps2.shape == (6,)


def test_supervised_fit_lowers_the_acceleration_error(tiny_split):
    cfg = SupervisedConfig(replace(SupervisedConfig().actor, architecture="mlp"), epochs=4,
                           batch_size=64)
    history = train_supervised(cfg, tiny_split, tiny_split).history
    assert history[-1]["train_mse_m2ps4"] < history[0]["train_mse_m2ps4"]
