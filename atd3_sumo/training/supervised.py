"""Supervised baselines (ANN, ANNRT, RNN, Attn), trained in one of two ways.

- ``open_loop`` (teacher forcing, the paper's baselines): every input is a state built from
  OBSERVED speeds and gaps, the target is the observed forward-difference acceleration that
  led to the next observed speed (:func:`atd3_sumo.physics.observed_accel`).
- ``closed_loop`` (rollouts): the model drives windows of ``rollout_steps`` steps through the
  same point-mass update the evaluation uses (differentiably, in torch), from an observed
  warm-up, and the loss is the squared speed error of its own trajectory relative to the
  observed one (RMSPE², the metric itself). Open-loop fits drift once a model drives on its
  own outputs; this trains against that drift directly.

Either way the epoch kept is the one with the lowest CLOSED-LOOP validation RMSPE (the
metric every model is judged by), with early stopping.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.evaluation.closed_loop import evaluate
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import HISTORY_STEPS, ObsNormalizer, make_observation, sliding_states
from atd3_sumo.physics import kinematic_step, observed_accel
from atd3_sumo.policy_file import Policy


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
    mode: str = "open_loop"
    """'open_loop' (fit observed accelerations) or 'closed_loop' (fit rollouts' speeds)."""
    rollout_steps: int = 100
    """closed_loop: simulated steps per training rollout (100 = 10 s)."""
    rollout_batches_per_epoch: int = 25
    """closed_loop: Adam steps per epoch, each on ``batch_size`` rollouts."""
    grad_clip_norm: float = 1.0
    """closed_loop: gradient norm clip (backpropagation through many steps can spike)."""
    seed: int = 0
    """Seeds weight initialisation and batch order."""

    def __post_init__(self):
        if self.mode not in ("open_loop", "closed_loop"):
            raise ValueError(f"mode must be 'open_loop' or 'closed_loop', not {self.mode!r}")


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
    states, accel = decision_samples(train)
    normalizer = ObsNormalizer.fit(states[:, -1])
    x = torch.from_numpy(normalizer(states))
    # The actor cannot command beyond its bounds; clipping keeps the rare noisy sample from
    # pinning its tanh in saturation.
    y = torch.from_numpy(np.clip(accel, spec.accel_min_mps2, spec.accel_max_mps2))
    actor = build_actor(spec)
    optimiser = torch.optim.Adam(actor.parameters(), lr=config.learning_rate)
    policy = Policy(actor, spec, normalizer, dt_s=train.dt_s)
    if config.mode == "open_loop":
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
        loss_name = "train_mse_m2ps4"
    else:
        windows = _rollout_windows(train, HISTORY_STEPS + config.rollout_steps)

        def run_epoch() -> float:
            """Mean rollout RMSPE² over the epoch."""
            losses = []
            for _ in range(config.rollout_batches_per_epoch):
                pick = torch.randint(len(windows[0]), (config.batch_size,), generator=generator)
                loss = rollout_speed_loss(actor, normalizer, *(w[pick] for w in windows),
                                          HISTORY_STEPS, train.dt_s)
                optimiser.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(actor.parameters(), config.grad_clip_norm)
                optimiser.step()
                losses.append(loss.item())
            return float(np.mean(losses))
        loss_name = "train_rollout_rmspe2"
    history, best_state, best_rmspe, best_epoch = [], None, np.inf, 0
    for epoch in range(1, config.epochs + 1):
        actor.train()
        train_loss = run_epoch()
        actor.eval()
        val_rmspe = evaluate(policy, validation).rmspe
        history.append({"epoch": epoch, loss_name: train_loss, "val_rmspe": val_rmspe})
        if progress:
            print(f"  {spec.architecture}/T={spec.history_steps} {config.mode} epoch {epoch}: "
                  f"{loss_name} {train_loss:.4f}, validation RMSPE {100 * val_rmspe:.2f} %",
                  flush=True)
        if val_rmspe < best_rmspe:
            best_state, best_rmspe, best_epoch = copy.deepcopy(actor.state_dict()), val_rmspe, epoch
        elif epoch - best_epoch >= config.patience_epochs:
            break
    actor.load_state_dict(best_state)
    policy.metadata = {
        "trainer": f"supervised ({config.mode.replace('_', ' ')}, closed-loop early stopping)",
        "config": {**asdict(config), "actor": asdict(spec)},
        "train_digest": train.digest(),
        "validation_rmspe": best_rmspe,
        "best_epoch": best_epoch,
    }
    return SupervisedResult(policy, history, best_epoch, best_rmspe, time.perf_counter() - start)


def _rollout_windows(episodes: EpisodeSet, rows: int) -> tuple[torch.Tensor, ...]:
    """Every window of ``rows`` consecutive rows, start every 10 rows: speed, leader, gap."""
    if episodes.n_steps < rows:
        raise ValueError(f"episodes of {episodes.n_steps} rows are shorter than a rollout "
                         f"window of {rows}")
    starts = np.arange(0, episodes.n_steps - rows + 1, 10)
    idx = starts[:, None] + np.arange(rows)[None, :]
    return tuple(torch.from_numpy(np.asarray(a, dtype=np.float32)[:, idx].reshape(-1, rows))
                 for a in (episodes.speed_mps, episodes.leader_speed_mps, episodes.gap_m))


def rollout_speed_loss(actor, normalizer: ObsNormalizer, speed_mps: torch.Tensor,
                       leader_speed_mps: torch.Tensor, gap_m: torch.Tensor, history: int,
                       dt_s: float) -> torch.Tensor:
    """RMSPE² of a differentiable closed-loop rollout over windows (B, history + S).

    The first ``history`` rows are observed (the warm-up); the actor then drives S steps by
    :func:`atd3_sumo.physics.kinematic_step`, with the leader replayed.
    """
    mean = torch.tensor(normalizer.mean, dtype=torch.float32)
    std = torch.tensor(normalizer.std, dtype=torch.float32)
    window = make_observation(speed_mps[:, :history], leader_speed_mps[:, :history],
                              gap_m[:, :history])
    v, gap = speed_mps[:, history - 1], gap_m[:, history - 1]
    simulated = []
    for k in range(history - 1, speed_mps.shape[1] - 1):
        accel, _ = actor((window - mean) / std)
        v, gap, _ = kinematic_step(v, gap, leader_speed_mps[:, k] - v, leader_speed_mps[:, k + 1],
                                   accel, dt_s)
        obs = make_observation(v, leader_speed_mps[:, k + 1], gap)
        window = torch.cat([window[:, 1:], obs[:, None]], dim=1)
        simulated.append(v)
    observed = speed_mps[:, history:]
    return ((torch.stack(simulated, dim=1) - observed) ** 2).sum() / (observed**2).sum()
