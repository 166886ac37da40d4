"""Closed-loop training: the loss is the scored simulation, it learns, it is seeded, it resumes."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.interrupt import Interrupted
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import HISTORY_STEPS, fit_normalizer
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.training.closed_loop import (
    ClosedLoopConfig,
    RolloutLoss,
    Windows,
    episode_windows,
    rollout_loss,
    train_closed_loop,
)

TINY = ClosedLoopConfig(actor=ActorSpec(hidden_size=8), phases=((20, 4), (60, 2)), batch_size=8,
                        all_rows=False, eval_every_updates=2)


@pytest.fixture(scope="module")
def episodes():
    return synthetic_episodes(6, n_steps=110, seed=5)


def _tensors(eps):
    return [torch.as_tensor(np.asarray(a, dtype=np.float32)) for a in Windows.of(eps).motion]


def test_speed_term_is_the_closed_loop_rmspe_squared(episodes):
    """The differentiable rollout and the numpy replay are the same simulation."""
    torch.manual_seed(0)
    spec = ActorSpec(hidden_size=8)
    policy = Policy(build_actor(spec), spec, fit_normalizer(episodes))
    _, terms = rollout_loss(policy.actor, policy.normalizer, *_tensors(episodes), HISTORY_STEPS,
                            episodes.dt_s, RolloutLoss())
    assert terms["speed"] ** 0.5 == pytest.approx(evaluate(policy, episodes).rmspe, rel=1e-4)


class _Constant(torch.nn.Module):
    """An 'actor' that always commands the same acceleration (no attention)."""

    def __init__(self, accel):
        super().__init__()
        self.accel = accel

    def forward(self, states):
        return torch.full((states.shape[0],), self.accel), None


def test_gap_and_barrier_terms_by_hand():
    # leader and follower at 10 m/s, gap 1.5 m; the 'actor' keeps speed: gap stays 1.5 m
    rows = HISTORY_STEPS + 4
    speed = torch.full((1, rows), 10.0)
    gap_obs = torch.full((1, rows), 1.5)
    gap_obs[:, HISTORY_STEPS:] = 3.0  # the recorded gap opened to 3 m after the warm-up
    loss = RolloutLoss(gap_weight=2.0, barrier_gap_m=2.0, barrier_weight=10.0)
    normalizer = fit_normalizer(synthetic_episodes(2, n_steps=40))
    total, terms = rollout_loss(_Constant(0.0), normalizer, speed, speed, gap_obs,
                                HISTORY_STEPS, 0.1, loss)
    assert terms["speed"] == pytest.approx(0.0)
    assert terms["gap"] == pytest.approx((1.5 - 3.0) ** 2 / 3.0**2)
    assert terms["barrier"] == pytest.approx(0.5**2)
    assert total.item() == pytest.approx(2.0 * 0.25 + 10.0 * 0.25)


def test_fluctuation_term_by_hand():
    # the recorded follower speeds up at 1 m/s², the 'actor' at 0.5 m/s²: every 1-s speed
    # change is half the recorded one, so sqrt(E_sim / E_obs) = 0.5 and the term (0.5 - 1)²
    rows = HISTORY_STEPS + 20
    speed = (10.0 + 0.1 * torch.arange(rows, dtype=torch.float32))[None]
    gap = torch.full((1, rows), 20.0)
    normalizer = fit_normalizer(synthetic_episodes(2, n_steps=40))
    plain, terms = rollout_loss(_Constant(0.5), normalizer, speed, speed, gap, HISTORY_STEPS,
                                0.1, RolloutLoss())
    assert "fluctuation" not in terms  # weight 0: not computed, the recipe's loss unchanged
    total, terms = rollout_loss(_Constant(0.5), normalizer, speed, speed, gap, HISTORY_STEPS,
                                0.1, RolloutLoss(fluctuation_weight=2.0))
    assert terms["fluctuation"] == pytest.approx(0.25, rel=1e-4)
    assert total.item() == pytest.approx(plain.item() + 2.0 * 0.25, rel=1e-4)
    # rollouts that hold their speed pass nothing on: (0 - 1)², a finite loss
    _, terms = rollout_loss(_Constant(0.0), normalizer, speed, speed, gap, HISTORY_STEPS, 0.1,
                            RolloutLoss(fluctuation_weight=1.0))
    assert terms["fluctuation"] == pytest.approx(1.0, abs=1e-3)  # up to the energy floor
    # recorded followers that never change speed: nothing to match, no term
    still = torch.full((1, rows), 10.0)
    _, terms = rollout_loss(_Constant(0.5), normalizer, still, still, gap, HISTORY_STEPS, 0.1,
                            RolloutLoss(fluctuation_weight=1.0))
    assert terms["fluctuation"] == 0.0
    with pytest.raises(ValueError, match="fluctuation"):
        RolloutLoss(fluctuation_weight=-1.0)


def test_fluctuation_gradients_are_finite_and_a_lag_longer_than_a_phase_is_refused(episodes):
    torch.manual_seed(0)
    spec = ActorSpec(hidden_size=8)
    policy = Policy(build_actor(spec), spec, fit_normalizer(episodes))
    loss, _ = rollout_loss(policy.actor, policy.normalizer, *_tensors(episodes), HISTORY_STEPS,
                           episodes.dt_s, RolloutLoss(fluctuation_weight=1.0))
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in policy.actor.parameters())
    # TINY's shortest phase rolls out 20 steps: a 3-s lag (30 steps) cannot be compared
    config = replace(TINY, loss=RolloutLoss(fluctuation_weight=1.0, fluctuation_lag_s=3.0))
    with pytest.raises(ValueError, match="shortest phase"):
        train_closed_loop(config, episode_windows(episodes, 10), episodes, episodes,
                          progress=False)


def test_training_lowers_the_rollout_error_and_keeps_the_best(episodes):
    result = train_closed_loop(replace(TINY, phases=((30, 12),), eval_every_updates=4,
                                       learning_rate=3e-3),
                               episode_windows(episodes, 10), episodes, episodes, progress=False)
    h = result.history
    assert h[-1]["loss_speed"] < h[0]["loss_speed"]
    best = min(h, key=lambda r: (r["val_collisions"], r["val_rmspe"]))
    assert result.policy.metadata["best_update"] == best["update"]
    assert evaluate(result.policy, episodes).rmspe == pytest.approx(best["val_rmspe"])
    assert result.policy.envelope is not None and result.policy.envelope.rows > 0


def test_same_seed_same_actor_and_resume_equals_uninterrupted(episodes, tmp_path):
    windows = episode_windows(episodes, 10)
    whole = train_closed_loop(TINY, windows, episodes, episodes, progress=False)
    again = train_closed_loop(TINY, windows, episodes, episodes, progress=False)
    calls = iter([False, True])  # stop at the second validation point (inside phase 1)
    with pytest.raises(Interrupted, match="after update 4 of 6"):
        train_closed_loop(TINY, windows, episodes, episodes, progress=False, out_dir=tmp_path,
                          stop=lambda: next(calls))
    resumed = train_closed_loop(TINY, windows, episodes, episodes, progress=False,
                                out_dir=tmp_path, resume=True)
    assert [r["update"] for r in resumed.history] == [r["update"] for r in whole.history]
    for other in (again, resumed):
        for a, b in zip(whole.policy.actor.parameters(), other.policy.actor.parameters(),
                        strict=True):
            assert torch.equal(a, b)


def test_resume_refuses_another_config(episodes, tmp_path):
    windows = episode_windows(episodes, 10)
    with pytest.raises(Interrupted):
        train_closed_loop(TINY, windows, episodes, episodes, progress=False, out_dir=tmp_path,
                          stop=lambda: True)
    with pytest.raises(ValueError, match="another trainer, config"):
        train_closed_loop(replace(TINY, seed=1), windows, episodes, episodes, progress=False,
                          out_dir=tmp_path, resume=True)


def test_episode_windows_cut_inside_each_episode(episodes):
    w = episode_windows(episodes, 25)(60)
    starts = np.arange(0, 110 - 60 + 1, 25)
    assert w.speed_mps.shape == (len(episodes) * len(starts), 60)
    np.testing.assert_array_equal(w.gap_m[1], episodes.gap_m[0, 25:85])
    with pytest.raises(ValueError, match="shorter than a rollout window"):
        episode_windows(episodes, 10)(200)


def test_config_refuses_empty_phases_and_round_trips():
    with pytest.raises(ValueError, match="phases"):
        ClosedLoopConfig(phases=())
    assert ClosedLoopConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match="unknown"):
        ClosedLoopConfig.from_dict({"epochs": 3})


def test_weighting_by_drivers_gives_each_driver_one_share_and_keeps_by_their_mean():
    from atd3_sumo.training.closed_loop import _per_driver

    owners = np.array(["a", "a", "a", "a", "b", "c", "c"])
    for power, totals in ((0.0, (1, 1, 1)), (0.5, (2, 1, 2 ** 0.5)), (1.0, (4, 1, 2))):
        weights = _per_driver(owners, power)
        for members, total in zip(([0, 1, 2, 3], [4], [5, 6]), totals, strict=True):
            assert weights[members].sum().item() == pytest.approx(total)
    eps = synthetic_episodes(6, n_steps=110, seed=5, n_drivers=3)
    cfg = replace(TINY, weighting="drivers", phases=((30, 6),))
    result = train_closed_loop(cfg, episode_windows(eps, 10), eps, eps, progress=False)
    h = result.history
    assert all("val_rmspe_driver_mean" in r for r in h)
    best = min(h, key=lambda r: (r["val_collisions"], r["val_rmspe_driver_mean"]))
    md = result.policy.metadata
    assert md["best_update"] == best["update"] and md["val_rmspe"] == best["val_rmspe"]
    assert md["val_rmspe_driver_mean"] == best["val_rmspe_driver_mean"]
    assert ClosedLoopConfig.from_dict(cfg.to_dict()) == cfg
    assert result.policy.normalizer == fit_normalizer(eps)  # every row alike by default
    # driver0 holds 3 of the 5 episodes, driver1 2: weighed by drivers, each weighs alike
    eps = synthetic_episodes(5, n_steps=110, seed=5, n_drivers=2)
    cfg = replace(cfg, weighted_normalizer=True, phases=((30, 2),))
    result = train_closed_loop(cfg, episode_windows(eps, 10), eps, eps, progress=False)
    assert result.policy.normalizer == fit_normalizer(eps, np.array([2, 3, 2, 3, 2]) / 6)
    assert result.policy.normalizer != fit_normalizer(eps)
    with pytest.raises(ValueError, match="weighting"):
        ClosedLoopConfig(weighting="hours")
