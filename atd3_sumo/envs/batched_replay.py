"""Closed-loop replay of many car-following episodes at once (numpy, no loop over episodes).

The leader is replayed from data; the follower moves by the paper's point-mass update
(:func:`atd3_sumo.physics.kinematic_step`) under the accelerations it is given. The first
``history`` rows of every episode are observed (the warm-up that fills the first state);
every later row is simulated, so an episode of L rows gives L - history simulated steps.
"""

from __future__ import annotations

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.observation import HISTORY_STEPS, make_observation
from atd3_sumo.physics import kinematic_step, speed_reward


class BatchedReplay:
    """Steps N episodes in lockstep.

    ``reset()`` returns states (N, T, 3); ``step(accel)`` applies one acceleration per episode
    and returns (states, reward, terminated, truncated). An episode is *terminated* at its
    first collision (gap <= 0) and keeps ``terminated`` True afterwards; the kinematics keep
    running for it so that every episode has simulated speeds over the full horizon (metrics
    compare models over the same steps; collisions are counted apart). *truncated* is True
    for all episodes once the data run out.
    """

    def __init__(
        self,
        episodes: EpisodeSet,
        history: int = HISTORY_STEPS,
        accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf),
    ):
        if episodes.n_steps <= history:
            raise ValueError(f"episodes of {episodes.n_steps} steps leave nothing to simulate "
                             f"after a warm-up of {history}")
        self.episodes = episodes
        self.history = int(history)
        self.accel_bounds_mps2 = accel_bounds_mps2
        self.dt_s = float(episodes.dt_s)
        self._leader = np.asarray(episodes.leader_speed_mps, dtype=np.float64)
        self._obs_speed = np.asarray(episodes.speed_mps, dtype=np.float64)
        self.reset()

    @property
    def n_sim_steps(self) -> int:
        """Simulated steps per episode, L - T."""
        return self.episodes.n_steps - self.history

    def reset(self) -> np.ndarray:
        """Restart every episode from its observed warm-up; returns states (N, T, 3)."""
        T = self.history
        self.k = T - 1  # index of the current row
        self.speed = np.array(self.episodes.speed_mps, dtype=np.float64)
        self.gap = np.array(self.episodes.gap_m, dtype=np.float64)
        self.speed[:, T:] = np.nan  # simulated rows are filled as they happen
        self.gap[:, T:] = np.nan
        self.accel = np.full(self.speed.shape, np.nan)
        self._obs = make_observation(self.speed, self._leader, self.gap)
        self.terminated = np.zeros(len(self.episodes), dtype=bool)
        return self.state()

    def state(self) -> np.ndarray:
        """Current states: the last T simulated (or warm-up) observations, (N, T, 3)."""
        return self._obs[:, self.k - self.history + 1 : self.k + 1]

    def step(self, accel_mps2: np.ndarray):
        """Apply accelerations (N,), m/s², clipped to ``accel_bounds_mps2``."""
        if self.k >= self.episodes.n_steps - 1:
            raise RuntimeError("episodes are over: call reset()")
        k = self.k
        a = np.clip(np.asarray(accel_mps2, dtype=np.float64).reshape(-1), *self.accel_bounds_mps2)
        v_next, gap_next, _ = kinematic_step(
            self.speed[:, k], self.gap[:, k], self._leader[:, k] - self.speed[:, k],
            self._leader[:, k + 1], a, self.dt_s,
        )
        self.accel[:, k] = a
        self.speed[:, k + 1] = v_next
        self.gap[:, k + 1] = gap_next
        self._obs[:, k + 1] = make_observation(v_next, self._leader[:, k + 1], gap_next)
        self.k = k + 1
        reward = speed_reward(v_next, self._obs_speed[:, k + 1])
        self.terminated |= gap_next <= 0.0
        truncated = self.k >= self.episodes.n_steps - 1
        return self.state(), reward, self.terminated.copy(), truncated

    @property
    def observations(self) -> np.ndarray:
        """Every row's observation so far (warm-up observed, then simulated), (N, L, 3)."""
        return self._obs

    @property
    def sim_speed_mps(self) -> np.ndarray:
        """Simulated follower speed over the simulated rows, (N, L - T)."""
        return self.speed[:, self.history :]

    @property
    def sim_gap_m(self) -> np.ndarray:
        """Simulated gap over the simulated rows, (N, L - T)."""
        return self.gap[:, self.history :]
