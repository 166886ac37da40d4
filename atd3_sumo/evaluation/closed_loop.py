"""Closed-loop evaluation: a driver model drives every episode, only the leader is replayed.

Metrics (over the L - T simulated steps of every episode):
- RMSPE of speed, pooled over all episodes (paper Eq. 16) and per driver;
- spacing RMSE (m) and MSE (m², FollowNet's metric) of the gap;
- collisions: episodes in which the gap reached 0 m or less.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.observation import HISTORY_STEPS, sliding_states
from atd3_sumo.physics import rmspe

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


@dataclass(frozen=True)
class Metrics:
    """Closed-loop accuracy and safety of one model on one episode set."""

    rmspe: float
    """Pooled RMSPE of speed, fraction (0.0755 = 7.55 %)."""
    spacing_rmse_m: float
    """Root mean square gap error, m."""
    spacing_mse_m2: float
    """Mean square gap error, m²."""
    collisions: int
    """Episodes with a collision."""
    episodes: int
    """Episodes evaluated."""
    drivers: int
    """Distinct drivers evaluated."""
    per_driver_rmspe: dict
    """RMSPE per driver id, fraction."""

    def to_json(self) -> dict:
        """The evaluate command's schema."""
        return {
            "rmspe": self.rmspe,
            "spacing_rmse_m": self.spacing_rmse_m,
            "spacing_mse_m2": self.spacing_mse_m2,
            "collisions": self.collisions,
            "episodes": self.episodes,
            "drivers": self.drivers,
            "per_driver": self.per_driver_rmspe,
        }


def score(result: Rollout, episodes: EpisodeSet, history: int = HISTORY_STEPS) -> Metrics:
    """Metrics of a rollout against the observed trajectories."""
    obs_speed = episodes.speed_mps[:, history:]
    obs_gap = episodes.gap_m[:, history:]
    mse_gap = float(np.mean((result.gap_m - obs_gap) ** 2))
    per_driver = {}
    for driver in np.unique(episodes.driver_id):
        rows = episodes.driver_id == driver
        per_driver[str(driver)] = rmspe(result.speed_mps[rows], obs_speed[rows])
    return Metrics(
        rmspe=rmspe(result.speed_mps, obs_speed),
        spacing_rmse_m=float(np.sqrt(mse_gap)),
        spacing_mse_m2=mse_gap,
        collisions=int(result.collided.sum()),
        episodes=len(episodes),
        drivers=len(per_driver),
        per_driver_rmspe=per_driver,
    )


def evaluate(model: DriverModel, episodes: EpisodeSet, history: int = HISTORY_STEPS,
             accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf)) -> Metrics:
    """Roll out and score in one call."""
    return score(rollout(model, episodes, history, accel_bounds_mps2), episodes, history)
