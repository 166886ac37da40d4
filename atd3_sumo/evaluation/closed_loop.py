"""Closed-loop evaluation: scores of a rollout (:mod:`atd3_sumo.envs.rollout`).

Metrics (over the L - T simulated steps of every episode):
- RMSPE of speed, pooled over all episodes (paper Eq. 16) and per driver;
- spacing RMSE (m) and MSE (m², FollowNet's metric) of the gap;
- collisions: episodes in which the gap reached 0 m or less.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import DriverModel, Rollout, rollout
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import rmspe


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
