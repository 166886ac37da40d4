"""IDM as a driver model, calibrated on training drivers by closed-loop speed error.

The fitness of a parameter vector is the pooled closed-loop RMSPE of speed (paper Eq. 16)
over every training episode, the same number :func:`atd3_sumo.scoring.evaluate`
reports. A whole population is scored in one batched replay: the episodes are tiled once per
candidate and each replayed row carries its own candidate's parameters.

Two optimisers search the same box (:data:`IDM_BOUNDS`) in coordinates scaled to [0, 1]:
a real-coded genetic algorithm (DEAP: tournament selection, simulated binary crossover,
polynomial mutation, (mu + lambda) survival), the paper's choice, and CMA-ES (``cma``),
reported beside it as the stronger optimiser.
"""

from __future__ import annotations

import hashlib
import json
import random
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import cma
import numpy as np
from deap import algorithms, base, creator, tools

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.envs.rollout import rollout
from atd3_sumo.interrupt import write_text_atomically
from atd3_sumo.observation import HISTORY_STEPS
from atd3_sumo.physics import IDMParams, idm_accel

IDM_BOUNDS: dict[str, tuple[float, float]] = {
    "desired_speed_mps": (5.0, 40.0),
    "time_headway_s": (0.1, 4.0),
    "min_gap_m": (0.1, 8.0),
    "max_accel_mps2": (0.1, 5.0),
    "comfort_decel_mps2": (0.1, 6.0),
    "delta": (1.0, 10.0),
}
"""Search box of each IDM parameter, in IDMParams field order (the usual calibration ranges,
e.g. Zhu et al. 2018, with v0 capped near the 65 mph limit)."""
_LOW = np.array([b[0] for b in IDM_BOUNDS.values()])
_HIGH = np.array([b[1] for b in IDM_BOUNDS.values()])
assert tuple(IDM_BOUNDS) == tuple(f.name for f in fields(IDMParams))

MAX_ROWS_PER_REPLAY = 12_000
"""Replayed rows (episodes x candidates) per batched rollout; bounds memory at ~0.3 GB."""


class IDMDriver:
    """A :data:`~atd3_sumo.scoring.DriverModel`: IDM on the newest observation.

    ``params`` may hold one value per state row (arrays of shape (B,)) to drive a batch in
    which every row has its own parameters.
    """

    def __init__(self, params: IDMParams):
        self.params = params

    def __call__(self, states: np.ndarray) -> np.ndarray:
        obs = np.asarray(states, dtype=np.float64)[:, -1]
        return idm_accel(obs[:, 0], obs[:, 1], obs[:, 2], self.params)


def params_from_unit(u: np.ndarray) -> IDMParams:
    """IDM parameters from coordinates in [0, 1]^6 (clipped into the box)."""
    x = _LOW + np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0) * (_HIGH - _LOW)
    return IDMParams(*(float(v) for v in x))


def unit_from_params(params: IDMParams) -> np.ndarray:
    """Inverse of :func:`params_from_unit` (clipped into the box)."""
    return np.clip((params.as_array() - _LOW) / (_HIGH - _LOW), 0.0, 1.0)


def population_rmspe(unit_population: np.ndarray, episodes: EpisodeSet,
                     history: int = HISTORY_STEPS) -> np.ndarray:
    """Pooled closed-loop RMSPE (fraction) of each candidate (P, 6) in [0, 1] coordinates."""
    unit_population = np.atleast_2d(unit_population)
    n = len(episodes)
    per_replay = max(1, MAX_ROWS_PER_REPLAY // n)
    obs_speed = np.asarray(episodes.speed_mps, dtype=np.float64)[:, history:]
    den = float(np.sum(obs_speed**2))
    out = []
    for start in range(0, len(unit_population), per_replay):
        chunk = unit_population[start : start + per_replay]
        p = len(chunk)
        x = _LOW + np.clip(chunk, 0.0, 1.0) * (_HIGH - _LOW)  # (p, 6)
        driver = IDMDriver(IDMParams(*np.repeat(x, n, axis=0).T))  # candidate-major rows
        sim = rollout(driver, episodes.subset(np.tile(np.arange(n), p)), history).speed_mps
        err = (sim - np.tile(obs_speed, (p, 1))) ** 2
        out.append(np.sqrt(err.reshape(p, -1).sum(axis=1) / den))
    return np.concatenate(out)


@dataclass(frozen=True)
class GAConfig:
    """Real-coded genetic algorithm (DEAP) over the scaled IDM box."""

    population: int = 40
    """Individuals kept each generation (mu); as many offspring are bred (lambda)."""
    generations: int = 40
    """Generations after the initial population."""
    crossover_prob: float = 0.7
    """Probability that an offspring comes from crossover."""
    mutation_prob: float = 0.3
    """Probability that an offspring comes from mutation (the rest are copies)."""
    crossover_eta: float = 15.0
    """SBX crowding degree: larger keeps children closer to their parents."""
    mutation_eta: float = 20.0
    """Polynomial mutation crowding degree."""
    gene_mutation_prob: float = 1.0 / len(IDM_BOUNDS)
    """Probability that a mutation changes any one parameter."""
    tournament_size: int = 3
    """Contestants per tournament selection."""
    seed: int = 0
    """Seeds the initial population and every random operator."""


@dataclass(frozen=True)
class CMAConfig:
    """CMA-ES (``cma``) over the scaled IDM box, started from the default IDM."""

    population: int = 16
    """Candidates per iteration."""
    iterations: int = 60
    """Iterations (ask/tell rounds)."""
    sigma0: float = 0.25
    """Initial step size in scaled coordinates (the box is [0, 1] in each parameter)."""
    seed: int = 0
    """Seed of CMA-ES's sampler (0 would mean 'random' to cma, so 1 is added)."""


@dataclass(frozen=True)
class CalibrationResult:
    """A calibrated IDM and how the search went."""

    params: IDMParams
    """Best parameters found."""
    rmspe: float
    """Their pooled closed-loop RMSPE on the calibration episodes, fraction."""
    initial_best_rmspe: float
    """Best RMSPE in the initial population (GA) or of the start point (CMA-ES), fraction."""
    history: list[float]
    """Best RMSPE so far after each generation / iteration, fraction."""
    evaluations: int
    """Candidates scored."""
    time_s: float
    """Wall-clock time of the search, s."""
    method: str
    """'ga' or 'cma-es'."""

    @property
    def driver(self) -> IDMDriver:
        """The calibrated IDM as a driver model."""
        return IDMDriver(self.params)

    def to_json(self) -> dict:
        """JSON-able summary: parameters with units in their names, and the search record."""
        return {
            "method": self.method,
            "params": {f.name: getattr(self.params, f.name) for f in fields(self.params)},
            "bounds": {k: list(v) for k, v in IDM_BOUNDS.items()},
            "rmspe": self.rmspe,
            "initial_best_rmspe": self.initial_best_rmspe,
            "history": self.history,
            "evaluations": self.evaluations,
            "time_s": self.time_s,
        }


if not hasattr(creator, "IDMFitness"):  # DEAP registers classes globally, once per process
    creator.create("IDMFitness", base.Fitness, weights=(-1.0,))
    creator.create("IDMIndividual", list, fitness=creator.IDMFitness)


def calibrate_ga(episodes: EpisodeSet, config: GAConfig = GAConfig(),
                 history: int = HISTORY_STEPS) -> CalibrationResult:
    """Calibrate IDM with the genetic algorithm; minimises pooled closed-loop RMSPE."""
    start = time.perf_counter()
    random.seed(config.seed)  # DEAP's operators draw from the global `random`
    n_genes = len(IDM_BOUNDS)
    toolbox = base.Toolbox()
    toolbox.register("mate", tools.cxSimulatedBinaryBounded, eta=config.crossover_eta,
                     low=0.0, up=1.0)
    toolbox.register("mutate", tools.mutPolynomialBounded, eta=config.mutation_eta, low=0.0,
                     up=1.0, indpb=config.gene_mutation_prob)
    toolbox.register("select", tools.selTournament, tournsize=config.tournament_size)
    evaluations = 0

    def assess(individuals):
        nonlocal evaluations
        todo = [ind for ind in individuals if not ind.fitness.valid]
        if todo:
            for ind, f in zip(todo, population_rmspe(np.array(todo), episodes, history),
                            strict=True):
                ind.fitness.values = (float(f),)
            evaluations += len(todo)

    population = [creator.IDMIndividual(random.random() for _ in range(n_genes))
                  for _ in range(config.population)]
    assess(population)
    best = tools.HallOfFame(1)
    best.update(population)
    initial_best = best[0].fitness.values[0]
    trace = []
    for _ in range(config.generations):
        offspring = algorithms.varOr(population, toolbox, config.population,
                                     config.crossover_prob, config.mutation_prob)
        assess(offspring)
        best.update(offspring)
        population = toolbox.select(population + offspring, config.population)
        trace.append(best[0].fitness.values[0])
    return CalibrationResult(params_from_unit(best[0]), best[0].fitness.values[0], initial_best,
                             trace, evaluations, time.perf_counter() - start, "ga")


def calibrate_cma(episodes: EpisodeSet, config: CMAConfig = CMAConfig(),
                  history: int = HISTORY_STEPS,
                  start_from: IDMParams | None = None) -> CalibrationResult:
    """Calibrate IDM with CMA-ES from ``start_from`` (default: the default IDM); minimises
    pooled closed-loop RMSPE."""
    start = time.perf_counter()
    x0 = unit_from_params(start_from or IDMParams())
    initial = float(population_rmspe(x0, episodes, history)[0])
    es = cma.CMAEvolutionStrategy(x0, config.sigma0, {
        "bounds": [0.0, 1.0], "popsize": config.population, "seed": config.seed + 1,
        "maxiter": config.iterations, "verbose": -9,
    })
    best_x, best_f, trace = x0, initial, []
    while not es.stop():
        candidates = es.ask()
        f = population_rmspe(np.array(candidates), episodes, history)
        es.tell(candidates, f.tolist())
        if f.min() < best_f:
            best_x, best_f = np.asarray(candidates[int(f.argmin())]), float(f.min())
        trace.append(best_f)
    return CalibrationResult(params_from_unit(best_x), best_f, initial, trace,
                             int(es.countevals), time.perf_counter() - start, "cma-es")


def calibrate_cma_cached(episodes: EpisodeSet, cache_dir: str | Path,
                         config: CMAConfig = CMAConfig(),
                         history: int = HISTORY_STEPS) -> IDMParams:
    """:func:`calibrate_cma`'s parameters, kept in ``cache_dir`` under a name that holds the
    episodes' digest and the search settings, so the same calibration runs once."""
    key = hashlib.sha256(json.dumps([episodes.digest(), asdict(config), history]).encode())
    path = Path(cache_dir) / f"idm_cma-{key.hexdigest()[:16]}.json"
    if path.is_file():
        return IDMParams(**json.loads(path.read_text())["params"])
    result = calibrate_cma(episodes, config, history)
    write_text_atomically(path, json.dumps(result.to_json(), indent=1))
    return result.params


def calibrate_per_driver(episodes: EpisodeSet, config: CMAConfig = CMAConfig(),
                         history: int = HISTORY_STEPS) -> tuple[IDMDriver, dict[str, IDMParams]]:
    """The per-driver oracle: IDM calibrated by CMA-ES on each driver's own episodes.

    No deployable model can be this: it is fitted on the very data it is scored on. It shows
    how much of a shared model's error is heterogeneity between drivers. Returns a driver
    model for ``episodes`` in their order (one parameter set per episode row) and the
    parameters per driver id.
    """
    per_driver = {str(d): calibrate_cma(episodes.subset(episodes.driver_id == d), config,
                                        history).params
                  for d in np.unique(episodes.driver_id)}
    rows = np.stack([per_driver[str(d)].as_array() for d in episodes.driver_id])
    return IDMDriver(IDMParams(*rows.T)), per_driver
