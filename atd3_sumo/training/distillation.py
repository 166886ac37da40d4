"""Distillation: an ensemble of smaller students that decide as a trained ensemble does.

A decision's cost grows with the square of an attention actor's hidden size, and an
ensemble of K members costs K networks. Each member k of a teacher ensemble gets a student
of the same architecture with a smaller hidden state: it reads member k's driver vectors,
normaliser and training envelope, and learns to command member k's acceleration and to
attend as member k does. The students are joined and calibrated as their teachers were
(:func:`~atd3_sumo.training.ensemble.calibrate`): their median decides and their spread
is the envelope.

The states it learns on are those of closed-loop rollouts over the training windows
(DAgger): in every batch half the rollouts are driven by the member, half by the student
itself, so the student also learns the states its own errors lead to; every state is
labelled by the member. Student k trains on member k's training drivers only (with the same
share driven as the unknown driver, z = 0), so a driver held out of member k is unseen by
student k too, and keeps the update that drives member k's held-out fold closed loop (as the
unknown driver and as drawn drivers, :func:`fold_check`) with the fewest collisions and,
among those, nearest its member's decisions: the teacher's members already made their
choice on those drivers, and a student is to repeat it.

A rollout is driven as the unknown driver (z = 0), as the window's own driver, or as a
training driver drawn at random: SUMO draws one for every learned vehicle on whatever road,
so the students learn their members on such pairs too. The student's own rollouts also
carry the barrier of the members' recipe, so that where its member comes within
millimetres of its leader the student keeps the margin the members were trained to keep.

Loss of a batch's states (member a°, β°; student a, β) and of the student's simulated gaps g:

    mean (a - a°)² + attention_weight · mean KL(β° || β)
        + barrier_weight · mean relu(barrier_gap_m - g)²
"""

from __future__ import annotations

import copy
import hashlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from atd3_sumo import __version__
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.models.actors import build_actor
from atd3_sumo.observation import make_observation, warmup_steps
from atd3_sumo.policy_file import Policy, ensemble_policy, load_policy
from atd3_sumo.scoring import score
from atd3_sumo.torch_threads import one_torch_thread
from atd3_sumo.training.closed_loop import ClosedLoopConfig, Windows, cosine_schedule, simulate
from atd3_sumo.training.ensemble import (
    calibrate,
    held_out_split,
    joined_record,
    run_member_jobs,
)


@dataclass(frozen=True)
class DistillConfig:
    """How a teacher ensemble's members are distilled into students."""

    hidden_size: int = 32
    """Hidden size of every student (the members' architecture otherwise)."""
    updates: int = 1500
    """Adam updates per student."""
    rollout_steps: int = 100
    """Simulated steps of each rollout whose states are learned."""
    batch_size: int = 64
    """Rollouts per update, half driven by the member and half by the student."""
    learning_rate: float = 3e-3
    """Adam step size at the start."""
    final_lr_fraction: float = 0.05
    """The step size decays along a cosine to this fraction of ``learning_rate``."""
    attention_weight: float = 0.1
    """Weight of the attention term, the mean KL divergence of the student's β from the
    member's, nats."""
    unknown_driver_share: float = 0.5
    """Share of the rollouts driven as the unknown driver (z = 0), as the members were."""
    drawn_driver_share: float = 0.25
    """Share of the rollouts driven by a training driver drawn at random instead of the
    window's own, as SUMO draws one for every learned vehicle whatever the road: the rest
    are driven by their own driver."""
    barrier_gap_m: float = 0.5
    """Gaps of the student's own rollouts below this are penalised, m (the members'
    recipe's barrier)."""
    barrier_weight: float = 100.0
    """Weight of the mean squared gap shortfall below ``barrier_gap_m`` in the student's
    rollouts, 1/m² (0: imitation alone)."""
    eval_every_updates: int = 100
    """The student drives its member's held-out fold after every this many updates."""
    seed: int = 0
    """Seeds initialisation and batches; student k's seed is ``seed`` + k."""
    workers: int = 2
    """Students trained at once, one process and one torch thread each."""
    spread_percentile: float = 99.5
    """Percentile of the students' spread over the closed-loop validation decisions that
    becomes their spread threshold, %."""

    def __post_init__(self):
        for name in ("hidden_size", "updates", "rollout_steps", "eval_every_updates",
                     "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size must be at least 2, got {self.batch_size}")
        if not (self.learning_rate > 0 and 0 < self.final_lr_fraction <= 1
                and self.attention_weight >= 0 and self.barrier_weight >= 0
                and self.barrier_gap_m >= 0):
            raise ValueError("learning_rate must be > 0, final_lr_fraction in (0, 1], "
                             "attention_weight, barrier_weight and barrier_gap_m >= 0")
        if not (self.unknown_driver_share >= 0 and self.drawn_driver_share >= 0
                and self.unknown_driver_share + self.drawn_driver_share < 1):
            raise ValueError("unknown_driver_share and drawn_driver_share must be >= 0 and "
                             "leave a share of rollouts to their own drivers (sum below 1)")
        if not 50.0 <= self.spread_percentile < 100.0:
            raise ValueError(f"spread_percentile must be in [50, 100), got "
                             f"{self.spread_percentile}")

    def to_dict(self) -> dict:
        """JSON-able form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> DistillConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown distillation config keys: {sorted(unknown)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ValueError(f"not a distillation configuration: {exc}") from exc


def distil_member(member: Policy, windows: Windows, fold: EpisodeSet, config: DistillConfig,
                  seed: int, on_validation: Callable[[dict], None] | None = None
                  ) -> tuple[Policy, list[dict]]:
    """A student of ``member`` (a single driver-conditioned or plain attention network)
    learnt on rollouts over ``windows`` (of T + ``config.rollout_steps`` rows) and kept by
    :func:`fold_check` on ``fold``; the student's policy and its training record
    (``on_validation`` gets each record as it is made)."""
    if member.members != 1:
        raise ValueError("a student learns from one member, not from an ensemble")
    start = time.perf_counter()
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    spec = replace(member.spec, hidden_size=config.hidden_size)
    student = build_actor(spec)
    T = warmup_steps(spec.history_steps)
    if windows.speed_mps.shape[1] != T + config.rollout_steps:
        raise ValueError(f"windows of {windows.speed_mps.shape[1]} rows; the rollouts need "
                         f"{T + config.rollout_steps}")
    data = [torch.from_numpy(np.asarray(a, dtype=np.float32)) for a in windows.motion]
    z_of = _driver_vectors(member, windows.driver_id)
    pool = None if z_of is None else torch.unique(z_of, dim=0)  # the drivers to draw from
    policy = Policy(student, spec, member.normalizer, dt_s=member.dt_s,
                    envelope=member.envelope, drivers=member.drivers)
    optimiser = torch.optim.Adam(student.parameters(), lr=config.learning_rate)
    schedule = cosine_schedule(optimiser, config.updates, config.final_lr_fraction)
    teacher, norm = member.actor, member.normalizer
    history, terms = [], []
    best = {"key": (np.inf, np.inf), "state": copy.deepcopy(student.state_dict()), "update": 0}
    half = config.batch_size // 2
    for update in range(1, config.updates + 1):
        pick = torch.randint(len(data[0]), (config.batch_size,), generator=generator)
        speed, leader, gap = (d[pick] for d in data)
        z = None if z_of is None else _rollout_drivers(z_of, pool, pick, config, generator)
        states, z_rows, g_student = _rollout_states(
            teacher, student, norm, speed, leader, gap, T, half, member.dt_s, z,
            with_grad=config.barrier_weight > 0)
        x = norm(states)
        with torch.no_grad():
            a_t, beta_t = teacher(x) if z is None else teacher(x, z_rows)
        student.train()
        a_s, beta_s = student(x) if z is None else student(x, z_rows)
        accel_term = ((a_s - a_t) ** 2).mean()
        loss = accel_term
        parts = {"accel_mse": accel_term.item()}
        if beta_t is not None and config.attention_weight > 0:
            kl = (beta_t * (beta_t.clamp_min(1e-12).log()
                            - beta_s.clamp_min(1e-12).log())).sum(-1).mean()
            loss = loss + config.attention_weight * kl
            parts["attention_kl"] = kl.item()
        if config.barrier_weight > 0:
            barrier = (torch.relu(config.barrier_gap_m - g_student) ** 2).mean()
            loss = loss + config.barrier_weight * barrier
            parts["barrier"] = barrier.item()
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(student.parameters(), 1.0)
        optimiser.step()
        schedule.step()
        terms.append(parts)
        if update % config.eval_every_updates == 0 or update == config.updates:
            student.eval()
            check = fold_check(member, policy, fold, seed)
            history.append({"update": update,
                            **{k: float(np.mean([t[k] for t in terms])) for k in terms[0]},
                            **check, "elapsed_s": time.perf_counter() - start})
            if on_validation is not None:
                on_validation(history[-1])
            terms = []
            key = (check["val_collisions"] + check["val_drawn_collisions"],
                   check["val_imitation_mse"])
            if key < best["key"]:
                best = {"key": key, "state": copy.deepcopy(student.state_dict()),
                        "update": update}
    student.load_state_dict(best["state"])
    student.eval()
    kept = next(r for r in history if r["update"] == best["update"])
    policy.metadata = {
        "trainer": "distilled from one member of an ensemble (closed-loop DAgger)",
        "distillation": config.to_dict(), "seed": seed, "best_update": best["update"],
        "val_rmspe": kept["val_rmspe"], "val_rmspe_driver_mean": kept["val_rmspe_driver_mean"],
        "val_collisions": kept["val_collisions"],
        "val_drawn_collisions": kept["val_drawn_collisions"],
        "val_imitation_mse": kept["val_imitation_mse"],
        "train_time_s": time.perf_counter() - start, "code_version": __version__}
    return policy, history


def fold_check(member: Policy, student: Policy, fold: EpisodeSet, seed: int) -> dict:
    """How the student drives the fold closed loop, as the unknown driver and (a
    driver-conditioned student) as a driver drawn from its member's population per episode
    (the same draws at every check): RMSPE, collisions, and the mean squared difference of
    its accelerations from its member's on the states it reached, (m/s²)²."""
    T = warmup_steps(student.history_steps)
    drivers = [None]
    if student.drivers is not None:
        drivers.append(student.drivers.sample(np.random.default_rng(seed), len(fold)))
    runs, errors = [], []
    for z in drivers:
        decided = []  # the student's accelerations as it drove, not decided again

        def drive(states, z=z, decided=decided):
            out = student.act(states, z)
            decided.append(out.accel_mps2)
            return out

        run = rollout(drive, fold, T)
        states = run.states.reshape(-1, T, run.observations.shape[-1])
        rows = None if z is None else np.repeat(z, run.speed_mps.shape[1], axis=0)
        errors.append((np.stack(decided, axis=1).reshape(-1)
                       - member.act(states, rows).accel_mps2) ** 2)
        runs.append(run)
    metrics = score(runs[0], fold, T)
    drawn_collisions = int(runs[1].collided.sum()) if len(runs) > 1 else 0
    return {"val_rmspe": metrics.rmspe,
            "val_rmspe_driver_mean": float(np.mean(list(metrics.per_driver_rmspe.values()))),
            "val_collisions": metrics.collisions, "val_drawn_collisions": drawn_collisions,
            "val_imitation_mse": float(np.mean(np.concatenate(errors)))}


def _driver_vectors(member: Policy, driver_ids: np.ndarray) -> torch.Tensor | None:
    """Each window's driver vector in ``member`` (None: not driver-conditioned)."""
    if not member.driver_dim:
        return None
    row = {d: i for i, d in enumerate(member.drivers.driver_ids)}
    missing = sorted({d for d in driver_ids.astype(str).tolist() if d not in row})
    if missing:
        raise ValueError(f"{len(missing)} window driver(s) unknown to the member, e.g. "
                         f"{missing[0]}: the windows are not of its training drivers")
    z = torch.from_numpy(member.drivers.z)
    return z[torch.tensor([row[d] for d in driver_ids.astype(str).tolist()])]


def _rollout_drivers(z_of: torch.Tensor, drivers: torch.Tensor, pick: torch.Tensor,
                     config: DistillConfig, generator: torch.Generator) -> torch.Tensor:
    """The z of each picked window's rollout: 0 (the unknown driver), one of ``drivers``
    drawn at random, or the window's own driver (``z_of[pick]``), in ``config``'s shares."""
    u = torch.rand(len(pick), generator=generator)
    unknown = u < config.unknown_driver_share
    drawn = ~unknown & (u < config.unknown_driver_share + config.drawn_driver_share)
    z = z_of[pick] * (~unknown)[:, None].to(z_of.dtype)
    z[drawn] = drivers[torch.randint(len(drivers), (int(drawn.sum()),), generator=generator)]
    return z


def _rollout_states(teacher, student, norm, speed, leader, gap, history: int, half: int,
                    dt_s: float, z, with_grad: bool):
    """The states (B·S, T, 3), SI, of the rollouts of windows (B, T + S): the first
    ``half`` driven by the teacher, the rest by the student; each state's z; and the
    student's simulated gaps (B - half, S), differentiable ``with_grad``."""
    parts = []
    for actor, rows in ((teacher, slice(0, half)), (student, slice(half, None))):
        actor.eval()
        zr = None if z is None else z[rows]
        with torch.set_grad_enabled(with_grad and actor is student):
            v, g = simulate(actor, norm, speed[rows], leader[rows], gap[rows], history, dt_s,
                            zr)
        obs = torch.cat([make_observation(speed[rows, :history], leader[rows, :history],
                                          gap[rows, :history]),
                         make_observation(v.detach(), leader[rows, history:], g.detach())],
                        dim=1)
        parts.append(obs)
    obs = torch.cat(parts)  # (B, T + S, 3)
    steps = obs.shape[1] - history
    states = obs.unfold(1, history, 1)[:, :steps].permute(0, 1, 3, 2)  # (B, S, T, 3)
    z_rows = None if z is None else z.repeat_interleave(steps, dim=0)
    return states.reshape(-1, history, obs.shape[-1]), z_rows, g


def _distil_job(teacher_path: str, k: int, config: DistillConfig, cache_dir, out_dir: Path,
                queue) -> str:
    """Student ``k``, in its own process: learnt on member k's training drivers, kept by its
    held-out fold."""
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.training.td3 import write_history

    teacher = load_policy(teacher_path)
    held_out = teacher.metadata["members"][k]["held_out_drivers"]
    recipe = ClosedLoopConfig.from_dict(teacher.metadata["config"]["member"])
    fold, windows = held_out_split(recipe, load_split("train", cache_dir), held_out, cache_dir)
    windows = windows(warmup_steps(teacher.history_steps) + config.rollout_steps)
    with one_torch_thread():
        student, history = distil_member(
            teacher.member(k), windows, fold, config, config.seed + k,
            on_validation=lambda r: queue.put((str(out_dir), r["update"])))
    student.metadata["held_out_drivers"] = sorted(held_out)
    student.metadata["teacher_member_digest"] = member_digest(teacher, k)
    write_history(out_dir / "history.jsonl", history)
    student.save(out_dir / "policy.pt")
    return str(out_dir / "policy.pt")


def member_digest(teacher: Policy, k: int) -> str:
    """SHA-256 of member ``k``'s weights and driver vectors: the member a student learnt
    from, whatever the teacher's file is called."""
    member = teacher.member(k)
    h = hashlib.sha256()
    for name, tensor in member.actor.state_dict().items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().numpy().tobytes())
    if member.drivers is not None:
        h.update(np.ascontiguousarray(member.drivers.z, np.float32).tobytes())
    return h.hexdigest()


def load_teacher(path: str | Path, train: EpisodeSet) -> Policy:
    """The ensemble at ``path``, refused unless it was trained with its folds recorded
    (:func:`~atd3_sumo.training.ensemble.train_ensemble`) on ``train``."""
    teacher = load_policy(path)
    if teacher.members < 2 or "members" not in teacher.metadata:
        raise ValueError(f"{path}: not an ensemble trained with its folds recorded "
                         "(train --trainer ensemble)")
    if teacher.metadata.get("train_digest") != train.digest():
        raise ValueError(f"{path} was trained on another training split: distil it on the "
                         "prepared cache it was trained on")
    return teacher


def distil_ensemble(teacher_path: str | Path, config: DistillConfig, train: EpisodeSet,
                    validation: EpisodeSet, out_dir: str | Path, cache_dir=None,
                    progress: bool = True) -> Policy:
    """Distil every member of the ensemble at ``teacher_path`` (trained by
    :func:`~atd3_sumo.training.ensemble.train_ensemble` on ``train``, the training split of
    the prepared cache ``cache_dir``) under ``out_dir/student_k`` (a finished student of
    the same member, by its weights, and configuration is kept), then join and calibrate
    the students on ``validation``: the students' ensemble policy (not yet written)."""
    start = time.perf_counter()
    teacher = load_teacher(teacher_path, train)
    out_dir = Path(out_dir)
    jobs, paths = [], []
    for k in range(teacher.members):
        student_dir = out_dir / f"student_{k}"
        student_dir.mkdir(parents=True, exist_ok=True)
        paths.append(student_dir / "policy.pt")
        if paths[-1].is_file():
            done = load_policy(paths[-1]).metadata
            if done.get("teacher_member_digest") != member_digest(teacher, k):
                raise ValueError(f"{paths[-1]} was distilled from another teacher: remove it "
                                 "or choose another output directory")
            if done.get("distillation") == config.to_dict():
                continue
            raise ValueError(f"{paths[-1]} was distilled by another configuration: remove it "
                             "or choose another output directory")
        jobs.append(((str(teacher_path), k, config, cache_dir, student_dir), config.updates))
    run_member_jobs(_distil_job, jobs, config.workers, "distil", progress)
    students = [load_policy(p) for p in paths]
    policy = ensemble_policy(students)
    measured = calibrate(policy, validation, config.spread_percentile)
    policy.metadata = {
        "trainer": f"{teacher.members} students distilled from the ensemble "
                   f"{Path(teacher_path).name}, cross-validated over drivers as it is",
        "distillation": config.to_dict(),
        "teacher": {"file": Path(teacher_path).name, "trainer": teacher.metadata.get("trainer"),
                    "config": teacher.metadata.get("config"),
                    "train_time_s": teacher.metadata.get("train_time_s")},
        "train_digest": teacher.metadata.get("train_digest"),
        "validation_digest": validation.digest(),
        **joined_record(students, [s.metadata["seed"] for s in students], measured,
                        policy.combine, start,
                        {"fold_drawn_collisions": "val_drawn_collisions",
                         "fold_imitation_mse": "val_imitation_mse"}),
    }
    return policy
