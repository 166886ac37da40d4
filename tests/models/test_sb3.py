"""An off-the-shelf agent (Stable-Baselines3's TD3) trains on the registered environment;
the project turns it into a policy file and scores it with ``evaluate``."""

import gymnasium as gym
import numpy as np
import pytest

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.envs.registration import ENV_ID
from atd3_sumo.evaluation.report import evaluate_by_site
from atd3_sumo.models.sb3_policy import policy_from_sb3
from atd3_sumo.observation import make_observation, sliding_states
from atd3_sumo.policy_file import load_policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.torch_threads import one_torch_thread

sb3 = pytest.importorskip("stable_baselines3",
                          reason="Stable-Baselines3 is in the dev extra: pip install -e '.[dev]'")


@pytest.fixture(scope="module")
def env():
    return gym.make(ENV_ID, data=synthetic_episodes(16, 410, seed=0, n_drivers=8),
                    episode_steps=100, normalize=True)


@pytest.fixture(scope="module")
def test_episodes():
    return synthetic_episodes(8, 410, seed=1)


@pytest.fixture(scope="module")
def trained(env):
    """TD3 for 2000 steps (about 10-30 s here): fewer leave it flooring the throttle."""
    with one_torch_thread():
        model = sb3.TD3("MlpPolicy", env, policy_kwargs={"net_arch": [64]},
                        learning_starts=500, seed=0)
        model.learn(total_timesteps=2000)
    return model


def _agent_accel(model, normalizer):
    """The agent itself as a driver: SI states (B, T, 3) -> accelerations (B,)."""
    return lambda s: model.predict(normalizer(s), deterministic=True)[0][:, 0]


@pytest.mark.slow
def test_the_policy_file_decides_as_the_agent(trained, env, test_episodes, tmp_path):
    policy = policy_from_sb3(trained, env)
    policy.save(tmp_path / "sb3_td3.pt")
    loaded = load_policy(tmp_path / "sb3_td3.pt")
    states = sliding_states(make_observation(test_episodes.speed_mps,
                                             test_episodes.leader_speed_mps,
                                             test_episodes.gap_m))[:, ::20].reshape(-1, 10, 3)
    np.testing.assert_allclose(loaded(states).accel_mps2,
                               _agent_accel(trained, policy.normalizer)(states),
                               rtol=1e-5, atol=1e-5)
    assert loaded.spec.architecture == "mlp-affine" and loaded.accel_bounds_mps2 == (-7.5, 3.5)
    assert loaded.normalizer == env.unwrapped.normalizer
    assert loaded.envelope == TrainingEnvelope.of(env.unwrapped.episodes)
    assert loaded.metadata["trainer"] == "stable-baselines3 TD3"


@pytest.mark.slow
def test_evaluate_scores_the_trained_agent(trained, env, test_episodes):
    policy = policy_from_sb3(trained, env)
    metrics = evaluate_by_site(policy, test_episodes)
    direct = evaluate(_agent_accel(trained, policy.normalizer), test_episodes, 10,
                      policy.accel_bounds_mps2)
    assert metrics["rmspe"] == pytest.approx(direct.rmspe, rel=1e-6)
    assert metrics["collisions"] == direct.collisions
    assert np.isfinite(metrics["rmspe"]) and np.isfinite(metrics["spacing_rmse_m"])
    hold_speed = evaluate(lambda s: np.zeros(len(s)), test_episodes).rmspe
    assert metrics["rmspe"] < hold_speed  # it learnt to follow, better than holding its speed


def test_agents_a_policy_cannot_carry_are_refused(env):
    with pytest.raises(ValueError, match="one ReLU hidden layer"):
        policy_from_sb3(sb3.TD3("MlpPolicy", env), env)  # SB3's default [400, 300]
    with pytest.raises(ValueError, match="no deterministic actor"):
        policy_from_sb3(sb3.PPO("MlpPolicy", env, n_steps=64), env)
    with pytest.raises(ValueError, match="not an atd3_sumo replay environment"):
        policy_from_sb3(sb3.TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}),
                        gym.make("Pendulum-v1"))
    other = gym.make(ENV_ID, data=env.unwrapped.episodes, accel_bounds_mps2=(-3.0, 2.0))
    with pytest.raises(ValueError, match="not the environment's accelerations"):
        policy_from_sb3(sb3.TD3("MlpPolicy", env, policy_kwargs={"net_arch": [8]}), other)
