"""Closed-loop scores of a rollout (:mod:`atd3_sumo.envs.rollout`): what the trainers
validate with and what evaluation reports (below both, so neither imports the other).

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
    rmspe_ci95: tuple[float, float]
    """Bootstrap 95 % interval of the pooled RMSPE over drivers (:func:`bootstrap_rmspe`)."""

    def to_json(self) -> dict:
        """The evaluate command's schema."""
        return {
            "rmspe": self.rmspe,
            "spacing_rmse_m": self.spacing_rmse_m,
            "spacing_mse_m2": self.spacing_mse_m2,
            "collisions": self.collisions,
            "episodes": self.episodes,
            "drivers": self.drivers,
            "rmspe_ci95": list(self.rmspe_ci95),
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
    sq_err, sq_obs = driver_sums(result.speed_mps, obs_speed, episodes.driver_id)
    return Metrics(
        rmspe=rmspe(result.speed_mps, obs_speed),
        spacing_rmse_m=float(np.sqrt(mse_gap)),
        spacing_mse_m2=mse_gap,
        collisions=int(result.collided.sum()),
        episodes=len(episodes),
        drivers=len(per_driver),
        per_driver_rmspe=per_driver,
        rmspe_ci95=bootstrap_rmspe(sq_err[None], sq_obs),
    )


def driver_sums(sim_speed_mps: np.ndarray, obs_speed_mps: np.ndarray,
                driver_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per driver (sorted ids): Σ(V_sim - V_obs)² and Σ V_obs² over all its steps, m²/s².

    The pooled RMSPE of any set of drivers is sqrt(Σ err / Σ obs) over them."""
    _, which = np.unique(np.asarray(driver_id), return_inverse=True)
    err = ((np.asarray(sim_speed_mps) - obs_speed_mps) ** 2).sum(axis=1)
    obs = (np.asarray(obs_speed_mps) ** 2).sum(axis=1)
    return np.bincount(which, err), np.bincount(which, obs)


def bootstrap_rmspe(sq_err: np.ndarray, sq_obs: np.ndarray, n_resamples: int = 2000,
                    seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the mean over runs of the pooled RMSPE, resampling drivers.

    ``sq_err`` (R runs, D drivers) and ``sq_obs`` (D,) are :func:`driver_sums`; each
    resample draws D drivers with replacement (the same drivers for every run, so seeds of
    one method stay paired) and takes the mean over runs of sqrt(Σ err / Σ obs).
    """
    sq_err = np.atleast_2d(sq_err)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, sq_obs.shape[0], size=(n_resamples, sq_obs.shape[0]))
    counts = np.zeros((n_resamples, sq_obs.shape[0]))  # (B, D): draws of each driver
    np.add.at(counts, (np.arange(n_resamples)[:, None], pick), 1.0)
    values = np.sqrt((counts @ sq_err.T) / (counts @ sq_obs)[:, None]).mean(axis=1)
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)


def evaluate(model: DriverModel, episodes: EpisodeSet, history: int = HISTORY_STEPS,
             accel_bounds_mps2: tuple[float, float] = (-np.inf, np.inf)) -> Metrics:
    """Roll out and score in one call."""
    return score(rollout(model, episodes, history, accel_bounds_mps2), episodes, history)
