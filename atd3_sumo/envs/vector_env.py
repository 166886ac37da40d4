"""The batched replay as a gymnasium VectorEnv: num_envs followers in one numpy update.

Each sub-environment is one slot of a :class:`~atd3_sumo.envs.batched_replay.BatchedReplay`
(the same physics as the single environment, the rollouts and the trainers), so stepping
all of them costs one vectorised update instead of num_envs Python calls. Registered for
``gymnasium.make_vec("atd3_sumo/NGSIMCarFollowing-v0", num_envs=N, data=...)``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.envs.replay_data import DataSource
from atd3_sumo.envs.replay_env import DEFAULT_ACCEL_BOUNDS_MPS2, setup_replay
from atd3_sumo.observation import HISTORY_STEPS, ObsNormalizer


class CarFollowingReplayVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` copies of :class:`~atd3_sumo.envs.replay_env.CarFollowingReplayEnv`,
    stepped together; the arguments after ``num_envs`` are the single environment's.

    It behaves as ``gymnasium.vector.SyncVectorEnv`` over single environments does, draw for
    draw: sub-environment i draws its episodes with its own generator, seeded ``seed + i``
    by ``reset(seed=seed)``. ``autoreset_mode`` is any :class:`gymnasium.vector.AutoresetMode`
    (default NEXT_STEP, gymnasium's): a sub-environment whose episode ended starts a freshly
    drawn one on the next step (NEXT_STEP; its action is ignored and it returns reward 0),
    on the same step (SAME_STEP; ``info["final_obs"]`` holds the last observation), or when
    ``reset(options={"reset_mask": mask})`` says so (DISABLED).
    ``reset(options={"episode": array})`` picks every sub-environment's episode.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        data: DataSource,
        history: int = HISTORY_STEPS,
        accel_bounds_mps2: tuple[float, float] = DEFAULT_ACCEL_BOUNDS_MPS2,
        episode_steps: int | None = None,
        normalize: bool | ObsNormalizer = False,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
    ):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be positive, got {num_envs}")
        self.num_envs = int(num_envs)
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        self.metadata = {"render_modes": [], "autoreset_mode": self.autoreset_mode}
        self.single_observation_space, self.single_action_space = setup_replay(
            self, data, history, accel_bounds_mps2, episode_steps, normalize)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.replay = BatchedReplay(self.episodes, history, accel_bounds_mps2,
                                    episode_index=np.zeros(self.num_envs, dtype=np.int64))
        self._rngs: list[np.random.Generator] | None = None
        self._ended = np.ones(self.num_envs, dtype=bool)

    def _draw(self, slots: np.ndarray) -> np.ndarray:
        """A fresh episode for each of ``slots``, from its own generator."""
        if self._rngs is None:
            self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        return np.array([self._rngs[i].integers(len(self.episodes)) for i in slots],
                        dtype=np.int64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rngs = [seeding.np_random(seed + i)[0] for i in range(self.num_envs)]
        options = options or {}
        mask = np.asarray(options.get("reset_mask", np.ones(self.num_envs, dtype=bool)))
        if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a boolean array of shape "
                             f"({self.num_envs},) with a True value, got {mask!r}")
        slots = np.flatnonzero(mask)
        if "episode" in options:
            episodes = np.asarray(options["episode"], dtype=np.int64).reshape(-1)
            if episodes.shape != (self.num_envs,):
                raise ValueError(f"options['episode'] must hold {self.num_envs} episode "
                                 f"indices, got {options['episode']!r}")
            episodes = episodes[slots]
        else:
            episodes = self._draw(slots)
        self.replay.restart(slots, episodes)
        self._ended[slots] = False
        info = {"episode_index": self.replay.episode_index.copy(), "_episode_index": mask.copy()}
        return self.normalizer(self.replay.state()), info

    def step(self, actions):
        accel = np.asarray(actions, dtype=np.float64).reshape(self.num_envs)
        restarted = np.zeros(self.num_envs, dtype=bool)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._ended.any():
            restarted = self._ended.copy()
            slots = np.flatnonzero(restarted)
            self.replay.restart(slots, self._draw(slots))
        elif self._ended.any():
            raise RuntimeError("a sub-environment's episode is over: reset it "
                               "(options={'reset_mask': mask}) before stepping")
        states, reward, terminated, truncated = self.replay.step(accel, ~restarted)
        terminated &= ~restarted
        truncated &= ~restarted
        ended = terminated | truncated
        infos = self._step_info(~restarted)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and ended.any():
            step_info = {k: v for k, v in infos.items() if not k.startswith("_")}
            for i in np.flatnonzero(ended):
                final = {"final_obs": self.normalizer(states[i]),
                         "final_info": {k: v[i] for k, v in step_info.items()}}
                infos = self._add_info(infos, final, int(i))
            slots = np.flatnonzero(ended)
            self.replay.restart(slots, self._draw(slots))
            restarted |= ended
            infos["episode_index"] = self.replay.episode_index.copy()
            for key in ("sim_speed_mps", "obs_speed_mps"):
                infos[f"_{key}"] &= ~ended
            states = self.replay.state()
            ended[:] = False
        self._ended = ended
        return self.normalizer(states), reward, terminated, truncated, infos

    def _step_info(self, stepped: np.ndarray) -> dict:
        """The single environment's step info for every sub-environment, batched with
        gymnasium's masks (``_key``: which sub-environments hold the key)."""
        slots, rows = np.arange(self.num_envs), self.replay.row
        episode = self.replay.episode_index.copy()
        return {
            "episode_index": episode, "_episode_index": np.ones(self.num_envs, dtype=bool),
            "sim_speed_mps": self.replay.speed[slots, rows],
            "_sim_speed_mps": stepped.copy(),
            "obs_speed_mps": self.episodes.speed_mps[episode, rows],
            "_obs_speed_mps": stepped.copy(),
        }
