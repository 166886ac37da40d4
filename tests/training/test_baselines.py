"""The seven baselines: IDM calibration (GA, CMA-ES), supervised networks, per-method configs."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.evaluation.benchmark import (
    SUPERVISED_ACTORS,
    BenchmarkConfig,
    method_config,
)
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import HISTORY_STEPS, ObsNormalizer
from atd3_sumo.physics import IDMParams, idm_accel
from atd3_sumo.scoring import evaluate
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
from atd3_sumo.training.replay_buffer import Batch
from atd3_sumo.training.supervised import SupervisedConfig, decision_samples, train_supervised
from atd3_sumo.training.td3 import TD3Agent, TD3Config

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


OBSERVATIONS_READ = {"ANN": 1, "ANNRT": HISTORY_STEPS, "RNN": HISTORY_STEPS,
                     "Attn": HISTORY_STEPS, "DDPG": 1, "DDPGRT": HISTORY_STEPS,
                     "ATD3-scratch": HISTORY_STEPS}
"""Fu, Gao & Wu: ANN and DDPG see the current state; the RT variants, the RNN and the
attention networks the last 1 s of observations."""


@pytest.mark.parametrize("method", list(OBSERVATIONS_READ))
def test_every_network_method_reads_the_observations_of_its_paper_definition(method):
    torch.manual_seed(0)
    actor = build_actor(method_config(BenchmarkConfig(), method, seed=0).actor)
    states = torch.randn(5, HISTORY_STEPS, 3)
    accel, beta = actor(states)
    assert accel.shape == (5,)
    # an observation older than those read cannot move the acceleration; one read does
    for age in range(1, HISTORY_STEPS):
        older = states.clone()
        older[:, -1 - age] += 3.0
        moved = not torch.allclose(actor(older)[0], accel)
        assert moved == (age < OBSERVATIONS_READ[method]), age
    # attention weighs the observations it reads (Attn and ATD3 are the attention actors)
    assert (beta is not None) == (method in ("Attn", "ATD3-scratch"))
    if beta is not None:
        assert torch.allclose(beta.sum(dim=1), torch.ones(5))


def _updates(cfg: TD3Config, n: int, noise_seed: int) -> tuple[list[dict], TD3Agent]:
    """``n`` updates of a fresh agent on one fixed random batch, torch's generator seeded
    with ``noise_seed`` for them (target-policy smoothing draws from it)."""
    torch.manual_seed(0)
    agent = TD3Agent(cfg, ObsNormalizer.identity())
    g = torch.Generator().manual_seed(1)
    states, next_states = (torch.randn(32, HISTORY_STEPS, 3, generator=g) for _ in range(2))
    batch = Batch(states, torch.randn(32, generator=g), torch.randn(32, generator=g),
                  next_states, torch.zeros(32))
    torch.manual_seed(noise_seed)
    return [agent.update(batch) for _ in range(n)], agent


def test_ddpg_methods_train_as_ddpg_and_atd3_as_td3():
    base = BenchmarkConfig(td3=TD3Config(epochs=7, actor_lr=3e-4, critic_hidden_size=16,
                                         actor=ActorSpec(hidden_size=16)))
    for method in ("DDPG", "DDPGRT", "ATD3-scratch"):
        cfg = method_config(base, method, seed=2)
        assert (cfg.epochs, cfg.actor_lr, cfg.seed) == (7, 3e-4, 2)  # the rest is shared
        outs, agent = _updates(cfg, 4, noise_seed=0)
        again = _updates(cfg, 4, noise_seed=1)[1]
        same = all(map(torch.equal, agent.critics.parameters(), again.critics.parameters()))
        actor_updates = sum("actor_loss" in o for o in outs)
        if method == "ATD3-scratch":  # twin critics, delayed actor, smoothed targets
            assert (len(agent.critics), actor_updates, same) == (2, 2, False)
        else:  # one critic, the actor at every update, deterministic targets
            assert (len(agent.critics), actor_updates, same) == (1, 4, True)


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
