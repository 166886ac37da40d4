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
    """Steps N slots, each replaying one episode of a pool, in one vectorised update.

    Slot i replays episode ``episode_index[i]`` of ``episodes`` (default: slot i replays
    episode i, every episode once). ``reset()`` returns states (N, T, 3); ``step(accel)``
    applies one acceleration per slot and returns (states, reward, terminated, truncated),
    each per slot. A slot is *terminated* at its first collision (gap <= 0) and keeps
    ``terminated`` True afterwards; the kinematics keep running for it so that every episode
    has simulated speeds over the full horizon (metrics compare models over the same steps;
    collisions are counted apart). A slot is *truncated* once its episode's data run out.

    Every slot sits at its own row (``row``), so :meth:`restart` can put some slots back to
    the start of another episode while the others go on (the vector environment's
    autoreset); :meth:`reset` restarts all of them together.
    """

    def __init__(
        self,
        episodes: EpisodeSet,
        history: int = HISTORY_STEPS,
        accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf),
        episode_index: np.ndarray | None = None,
    ):
        if episodes.n_steps <= history:
            raise ValueError(f"episodes of {episodes.n_steps} steps leave nothing to simulate "
                             f"after a warm-up of {history}")
        self.episodes = episodes
        self.history = int(history)
        self.accel_bounds_mps2 = accel_bounds_mps2
        self.dt_s = float(episodes.dt_s)
        self.episode_index = (np.arange(len(episodes)) if episode_index is None
                              else np.array(episode_index, dtype=np.int64).reshape(-1))
        self._check_episodes(self.episode_index)
        n, length = len(self.episode_index), episodes.n_steps
        self._leader = np.empty((n, length))
        self._obs_speed = np.empty((n, length))
        self.speed = np.empty((n, length))
        self.gap = np.empty((n, length))
        self.accel = np.empty((n, length))
        self._obs = np.empty((n, length, 3), dtype=np.float32)
        self.row = np.empty(n, dtype=np.int64)
        self.terminated = np.zeros(n, dtype=bool)
        self.reset()

    @property
    def n_slots(self) -> int:
        """N, episodes replayed at once."""
        return len(self.episode_index)

    @property
    def n_sim_steps(self) -> int:
        """Simulated steps per episode, L - T."""
        return self.episodes.n_steps - self.history

    def _check_episodes(self, episode_index: np.ndarray) -> None:
        if len(episode_index) and not (0 <= episode_index.min()
                                       and episode_index.max() < len(self.episodes)):
            raise ValueError(f"episode index out of range 0..{len(self.episodes) - 1}: "
                             f"{episode_index.tolist()}")

    def reset(self) -> np.ndarray:
        """Restart every slot from its episode's observed warm-up; returns states (N, T, 3)."""
        self.restart(np.arange(self.n_slots), self.episode_index)
        return self.state()

    def restart(self, slots: np.ndarray, episode_index: np.ndarray) -> None:
        """Put ``slots`` (indices) back to the warm-up of the episodes ``episode_index``."""
        slots = np.asarray(slots, dtype=np.int64).reshape(-1)
        episode_index = np.asarray(episode_index, dtype=np.int64).reshape(-1)
        self._check_episodes(episode_index)
        T, ep = self.history, self.episodes
        self.episode_index[slots] = episode_index
        self._leader[slots] = ep.leader_speed_mps[episode_index]
        self._obs_speed[slots] = ep.speed_mps[episode_index]
        self.speed[slots] = ep.speed_mps[episode_index]
        self.gap[slots] = ep.gap_m[episode_index]
        self.speed[slots, T:] = np.nan  # simulated rows are filled as they happen
        self.gap[slots, T:] = np.nan
        self.accel[slots] = np.nan
        self._obs[slots] = make_observation(self.speed[slots], self._leader[slots],
                                            self.gap[slots])
        self.row[slots] = T - 1  # the current row of each slot
        self.terminated[slots] = False

    def state(self) -> np.ndarray:
        """Current states: the last T simulated (or warm-up) observations, (N, T, 3)."""
        rows = self.row[:, None] + np.arange(1 - self.history, 1)
        return self._obs[np.arange(self.n_slots)[:, None], rows]

    def step(self, accel_mps2: np.ndarray, slots: np.ndarray | None = None):
        """Apply accelerations (N,), m/s², clipped to ``accel_bounds_mps2``.

        ``slots`` (a boolean mask, default all) says which slots move; the others keep
        their row, and their acceleration and reward (0) mean nothing.
        """
        moving = np.arange(self.n_slots) if slots is None else np.flatnonzero(slots)
        k = self.row[moving]
        if np.any(k >= self.episodes.n_steps - 1):
            raise RuntimeError("an episode is over: restart its slot or call reset()")
        a = np.clip(np.asarray(accel_mps2, dtype=np.float64).reshape(-1)[moving],
                    *self.accel_bounds_mps2)
        v_next, gap_next, _ = kinematic_step(
            self.speed[moving, k], self.gap[moving, k],
            self._leader[moving, k] - self.speed[moving, k], self._leader[moving, k + 1], a,
            self.dt_s,
        )
        self.accel[moving, k] = a
        self.speed[moving, k + 1] = v_next
        self.gap[moving, k + 1] = gap_next
        self._obs[moving, k + 1] = make_observation(v_next, self._leader[moving, k + 1],
                                                    gap_next)
        self.row[moving] = k + 1
        reward = np.zeros(self.n_slots)
        reward[moving] = speed_reward(v_next, self._obs_speed[moving, k + 1])
        self.terminated[moving] |= gap_next <= 0.0
        truncated = self.row >= self.episodes.n_steps - 1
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
