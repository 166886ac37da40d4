"""A stand-in policy for tests and benchmarks while no trained ATD3 policy is at hand.

An attention actor fitted for a few hundred supervised steps to IDM accelerations on
synthetic car-following states (seeded), saved as an ordinary policy file. It follows cars
plausibly, so SUMO runs with it exercise the controller; it is not a model of drivers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import HISTORY_STEPS, ObsNormalizer, make_observation
from atd3_sumo.physics import IDMParams, idm_accel
from atd3_sumo.policy_file import Policy


def synthetic_states(n: int, rng: np.random.Generator, history: int = HISTORY_STEPS):
    """n random following situations as constant-acceleration windows, (n, T, 3)."""
    v = rng.uniform(0.0, 32.0, n)
    dv = rng.normal(0.0, 2.5, n)
    gap = rng.uniform(2.0, 110.0, n)
    a = rng.normal(0.0, 0.8, n)
    lag = np.arange(history - 1, -1, -1) * 0.1  # seconds before now, oldest first
    speed = np.maximum(v[:, None] - a[:, None] * lag, 0.0)
    leader = np.maximum(speed + dv[:, None], 0.0)
    gaps = np.maximum(gap[:, None] - dv[:, None] * lag, 0.5)
    return make_observation(speed, leader, gaps)


def fit_idm_policy(seed: int = 0, steps: int = 200, hidden_size: int = 16) -> Policy:
    """An attention policy regressed onto IDM (physics.IDMParams defaults) in ``steps``."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    spec = ActorSpec(hidden_size=hidden_size)
    states = synthetic_states(8000, rng, spec.history_steps)
    now = states[:, -1]
    target = np.clip(idm_accel(now[:, 0], now[:, 1], now[:, 2], IDMParams()),
                     spec.accel_min_mps2 * 0.99, spec.accel_max_mps2 * 0.99)
    norm = ObsNormalizer.fit(states)
    actor = build_actor(spec)
    x = torch.from_numpy(norm(states))
    y = torch.from_numpy(target.astype(np.float32))
    opt = torch.optim.Adam(actor.parameters(), lr=1e-2)
    for _ in range(steps):
        idx = torch.from_numpy(rng.integers(0, len(x), 256))
        loss = torch.mean((actor(x[idx])[0] - y[idx]) ** 2)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return Policy(actor, spec, norm, {"name": "idm-stand-in", "trained": False,
                                      "fit_steps": steps, "seed": seed})


def write_idm_policy(path: str | Path, seed: int = 0, steps: int = 200) -> Path:
    """Fit and save a stand-in policy file."""
    fit_idm_policy(seed, steps).save(path)
    return Path(path)
