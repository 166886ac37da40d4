"""The registered gymnasium environments: make / make_vec, data=, spaces, the vector env."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

from atd3_sumo.data.synthetic import synthetic_episodes
from atd3_sumo.envs.registration import ENV_ID
from atd3_sumo.observation import fit_normalizer, make_observation


@pytest.fixture(scope="module")
def episodes():
    return synthetic_episodes(5, 40, seed=2)


def test_import_registers_without_importing_the_envs_or_torch():
    code = ("import sys, atd3_sumo; "
            "assert 'gymnasium' not in sys.modules and 'torch' not in sys.modules; "
            "import gymnasium, atd3_sumo.envs; "
            f"assert {ENV_ID!r} in gymnasium.registry; "
            "assert 'torch' not in sys.modules and 'atd3_sumo.envs.replay_env' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
    # gymnasium's module:id form imports the package itself
    code = ("import gymnasium; from atd3_sumo.data.synthetic import synthetic_episodes; "
            f"gymnasium.make('atd3_sumo.envs:{ENV_ID}', data=synthetic_episodes(2, 30))")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_make_passes_the_env_checker(episodes):
    env = gym.make(ENV_ID, data=episodes)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (10, 3) and env.observation_space.dtype == np.float32
    assert (env.action_space.low[0], env.action_space.high[0]) == (-7.5, 3.5)


def test_the_observation_is_the_deployed_state(episodes):
    """The last T observations (V_F, ΔV, gap), oldest first: what a policy reads in SUMO."""
    env = gym.make(ENV_ID, data=episodes)
    obs, _ = env.reset(options={"episode": 3})
    want = make_observation(episodes.speed_mps, episodes.leader_speed_mps, episodes.gap_m)
    np.testing.assert_array_equal(obs, want[3, :10])
    obs, *_ = env.step(np.array([0.5], dtype=np.float32))
    v = episodes.speed_mps[3, 9] + 0.05
    np.testing.assert_allclose(obs[-1], [v, episodes.leader_speed_mps[3, 10] - v, obs[-1, 2]],
                               rtol=1e-6)
    np.testing.assert_array_equal(obs[:-1], want[3, 1:10])


def test_normalize_applies_the_trainers_normalizer(episodes):
    raw = gym.make(ENV_ID, data=episodes)
    norm = gym.make(ENV_ID, data=episodes, normalize=True)
    assert norm.unwrapped.normalizer == fit_normalizer(episodes)
    a, _ = raw.reset(options={"episode": 1})
    b, _ = norm.reset(options={"episode": 1})
    np.testing.assert_allclose(b, norm.unwrapped.normalizer(a), rtol=1e-6)
    check_env(norm.unwrapped, skip_render_check=True)


def test_data_forms(episodes, tmp_path):
    """An EpisodeSet, an episode file, a cache folder (its train split) and a split name."""
    episodes.save(tmp_path / "train.npz")
    for data in (tmp_path / "train.npz", str(tmp_path / "train.npz"), tmp_path):
        env = gym.make(ENV_ID, data=data)
        assert env.unwrapped.episodes.digest() == episodes.digest()
    short = gym.make(ENV_ID, data=episodes, episode_steps=10).unwrapped.episodes
    assert short.n_steps == 20 and len(short) == 2 * len(episodes)


def test_split_name_reads_the_default_cache(episodes, tmp_path, monkeypatch):
    episodes.subset([0, 1]).save(tmp_path / "test.npz")
    monkeypatch.setenv("ATD3_DATA_DIR", str(tmp_path))
    assert len(gym.make(ENV_ID, data="test").unwrapped.episodes) == 2
    with pytest.raises(FileNotFoundError, match="atd3-sumo data prepare"):
        gym.make(ENV_ID, data="validation")


@pytest.mark.parametrize(("data", "error", "match"), [
    ("no/such/folder", FileNotFoundError, "no such file or folder, and not a split name"),
    (42, ValueError, "data must be an EpisodeSet, a split name"),
])
def test_bad_data_is_a_clear_error(data, error, match):
    with pytest.raises(error, match=match):
        gym.make(ENV_ID, data=data)


def test_bad_files_and_arguments_are_clear_errors(episodes, tmp_path):
    (tmp_path / "x.npz").write_text("not an episode file")
    with pytest.raises(ValueError, match="is not an episode file"):
        gym.make(ENV_ID, data=tmp_path / "x.npz")
    with pytest.raises(ValueError, match="cannot be cut"):
        gym.make(ENV_ID, data=episodes, episode_steps=100)
    with pytest.raises(ValueError, match="normalize must be"):
        gym.make(ENV_ID, data=episodes, normalize="yes")
    with pytest.raises(ValueError, match="num_envs must be positive"):
        gym.make_vec(ENV_ID, num_envs=0, data=episodes)


def _run_pair(episodes, mode, steps=90):
    """The vector env and gymnasium's SyncVectorEnv of single envs, side by side."""
    vec = gym.make_vec(ENV_ID, num_envs=3, data=episodes, autoreset_mode=mode)
    sync = gym.make_vec(ENV_ID, num_envs=3, data=episodes, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": mode})
    assert vec.metadata["autoreset_mode"] == mode
    assert vec.observation_space == sync.observation_space
    assert vec.action_space == sync.action_space
    out = [(vec.reset(seed=7), sync.reset(seed=7))]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        a = rng.uniform(1.5, 3.5, (3, 1)).astype(np.float32)  # some of them collide
        out.append((vec.step(a), sync.step(a)))
    return out


def _assert_same_info(mine: dict, theirs: dict):
    """The same values wherever gymnasium's masks say a sub-environment holds the key."""
    for key in ("episode_index", "sim_speed_mps", "obs_speed_mps"):
        held = theirs.get(f"_{key}", np.zeros(3, dtype=bool))
        np.testing.assert_array_equal(mine.get(f"_{key}", np.zeros(3, dtype=bool)), held)
        if held.any():
            np.testing.assert_allclose(mine[key][held], theirs[key][held], rtol=1e-6)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_equals_sync_vector_env_of_single_envs(episodes, mode):
    out = _run_pair(episodes, mode)
    terminated = 0
    for mine, theirs in out:
        for a, b in zip(mine[:-1], theirs[:-1], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6)
        _assert_same_info(mine[-1], theirs[-1])
        if "final_obs" in theirs[-1]:
            np.testing.assert_array_equal(mine[-1]["_final_obs"], theirs[-1]["_final_obs"])
            for a, b in zip(mine[-1]["final_obs"], theirs[-1]["final_obs"], strict=True):
                assert (a is None and b is None) or np.allclose(a, b, rtol=1e-6)
            _assert_same_info(mine[-1]["final_info"], theirs[-1]["final_info"])
        if len(mine) == 5:
            terminated += int(mine[2].sum())
    assert terminated > 0  # collisions happened, and were autoreset like the sync env does


def test_disabled_autoreset_resets_only_the_masked_envs(episodes):
    vec = gym.make_vec(ENV_ID, num_envs=2, data=episodes, autoreset_mode="Disabled")
    obs, _ = vec.reset(seed=0, options={"episode": np.array([0, 1])})
    for _ in range(30):
        obs, _, _, truncated, _ = vec.step(np.zeros((2, 1), dtype=np.float32))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset it"):
        vec.step(np.zeros((2, 1), dtype=np.float32))
    new, info = vec.reset(options={"reset_mask": np.array([True, False]),
                                   "episode": np.array([4, 0])})
    np.testing.assert_array_equal(new[1], obs[1])
    np.testing.assert_array_equal(info["episode_index"], [4, 1])
    np.testing.assert_allclose(new[0, :, 0], episodes.speed_mps[4, :10], rtol=1e-6)
