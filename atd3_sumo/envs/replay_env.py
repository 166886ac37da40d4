"""Gymnasium environment: one NGSIM car-following episode replayed in closed loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.observation import HISTORY_STEPS, N_FEATURES

DEFAULT_ACCEL_BOUNDS_MPS2 = (-7.5, 3.5)
"""Hard braking of a passenger car (about 0.75 g) to a brisk acceleration, m/s²."""


class CarFollowingReplayEnv(gym.Env):
    """Follow a replayed NGSIM leader; the agent chooses the follower's acceleration.

    ## Observation Space
    ``Box(shape=(T, 3), float32)``: the last T = 10 observations, oldest first.

    | index | observation                          | unit | range      |
    |-------|--------------------------------------|------|------------|
    | 0     | V_F, follower speed                  | m/s  | [0, inf)   |
    | 1     | ΔV = V_L - V_F, leader minus follower | m/s  | (-inf, inf)|
    | 2     | ΔS, bumper-to-bumper gap             | m    | (-inf, inf)|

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

    ``info`` carries ``episode`` (index), ``sim_speed_mps`` and ``obs_speed_mps`` of the step.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        episodes: EpisodeSet,
        history: int = HISTORY_STEPS,
        accel_bounds_mps2: tuple[float, float] = DEFAULT_ACCEL_BOUNDS_MPS2,
    ):
        if len(episodes) == 0:
            raise ValueError("no episodes to replay")
        self.episodes = episodes
        self.history = history
        self.accel_bounds_mps2 = accel_bounds_mps2
        self.observation_space = gym.spaces.Box(
            low=np.tile(np.array([0.0, -np.inf, -np.inf], dtype=np.float32), (history, 1)),
            high=np.full((history, N_FEATURES), np.inf, dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space = gym.spaces.Box(
            low=np.float32(accel_bounds_mps2[0]), high=np.float32(accel_bounds_mps2[1]),
            shape=(1,), dtype=np.float32,
        )
        self._replay: BatchedReplay | None = None
        self._episode = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "episode" in options:
            self._episode = int(options["episode"])
            if not 0 <= self._episode < len(self.episodes):
                raise ValueError(f"episode {self._episode} out of range "
                                 f"0..{len(self.episodes) - 1}")
        else:
            self._episode = int(self.np_random.integers(len(self.episodes)))
        self._replay = BatchedReplay(
            self.episodes.subset([self._episode]), self.history, self.accel_bounds_mps2
        )
        return self._replay.state()[0].copy(), {"episode": self._episode}

    def step(self, action):
        if self._replay is None:
            raise RuntimeError("call reset() before step()")
        states, reward, terminated, truncated = self._replay.step(np.asarray(action).reshape(1))
        k = self._replay.k
        info = {
            "episode": self._episode,
            "sim_speed_mps": float(self._replay.speed[0, k]),
            "obs_speed_mps": float(self.episodes.speed_mps[self._episode, k]),
        }
        return states[0].copy(), float(reward[0]), bool(terminated[0]), bool(truncated), info
