"""Supervised baselines (ANN, ANNRT, RNN, Attn): the paper's open-loop fits.

Teacher forcing: every input is a state built from OBSERVED speeds and gaps, the target is
the observed forward-difference acceleration that led to the next observed speed
(:func:`atd3_sumo.physics.observed_accel`). Open-loop fits drift once a model drives on its
own outputs; :mod:`atd3_sumo.training.closed_loop` trains against that drift directly.

The epoch kept is the one with the lowest CLOSED-LOOP validation RMSPE (the metric every
model is judged by), with early stopping.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import (
    HISTORY_STEPS,
    fit_normalizer,
    make_observation,
    sliding_states,
    warmup_steps,
)
from atd3_sumo.physics import observed_accel
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import evaluate


@dataclass(frozen=True)
class SupervisedConfig:
    """One supervised baseline's network and its training schedule."""

    actor: ActorSpec = field(default_factory=ActorSpec)
    """Network to fit (architecture, hidden size, observations read, acceleration bounds)."""
    epochs: int = 30
    """Most passes over the training decisions."""
    patience_epochs: int = 5
    """Stop after this many epochs without a better validation RMSPE."""
    batch_size: int = 200
    """Decisions per Adam step (the paper's batch size)."""
    learning_rate: float = 1e-3
    """Adam step size (the paper's learning rate)."""
    max_batches_per_epoch: int | None = None
    """Cap on Adam steps per epoch (None: the whole training set); for smoke runs."""
    seed: int = 0
    """Seeds weight initialisation and batch order."""


@dataclass(frozen=True)
class SupervisedResult:
    """A fitted baseline and its training record."""

    policy: Policy
    """The actor of the best validation epoch, with its normaliser."""
    history: list[dict]
    """Per epoch: epoch, train_mse_m2ps4 (mean squared acceleration error), val_rmspe."""
    best_epoch: int
    """Epoch (1-based) whose weights were kept."""
    best_val_rmspe: float
    """Closed-loop RMSPE of that epoch on the validation episodes, fraction."""
    train_time_s: float
    """Wall-clock training time including validation rollouts, s."""


def decision_samples(episodes: EpisodeSet, history: int = HISTORY_STEPS):
    """Open-loop training pairs: observed states (M, T, 3) and observed accelerations (M,).

    Decision k (k = T-1 .. L-2, the rows a closed-loop replay simulates from) reads
    observations k-T+1 .. k and is labelled a(k) = (V(k+1) - V(k)) / dt.
    """
    obs = make_observation(episodes.speed_mps, episodes.leader_speed_mps, episodes.gap_m)
    states = sliding_states(obs, history)[:, :-1]  # the last state has no next speed
    accel = observed_accel(np.asarray(episodes.speed_mps, dtype=np.float64), episodes.dt_s)
    return (np.ascontiguousarray(states.reshape(-1, history, obs.shape[-1])),
            accel[:, history - 1 :].reshape(-1).astype(np.float32))


def train_supervised(config: SupervisedConfig, train: EpisodeSet, validation: EpisodeSet,
                     progress: bool = False) -> SupervisedResult:
    """Fit ``config.actor`` to observed accelerations; keep the best closed-loop epoch."""
    start = time.perf_counter()
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    spec = config.actor
    T = warmup_steps(spec.history_steps)
    states, accel = decision_samples(train, T)
    normalizer = fit_normalizer(train)
    x = torch.from_numpy(normalizer(states))
    # The actor cannot command beyond its bounds; clipping keeps the rare noisy sample from
    # pinning its tanh in saturation.
    y = torch.from_numpy(np.clip(accel, spec.accel_min_mps2, spec.accel_max_mps2))
    actor = build_actor(spec)
    optimiser = torch.optim.Adam(actor.parameters(), lr=config.learning_rate)
    policy = Policy(actor, spec, normalizer, dt_s=train.dt_s,
                    envelope=TrainingEnvelope.of(train))

    def run_epoch() -> float:
        """Mean squared acceleration error over the epoch, m²/s⁴."""
        order = torch.randperm(len(y), generator=generator)
        batches = order.split(config.batch_size)[: config.max_batches_per_epoch]
        total = 0.0
        for idx in batches:
            loss = torch.mean((actor(x[idx])[0] - y[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        return total / sum(map(len, batches))
    history, best_state, best_rmspe, best_epoch = [], None, np.inf, 0
    for epoch in range(1, config.epochs + 1):
        actor.train()
        train_loss = run_epoch()
        actor.eval()
        val_rmspe = evaluate(policy, validation, T).rmspe
        history.append({"epoch": epoch, "train_mse_m2ps4": train_loss, "val_rmspe": val_rmspe})
        if progress:
            print(f"  {spec.architecture}/T={spec.history_steps} epoch {epoch}: train MSE "
                  f"{train_loss:.4f} m²/s⁴, validation RMSPE {100 * val_rmspe:.2f} %",
                  flush=True)
        if val_rmspe < best_rmspe:
            best_state, best_rmspe, best_epoch = copy.deepcopy(actor.state_dict()), val_rmspe, epoch
        elif epoch - best_epoch >= config.patience_epochs:
            break
    actor.load_state_dict(best_state)
    policy.metadata = {
        "trainer": "supervised (open loop, closed-loop early stopping)",
        "config": {**asdict(config), "actor": asdict(spec)},
        "train_digest": train.digest(),
        "validation_rmspe": best_rmspe,
        "best_epoch": best_epoch,
    }
    return SupervisedResult(policy, history, best_epoch, best_rmspe, time.perf_counter() - start)
