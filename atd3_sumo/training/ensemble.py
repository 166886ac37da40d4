"""An ensemble of closed-loop drivers, cross-validated over drivers.

K members are trained with the closed-loop recipe (:mod:`atd3_sumo.training.closed_loop`),
each on the training drivers less one fold of them, with its own seed. A member keeps the
update that drives its held-out fold best, so every choice a member makes is made on drivers
it never trained on (cross-validation over drivers: a site with few drivers, such as
OpenACC's four motorway drivers, has each of them held out once, not one validation driver
deciding). The folds are stratified by site.

The members are then joined into one policy file (:func:`atd3_sumo.policy_file.ensemble_policy`)
and calibrated on the validation split, which no member saw:

- the combination of the members' accelerations (:data:`atd3_sumo.models.actors.COMBINES`)
  with the lowest mean validation-driver RMSPE, the unknown driver driving;
- the spread threshold (:class:`atd3_sumo.envelope.SpreadThreshold`): a high percentile of
  the members' spread over every decision of those closed-loop validation rollouts (the
  states learned drivers reach when they drive, as in SUMO; on the recorded states, whose
  measurement noise the drivers never reproduce, the percentile was twice as high); and
  the same percentile over those rollouts driven by drawn training drivers, the drawn
  drivers' threshold (a member that never saw a driver drives it as the unknown one, so
  members agree less on training drivers than on the unknown driver).

Members train in separate processes (``workers`` at a time, one torch thread each); each
writes its checkpoint at every validation point and its policy when done, so an interrupted
ensemble resumes where it stopped and a finished member is never trained twice.
"""

from __future__ import annotations

import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from atd3_sumo import __version__
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envelope import SpreadThreshold
from atd3_sumo.envs.rollout import rollout_with_spread
from atd3_sumo.models.actors import COMBINES
from atd3_sumo.observation import warmup_steps
from atd3_sumo.policy_file import Policy, ensemble_policy, load_policy
from atd3_sumo.scoring import score
from atd3_sumo.training.closed_loop import (
    ClosedLoopConfig,
    Windows,
    WindowSource,
    population_recipe,
    train_closed_loop,
    window_source,
)
from atd3_sumo.training.overrides import merged


def _member_recipe() -> ClosedLoopConfig:
    recipe = population_recipe(weighting="drivers", weighted_normalizer=True,
                               unknown_driver_share=0.8)
    return replace(recipe, loss=replace(recipe.loss, gap_weight=0.3))


@dataclass(frozen=True)
class EnsembleConfig:
    """The shipped default's recipe: K cross-validated closed-loop members in one file."""

    member: ClosedLoopConfig = field(default_factory=_member_recipe)
    """Recipe of every member (its seed is ``seed`` + the member's index): the driver-
    conditioned population actor, every training driver weighing alike, the normaliser
    fitted to the rows weighed the same way (the NGSIM + OpenACC recipe), the unknown driver
    in 80 % of the rollouts and the gap term at 0.3 (the rollout's gap held to the recorded
    one; docs/default_driver.md measures both against the recipe without them)."""
    members: int = 4
    """K, members (and folds of the training drivers); at least 2."""
    seed: int = 0
    """Seeds the folds and, plus the member index, every member."""
    spread_percentile: float = 99.5
    """Percentile of the members' spread over the closed-loop validation decisions that
    becomes the threshold above which a decision counts as uncertain, %."""
    workers: int = 2
    """Members trained at once, one process and one torch thread each."""

    def __post_init__(self):
        if self.members < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {self.members}")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        if not 50.0 <= self.spread_percentile < 100.0:
            raise ValueError("spread_percentile must be in [50, 100), got "
                             f"{self.spread_percentile}")
        if self.member.actor.ensemble_size != 1:
            raise ValueError("an ensemble's member is a single network (ensemble_size 1)")

    def member_config(self, k: int) -> ClosedLoopConfig:
        """Member ``k``'s recipe (its own seed)."""
        return replace(self.member, seed=self.seed + k)

    def to_dict(self) -> dict:
        """JSON-able form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EnsembleConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error. ``member`` holds
        overrides of the member recipe's fields."""
        d = dict(d)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown ensemble config keys: {sorted(unknown)}")
        member = merged(_member_recipe().to_dict(), d.pop("member", {}))
        try:
            return cls(member=ClosedLoopConfig.from_dict(member), **d)
        except TypeError as exc:
            raise ValueError(f"not an ensemble configuration: {exc}") from exc


def driver_folds(driver_ids, sites, k: int, seed: int) -> dict[str, int]:
    """Fold (0..k-1) of every driver: each site's drivers shuffled by ``seed`` and dealt
    round the folds in turn, continuing where the previous site stopped, so that every
    fold holds each site's drivers as evenly as their number allows."""
    rng = np.random.default_rng(seed)
    site_of = dict(zip(map(str, driver_ids), map(str, sites), strict=True))
    fold: dict[str, int] = {}
    dealt = 0
    for site in sorted(set(site_of.values())):
        ids = sorted(d for d, s in site_of.items() if s == site)
        for d in rng.permutation(ids):
            fold[str(d)] = dealt % k
            dealt += 1
    return fold


def without_drivers(windows: WindowSource, drivers: frozenset[str]) -> WindowSource:
    """``windows`` less every window of ``drivers``."""

    def cut(rows: int) -> Windows:
        w = windows(rows)
        keep = ~np.isin(w.driver_id.astype(str), sorted(drivers))
        return Windows(*(np.asarray(a)[keep] for a in w))

    return cut


def held_out_split(recipe: ClosedLoopConfig, train: EpisodeSet, held_out: list[str],
                   cache_dir=None) -> tuple[EpisodeSet, WindowSource]:
    """A member's fold (the training episodes of ``held_out``) and its training windows
    (``recipe``'s, less every window of ``held_out``)."""
    fold = train.subset(np.flatnonzero(np.isin(train.driver_id.astype(str), held_out)))
    return fold, without_drivers(window_source(recipe, train, cache_dir), frozenset(held_out))


def _train_member(config: ClosedLoopConfig, held_out: list[str], cache_dir, out_dir: Path,
                  queue) -> str:
    """One member, in its own process: trained without ``held_out``, kept by them."""
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.training.td3 import write_history

    train = load_split("train", cache_dir)
    fold, windows = held_out_split(config, train, held_out, cache_dir)
    result = train_closed_loop(
        config, windows, train, fold, progress=False, out_dir=out_dir,
        resume=(out_dir / "checkpoint.pt").is_file(),
        on_validation=lambda r: queue.put((str(out_dir), r["update"])))
    result.policy.metadata["held_out_drivers"] = sorted(held_out)
    write_history(out_dir / "history.jsonl", result.history)
    result.policy.save(out_dir / "policy.pt")
    return str(out_dir / "policy.pt")


def train_members(config: EnsembleConfig, train: EpisodeSet, out_dir: str | Path,
                  cache_dir=None, progress: bool = True) -> list[Path]:
    """Train (or resume, or reuse) the K members under ``out_dir/member_k``; their policy
    files, in member order."""
    out_dir = Path(out_dir)
    folds = driver_folds(train.driver_id, train.site, config.members, config.seed)
    paths, todo = [], []
    for k in range(config.members):
        member_dir = out_dir / f"member_{k}"
        member_dir.mkdir(parents=True, exist_ok=True)
        held_out = sorted(d for d, f in folds.items() if f == k)
        paths.append(member_dir / "policy.pt")
        if paths[-1].is_file():
            done = load_policy(paths[-1]).metadata
            if (done.get("config") == config.member_config(k).to_dict()
                    and done.get("held_out_drivers") == held_out):
                continue
            raise ValueError(f"{paths[-1]} was trained by another recipe or fold: remove it "
                             "or choose another output directory")
        todo.append(((config.member_config(k), held_out, cache_dir, member_dir),
                     config.member_config(k).updates))
    run_member_jobs(_train_member, todo, config.workers, "train", progress)
    return paths


def run_member_jobs(job, todo: list[tuple[tuple, int]], workers: int, verb: str,
                    progress: bool = True) -> None:
    """Run ``job(*args, queue)`` for every ``(args, updates)`` of ``todo`` in ``workers``
    processes at once, one progress bar over all their updates: a job puts ``(its output
    directory, updates done)`` on ``queue`` as it goes. A job's failure ends the run, with
    its error."""
    if not todo:
        return
    bar = tqdm(total=sum(u for _, u in todo), desc=f"{verb} {len(todo)} member(s)",
               unit="update", disable=not progress)
    context = get_context("spawn")  # libsumo and torch hold state a fork would copy
    with context.Manager() as manager, ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), mp_context=context) as pool:
        queue = manager.Queue()
        pending = {pool.submit(job, *args, queue) for args, _ in todo}
        last: dict[str, int] = {}
        while pending:
            finished, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            while not queue.empty():
                member, update = queue.get()
                bar.update(update - last.get(member, 0))
                last[member] = update
            for f in finished:
                f.result()
    bar.close()


DRAWN_CALIBRATION_SEED = 0
"""Seeds the training drivers drawn for the validation episodes that calibrate the drawn
drivers' spread threshold."""


def calibrate(policy: Policy, validation: EpisodeSet, spread_percentile: float) -> dict:
    """Choose the ensemble's combination and spread threshold on ``validation`` (drivers no
    member saw), setting both on ``policy``; what was measured. A driver-conditioned
    ensemble gets a second threshold, at the same percentile of the spread of the
    validation episodes driven by drawn training drivers (one each)."""
    history = warmup_steps(policy.history_steps)
    scores, spread = {}, {}
    for combine in COMBINES:
        policy.combine = combine
        result, spread[combine] = rollout_with_spread(policy, validation, history,
                                                      policy.accel_bounds_mps2)
        metrics = score(result, validation, history)
        per_driver = list(metrics.per_driver_rmspe.values())
        scores[combine] = {"collisions": metrics.collisions, "rmspe": metrics.rmspe,
                           "rmspe_driver_mean": float(np.mean(per_driver))}
    policy.combine = min(COMBINES, key=lambda c: (scores[c]["collisions"],
                                                  scores[c]["rmspe_driver_mean"]))
    drawn = None
    if policy.drivers is not None:  # SUMO draws a training driver for every learned vehicle
        z = policy.drivers.sample(np.random.default_rng(DRAWN_CALIBRATION_SEED), len(validation))
        _, drawn = rollout_with_spread(policy.as_drivers(z), validation, history,
                                       policy.accel_bounds_mps2)
    policy.spread_threshold = SpreadThreshold.fit(spread[policy.combine], spread_percentile,
                                                  drawn)
    return {"combine": policy.combine, "validation": scores,
            "spread_threshold": policy.spread_threshold.to_dict()}


def train_ensemble(config: EnsembleConfig, train: EpisodeSet, validation: EpisodeSet,
                   out_dir: str | Path, cache_dir=None, progress: bool = True) -> Policy:
    """Train the members (resuming any under ``out_dir``), join and calibrate them: the
    ensemble policy (not yet written)."""
    start = time.perf_counter()
    paths = train_members(config, train, out_dir, cache_dir, progress)
    members = [load_policy(p) for p in paths]
    policy = ensemble_policy(members)
    measured = calibrate(policy, validation, config.spread_percentile)
    policy.metadata = {
        "trainer": f"ensemble of {config.members} closed-loop members, cross-validated over "
                   "drivers",
        "config": config.to_dict(),
        "train_digest": train.digest(),
        "validation_digest": validation.digest(),
        **joined_record(members, [m.metadata["config"]["seed"] for m in members], measured,
                        policy.combine, start),
    }
    return policy


def joined_record(members: list[Policy], seeds: list[int], measured: dict, combine: str,
                  start_s: float, extra: dict[str, str] | None = None) -> dict:
    """What a cross-validated ensemble's file records of its members (their seeds, held-out
    folds, kept updates and fold scores, plus ``extra``: record key -> member metadata key)
    and of its calibration ``measured`` (:func:`calibrate`); ``start_s``: when the run began
    (``time.perf_counter``)."""
    extra = extra or {}
    return {
        "members": [{"seed": seed, "held_out_drivers": m.metadata["held_out_drivers"],
                     "best_update": m.metadata["best_update"],
                     "fold_rmspe_driver_mean": m.metadata.get("val_rmspe_driver_mean"),
                     "fold_collisions": m.metadata["val_collisions"],
                     **{k: m.metadata[v] for k, v in extra.items()},
                     "train_time_s": m.metadata["train_time_s"]}
                    for seed, m in zip(seeds, members, strict=True)],
        "calibration": measured,
        "val_rmspe": measured["validation"][combine]["rmspe"],
        "val_collisions": measured["validation"][combine]["collisions"],
        "train_time_s": sum(m.metadata["train_time_s"] for m in members),
        "ensemble_wall_s": time.perf_counter() - start_s,
        "code_version": __version__,
    }
