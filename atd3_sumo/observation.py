"""The one place that turns vehicle quantities into model inputs.

Training (replay environments) and deployment (the SUMO controller) both build their
inputs here, so they can never disagree about units, gap definition, feature order,
window order or normalisation.

- observation obs_t = (V_F [m/s], ΔV = V_L - V_F [m/s], ΔS = bumper-to-bumper gap [m]);
- state s_t = the last T observations, oldest first: shape (..., T, 3), s_t[..., -1, :] = obs_t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

FEATURES = ("speed_mps", "dv_mps", "gap_m")
"""Observation features, in order: follower speed, leader minus follower speed, net gap."""
N_FEATURES = len(FEATURES)
HISTORY_STEPS = 10
"""T: observations in a state (1 s reaction time at 0.1 s steps)."""


def warmup_steps(history_steps: int) -> int:
    """Observed rows before the first simulated step of an episode.

    Every model is warmed up on the same observed rows and judged on the same simulated
    ones: at least :data:`HISTORY_STEPS`, more for a model that reads a longer history
    (one that reads fewer, such as DDPG's single observation, just looks at less).
    """
    return max(HISTORY_STEPS, int(history_steps))


def make_observation(speed_mps, leader_speed_mps, gap_m):
    """Stack (V_F, V_L - V_F, ΔS) into observations of shape (..., 3), float32.

    Torch tensors in give a (differentiable) tensor out; anything else gives numpy.
    """
    if isinstance(speed_mps, torch.Tensor):
        return torch.stack([speed_mps, leader_speed_mps - speed_mps, gap_m], dim=-1)
    speed = np.asarray(speed_mps, dtype=np.float64)
    obs = np.stack(
        [speed, np.asarray(leader_speed_mps, dtype=np.float64) - speed, np.asarray(gap_m)],
        axis=-1,
    )
    return obs.astype(np.float32)


@dataclass(frozen=True)
class ObsNormalizer:
    """Per-feature affine normalisation z = (obs - mean) / std, carried by every policy file."""

    mean: tuple[float, float, float]
    """Feature means in SI units (m/s, m/s, m)."""
    std: tuple[float, float, float]
    """Feature standard deviations in SI units, all > 0."""

    @classmethod
    def fit(cls, observations: np.ndarray, weights: np.ndarray | None = None) -> ObsNormalizer:
        """Fit to observations of shape (..., 3); ``weights`` (shape (...), >= 0, not all 0)
        weigh them (None: all alike)."""
        flat = np.asarray(observations, dtype=np.float64).reshape(-1, N_FEATURES)
        w = None if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
        if w is not None and (len(w) != len(flat) or not np.isfinite(w).all() or (w < 0).any()
                              or w.sum() <= 0):
            raise ValueError(f"weights must be {len(flat)} finite non-negative numbers, not "
                             "all 0")
        mean = np.average(flat, axis=0, weights=w)
        std = np.maximum(np.sqrt(np.average((flat - mean) ** 2, axis=0, weights=w)), 1e-3)
        return cls(tuple(float(m) for m in mean), tuple(float(s) for s in std))

    @classmethod
    def identity(cls) -> ObsNormalizer:
        """No normalisation."""
        return cls((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))

    def __call__(self, observations):
        """Normalise observations of shape (..., 3): float32 numpy in, float32 numpy out;
        a torch tensor in gives a (differentiable) tensor out."""
        if isinstance(observations, torch.Tensor):
            mean = torch.tensor(self.mean, dtype=observations.dtype)
            std = torch.tensor(self.std, dtype=observations.dtype)
            return (observations - mean) / std
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        return ((np.asarray(observations, dtype=np.float32) - mean) / std).astype(np.float32)

    def to_dict(self) -> dict:
        """JSON-able form, with the feature names and units."""
        return {"features": list(FEATURES), "mean": list(self.mean), "std": list(self.std)}

    @classmethod
    def from_dict(cls, d: dict) -> ObsNormalizer:
        """Inverse of :meth:`to_dict`; refuses a different feature layout."""
        if list(d.get("features", [])) != list(FEATURES):
            raise ValueError(f"normaliser features {d.get('features')} differ from {FEATURES}")
        return cls(tuple(map(float, d["mean"])), tuple(map(float, d["std"])))


def fit_normalizer(episodes, episode_weights: np.ndarray | None = None) -> ObsNormalizer:
    """The normaliser of every trainer: fitted to every observed row of the training
    episodes (an :class:`~atd3_sumo.data.episode_set.EpisodeSet`), each episode's rows
    weighing ``episode_weights`` (shape (N,); None: every row alike)."""
    observations = make_observation(episodes.speed_mps, episodes.leader_speed_mps,
                                    episodes.gap_m)
    weights = None
    if episode_weights is not None:
        weights = np.asarray(episode_weights, dtype=np.float64)
        if weights.shape != (len(observations),):
            raise ValueError(f"episode_weights must be one per episode ({len(observations)}), "
                             f"got shape {weights.shape}")
        weights = np.broadcast_to(weights[:, None], observations.shape[:2])
    return ObsNormalizer.fit(observations, weights)


def sliding_states(observations: np.ndarray, history: int = HISTORY_STEPS) -> np.ndarray:
    """All states of a sequence: (..., L, 3) -> (..., L - history + 1, history, 3), oldest first.

    State k holds observations k .. k + history - 1 (a view; copy before writing).
    """
    windows = np.lib.stride_tricks.sliding_window_view(observations, history, axis=-2)
    return np.swapaxes(windows, -1, -2)
