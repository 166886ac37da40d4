"""Closed-loop rollouts: a driver model drives every episode, only the leader is replayed.

Every trainer and the evaluation drive episodes through :func:`rollout` (one batched model
call per step over :class:`~atd3_sumo.envs.batched_replay.BatchedReplay`); evaluation
only scores what it returns.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.observation import HISTORY_STEPS, sliding_states

DriverModel = Callable[[np.ndarray], object]
"""states (B, T, 3) in SI -> accelerations (B,) m/s², or an object with ``accel_mps2`` and
``attention`` (such as :class:`atd3_sumo.policy_file.PolicyOutput`)."""


@dataclass(frozen=True)
class Rollout:
    """Simulated trajectories of every episode over its simulated steps."""

    speed_mps: np.ndarray
    """Simulated follower speed, (N, S)."""
    gap_m: np.ndarray
    """Simulated gap, (N, S)."""
    accel_mps2: np.ndarray
    """Applied acceleration (after clipping) that led to each simulated step, (N, S)."""
    attention: np.ndarray | None
    """β at each decision, (N, S, T), or None for models without attention."""
    collided: np.ndarray
    """Whether the gap reached 0 m or less, (N,)."""
    observations: np.ndarray
    """Every row's observation, the T warm-up rows observed and the rest simulated,
    (N, T + S, 3): the states are windows of it (see :attr:`states`)."""

    def subset(self, index) -> Rollout:
        """The rollouts of some episodes (an index array or boolean mask)."""
        return Rollout(*(None if a is None else a[index] for a in
                         (self.speed_mps, self.gap_m, self.accel_mps2, self.attention,
                          self.collided, self.observations)))

    @property
    def states(self) -> np.ndarray:
        """The state each decision was taken from, (N, S, T, 3) (a view, not a copy)."""
        history = self.observations.shape[1] - self.speed_mps.shape[1]
        return sliding_states(self.observations, history)[:, :-1]


def rollout(model: DriverModel, episodes: EpisodeSet, history: int = HISTORY_STEPS,
            accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf)) -> Rollout:
    """Drive all episodes at once with one batched model call per step."""
    env = BatchedReplay(episodes, history, accel_bounds_mps2)
    state = env.reset()
    n, steps = len(episodes), env.n_sim_steps
    attention = None
    for s in range(steps):
        out = model(state)
        accel = getattr(out, "accel_mps2", out)
        beta = getattr(out, "attention", None)
        if beta is not None:
            if attention is None:
                attention = np.empty((n, steps, beta.shape[-1]))
            attention[:, s] = beta
        state, _, _, _ = env.step(accel)
    return Rollout(env.sim_speed_mps.copy(), env.sim_gap_m.copy(),
                   env.accel[:, history - 1 : -1].copy(), attention, env.terminated.copy(),
                   env.observations.copy())


def rollout_with_spread(policy, episodes: EpisodeSet, history: int = HISTORY_STEPS,
                        accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf)
                        ) -> tuple[Rollout, np.ndarray]:
    """:func:`rollout` of an ensemble policy, and the members' spread at every decision,
    m/s², (N, S) (:attr:`atd3_sumo.policy_file.PolicyOutput.spread_mps2`)."""
    spread: list[np.ndarray] = []

    def model(states):
        out = policy(states)
        spread.append(out.spread_mps2)
        return out

    result = rollout(model, episodes, history, accel_bounds_mps2)
    if spread and spread[0] is None:
        raise ValueError("a single network has no spread: rollout_with_spread needs an "
                         "ensemble policy")
    return result, np.stack(spread, axis=1) if spread else np.empty((len(episodes), 0))
