"""TD3 (and DDPG, as a configuration of it) on the batched closed-loop replay.

Algorithm 1 of the paper: the actor drives ``env_batch`` training episodes in lockstep with
Gaussian exploration noise; every transition goes into a circular replay buffer; critics
are updated toward the clipped double-Q target with target-policy smoothing; the actor and
the three target networks are updated every ``policy_delay``-th critic update (soft, τ).
DDPG is ``n_critics=1, policy_delay=1, target_noise_std_mps2=0``.

Known defects of the authors' public code that this one avoids: each critic owns all its
layers; predictions and targets are both (B,) (no (B, 1) vs (B, B, 1) broadcast); speeds and
gaps are SI (no mph integrated into metres); exploration noise is zero-mean.
"""

from __future__ import annotations

import copy
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from atd3_sumo import __version__
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.envs.batched_replay import BatchedReplay
from atd3_sumo.interrupt import Interrupted
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.models.critic import Critic
from atd3_sumo.observation import ObsNormalizer, fit_normalizer, warmup_steps
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.torch_threads import one_torch_thread
from atd3_sumo.training.checkpoint import save_checkpoint
from atd3_sumo.training.replay_buffer import ReplayBuffer


@dataclass(frozen=True)
class TD3Config:
    """TD3 / DDPG training settings; defaults follow the paper's Section 4.2."""

    actor: ActorSpec = field(default_factory=ActorSpec)
    """Actor architecture, history T and acceleration bounds."""
    critic_hidden_size: int = 100
    """Width of each critic's hidden layers."""
    n_critics: int = 2
    """2: TD3's clipped double Q; 1: DDPG."""
    policy_delay: int = 2
    """Critic updates per actor and target update (TD3: 2, DDPG: 1)."""
    target_noise_std_mps2: float = 0.2
    """Std of the target-policy smoothing noise, m/s² (0 disables it, as in DDPG)."""
    target_noise_clip_mps2: float = 0.5
    """Clip of the target-policy smoothing noise, m/s²."""
    exploration_noise_std_mps2: float = 0.1
    """Std of the zero-mean Gaussian exploration noise added to actions, m/s²."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 1e-3
    """Soft target update rate."""
    batch_size: int = 200
    """Minibatch size."""
    buffer_size: int = 100_000
    """Replay buffer capacity, transitions."""
    epochs: int = 60
    """Training epochs; the validation RMSPE is measured after each."""
    cycles_per_epoch: int = 60
    """Cycles per epoch; a cycle collects ``env_batch`` transitions then updates."""
    env_batch: int = 200
    """Training episodes driven in lockstep: one cycle steps each once (200 samples)."""
    updates_per_cycle: int = 20
    """Critic updates per cycle."""
    seed: int = 0
    """Seeds numpy and torch: the same seed gives the same policy."""
    critic_warmup_epochs: int = 0
    """Epochs at the start in which only the critics learn (the actor is frozen): with a
    pretrained actor, its first updates then follow a critic that has learnt its values."""
    anchor_weight: float = 0.0
    """> 0: the actor loss is anchor_weight · mean((π(s) - π₀(s))²) / (1 m²/s⁴) minus Q
    scaled to mean |Q| = 1 (the TD3+BC form, Fujimoto & Gu 2021, with the starting actor π₀
    in place of the data's actions), so TD3 improves on π₀ without forgetting it."""

    def __post_init__(self):
        if self.n_critics not in (1, 2):
            raise ValueError("n_critics must be 1 (DDPG) or 2 (TD3)")
        for name in ("policy_delay", "batch_size", "buffer_size", "epochs", "cycles_per_epoch",
                     "env_batch", "updates_per_cycle"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        if self.critic_warmup_epochs < 0 or self.anchor_weight < 0:
            raise ValueError("critic_warmup_epochs and anchor_weight must be >= 0")

    @classmethod
    def ddpg(cls, **overrides) -> TD3Config:
        """DDPG with the paper's settings: one critic, no policy delay, no target smoothing."""
        return replace(cls(**overrides).as_ddpg())

    def as_ddpg(self) -> TD3Config:
        """This configuration as DDPG: one critic, no policy delay, no target smoothing."""
        return replace(self, n_critics=1, policy_delay=1, target_noise_std_mps2=0.0)

    @classmethod
    def from_closed_loop(cls, **overrides) -> TD3Config:
        """TD3 that starts from a closed-loop-trained actor and keeps what it starts from:
        critics learn alone first, then the actor follows Q anchored to where it started."""
        return cls(**{"epochs": 20, "critic_warmup_epochs": 5, "anchor_weight": 1.0,
                      **overrides})

    def to_dict(self) -> dict:
        """JSON-able form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TD3Config:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        d = dict(d)
        unknown = set(d) - {f for f in cls.__dataclass_fields__}
        if unknown:
            raise ValueError(f"unknown TD3 config keys: {sorted(unknown)}")
        try:
            return cls(actor=ActorSpec(**d.pop("actor", {})), **d)
        except TypeError as exc:  # a wrong type or an unknown key of the actor
            raise ValueError(f"not a TD3 configuration: {exc}") from exc


@dataclass
class TrainResult:
    """Outcome of a training run."""

    policy: Policy
    """The actor with the best validation RMSPE, ready to save or deploy."""
    history: list[dict]
    """One record per epoch: losses, validation RMSPE, collisions, elapsed seconds."""
    wall_s: float
    """Training wall time, s (this run only, not earlier runs it resumed)."""


class TD3Agent:
    """Networks, optimisers and the update rule."""

    def __init__(self, config: TD3Config, normalizer: ObsNormalizer,
                 init_actor: nn.Module | None = None):
        self.config = config
        self.normalizer = normalizer
        spec = config.actor
        self.actor = build_actor(spec)
        if init_actor is not None:
            self.actor.load_state_dict(init_actor.state_dict())
        # π₀, the actor TD3 starts from, for the anchor term (frozen)
        self.anchor = copy.deepcopy(self.actor).requires_grad_(False)
        scale = max(abs(spec.accel_min_mps2), spec.accel_max_mps2)
        self.critics = nn.ModuleList(
            Critic(spec.history_steps, config.critic_hidden_size, scale)
            for _ in range(config.n_critics)
        )
        self.actor_target = copy.deepcopy(self.actor)
        self.critics_target = copy.deepcopy(self.critics)
        for p in (*self.actor_target.parameters(), *self.critics_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=config.critic_lr)
        self.n_updates = 0
        self.actor_frozen = False

    def policy(self, metadata: dict | None = None) -> Policy:
        """The current actor as a deployable policy (a copy: training may go on)."""
        return Policy(copy.deepcopy(self.actor), self.config.actor, self.normalizer,
                      dict(metadata or {}))

    def update(self, batch) -> dict:
        """One critic update, and every ``policy_delay``-th an actor and target update."""
        c = self.config
        lo, hi = c.actor.accel_min_mps2, c.actor.accel_max_mps2
        s, s_next = self.normalizer(batch.states), self.normalizer(batch.next_states)
        with torch.no_grad():
            a_next, _ = self.actor_target(s_next)
            if c.target_noise_std_mps2 > 0:
                noise = (torch.randn_like(a_next) * c.target_noise_std_mps2).clamp(
                    -c.target_noise_clip_mps2, c.target_noise_clip_mps2)
                a_next = (a_next + noise).clamp(lo, hi)
            q_next = torch.stack([q(s_next, a_next) for q in self.critics_target]).min(dim=0).values
            target = batch.rewards + c.gamma * (1.0 - batch.terminals) * q_next
        critic_loss = sum(((q(s, batch.actions) - target) ** 2).mean() for q in self.critics)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.n_updates += 1
        out = {"critic_loss": critic_loss.item() / c.n_critics}
        if self.n_updates % c.policy_delay == 0:
            if not self.actor_frozen:
                out["actor_loss"] = self._update_actor(s)
            with torch.no_grad():
                for net, tgt in ((self.actor, self.actor_target),
                                 (self.critics, self.critics_target)):
                    for p, tp in zip(net.parameters(), tgt.parameters(), strict=True):
                        tp.lerp_(p, c.tau)
        return out

    def _update_actor(self, s: torch.Tensor) -> float:
        action = self.actor(s)[0]
        q = self.critics[0](s, action)
        if self.config.anchor_weight > 0:
            with torch.no_grad():
                reference = self.anchor(s)[0]
            loss = (-q.mean() / q.abs().mean().detach().clamp(min=1e-6)
                    + self.config.anchor_weight * ((action - reference) ** 2).mean())
        else:
            loss = -q.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return loss.item()

    def state_dict(self) -> dict:
        """Everything needed to resume training."""
        return {
            "actor": self.actor.state_dict(), "critics": self.critics.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critics_target": self.critics_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "anchor": self.anchor.state_dict(), "n_updates": self.n_updates,
        }

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` output."""
        for name in ("actor", "critics", "actor_target", "critics_target", "actor_opt",
                     "critic_opt", "anchor"):
            getattr(self, name).load_state_dict(d[name])
        self.n_updates = int(d["n_updates"])


def train_td3(
    config: TD3Config,
    train: EpisodeSet,
    validation: EpisodeSet,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    init_policy: Policy | None = None,
    stop: Callable[[], bool] | None = None,
) -> TrainResult:
    """Train on ``train``, select the epoch with the best closed-loop RMSPE on ``validation``.

    With ``init_policy`` (e.g. a closed-loop-trained actor of the same spec), TD3 starts
    from its actor and normaliser instead of a random actor.
    With ``out_dir``, a resumable checkpoint (networks, optimisers, buffer, generators) is
    written there after every epoch, and ``resume=True`` continues from it. When ``stop()``
    is True at the end of an epoch (a :class:`~atd3_sumo.interrupt.StopRequest`), training
    raises :class:`~atd3_sumo.interrupt.Interrupted` after that epoch's checkpoint.
    """
    if len(train) == 0 or len(validation) == 0:
        raise ValueError("training needs non-empty train and validation episode sets")
    with one_torch_thread():
        return _train(config, train, validation, out_dir, resume, progress, init_policy, stop)


def _stop_after(epoch: int, config, stop, ckpt_path) -> None:
    """Raise Interrupted at the end of an epoch (not the last) when a stop was requested."""
    if stop is not None and epoch + 1 < config.epochs and stop():
        kept = f"checkpoint {ckpt_path} kept" if ckpt_path else "nothing kept (no out_dir)"
        raise Interrupted(f"stopped after epoch {epoch + 1} of {config.epochs}; {kept}")


def _train(config, train, validation, out_dir, resume, progress, init_policy,
           stop=None) -> TrainResult:
    t_start = time.perf_counter()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    # Every model is warmed up on the same observed rows and judged on the same simulated
    # ones, whatever its own history (DDPG reads only the newest observation).
    T = warmup_steps(config.actor.history_steps)
    bounds = (config.actor.accel_min_mps2, config.actor.accel_max_mps2)
    if init_policy is not None and init_policy.spec != config.actor:
        raise ValueError(f"the starting policy's actor {init_policy.spec} differs from the "
                         f"config's {config.actor}")
    agent = (TD3Agent(config, fit_normalizer(train)) if init_policy is None
             else TD3Agent(config, init_policy.normalizer, init_policy.actor))
    buffer = ReplayBuffer(config.buffer_size, T)
    train_digest = train.digest()
    history: list[dict] = []
    best = {"rmspe": np.inf, "collisions": np.inf,
            "actor": copy.deepcopy(agent.actor.state_dict()), "epoch": -1}
    if init_policy is not None:  # TD3 must beat where it starts to replace it
        start = evaluate(agent.policy(), validation, T, bounds)
        best.update(rmspe=start.rmspe, collisions=start.collisions)
    env, state = None, None
    start_epoch = 0
    ckpt_path = Path(out_dir) / "checkpoint.pt" if out_dir else None
    if resume:
        if ckpt_path is None or not ckpt_path.is_file():
            raise FileNotFoundError(f"no checkpoint to resume at {ckpt_path}")
        ckpt = torch.load(ckpt_path, weights_only=False)
        # more epochs than the checkpoint's run had is an extension, anything else another run
        if ({**ckpt["config"], "epochs": config.epochs} != config.to_dict()
                or ckpt["train_digest"] != train_digest):
            raise ValueError(f"{ckpt_path} was written with another config or training data")
        if ckpt["epoch"] + 1 > config.epochs:
            raise ValueError(f"{ckpt_path} already holds {ckpt['epoch'] + 1} epochs, more than "
                             f"the {config.epochs} asked for")
        agent.load_state_dict(ckpt["agent"])
        buffer.load_state_dict(ckpt["buffer"])
        rng.bit_generator.state = ckpt["numpy_rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        history, best, start_epoch = ckpt["history"], ckpt["best"], ckpt["epoch"] + 1
        env, state = ckpt["env"], ckpt["state"]  # mid-episode: resume exactly where it stopped

    def new_env():
        pick = rng.choice(len(train), size=min(config.env_batch, len(train)), replace=False)
        return BatchedReplay(train.subset(pick), T, bounds)

    bar = tqdm(range(start_epoch, config.epochs), desc="train", unit="epoch",
               disable=not progress, initial=start_epoch, total=config.epochs)
    for epoch in bar:
        losses: dict[str, list[float]] = {"critic_loss": [], "actor_loss": []}
        agent.actor_frozen = epoch < config.critic_warmup_epochs
        if env is None:
            env = new_env()
            state = env.reset()
        for _ in range(config.cycles_per_epoch):
            with torch.no_grad():
                accel = agent.actor(agent.normalizer(torch.from_numpy(state)))[0].numpy()
            accel = np.clip(accel + rng.normal(0.0, config.exploration_noise_std_mps2,
                                               accel.shape), *bounds)
            alive = ~env.terminated
            next_state, reward, terminated, truncated = env.step(accel)
            buffer.add(state[alive], accel[alive], reward[alive], next_state[alive],
                       terminated[alive].astype(np.float32))
            state = next_state
            if truncated.all() or terminated.all():
                env = new_env()
                state = env.reset()
            if len(buffer) >= config.batch_size:
                for _ in range(config.updates_per_cycle):
                    for k, v in agent.update(buffer.sample(config.batch_size, rng)).items():
                        losses[k].append(v)
        metrics = evaluate(agent.policy(), validation, T, bounds)
        record = {
            "epoch": epoch,
            "critic_loss": float(np.mean(losses["critic_loss"])) if losses["critic_loss"] else None,
            "actor_loss": float(np.mean(losses["actor_loss"])) if losses["actor_loss"] else None,
            "val_rmspe": metrics.rmspe,
            "val_collisions": metrics.collisions,
            "elapsed_s": time.perf_counter() - t_start,
        }
        history.append(record)
        # fewest validation collisions first, then the lowest RMSPE
        if (metrics.collisions, metrics.rmspe) < (best["collisions"], best["rmspe"]):
            best = {"rmspe": metrics.rmspe, "collisions": metrics.collisions,
                    "actor": copy.deepcopy(agent.actor.state_dict()), "epoch": epoch}
        bar.set_postfix(val_rmspe=f"{100 * metrics.rmspe:.2f}%",
                        best=f"{100 * best['rmspe']:.2f}%")
        if ckpt_path is not None:
            save_checkpoint(ckpt_path, {
                "config": config.to_dict(), "train_digest": train_digest,
                "agent": agent.state_dict(), "buffer": buffer.state_dict(),
                "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                "history": history, "best": best, "epoch": epoch, "env": env, "state": state,
            })
        _stop_after(epoch, config, stop, ckpt_path)
    wall_s = time.perf_counter() - t_start
    agent.actor.load_state_dict(best["actor"])
    policy = agent.policy({
        "trainer": "td3" if config.n_critics == 2 else "ddpg",
        "config": config.to_dict(),
        "train_digest": train_digest,
        "validation_digest": validation.digest(),
        "best_epoch": best["epoch"],
        "val_rmspe": best["rmspe"],
        "val_collisions": best["collisions"],
        "started_from": None if init_policy is None else init_policy.metadata.get("trainer"),
        "train_time_s": wall_s,
        "code_version": __version__,
    })
    policy.envelope = TrainingEnvelope.of(train)
    return TrainResult(policy, history, wall_s)


def write_history(path: str | Path, history: list[dict]) -> None:
    """Per-epoch log as JSON lines."""
    with open(path, "w") as f:
        for rec in history:
            f.write(json.dumps(rec) + "\n")
