"""Infer who is driving: fit driver vectors z to observed driving, the actor frozen.

For each group of episodes (one episode, or all of one driver's), z minimises the
closed-loop loss of the group's rollouts (the actor drives from the observed warm-up, only
the leader is replayed, as in training: RMSPE² of speed plus the gap barrier) plus a prior
penalty ``prior_weight`` · |z|². The data term counts as many times as the group has
10-s stretches of scored driving, so the prior weighs less the more is observed (a
maximum a posteriori estimate). The weight was chosen on the validation drivers for the
personal protocol (10 s observed, 90 steps fitted; seed 0's population actor): pooled
RMSPE 11.76 % with 1e-3, 11.28 % with 1e-2 and 11.20 % with 0.03, against 11.42 % at
z = 0. Groups are independent, so all of them are fitted at once in one batched rollout per
iteration.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import Policy
from atd3_sumo.torch_threads import one_torch_thread
from atd3_sumo.training.closed_loop import RolloutLoss, simulate


@dataclass(frozen=True)
class DriverFitConfig:
    """Gradient fit of driver vectors."""

    iterations: int = 30
    """Adam steps (30 fitted the validation drivers as well as 60)."""
    learning_rate: float = 0.1
    """Adam step size, in units of z."""
    prior_weight: float = 0.03
    """Weight of |z|² per group, against the RMSPE² of each 10 s of its driving."""
    stretch_steps: int = 100
    """Steps of driving that count once in the data term (10 s, the training rollouts')."""
    loss: RolloutLoss = RolloutLoss(barrier_gap_m=0.5)
    """Gap barrier of the fit (the shipped recipe's): a z that crashes is not a driver."""

    def __post_init__(self):
        if (self.iterations < 1 or self.learning_rate <= 0 or self.prior_weight < 0
                or self.stretch_steps < 1):
            raise ValueError("iterations >= 1, learning_rate > 0, prior_weight >= 0 and "
                             "stretch_steps >= 1 needed")


@contextmanager
def _frozen(module: torch.nn.Module):
    """No gradients for the module's weights inside (they are not fitted)."""
    flags = [p.requires_grad for p in module.parameters()]
    for p in module.parameters():
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(module.parameters(), flags, strict=True):
            p.requires_grad_(flag)


def fit_driver_vectors(policy: Policy, episodes: EpisodeSet, groups: np.ndarray,
                       config: DriverFitConfig = DriverFitConfig()) -> dict[str, np.ndarray]:
    """z per group label, fitted on the episodes' rollouts (warm-up on the first T rows,
    every later row simulated); ``groups`` labels each episode, (N,)."""
    if not policy.driver_dim:
        raise ValueError("this policy is not driver-conditioned: it has no z to fit")
    groups = np.asarray(groups).astype(str)
    if groups.shape != (len(episodes),):
        raise ValueError(f"one group label per episode is needed, got {groups.shape}")
    T = warmup_steps(policy.history_steps)
    if episodes.n_steps <= T:
        raise ValueError(f"fitting z needs more than the {T} warm-up rows, got "
                         f"{episodes.n_steps}")
    labels, owner = np.unique(groups, return_inverse=True)
    owner_t = torch.from_numpy(owner)
    speed, leader, gap = (torch.from_numpy(np.asarray(a, dtype=np.float32)) for a in
                          (episodes.speed_mps, episodes.leader_speed_mps, episodes.gap_m))
    v_obs = speed[:, T:]
    obs_sq = torch.zeros(len(labels)).index_add_(0, owner_t, (v_obs**2).sum(1))
    steps = torch.bincount(owner_t, minlength=len(labels)).to(v_obs.dtype) * v_obs.shape[1]
    stretches = steps / config.stretch_steps
    z = torch.zeros(len(labels), policy.driver_dim, requires_grad=True)
    optimiser = torch.optim.Adam([z], lr=config.learning_rate)
    with one_torch_thread(), _frozen(policy.actor):
        for _ in range(config.iterations):
            v_sim, g_sim = simulate(policy.actor, policy.normalizer, speed, leader, gap, T,
                                    episodes.dt_s, z[owner_t])
            err = torch.zeros(len(labels)).index_add(0, owner_t, ((v_sim - v_obs) ** 2).sum(1))
            short = (torch.relu(config.loss.barrier_gap_m - g_sim) ** 2).sum(1)
            barrier = torch.zeros(len(labels)).index_add(0, owner_t, short) / steps
            loss = (stretches * (err / obs_sq + config.loss.barrier_weight * barrier)
                    + config.prior_weight * (z**2).sum(1)).sum()
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
    fitted = z.detach().numpy().astype(np.float32)
    return {str(label): fitted[i] for i, label in enumerate(labels)}
