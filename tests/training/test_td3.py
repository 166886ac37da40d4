"""TD3 / ATD3: updates, determinism, save/load, learning on a tiny split."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.policy_file import Policy, load_policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.training.replay_buffer import ReplayBuffer
from atd3_sumo.training.td3 import TD3Agent, TD3Config, fit_normalizer, train_td3

TINY = TD3Config(epochs=2, cycles_per_epoch=10, updates_per_cycle=2, env_batch=4,
                 batch_size=32, buffer_size=2000, actor=ActorSpec(hidden_size=16),
                 critic_hidden_size=16)


@pytest.fixture(scope="module")
def split():
    eps = synthetic_episodes(12, 60, seed=0)
    return eps.subset(np.arange(8)), eps.subset(np.arange(8, 12))


def _filled_buffer(n=500, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(1000, 10)
    buf.add(rng.normal(12, 3, (n, 10, 3)).astype(np.float32), rng.normal(0, 1, n),
            rng.normal(3, 1, n), rng.normal(12, 3, (n, 10, 3)).astype(np.float32), np.zeros(n))
    return buf, rng


@pytest.mark.parametrize("config", [TINY, TD3Config.ddpg(**{
    k: getattr(TINY, k) for k in ("actor", "critic_hidden_size", "batch_size")})])
def test_one_update_changes_actor_and_critics(split, config):
    torch.manual_seed(0)
    agent = TD3Agent(config, fit_normalizer(split[0]))
    before_actor = [p.clone() for p in agent.actor.parameters()]
    before_critics = [p.clone() for p in agent.critics.parameters()]
    buf, rng = _filled_buffer()
    for _ in range(config.policy_delay):  # the actor moves on every policy_delay-th update
        out = agent.update(buf.sample(config.batch_size, rng))
    assert "actor_loss" in out
    assert not all(map(torch.equal, before_actor, agent.actor.parameters()))
    assert not all(map(torch.equal, before_critics, agent.critics.parameters()))
    assert len(agent.critics) == config.n_critics


def test_critics_are_independent():
    agent = TD3Agent(TINY, fit_normalizer(synthetic_episodes(2, 20)))
    ids = [{id(p) for p in c.parameters()} for c in agent.critics]
    assert not ids[0] & ids[1]


def test_actor_delay_in_td3():
    agent = TD3Agent(TINY, fit_normalizer(synthetic_episodes(2, 20)))
    buf, rng = _filled_buffer()
    assert "actor_loss" not in agent.update(buf.sample(32, rng))
    assert "actor_loss" in agent.update(buf.sample(32, rng))


def test_same_seed_same_policy(split):
    a = train_td3(TINY, *split, progress=False)
    b = train_td3(TINY, *split, progress=False)
    states = np.random.default_rng(0).normal(12, 3, (5, 10, 3))
    np.testing.assert_array_equal(a.policy.act(states).accel_mps2, b.policy.act(states).accel_mps2)
    c = train_td3(replace(TINY, seed=1), *split, progress=False)
    assert not np.array_equal(a.policy.act(states).accel_mps2, c.policy.act(states).accel_mps2)


def test_resume_equals_uninterrupted(split, tmp_path):
    full = train_td3(TINY, *split, progress=False)
    train_td3(replace(TINY, epochs=1), *split, out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="another config"):
        train_td3(replace(TINY, seed=5), *split, out_dir=tmp_path, resume=True, progress=False)
    # the checkpoint's run had 1 epoch: asking for 2 extends that same run
    resumed = train_td3(TINY, *split, out_dir=tmp_path, resume=True, progress=False)
    with pytest.raises(ValueError, match="already holds 2 epochs"):
        train_td3(replace(TINY, epochs=1), *split, out_dir=tmp_path, resume=True,
                  progress=False)
    states = np.random.default_rng(0).normal(12, 3, (5, 10, 3))
    np.testing.assert_allclose(full.policy.act(states).accel_mps2,
                               resumed.policy.act(states).accel_mps2, rtol=1e-6)
    assert [h["val_rmspe"] for h in full.history] == pytest.approx(
        [h["val_rmspe"] for h in resumed.history])


def test_save_load_identical_actions(split, tmp_path):
    result = train_td3(TINY, *split, progress=False)
    path = tmp_path / "p.pt"
    result.policy.save(path)
    loaded = load_policy(path)
    states = np.random.default_rng(1).normal(12, 3, (7, 10, 3))
    a, b = result.policy.act(states), loaded.act(states)
    np.testing.assert_array_equal(a.accel_mps2, b.accel_mps2)
    np.testing.assert_array_equal(a.attention, b.attention)
    assert loaded.metadata["train_digest"] == split[0].digest()
    assert loaded.spec == result.policy.spec


def test_damaged_policy_files_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a policy")
    with pytest.raises(ValueError, match="not a readable policy file"):
        load_policy(bad)
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an atd3-sumo policy file"):
        load_policy(tmp_path / "other.pt")
    spec = ActorSpec(hidden_size=8)
    good = tmp_path / "good.pt"
    Policy(build_actor(spec), spec, fit_normalizer(synthetic_episodes(2, 20))).save(good)
    payload = torch.load(good, weights_only=True)
    payload["format_version"] = 99
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(ValueError, match="format version 99"):
        load_policy(tmp_path / "future.pt")
    payload["format_version"] = 1
    payload["spec"]["hidden_size"] = 9
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="do not fit a .attention. actor of hidden size 9: size"):
        load_policy(tmp_path / "mismatch.pt")


def test_attention_is_a_distribution(split):
    spec = ActorSpec(hidden_size=16)
    policy = Policy(build_actor(spec), spec, fit_normalizer(split[0]))
    out = policy.act(np.random.default_rng(0).normal(12, 3, (4, 10, 3)))
    assert out.attention.shape == (4, 10)
    np.testing.assert_allclose(out.attention.sum(-1), 1.0, rtol=1e-6)
    assert (out.accel_mps2 >= spec.accel_min_mps2).all()
    assert (out.accel_mps2 <= spec.accel_max_mps2).all()


@pytest.mark.slow
def test_short_training_beats_untrained_actor():
    eps = synthetic_episodes(24, 110, seed=2)
    train, val = eps.subset(np.arange(18)), eps.subset(np.arange(18, 24))
    config = replace(TINY, epochs=6, cycles_per_epoch=60, updates_per_cycle=4, env_batch=18,
                     batch_size=64, actor=ActorSpec(hidden_size=32), critic_hidden_size=32)
    untrained = TD3Agent(config, fit_normalizer(train)).policy()
    result = train_td3(config, train, val, progress=False)
    before = evaluate(untrained, val).rmspe
    after = evaluate(result.policy, val).rmspe
    assert after < 0.8 * before, (before, after)
