"""Synthetic car-following episodes: an IDM follower behind a leader that varies and brakes.

For tests and examples that must run without NGSIM data. The follower obeys the point-mass
model exactly, so replaying its accelerations reproduces it, and an IDM with the same
parameters drives it with zero error.
"""

from __future__ import annotations

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.physics import IDMParams, idm_accel, kinematic_step


def synthetic_episodes(n_episodes: int = 8, n_steps: int = 410, seed: int = 0,
                       idm: IDMParams = IDMParams(), dt_s: float = 0.1,
                       n_drivers: int | None = None) -> EpisodeSet:
    """``n_episodes`` episodes of ``n_steps`` rows from ``n_drivers`` drivers (default one each).

    The leader's speed (m/s) wanders around 8-20 m/s and brakes hard once per episode.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps) * dt_s
    base = rng.uniform(10.0, 18.0, (n_episodes, 1))
    amp = rng.uniform(1.0, 4.0, (n_episodes, 1))
    period = rng.uniform(15.0, 40.0, (n_episodes, 1))
    phase = rng.uniform(0, 2 * np.pi, (n_episodes, 1))
    leader = base + amp * np.sin(2 * np.pi * t / period + phase)
    brake_at = rng.uniform(0.3, 0.7, (n_episodes, 1)) * t[-1]
    dip = 5.0 * np.exp(-0.5 * ((t - brake_at) / 1.5) ** 2)  # a 5 m/s braking dip
    leader = np.maximum(leader - dip, 0.0)
    speed = np.empty_like(leader)
    gap = np.empty_like(leader)
    accel = np.zeros_like(leader)
    speed[:, 0] = leader[:, 0]
    gap[:, 0] = idm.min_gap_m + leader[:, 0] * idm.time_headway_s
    for k in range(n_steps - 1):
        a = idm_accel(speed[:, k], leader[:, k] - speed[:, k], gap[:, k], idm)
        accel[:, k] = a
        speed[:, k + 1], gap[:, k + 1], _ = kinematic_step(
            speed[:, k], gap[:, k], leader[:, k] - speed[:, k], leader[:, k + 1], a, dt_s)
    # forward-difference accelerations: what replay needs, clipped at stand-still
    accel[:, :-1] = np.diff(speed, axis=1) / dt_s
    position = np.concatenate([np.zeros((n_episodes, 1)),
                               np.cumsum(0.5 * (speed[:, 1:] + speed[:, :-1]) * dt_s, axis=1)], 1)
    leader_pos = position + gap + 4.5  # 4.5 m leader length
    n_drivers = n_drivers or n_episodes
    ids = np.array([f"synthetic:{i}" for i in range(n_episodes)])
    drivers = np.array([f"synthetic:driver{i % n_drivers}" for i in range(n_episodes)])
    return EpisodeSet(
        speed_mps=speed, leader_speed_mps=leader, gap_m=gap, accel_mps2=accel,
        position_m=position, leader_position_m=leader_pos, episode_id=ids, driver_id=drivers,
        site=np.array(["synthetic"] * n_episodes), source=np.array(["synthetic"] * n_episodes),
        t0_s=np.zeros(n_episodes), dt_s=dt_s,
    )
