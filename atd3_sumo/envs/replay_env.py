"""Gymnasium environment: one NGSIM car-following episode replayed in closed loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.envs.replay_data import DataSource, episodes_from
from atd3_sumo.observation import HISTORY_STEPS, N_FEATURES, ObsNormalizer, fit_normalizer

DEFAULT_ACCEL_BOUNDS_MPS2 = (-7.5, 3.5)
"""Hard braking of a passenger car (about 0.75 g) to a brisk acceleration, m/s²."""


def setup_replay(env, data: DataSource, history: int, accel_bounds_mps2: tuple[float, float],
                 episode_steps: int | None, normalize: bool | ObsNormalizer
                 ) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """Give a replay environment (single or vector) its ``episodes``, ``history``,
    ``accel_bounds_mps2`` and ``normalizer``; returns the (observation space, action space)
    of one follower.

    The normaliser is none (``normalize=False``), the project trainers' one fitted to the
    episodes (True), or the ObsNormalizer given.
    """
    env.episodes = episodes_from(data, history, episode_steps)
    env.history, env.accel_bounds_mps2 = history, accel_bounds_mps2
    if isinstance(normalize, ObsNormalizer):
        env.normalizer = normalize
    elif normalize is True:
        env.normalizer = fit_normalizer(env.episodes)
    elif normalize is False:
        env.normalizer = ObsNormalizer.identity()
    else:
        raise ValueError(f"normalize must be True, False or an ObsNormalizer, not {normalize!r}")
    low = np.tile(np.array([0.0, -np.inf, -np.inf], dtype=np.float32), (history, 1))
    high = np.full((history, N_FEATURES), np.inf, dtype=np.float32)
    observation_space = gym.spaces.Box(low=env.normalizer(low), high=env.normalizer(high),
                                       dtype=np.float32)
    action_space = gym.spaces.Box(
        low=np.float32(accel_bounds_mps2[0]), high=np.float32(accel_bounds_mps2[1]),
        shape=(1,), dtype=np.float32,
    )
    return observation_space, action_space


class CarFollowingReplayEnv(gym.Env):
    """Follow a replayed NGSIM leader; the agent chooses the follower's acceleration.

    Registered as ``atd3_sumo/NGSIMCarFollowing-v0`` (``gymnasium.make(ID, data=...)`` after
    ``import atd3_sumo``); ``data`` is what :func:`~atd3_sumo.envs.replay_data.episodes_from`
    reads: an EpisodeSet, a split name of the prepared cache, a cache folder or an episode
    file. ``episode_steps`` cuts the episodes into shorter windows of T + episode_steps rows.

    ## Observation Space
    ``Box(shape=(T, 3), float32)``: the last T = 10 observations, oldest first, exactly the
    state a deployed policy reads (:mod:`atd3_sumo.observation`).

    | index | observation                          | unit | range      |
    |-------|--------------------------------------|------|------------|
    | 0     | V_F, follower speed                  | m/s  | [0, inf)   |
    | 1     | ΔV = V_L - V_F, leader minus follower | m/s  | (-inf, inf)|
    | 2     | ΔS, bumper-to-bumper gap             | m    | (-inf, inf)|

    With ``normalize`` the observations are z-scored by :attr:`normalizer` (True: fitted to
    the episodes, as the project's trainers do; or an ObsNormalizer, e.g. the training
    environment's for a test environment); the space is the normalised one.

    ## Action Space
    ``Box(low=a_min, high=a_max, shape=(1,))``: follower acceleration in m/s² (default
    [-7.5, 3.5]); actions outside are clipped.

    ## Transition
    V_F' = max(V_F + a·dt, 0); ΔV' = V_L' - V_F'; ΔS' = ΔS + (ΔV + ΔV')/2·dt, dt = 0.1 s,
    with V_L replayed from the data.

    ## Reward
    r = -log(|V_sim - V_obs| / max(V_obs, 1 m/s) + 1e-8): larger when the simulated speed
    matches the observed one (paper Eq. 15, negated so that it is maximised).

    ## Starting State
    The episode's first T observed rows. ``reset(options={"episode": i})`` picks episode i;
    otherwise one is drawn with the environment's seeded generator.

    ## Episode End
    *terminated*: collision, the gap reaches 0 m or less. *truncated*: the recorded
    trajectory ends (L - T simulated steps, 400 by default).

    ``info`` carries ``episode_index``, ``sim_speed_mps`` and ``obs_speed_mps`` of the step
    (not ``episode``: gymnasium's RecordEpisodeStatistics and SB3's Monitor write their
    episode statistics there).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        data: DataSource,
        history: int = HISTORY_STEPS,
        accel_bounds_mps2: tuple[float, float] = DEFAULT_ACCEL_BOUNDS_MPS2,
        episode_steps: int | None = None,
        normalize: bool | ObsNormalizer = False,
    ):
        self.observation_space, self.action_space = setup_replay(
            self, data, history, accel_bounds_mps2, episode_steps, normalize)
        self._replay = BatchedReplay(self.episodes, history, accel_bounds_mps2,
                                     episode_index=[0])
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "episode" in options:
            episode = int(options["episode"])
            if not 0 <= episode < len(self.episodes):
                raise ValueError(f"episode {episode} out of range 0..{len(self.episodes) - 1}")
        else:
            episode = int(self.np_random.integers(len(self.episodes)))
        self._replay.restart([0], [episode])
        self._started = True
        return self.normalizer(self._replay.state()[0]), {"episode_index": episode}

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        states, reward, terminated, truncated = self._replay.step(np.asarray(action).reshape(1))
        episode, k = int(self._replay.episode_index[0]), int(self._replay.row[0])
        info = {
            "episode_index": episode,
            "sim_speed_mps": float(self._replay.speed[0, k]),
            "obs_speed_mps": float(self.episodes.speed_mps[episode, k]),
        }
        return (self.normalizer(states[0]), float(reward[0]), bool(terminated[0]),
                bool(truncated[0]), info)
