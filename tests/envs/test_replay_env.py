"""The closed-loop replay: gymnasium compliance, batched = single, replay of observed data."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.envs.replay_env import CarFollowingReplayEnv
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.scoring import evaluate, score


@pytest.fixture(scope="module")
def episodes():
    return synthetic_episodes(6, 60, seed=1)


def test_check_env(episodes):
    check_env(CarFollowingReplayEnv(episodes), skip_render_check=True)


def test_env_episode_end_and_shapes(episodes):
    env = CarFollowingReplayEnv(episodes)
    obs, info = env.reset(seed=0, options={"episode": 2})
    assert obs.shape == (10, 3) and info["episode_index"] == 2
    np.testing.assert_allclose(obs[:, 0], episodes.speed_mps[2, :10], rtol=1e-6)
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, _ = env.step(np.array([0.0]))
        steps += 1
        assert not terminated
    assert steps == 60 - 10


def test_collision_terminates():
    ep = synthetic_episodes(1, 200, seed=3)
    env = CarFollowingReplayEnv(ep)
    env.reset(options={"episode": 0})
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.array([3.5]))  # floor it
    assert terminated


def test_batched_equals_single(episodes):
    def model(s):
        return 0.3 * s[:, -1, 1] - 0.05 * (s[:, -1, 0] - 12.0)

    batched = rollout(model, episodes)
    for i in range(len(episodes)):
        single = rollout(model, episodes.subset([i]))
        np.testing.assert_allclose(single.speed_mps[0], batched.speed_mps[i], rtol=1e-12)


def test_replaying_observed_accel_reproduces_the_episode(episodes):
    """Synthetic episodes obey the point-mass model, so replay is exact to float error."""
    k = [10 - 1]

    def replay(s):
        a = episodes.accel_mps2[:, k[0]]
        k[0] += 1
        return a

    result = rollout(replay, episodes)
    np.testing.assert_allclose(result.speed_mps, episodes.speed_mps[:, 10:], atol=1e-9)
    np.testing.assert_allclose(result.gap_m, episodes.gap_m[:, 10:], atol=1e-8)
    assert evaluate(lambda s: np.zeros(len(s)), episodes).rmspe > 1e-3


def test_step_after_end_is_an_error(episodes):
    env = BatchedReplay(episodes.subset([0]))
    env.reset()
    for _ in range(env.n_sim_steps):
        env.step(np.zeros(1))
    with pytest.raises(RuntimeError):
        env.step(np.zeros(1))


def test_scoring_a_subset_of_a_rollout_equals_rolling_out_the_subset(episodes):
    def model(s):
        return 0.3 * s[:, -1, 1] - 0.05 * (s[:, -1, 0] - 12.0)

    pick = np.array([True, False, True, False, False, True])
    part = score(rollout(model, episodes).subset(pick), episodes.subset(pick))
    assert part == evaluate(model, episodes.subset(pick))
