"""Closed-loop training: the actor drives whole rollouts, and the loss is what is scored.

The actor drives windows of recorded car following through the same point-mass update the
evaluation uses (:func:`atd3_sumo.physics.kinematic_step`, differentiably in torch): the
first T rows of a window are observed (the warm-up), the leader is replayed, and every later
speed and gap is the actor's own. Backpropagation runs through the whole rollout, so the
actor is trained against the drift that open-loop fits suffer from, over the horizon it is
judged on (40 s).

Loss of a batch of rollouts (speeds v, gaps g; observed v°, g°):

    RMSPE²(v) + gap_weight · Σ(g - g°)² / Σ g°² + barrier_weight · mean(relu(barrier_gap_m - g)²)
              + fluctuation_weight · (sqrt(E(v) / E(v°)) - 1)²

The first term is the metric itself (pooled RMSPE of speed, squared); the second ties the
gap to the recorded one; the barrier makes gaps under ``barrier_gap_m`` costly, and a
collision (g <= 0) very costly, because the metric alone never sees a crash. The last asks
the batch's speeds to move as much as the people's (E: the energy of speed changes over
``fluctuation_lag_s``, :func:`atd3_sumo.physics.speed_change_energy`): a pointwise speed
error is lowest for a driver that smooths what it cannot time, and such a driver passes on
less of its leader's fluctuations than people do (docs/ring_and_headways.md measures both).

A driver-conditioned actor (``actor.driver_dim`` > 0) is trained as an auto-decoder
(:mod:`atd3_sumo.driver_population`): every training driver owns a vector z, learned with
the actor; the loss adds ``driver_prior_weight`` · mean |z|² (a Gaussian prior on z), and a
share ``unknown_driver_share`` of the rollouts is driven with z = 0, so the prior mean is a
trained unknown driver (what the validation, and the population protocol, use).

Training runs in phases of rollout length (the recipe: one phase of 10-s rollouts; a
phase of 40-s ones cost about 15 s an update and scored no better, docs/fidelity.md). After
every ``eval_every_updates`` updates the actor drives the validation episodes; the actor
kept is the one with the fewest validation collisions and, among those, the lowest
validation RMSPE.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm.auto import tqdm

from atd3_sumo import __version__
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.driver_population import DriverPopulation
from atd3_sumo.envelope import TrainingEnvelope
from atd3_sumo.interrupt import Interrupted
from atd3_sumo.models.actors import ActorSpec, build_actor
from atd3_sumo.observation import fit_normalizer, make_observation, warmup_steps
from atd3_sumo.physics import SPEED_CHANGE_LAG_S, kinematic_step, speed_change_energy
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import evaluate
from atd3_sumo.torch_threads import one_torch_thread
from atd3_sumo.training.checkpoint import save_checkpoint


@dataclass(frozen=True)
class RolloutLoss:
    """Weights of the closed-loop loss terms (the speed term has weight 1)."""

    gap_weight: float = 0.0
    """Weight of the normalised squared gap error Σ(g - g°)² / Σg°²."""
    barrier_gap_m: float = 2.0
    """Gaps below this are penalised quadratically, m."""
    barrier_weight: float = 100.0
    """Weight of the mean squared gap shortfall below ``barrier_gap_m``, 1/m²."""
    fluctuation_weight: float = 0.0
    """Weight of (sqrt(E_sim / E_obs) - 1)², E the batch's energy of speed changes over
    ``fluctuation_lag_s`` (0: the term is not computed)."""
    fluctuation_lag_s: float = SPEED_CHANGE_LAG_S
    """Lag of the speed changes the fluctuation term compares, s."""

    def __post_init__(self):
        if self.fluctuation_weight < 0 or self.fluctuation_lag_s <= 0:
            raise ValueError(f"fluctuation_weight must be >= 0 and fluctuation_lag_s > 0, got "
                             f"{self.fluctuation_weight} and {self.fluctuation_lag_s}")


MIN_SPEED_CHANGE_ENERGY = 1e-6
"""Batches whose recorded speeds change less than this (Σ squared changes, m²/s²) carry
no fluctuation term."""
WEIGHTINGS = {"rows": 1.0, "sqrt": 0.5, "drivers": 0.0}
"""How :class:`ClosedLoopConfig` weighs the training drivers: the power of a driver's
number of windows that its windows weigh together."""


@dataclass(frozen=True)
class ClosedLoopConfig:
    """The closed-loop training recipe of the shipped driver."""

    actor: ActorSpec = field(default_factory=lambda: ActorSpec(hidden_size=64))
    """Network: the ATD3 actor (RNN encoder, concat attention over T = 10 observations);
    hidden 64 learnt as well as 100 here at 2.4x less compute per update."""
    phases: tuple[tuple[int, int], ...] = ((100, 1200),)
    """(simulated steps per rollout, Adam updates) of each phase, in order."""
    batch_size: int = 100
    """Rollouts per Adam update."""
    learning_rate: float = 1e-3
    """Adam step size at the start."""
    final_lr_fraction: float = 0.1
    """The step size decays along a cosine to this fraction of ``learning_rate`` at the last
    update (1.0: constant)."""
    grad_clip_norm: float = 1.0
    """Gradient norm clip (backpropagation through hundreds of steps can spike)."""
    loss: RolloutLoss = field(default_factory=lambda: RolloutLoss(barrier_gap_m=0.5))
    """Weights of the gap, barrier and fluctuation terms (barrier under 0.5 m: NGSIM's queues
    stop at 1-2 m, which a 2 m barrier would push away; no fluctuation term)."""
    window_stride_steps: int = 10
    """Training windows start every this many rows of the recordings."""
    all_rows: bool = True
    """Cut windows from every recorded row of the training drivers (remainders and short
    segments too), not only from their 410-row episodes."""
    eval_every_updates: int = 100
    """Validation rollouts after every this many updates (and at the end)."""
    unknown_driver_share: float = 0.5
    """Driver-conditioned actors: share of the rollouts driven with z = 0, the unknown
    driver (the prior mean)."""
    driver_prior_weight: float = 1e-4
    """Driver-conditioned actors: weight of the prior penalty, the mean |z|² of a batch's
    drivers (a prior N(0, I) on z up to scale). With 1e-3 (and unknown share 0.25, driver
    lr 1e-2, changed together) |z|² stayed near 0.1, the unknown driver scored 0.96× IDM-CMA
    on I-80 and the oracle fit 0.81×; these defaults gave 0.93× and 0.72× (seed 0)."""
    driver_lr: float = 3e-2
    """Driver-conditioned actors: Adam step size of the drivers' vectors at the start (each
    driver is in few batches, so its vector moves faster than the shared weights)."""
    weighting: str = "rows"
    """How the training drivers weigh (:data:`WEIGHTINGS`): 'rows', every training window
    alike, so a driver (and a source) weighs by its recorded rows and the kept update has the
    lowest validation RMSPE pooled over steps; 'drivers', every training driver's windows
    together weigh as one driver, 'sqrt' as the square root of their number (between the
    two), and the kept update has the lowest mean of the validation drivers' RMSPEs (sources
    that record few drivers for hours, as OpenACC's, then weigh less by their hours)."""
    weighted_normalizer: bool = False
    """Fit the observation normaliser to the training rows weighed as ``weighting`` weighs
    the drivers (False: every row alike). With 'drivers', OpenACC's hours at 20-37 m/s
    then no longer set the scale of NGSIM's queues. Exact for 'drivers'; for 'sqrt' a
    driver's weight counts its training episodes, not its windows."""
    seed: int = 0
    """Seeds weight initialisation and batch order: the same seed gives the same actor."""

    def __post_init__(self):
        if not self.phases or any(s < 1 or u < 1 for s, u in self.phases):
            raise ValueError(f"phases must be (steps >= 1, updates >= 1) pairs, got {self.phases}")
        for name in ("batch_size", "window_stride_steps", "eval_every_updates"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        if not 0 < self.final_lr_fraction <= 1:
            raise ValueError("final_lr_fraction must be in (0, 1]")
        if not 0 <= self.unknown_driver_share < 1:
            raise ValueError("unknown_driver_share must be in [0, 1)")
        if self.driver_prior_weight < 0 or self.driver_lr <= 0:
            raise ValueError("driver_prior_weight must be >= 0 and driver_lr > 0")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {list(WEIGHTINGS)}, got "
                             f"{self.weighting!r}")

    @property
    def updates(self) -> int:
        """Adam updates over all phases."""
        return sum(u for _, u in self.phases)

    def to_dict(self) -> dict:
        """JSON-able form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ClosedLoopConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        d = dict(d)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown closed-loop config keys: {sorted(unknown)}")
        try:
            actor = ActorSpec(**d.pop("actor", {}))
            loss = RolloutLoss(**d.pop("loss", {}))
            phases = tuple((int(s), int(u)) for s, u in d.pop("phases", cls.phases))
            return cls(actor=actor, loss=loss, phases=phases, **d)
        except TypeError as exc:  # a wrong type or shape of a value
            raise ValueError(f"not a closed-loop configuration: {exc}") from exc


def population_recipe(**overrides) -> ClosedLoopConfig:
    """The shipped recipe with the driver-conditioned actor: the same network, rollouts and
    loss, plus a learned vector z per training driver (an auto-decoder)."""
    base = ClosedLoopConfig()
    actor = replace(base.actor, architecture="attention-driver", driver_dim=POPULATION_DRIVER_DIM)
    return replace(base, actor=actor, **overrides)


POPULATION_DRIVER_DIM = 8
"""D of the population recipe's driver vector."""


@dataclass(frozen=True)
class ClosedLoopResult:
    """A trained actor and its training record."""

    policy: Policy
    """The kept actor with its normaliser and training envelope."""
    history: list[dict]
    """Per validation point: update, phase steps, mean loss terms since the last point,
    validation RMSPE and collisions, elapsed seconds."""
    wall_s: float
    """Training wall time, s."""


class Windows(NamedTuple):
    """Training windows of one length: observed speed, leader speed and gap, (N, rows), and
    whose they are, (N,)."""

    speed_mps: np.ndarray
    leader_speed_mps: np.ndarray
    gap_m: np.ndarray
    driver_id: np.ndarray
    site: np.ndarray

    @classmethod
    def of(cls, episodes: EpisodeSet) -> Windows:
        """The windows of an episode set (e.g. :func:`atd3_sumo.data.windows.split_windows`)."""
        return cls(episodes.speed_mps, episodes.leader_speed_mps, episodes.gap_m,
                   episodes.driver_id, episodes.site)

    @property
    def motion(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(speed, leader speed, gap), what a rollout reads."""
        return self.speed_mps, self.leader_speed_mps, self.gap_m


WindowSource = Callable[[int], Windows]
"""rows -> training windows of that many rows."""


def episode_windows(episodes: EpisodeSet, stride: int) -> WindowSource:
    """Windows cut every ``stride`` rows from inside each episode (no data beyond them)."""

    def windows(rows: int) -> Windows:
        if episodes.n_steps < rows:
            raise ValueError(f"episodes of {episodes.n_steps} rows are shorter than a rollout "
                             f"window of {rows}")
        starts = np.arange(0, episodes.n_steps - rows + 1, stride)
        idx = starts[:, None] + np.arange(rows)[None, :]
        whole = Windows.of(episodes)
        return Windows(*(np.asarray(a)[:, idx].reshape(-1, rows) for a in whole.motion),
                       np.repeat(whole.driver_id, len(starts)), np.repeat(whole.site, len(starts)))

    return windows


def recording_windows(split: str, stride: int, cache_dir=None) -> WindowSource:
    """Windows from every recorded row of one prepared split's drivers
    (:func:`atd3_sumo.data.windows.split_windows`), cut once per length."""
    from atd3_sumo.data.windows import split_windows

    cut: dict[int, Windows] = {}

    def windows(rows: int) -> Windows:
        if rows not in cut:
            cut[rows] = Windows.of(split_windows(split, rows, stride, cache_dir))
        return cut[rows]

    return windows


def window_source(config: ClosedLoopConfig, train: EpisodeSet, cache_dir=None) -> WindowSource:
    """The windows ``config`` asks for: every recorded row of the training drivers
    (``all_rows``, from the prepared cache's sources) or the training episodes alone."""
    if config.all_rows:
        return recording_windows("train", config.window_stride_steps, cache_dir)
    return episode_windows(train, config.window_stride_steps)


def simulate(actor, normalizer, speed_mps: torch.Tensor, leader_speed_mps: torch.Tensor,
             gap_m: torch.Tensor, history: int, dt_s: float,
             z: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Differentiable closed-loop replay of windows (B, history + S): the first ``history``
    rows observed, then the actor's own (speed m/s, gap m), each (B, S). ``z``: the driver
    vector of every row, (B, D), for a driver-conditioned actor."""
    window = make_observation(speed_mps[:, :history], leader_speed_mps[:, :history],
                              gap_m[:, :history])
    v, gap = speed_mps[:, history - 1], gap_m[:, history - 1]
    speeds, gaps = [], []
    for k in range(history - 1, speed_mps.shape[1] - 1):
        accel, _ = actor(normalizer(window)) if z is None else actor(normalizer(window), z)
        v, gap, _ = kinematic_step(v, gap, leader_speed_mps[:, k] - v,
                                   leader_speed_mps[:, k + 1], accel, dt_s)
        window = torch.cat([window[:, 1:], make_observation(v, leader_speed_mps[:, k + 1],
                                                            gap)[:, None]], dim=1)
        speeds.append(v)
        gaps.append(gap)
    return torch.stack(speeds, dim=1), torch.stack(gaps, dim=1)


def rollout_loss(actor, normalizer, speed_mps: torch.Tensor, leader_speed_mps: torch.Tensor,
                 gap_m: torch.Tensor, history: int, dt_s: float, loss: RolloutLoss,
                 z: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """The closed-loop loss of windows (B, history + S) and its terms as floats."""
    v_sim, g_sim = simulate(actor, normalizer, speed_mps, leader_speed_mps, gap_m, history,
                            dt_s, z)
    v_obs, g_obs = speed_mps[:, history:], gap_m[:, history:]
    speed_term = ((v_sim - v_obs) ** 2).sum() / (v_obs**2).sum()
    gap_term = ((g_sim - g_obs) ** 2).sum() / (g_obs**2).sum()
    barrier_term = (torch.relu(loss.barrier_gap_m - g_sim) ** 2).mean()
    total = speed_term + loss.gap_weight * gap_term + loss.barrier_weight * barrier_term
    terms = {"speed": speed_term.item(), "gap": gap_term.item(), "barrier": barrier_term.item()}
    if loss.fluctuation_weight > 0:
        lag = round(loss.fluctuation_lag_s / dt_s)
        e_obs = speed_change_energy(v_obs, lag).sum()
        fluctuation_term = torch.zeros(())
        if e_obs > MIN_SPEED_CHANGE_ENERGY:  # a batch of still queues has nothing to match
            # the floor keeps the square root's gradient finite where the rollouts hold speed
            e_sim = speed_change_energy(v_sim, lag).sum().clamp_min(MIN_SPEED_CHANGE_ENERGY)
            fluctuation_term = ((e_sim / e_obs) ** 0.5 - 1.0) ** 2
        total = total + loss.fluctuation_weight * fluctuation_term
        terms["fluctuation"] = fluctuation_term.item()
    return total, terms


def train_closed_loop(config: ClosedLoopConfig, windows: WindowSource, train: EpisodeSet,
                      validation: EpisodeSet, progress: bool = True,
                      out_dir: str | Path | None = None, resume: bool = False,
                      stop: Callable[[], bool] | None = None,
                      on_validation: Callable[[dict], None] | None = None) -> ClosedLoopResult:
    """Train ``config.actor`` on rollouts over ``windows(rows)``; keep the best validation
    point. ``train`` (the training episodes) fits the normaliser and the envelope.

    With ``out_dir``, a checkpoint is written there at every validation point, and
    ``resume=True`` continues from it exactly (same result as an uninterrupted run).
    ``stop()`` is asked after every validation point; True raises
    :class:`~atd3_sumo.interrupt.Interrupted` there, after the checkpoint is written.
    ``on_validation(record)`` gets every validation point's history record as it is made
    (how a parent process shows the progress of trainers it cannot draw bars for).
    """
    if len(train) == 0 or len(validation) == 0:
        raise ValueError("training needs non-empty train and validation episode sets")
    if config.loss.fluctuation_weight > 0:
        lag = round(config.loss.fluctuation_lag_s / train.dt_s)
        shortest = min(steps for steps, _ in config.phases)
        if not 1 <= lag < shortest:
            raise ValueError(f"fluctuation_lag_s {config.loss.fluctuation_lag_s} s is {lag} "
                             f"steps of {train.dt_s} s: it must be at least one step and "
                             f"shorter than the shortest phase's {shortest} rollout steps")
    with one_torch_thread():
        return _train(config, windows, train, validation, progress, out_dir, resume, stop,
                      on_validation)


def cosine_schedule(optimiser, updates: int, final_fraction: float):
    """Step sizes that decay along a cosine from the optimiser's own to ``final_fraction`` of
    them at update ``updates`` (and stay there)."""
    f = final_fraction
    return torch.optim.lr_scheduler.LambdaLR(
        optimiser,
        lambda k: f + (1 - f) * 0.5 * (1 + np.cos(np.pi * min(k, updates) / updates)))


def _per_driver(driver_id: np.ndarray, power: float) -> torch.Tensor:
    """Sampling weights of windows that give every driver the total weight n ** power, n
    its number of windows."""
    _, owner, counts = np.unique(driver_id, return_inverse=True, return_counts=True)
    return torch.from_numpy(counts[owner] ** (power - 1.0))


def _kept_record(history: list[dict], update: int) -> dict:
    """Weighting other than by rows: the kept update's pooled validation RMSPE (``val_rmspe``, as
    with rows) and the mean over drivers it was chosen by."""
    kept = next(r for r in history if r["update"] == update)
    return {"val_rmspe": kept["val_rmspe"],
            "val_rmspe_driver_mean": kept["val_rmspe_driver_mean"]}


def _driver_mean(metrics) -> float:
    """Mean of the validation drivers' RMSPEs."""
    return float(np.mean(list(metrics.per_driver_rmspe.values())))


def _train(config, windows, train, validation, progress, out_dir, resume, stop,
           on_validation) -> ClosedLoopResult:
    start = time.perf_counter()
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    T = warmup_steps(config.actor.history_steps)
    normalizer = fit_normalizer(train, _per_driver(
        train.driver_id, WEIGHTINGS[config.weighting]).numpy() if config.weighted_normalizer
        else None)
    actor = build_actor(config.actor)
    drivers = _DriverVectors(config, windows, T, generator) if config.actor.driver_dim else None
    groups = [{"params": actor.parameters()}]
    if drivers is not None:
        groups.append({"params": [drivers.z], "lr": config.driver_lr})
    optimiser = torch.optim.Adam(groups, lr=config.learning_rate)
    schedule = cosine_schedule(optimiser, config.updates, config.final_lr_fraction)
    policy = Policy(actor, config.actor, normalizer, dt_s=train.dt_s,
                    envelope=TrainingEnvelope.of(train))
    history: list[dict] = []
    best = {"key": (np.inf, np.inf), "state": copy.deepcopy(actor.state_dict()), "update": 0,
            "z": None if drivers is None else drivers.z.detach().clone()}
    update = 0
    train_digest = train.digest()
    ckpt_path = Path(out_dir) / "checkpoint.pt" if out_dir else None
    if resume:
        if ckpt_path is None or not ckpt_path.is_file():
            raise FileNotFoundError(f"no checkpoint to resume at {ckpt_path}")
        ckpt = torch.load(ckpt_path, weights_only=False)
        if ckpt.get("trainer") != "closed_loop" or ckpt["train_digest"] != train_digest \
                or ckpt["config"] != config.to_dict():
            raise ValueError(f"{ckpt_path} was written by another trainer, config or "
                             "training data")
        actor.load_state_dict(ckpt["actor"])
        if drivers is not None:
            drivers.z.data.copy_(ckpt["drivers_z"])
        optimiser.load_state_dict(ckpt["optimiser"])
        schedule.load_state_dict(ckpt["schedule"])
        generator.set_state(ckpt["generator"])
        torch.set_rng_state(ckpt["torch_rng"])
        history, best, update = ckpt["history"], ckpt["best"], ckpt["update"]
    bar = tqdm(total=config.updates, desc="train", unit="update", disable=not progress,
               initial=update)
    done = 0  # updates of earlier phases
    for steps, n_updates in config.phases:
        if done + n_updates <= update:
            done += n_updates
            continue
        w = windows(T + steps)
        data = [torch.from_numpy(np.asarray(a, dtype=np.float32)) for a in w.motion]
        owner = None if drivers is None else drivers.index_of(w.driver_id)
        weights = None if config.weighting == "rows" else _per_driver(
            w.driver_id, WEIGHTINGS[config.weighting])
        terms: list[dict] = []
        for _ in range(update - done, n_updates):
            if weights is None:
                pick = torch.randint(len(data[0]), (config.batch_size,), generator=generator)
            else:
                pick = torch.multinomial(weights, config.batch_size, replacement=True,
                                         generator=generator)
            actor.train()
            z = None if drivers is None else drivers.batch(owner[pick], generator)
            loss, parts = rollout_loss(actor, normalizer, *(d[pick] for d in data), T,
                                       train.dt_s, config.loss, z)
            if drivers is not None:
                prior = config.driver_prior_weight * (drivers.z[owner[pick]] ** 2).sum(-1).mean()
                loss = loss + prior
                parts["prior"] = prior.item()
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(actor.parameters(), config.grad_clip_norm)
            optimiser.step()
            schedule.step()
            update += 1
            terms.append(parts)
            bar.update()
            if update % config.eval_every_updates == 0 or update == config.updates:
                actor.eval()
                metrics = evaluate(policy, validation, T)
                record = {"update": update, "rollout_steps": steps, "windows": len(data[0]),
                          **{f"loss_{k}": float(np.mean([t[k] for t in terms]))
                             for k in terms[0]},
                          "val_rmspe": metrics.rmspe, "val_collisions": metrics.collisions,
                          "elapsed_s": time.perf_counter() - start}
                if config.weighting != "rows":
                    record["val_rmspe_driver_mean"] = _driver_mean(metrics)
                history.append(record)
                if on_validation is not None:
                    on_validation(record)
                terms = []
                key = (metrics.collisions, record.get("val_rmspe_driver_mean", metrics.rmspe))
                if key < best["key"]:
                    best = {"key": key, "state": copy.deepcopy(actor.state_dict()),
                            "update": update,
                            "z": None if drivers is None else drivers.z.detach().clone()}
                bar.set_postfix(val_rmspe=f"{100 * metrics.rmspe:.2f}%",
                                best=f"{100 * best['key'][1]:.2f}%")
                if ckpt_path is not None:
                    save_checkpoint(ckpt_path, {
                        "trainer": "closed_loop", "config": config.to_dict(),
                        "train_digest": train_digest, "actor": actor.state_dict(),
                        "drivers_z": None if drivers is None else drivers.z.detach(),
                        "optimiser": optimiser.state_dict(), "schedule": schedule.state_dict(),
                        "generator": generator.get_state(),
                        "torch_rng": torch.get_rng_state(), "history": history, "best": best,
                        "update": update})
                if stop is not None and update < config.updates and stop():
                    kept = f"checkpoint {ckpt_path} kept" if ckpt_path else "nothing kept"
                    raise Interrupted(f"stopped after update {update} of {config.updates}; "
                                      f"{kept}")
        done += n_updates
    bar.close()
    actor.load_state_dict(best["state"])
    actor.eval()
    if drivers is not None:
        policy.drivers = DriverPopulation(drivers.ids, drivers.sites, best["z"].numpy())
    wall_s = time.perf_counter() - start
    policy.metadata = {
        "trainer": "closed-loop rollouts (differentiable replay)",
        "config": config.to_dict(),
        "train_digest": train.digest(),
        "validation_digest": validation.digest(),
        "best_update": best["update"],
        "val_rmspe": best["key"][1],
        "val_collisions": best["key"][0],
        **({} if config.weighting == "rows" else _kept_record(history, best["update"])),
        "train_time_s": wall_s,
        "updates_done": update,
        "code_version": __version__,
    }
    return ClosedLoopResult(policy, history, wall_s)


class _DriverVectors:
    """The auto-decoder's table: one learned z per driver of the training windows."""

    def __init__(self, config: ClosedLoopConfig, windows: WindowSource, history: int,
                 generator: torch.Generator):
        site_of: dict[str, str] = {}
        for steps, _ in config.phases:  # every phase's windows, so none has an unknown owner
            w = windows(history + steps)
            site_of.update(zip(w.driver_id.tolist(), w.site.tolist(), strict=True))
        self.ids = tuple(sorted(site_of))
        self.sites = tuple(site_of[d] for d in self.ids)
        self._row = {d: i for i, d in enumerate(self.ids)}
        self.unknown_share = config.unknown_driver_share
        self.z = torch.nn.Parameter(0.01 * torch.randn(len(self.ids), config.actor.driver_dim,
                                                       generator=generator))

    def index_of(self, driver_ids: np.ndarray) -> torch.Tensor:
        """Rows of the table of each window's driver, (N,)."""
        return torch.tensor([self._row[d] for d in driver_ids.tolist()], dtype=torch.long)

    def batch(self, rows: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """z of a batch's drivers, each replaced by 0 (unknown) with the configured share."""
        known = torch.rand(len(rows), generator=generator) >= self.unknown_share
        return self.z[rows] * known[:, None].to(self.z.dtype)

