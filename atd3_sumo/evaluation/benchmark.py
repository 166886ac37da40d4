"""The paper's Table 1: ATD3 and the seven baselines trained on one split, judged one way.

Every method is trained on the same training drivers, selected on the same validation
drivers, and scored closed loop on the same test drivers with
:func:`atd3_sumo.scoring.evaluate`: only the leader is replayed, the model's
own speed and gap feed its next state, and every model simulates the same 400 steps after
the same 10-step observed warm-up (models that read one observation just look at less).

Methods (hidden size 100, inputs (V_F, ΔV, ΔS) in SI units, as ATD3):
- IDM: calibrated by a genetic algorithm (the paper's choice); IDM-CMA: by CMA-ES, beside it;
- ANN / ANNRT: one hidden layer over the current / last 10 observations, supervised;
- RNN: a GRU over the last 10 observations, supervised (the paper's table calls it RNN);
- Attn: the ATD3 actor network, supervised; Attn-CL: the same network trained on
  closed-loop rollouts (differentiable replay), ours;
- IDM-oracle: IDM calibrated by CMA-ES on each TEST driver's own data; no deployable model
  can be this (it is fitted on what it is scored on): it measures how much of a shared
  model's error is heterogeneity between drivers;
- Attn-CL: the attention actor trained on closed-loop rollouts over the full horizon
  (:mod:`atd3_sumo.training.closed_loop`, ours: the shipped recipe's first stage);
- DDPG / DDPGRT: the TD3 trainer configured as DDPG (one critic, no policy delay, no target
  smoothing) with the MLP actor over 1 / 10 observations;
- ATD3-scratch: the TD3 trainer with the attention actor, from a random actor, the paper's
  settings;
- ATD3: TD3 started from the same seed's Attn-CL actor, critics warmed up first, the actor
  anchored to where it started (TD3+BC form);
- ATD3-pop: the Attn-CL recipe with the driver-conditioned actor (a learned z per training
  driver, :func:`~atd3_sumo.training.closed_loop.population_recipe`); its table row is the
  population protocol at z = 0, and ``drivers.md`` scores it under all three protocols of
  :mod:`atd3_sumo.evaluation.driver_protocols` beside the IDMs that know as much (IDM-CMA of
  the same seed, IDM personal, IDM-oracle).
RMSPE figures carry bootstrap 95 % intervals over test drivers.
Per (method, seed) the trained model and its test metrics are kept under ``out/runs`` and
``out/models`` and reused by a later run with the same configuration, so a long run that
stops can be continued.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from atd3_sumo import __version__
from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.driver_population import PROTOCOLS
from atd3_sumo.envs.rollout import DriverModel, rollout
from atd3_sumo.evaluation.driver_protocols import (
    ProtocolConfig,
    RowScore,
    format_protocol_table,
    protocol_markdown,
    protocol_table,
    run_protocol,
)
from atd3_sumo.figures import plot_attention_over_time, plot_speed_traces
from atd3_sumo.interrupt import write_text_atomically
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import IDMParams
from atd3_sumo.policy_file import load_policy
from atd3_sumo.scoring import bootstrap_rmspe, driver_sums, score
from atd3_sumo.torch_threads import one_torch_thread
from atd3_sumo.training.closed_loop import (
    ClosedLoopConfig,
    WindowSource,
    population_recipe,
    train_closed_loop,
    window_source,
)
from atd3_sumo.training.driver_fit import DriverFitConfig
from atd3_sumo.training.idm_calibration import (
    CMAConfig,
    GAConfig,
    IDMDriver,
    calibrate_cma,
    calibrate_ga,
    calibrate_per_driver,
)
from atd3_sumo.training.supervised import SupervisedConfig, train_supervised
from atd3_sumo.training.td3 import TD3Config, train_td3

FINETUNE_TD3 = TD3Config.from_closed_loop()

IDM_METHODS = ("IDM", "IDM-CMA", "IDM-oracle")
METHODS = ("IDM", "IDM-CMA", "IDM-oracle", "ANN", "ANNRT", "RNN", "Attn", "Attn-CL", "DDPG",
           "DDPGRT", "ATD3-scratch", "ATD3", "ATD3-pop")
"""Table rows, in the paper's order; IDM-CMA, IDM-oracle, Attn-CL, ATD3 from Attn-CL and
ATD3-pop are ours, beside the paper's methods (its ATD3 is ATD3-scratch here)."""
CLOSED_LOOP_METHODS = ("Attn-CL", "ATD3-pop")
"""Methods trained by :func:`~atd3_sumo.training.closed_loop.train_closed_loop`."""
PAPER_RMSPE_PCT = {"IDM": 13.28, "ANN": 9.04, "ANNRT": 8.56, "RNN": 8.50, "Attn": 8.09,
                   "DDPG": 8.10, "DDPGRT": 7.82, "ATD3-scratch": 7.55}
"""Table 1 of Fu, Gao & Wu (NGSIM), RMSPE of speed, %; their ATD3 (TD3 from a random
actor) is our ATD3-scratch."""
FOLLOWNET = {"IDM": ("IDM", 54.97, None), "ANN": ("NN", 29.00, 3.46),
             "RNN": ("LSTM", 23.86, 17.30), "DDPG": ("DDPG", 46.93, None)}
"""FollowNet (Chen et al. 2023) on NGSIM, by our closest method: (their model, spacing MSE
m², collision rate ‰ or None where not reported)."""
SUPERVISED_ACTORS = {"ANN": ("mlp", 1), "ANNRT": ("mlp", HISTORY_STEPS),
                     "RNN": ("gru", HISTORY_STEPS), "Attn": ("attention", HISTORY_STEPS)}
"""Open-loop supervised methods: (actor architecture, observations read)."""
RL_ACTORS = {"DDPG": ("mlp", 1), "DDPGRT": ("mlp", HISTORY_STEPS),
             "ATD3-scratch": ("attention", HISTORY_STEPS)}
"""Methods trained by the TD3 code from a random actor: (architecture, observations read)."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """What the benchmark trains and on how much data; per-method configs derive from it."""

    methods: tuple[str, ...] = METHODS
    """Rows of the table, a subset of :data:`METHODS`."""
    seeds: int = 3
    """Seeds first_seed .. first_seed+seeds-1 per method; the table gives mean ± std."""
    first_seed: int = 0
    """First seed: separate processes can each run some seeds into one output directory,
    and a last run over all seeds then only collects them."""
    ga: GAConfig = field(default_factory=GAConfig)
    """IDM's genetic algorithm (its seed is replaced per run)."""
    cma: CMAConfig = field(default_factory=CMAConfig)
    """IDM-CMA's CMA-ES (its seed is replaced per run)."""
    supervised: SupervisedConfig = field(default_factory=SupervisedConfig)
    """Base of ANN, ANNRT, RNN, Attn: each replaces the actor's architecture and history."""
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)
    """Attn-CL (its seed is replaced per run)."""
    td3: TD3Config = field(default_factory=TD3Config)
    """Base of ATD3-scratch; DDPG and DDPGRT are its DDPG form with the MLP actor."""
    td3_from_closed_loop: TD3Config = field(default_factory=lambda: FINETUNE_TD3)
    """ATD3: TD3 from the same seed's Attn-CL actor (its seed is replaced per run)."""
    oracle_cma: CMAConfig = field(default_factory=lambda: CMAConfig(population=10,
                                                                    iterations=30))
    """IDM-oracle's CMA-ES, run once per test driver."""
    population: ClosedLoopConfig = field(default_factory=population_recipe)
    """ATD3-pop (its seed is replaced per run)."""
    protocols: ProtocolConfig = field(default_factory=ProtocolConfig)
    """ATD3-pop's three protocols (drivers.md)."""
    max_train_episodes: int | None = None
    """Use only the first this many training (and validation) episodes; None: all."""
    max_test_episodes: int | None = None
    """Score on only the first this many test episodes; None: all."""

    def __post_init__(self):
        unknown = set(self.methods) - set(METHODS)
        if unknown:
            raise ValueError(f"unknown methods {sorted(unknown)}; known: {list(METHODS)}")
        if self.seeds < 1 or self.first_seed < 0:
            raise ValueError("seeds must be at least 1 and first_seed at least 0")

    @classmethod
    def quick(cls, **overrides) -> BenchmarkConfig:
        """A smoke configuration: every method runs end to end in about a minute."""
        base = cls(
            seeds=1,
            ga=GAConfig(population=6, generations=2),
            cma=CMAConfig(population=6, iterations=2),
            oracle_cma=CMAConfig(population=6, iterations=2),
            supervised=SupervisedConfig(epochs=2, max_batches_per_epoch=5),
            closed_loop=ClosedLoopConfig(phases=((20, 2), (40, 1)), batch_size=8,
                                         all_rows=False, eval_every_updates=2),
            td3=TD3Config(epochs=2, cycles_per_epoch=3, env_batch=8, updates_per_cycle=2,
                          batch_size=16),
            td3_from_closed_loop=TD3Config(epochs=2, cycles_per_epoch=3, env_batch=8,
                                           updates_per_cycle=2, batch_size=16,
                                           critic_warmup_epochs=1, anchor_weight=1.0),
            population=population_recipe(phases=((20, 2),), batch_size=8, all_rows=False,
                                         eval_every_updates=2),
            protocols=ProtocolConfig(population_samples=2, fit=DriverFitConfig(iterations=2),
                                     idm_cma=CMAConfig(population=6, iterations=2)),
            max_train_episodes=8,
            max_test_episodes=4,
        )
        return replace(base, **overrides)


def method_config(config: BenchmarkConfig, method: str, seed: int):
    """The training configuration of one method and seed, derived from the base configs."""
    if method == "IDM":
        return replace(config.ga, seed=seed)
    if method == "IDM-CMA":
        return replace(config.cma, seed=seed)
    if method == "IDM-oracle":
        return replace(config.oracle_cma, seed=seed)
    if method == "Attn-CL":
        return replace(config.closed_loop, seed=seed)
    if method == "ATD3-pop":
        return replace(config.population, seed=seed)
    if method == "ATD3":  # the actor it starts from is Attn-CL's
        return replace(config.td3_from_closed_loop, seed=seed, actor=config.closed_loop.actor)
    if method in SUPERVISED_ACTORS:
        arch, history = SUPERVISED_ACTORS[method]
        actor = replace(config.supervised.actor, architecture=arch, history_steps=history)
        return replace(config.supervised, actor=actor, seed=seed)
    arch, history = RL_ACTORS[method]
    td3 = replace(config.td3, actor=replace(config.td3.actor, architecture=arch,
                                            history_steps=history), seed=seed)
    return td3 if method == "ATD3-scratch" else td3.as_ddpg()


def train_method(method: str, method_cfg, splits: tuple[EpisodeSet, EpisodeSet, EpisodeSet],
                 windows: WindowSource, start_from=None,
                 progress: bool = False) -> tuple[DriverModel, float, dict]:
    """Train one method: (driver model, training time s, JSON-able training record).

    ``windows`` feeds Attn-CL's rollouts; ``start_from`` is the policy ATD3 starts from.
    IDM-oracle is fitted on the test split itself (see the module docstring).
    """
    train, validation, test = splits
    start = time.perf_counter()
    if method == "IDM-oracle":
        driver, per_driver = calibrate_per_driver(test, method_cfg)
        return driver, time.perf_counter() - start, {
            "per_driver_params": {d: asdict(p) for d, p in per_driver.items()}}
    if method in IDM_METHODS:
        result = (calibrate_ga if method == "IDM" else calibrate_cma)(train, method_cfg)
        return result.driver, time.perf_counter() - start, result.to_json()
    if method in CLOSED_LOOP_METHODS:
        result = train_closed_loop(method_cfg, windows, train, validation, progress)
        record = {"history": result.history}
    elif method in SUPERVISED_ACTORS:
        result = train_supervised(method_cfg, train, validation, progress)
        record = {"history": result.history, "best_epoch": result.best_epoch}
    else:
        result = train_td3(method_cfg, train, validation, progress=progress,
                           init_policy=start_from)
        record = {"history": result.history}
    return result.policy, time.perf_counter() - start, record


def _config_json(method_cfg) -> dict:
    return json.loads(json.dumps(asdict(method_cfg), default=str))


def _idm_driver(method: str, record: dict, test: EpisodeSet) -> IDMDriver:
    """The calibrated IDM a run record holds (per test driver for the oracle)."""
    if method == "IDM-oracle":
        per = {d: IDMParams(**p) for d, p in record["per_driver_params"].items()}
        rows = np.stack([per[str(d)].as_array() for d in test.driver_id])
        return IDMDriver(IDMParams(*rows.T))
    return IDMDriver(IDMParams(**record["params"]))


def _without_protocols(cfg_json: dict) -> dict:
    return {k: v for k, v in cfg_json.items() if k != "protocols"}


def _protocols(driver, seed, config, splits, windows, out: Path, progress) -> list[dict]:
    """ATD3-pop's three protocols, beside IDM-CMA of the same seed."""
    idm = _run_one("IDM-CMA", seed, config, splits, windows, out, progress)[1].params
    return [r.to_json() for protocol in PROTOCOLS
            for r in run_protocol(protocol, driver, splits[2], idm, config.protocols)]


def _run_one(method, seed, config, splits, windows, out: Path, progress):
    """Train and score one (method, seed), or reuse what an earlier identical run left
    (same configuration, data and code version; a trained ATD3-pop whose protocol settings
    changed is scored again, not trained again). Returns (row, driver, driver sums)."""
    train, validation, test = splits
    method_cfg = method_config(config, method, seed)
    cfg_json = {"method": _config_json(method_cfg), "code_version": __version__}
    if method == "ATD3-pop":
        cfg_json["protocols"] = _config_json(config.protocols)
        cfg_json["idm_cma"] = _config_json(method_config(config, "IDM-CMA", seed))
    data_digest = hashlib.sha256("".join(s.digest() for s in splits).encode()).hexdigest()
    run_path = out / "runs" / f"{method}-seed{seed}.json"
    model_path = out / "models" / f"{method}-seed{seed}.pt"
    if run_path.is_file():
        old = json.loads(run_path.read_text())
        if (_without_protocols(old["config"]) == _without_protocols(cfg_json)
                and old["data_digest"] == data_digest):
            driver = (_idm_driver(method, old["record"], test) if method in IDM_METHODS
                      else load_policy(model_path))
            if old["config"] != cfg_json:
                old["record"]["protocols"] = _protocols(driver, seed, config, splits, windows,
                                                        out, progress)
                old["config"] = cfg_json
                write_text_atomically(run_path, json.dumps(old, indent=1, default=float))
            return old["row"], driver, old["driver_sums"]
    start_from = None
    if method == "ATD3":  # TD3 starts from this seed's Attn-CL actor
        start_from = _run_one("Attn-CL", seed, config, splits, windows, out, progress)[1]
    driver, train_time_s, record = train_method(method, method_cfg, splits, windows,
                                                start_from, progress)
    if method == "ATD3-pop":
        record["protocols"] = _protocols(driver, seed, config, splits, windows, out, progress)
    if method not in IDM_METHODS:
        driver.save(model_path)
    result = rollout(driver, test)
    metrics = score(result, test)
    sq_err, sq_obs = driver_sums(result.speed_mps, test.speed_mps[:, HISTORY_STEPS:],
                                 test.driver_id)
    drivers = np.unique(test.driver_id)
    site_of = {d: s for d, s in zip(test.driver_id, test.site, strict=True)}
    sums = {"drivers": drivers.tolist(), "site": [site_of[d] for d in drivers],
            "sq_err": sq_err.tolist(), "sq_obs": sq_obs.tolist()}
    row = {
        "method": method, "seed": seed, "rmspe_pct": 100 * metrics.rmspe,
        **{f"rmspe_pct_{site}": 100 * score(result.subset(test.site == site),
                                            test.subset(test.site == site)).rmspe
           for site in np.unique(test.site)},
        "spacing_rmse_m": metrics.spacing_rmse_m, "spacing_mse_m2": metrics.spacing_mse_m2,
        "collision_rate_permille": 1000 * metrics.collisions / metrics.episodes,
        "collisions": metrics.collisions, "test_episodes": metrics.episodes,
        "test_drivers": metrics.drivers, "train_time_s": train_time_s,
    }
    write_text_atomically(run_path, json.dumps(
        {"row": row, "config": cfg_json, "data_digest": data_digest, "driver_sums": sums,
         "record": record}, indent=1, default=float))
    return row, driver, sums


def protocol_rows(config: BenchmarkConfig, out: Path) -> list[RowScore]:
    """ATD3-pop's protocol rows of every seed of ``config``, each row joined over seeds."""
    joined: dict[tuple[str, str], RowScore] = {}
    for seed in range(config.first_seed, config.first_seed + config.seeds):
        record = json.loads((out / "runs" / f"ATD3-pop-seed{seed}.json").read_text())["record"]
        for r in map(RowScore.from_json, record["protocols"]):
            key = (r.protocol, r.model)
            joined[key] = joined[key].join(r) if key in joined else r
    return list(joined.values())


def rmspe_intervals(sums: list[dict]) -> dict[str, tuple[float, float]]:
    """Bootstrap 95 % intervals (%) of one method's mean-over-seeds RMSPE, pooled and per
    site, resampling test drivers (:func:`~atd3_sumo.scoring.bootstrap_rmspe`)."""
    site = np.array(sums[0]["site"])
    err = np.array([s["sq_err"] for s in sums])
    obs = np.array(sums[0]["sq_obs"])
    out = {"all": bootstrap_rmspe(err, obs)}
    for name in np.unique(site):
        here = site == name
        out[str(name)] = bootstrap_rmspe(err[:, here], obs[here])
    return {k: (100 * lo, 100 * hi) for k, (lo, hi) in out.items()}


def summarise(runs: pd.DataFrame,
              intervals: dict[str, dict[str, tuple[float, float]]] | None = None) -> pd.DataFrame:
    """One row per method: means over seeds (std of the pooled RMSPE), per-site RMSPE and its
    ratio to IDM-CMA on the same site, bootstrap intervals (:func:`rmspe_intervals`), beside
    the published numbers."""
    g = runs.groupby("method", sort=False)
    sites = sorted(c.removeprefix("rmspe_pct_") for c in runs.columns
                   if c.startswith("rmspe_pct_"))
    table = pd.DataFrame({
        "rmspe_pct_mean": g.rmspe_pct.mean(),
        "rmspe_pct_std": g.rmspe_pct.std(ddof=1),
        **{f"rmspe_pct_{site}": g[f"rmspe_pct_{site}"].mean() for site in sites},
        "spacing_rmse_m": g.spacing_rmse_m.mean(),
        "spacing_mse_m2": g.spacing_mse_m2.mean(),
        "collision_rate_permille": g.collision_rate_permille.mean(),
        "collisions_max": g.collisions.max(),
        "train_time_s": g.train_time_s.mean(),
        "seeds": g.seed.count(),
    })
    for site in sites:
        idm = table[f"rmspe_pct_{site}"].get("IDM-CMA", np.nan)
        table[f"x_idm_cma_{site}"] = table[f"rmspe_pct_{site}"] / idm
    for key in ("all", *sites):
        for end, col in ((0, "lo"), (1, "hi")):
            table[f"ci95_{col}_{key}"] = [
                (intervals or {}).get(m, {}).get(key, (np.nan, np.nan))[end] for m in table.index]
    follownet = [FOLLOWNET.get(m, ("", np.nan, None)) for m in table.index]
    table["paper_rmspe_pct"] = [PAPER_RMSPE_PCT.get(m, np.nan) for m in table.index]
    table["follownet_model"] = [f[0] for f in follownet]
    table["follownet_spacing_mse_m2"] = [f[1] for f in follownet]
    table["follownet_collision_rate_permille"] = [np.nan if f[2] is None else f[2]
                                                  for f in follownet]
    return table.reset_index()


def _fmt(x, digits=2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"


def _ci(r: dict, key: str) -> str:
    lo, hi = r[f"ci95_lo_{key}"], r[f"ci95_hi_{key}"]
    return "" if np.isnan(lo) else f" [{lo:.2f}, {hi:.2f}]"


def table_markdown(table: pd.DataFrame, header: str) -> str:
    """Table 1 as Markdown (ours beside the paper's RMSPE and FollowNet's spacing and
    collisions), then the per-site table with each method's ratio to IDM-CMA."""
    lines = [header, "",
             "| Method | RMSPE % (mean ± std over seeds) [95 % CI over drivers] | RMSPE % "
             "(paper) | spacing RMSE, m | spacing MSE, m² | FollowNet MSE, m² | collisions, ‰ "
             "| FollowNet collisions, ‰ | training time, s | seeds |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    records = table.to_dict("records")
    for r in records:
        follownet = (f"{_fmt(r['follownet_spacing_mse_m2'])} ({r['follownet_model']})"
                     if r["follownet_model"] else "")
        lines.append(
            f"| {r['method']} | {_fmt(r['rmspe_pct_mean'])} ± {_fmt(r['rmspe_pct_std'])}"
            f"{_ci(r, 'all')} | {_fmt(r['paper_rmspe_pct'])} | {_fmt(r['spacing_rmse_m'])} "
            f"| {_fmt(r['spacing_mse_m2'])} | {follownet} "
            f"| {_fmt(r['collision_rate_permille'], 1)} "
            f"| {_fmt(r['follownet_collision_rate_permille']) if r['follownet_model'] else ''} "
            f"| {_fmt(r['train_time_s'], 0)} | {r['seeds']} |")
    sites = [c.removeprefix("x_idm_cma_") for c in table.columns if c.startswith("x_idm_cma_")]
    lines += ["", "Per site, mean over seeds [95 % CI over drivers], and the ratio to IDM-CMA "
              "on the same site:", "",
              "| Method | " + " | ".join(f"{s} RMSPE % | ×IDM-CMA" for s in sites) + " |",
              "|---|" + "---|---|" * len(sites)]
    for r in records:
        cells = [f"{_fmt(r[f'rmspe_pct_{s}'])}{_ci(r, s)} | {_fmt(r[f'x_idm_cma_{s}'])}"
                 for s in sites]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def showcase_episode(test: EpisodeSet, history: int = HISTORY_STEPS) -> int:
    """The test episode whose leader brakes hardest: ΔV falls most within 1 s (cf. Fig. 6)."""
    dv = test.dv_mps[:, history:]
    drop = dv[:, history:] - dv[:, :-history]
    return int(np.argmin(drop.min(axis=1)))


def write_figures(drivers: dict[str, DriverModel], test: EpisodeSet, out: Path,
                  history: int = HISTORY_STEPS) -> list[Path]:
    """Fig. 4 (speed of one test driver, every model) and Figs. 5-6 (β over time above that
    driver's observations) for the attention model, ATD3 if trained, else Attn."""
    i = showcase_episode(test, history)
    episode = test.subset([i])
    runs = {name: rollout(d, episode, history) for name, d in drivers.items()}
    steps = episode.n_steps - history
    time_s = np.arange(1, steps + 1) * episode.dt_s
    who = f"test driver {episode.driver_id[0]}\n(episode {episode.episode_id[0]})"
    paths = [plot_speed_traces(out / "fig4_speed.png", time_s, episode.speed_mps[0, history:],
                               {n: r.speed_mps[0] for n, r in runs.items()},
                               f"Closed-loop speed of {who}")]
    attn = next((n for n in ("ATD3", "Attn") if n in runs and runs[n].attention is not None),
                None)
    if attn is not None:
        r = runs[attn]
        observed = np.stack([episode.speed_mps[0], episode.dv_mps[0], episode.gap_m[0]], -1)
        paths.append(plot_attention_over_time(
            out / "fig5_6_attention.png", time_s, r.attention[0], r.states[0, :, -1],
            observed[history - 1 : -1], f"{attn}: attention β at every decision, {who}"))
    return paths


def run_benchmark(config: BenchmarkConfig, train: EpisodeSet, validation: EpisodeSet,
                  test: EpisodeSet, out: str | Path, progress: bool = True,
                  cache_dir: Path | None = None) -> pd.DataFrame:
    """Train and score every method and seed; write runs.csv, table1.csv, table1.md, figures.

    ``cache_dir``: the prepared cache the splits came from (Attn-CL's windows of every
    recorded row are cut from its sources)."""
    out = Path(out)
    n_train, n_test = config.max_train_episodes, config.max_test_episodes
    splits = (train.subset(np.arange(min(len(train), n_train or len(train)))),
              validation.subset(np.arange(min(len(validation), n_train or len(validation)))),
              test.subset(np.arange(min(len(test), n_test or len(test)))))
    windows = window_source(config.closed_loop, splits[0], cache_dir)
    rows, first_seed_drivers, sums = [], {}, {}
    start = time.perf_counter()
    with one_torch_thread():
        for method in config.methods:
            for seed in range(config.first_seed, config.first_seed + config.seeds):
                row, driver, run_sums = _run_one(method, seed, config, splits, windows, out,
                                                 progress)
                rows.append(row)
                sums.setdefault(method, []).append(run_sums)
                if seed == config.first_seed and method != "IDM-oracle":
                    first_seed_drivers[method] = driver  # (the oracle is bound to test rows)
                if progress:
                    print(f"{method} seed {seed}: test RMSPE {row['rmspe_pct']:.2f} %, "
                          f"collisions {row['collisions']}/{row['test_episodes']}, "
                          f"trained in {row['train_time_s']:.0f} s", flush=True)
        runs = pd.DataFrame(rows)
        table = summarise(runs, {m: rmspe_intervals(v) for m, v in sums.items()})
        write_text_atomically(out / "runs.csv", runs.to_csv(index=False))
        write_text_atomically(out / "table1.csv", table.to_csv(index=False))
        header = (f"Closed-loop results on {len(splits[2])} test episodes "
                  f"({len(np.unique(splits[2].driver_id))} drivers); "
                  f"trained on {len(splits[0])} episodes, selected on "
                  f"{len(splits[1])}; {config.seeds} seed(s); training time of all runs "
                  f"{runs.train_time_s.sum():.0f} s (this invocation: "
                  f"{time.perf_counter() - start:.0f} s, reused runs included).")
        write_text_atomically(out / "table1.md", table_markdown(table, header))
        if "ATD3-pop" in config.methods:
            drivers = protocol_table(protocol_rows(config, out))
            write_text_atomically(out / "drivers.json", json.dumps(drivers, indent=1))
            write_text_atomically(out / "drivers.md", protocol_markdown(drivers, (
                f"ATD3-pop under the three driver protocols, {config.seeds} seed(s) "
                f"(± the spread over seeds, over seeds × {config.protocols.population_samples}"
                " draws for z drawn; personal: the first "
                f"{config.protocols.observe_s:g} s observed, the rest scored).")))
            if progress:
                print(format_protocol_table(drivers, "seeds"), flush=True)
        write_figures(first_seed_drivers, splits[2], out)
    return table
