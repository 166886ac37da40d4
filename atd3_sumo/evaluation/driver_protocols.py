"""How much a model knows of who drives: the population, personal and oracle protocols.

Every protocol scores closed-loop rollouts (only the leader replayed) and puts each model
beside IDMs that know as much of the driver, on exactly the same scored steps:

- ``population`` (today's protocol: 10 observed rows, then 400 simulated): nothing is known
  of the driver. The driver-conditioned actor drives as the prior mean (z = 0), and, as a
  spread, as drivers drawn from the population (each episode gets a training driver's z;
  ``population_samples`` draws); beside IDM-CMA, calibrated on the training drivers.
- ``personal``: the first ``observe_s`` of each episode are observed; z is fitted on them
  (:func:`~atd3_sumo.training.driver_fit.fit_driver_vectors`) and the rest of the episode
  is scored, from the last T observed rows on. Beside IDM-CMA, and "IDM personal": IDM
  calibrated by CMA-ES on that episode's same observed seconds, starting from IDM-CMA (the
  population's IDM, as z starts from the population's prior mean), a deployable per-driver
  IDM.
- ``oracle``: z fitted per driver on the scored episodes themselves, beside IDM-oracle
  (IDM calibrated per test driver on them): how much of real drivers each can express.

Intervals resample test drivers (:func:`~atd3_sumo.scoring.bootstrap_rmspe`); with several
runs (seeds, draws) a row's RMSPE is their mean, and the resampled drivers are the same for
every run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atd3_sumo.data.episode_set import EpisodeSet
from atd3_sumo.driver_population import PROTOCOLS
from atd3_sumo.envs.rollout import DriverModel, rollout
from atd3_sumo.observation import warmup_steps
from atd3_sumo.physics import IDMParams
from atd3_sumo.policy_file import Policy
from atd3_sumo.scoring import bootstrap_rmspe, driver_sums
from atd3_sumo.training.driver_fit import DriverFitConfig, fit_driver_vectors
from atd3_sumo.training.idm_calibration import CMAConfig, IDMDriver, calibrate_cma


@dataclass(frozen=True)
class ProtocolConfig:
    """Settings of the three protocols."""

    observe_s: float = 10.0
    """personal: seconds observed at the start of each episode (10 s = 100 rows)."""
    population_samples: int = 10
    """population: draws of a training driver per episode, for the spread over drivers."""
    fit: DriverFitConfig = field(default_factory=DriverFitConfig)
    """personal: the gradient fit of z (its prior chosen on the validation drivers)."""
    oracle_fit: DriverFitConfig = field(default_factory=lambda: DriverFitConfig(
        iterations=60, prior_weight=1e-4))
    """oracle: the gradient fit of z, near the training prior's weight and with more steps,
    since it measures how much of a driver the population can express, not what a few
    seconds tell (with the personal fit's prior 0.03 and 30 steps it reached 0.83× / 0.75×
    IDM-CMA on I-80 / US-101, against 0.73× / 0.66× like this; 3 seeds)."""
    idm_cma: CMAConfig = field(default_factory=lambda: CMAConfig(population=10, iterations=30))
    """CMA-ES of IDM personal (per episode) and IDM-oracle (per driver)."""
    seed: int = 0
    """Seeds the population draws and the CMA-ES searches."""

    def __post_init__(self):
        if self.observe_s <= 0 or self.population_samples < 1:
            raise ValueError("observe_s must be positive and population_samples at least 1")


@dataclass(frozen=True)
class RowScore:
    """One model's closed-loop errors per test driver, over one or more runs."""

    protocol: str
    """'population', 'personal' or 'oracle'."""
    model: str
    """What drove, e.g. 'IDM personal'."""
    drivers: tuple[str, ...]
    """Test driver ids, sorted."""
    site: tuple[str, ...]
    """Each driver's site."""
    sq_err: np.ndarray
    """Σ(V_sim - V_obs)² per run and driver, (R, D), m²/s²."""
    sq_obs: np.ndarray
    """Σ V_obs² per driver over the scored steps, (D,), m²/s²."""
    collisions: int
    """Episodes with a collision, summed over runs."""
    episodes: int
    """Episodes scored per run."""
    scored_steps: int
    """Simulated (scored) steps per episode."""

    def join(self, other: RowScore) -> RowScore:
        """This row and another's runs (another seed) as one row."""
        if (other.drivers, other.protocol, other.model) != (self.drivers, self.protocol,
                                                            self.model):
            raise ValueError("rows of other drivers or models cannot be joined")
        return RowScore(self.protocol, self.model, self.drivers, self.site,
                        np.concatenate([self.sq_err, other.sq_err]), self.sq_obs,
                        self.collisions + other.collisions, self.episodes, self.scored_steps)

    def runs_rmspe(self, site: str | None = None) -> np.ndarray:
        """Pooled RMSPE of each run (fraction), over one site's drivers or all, (R,)."""
        here = self._where(site)
        return np.sqrt(self.sq_err[:, here].sum(1) / self.sq_obs[here].sum())

    def rmspe_ci95(self, site: str | None = None) -> tuple[float, float]:
        """95 % interval of the mean-over-runs RMSPE, resampling drivers."""
        here = self._where(site)
        return bootstrap_rmspe(self.sq_err[:, here], self.sq_obs[here])

    def _where(self, site):
        site_arr = np.asarray(self.site)
        return np.ones(len(site_arr), bool) if site is None else site_arr == site

    def to_json(self) -> dict:
        """Plain lists, to be read back by :meth:`from_json`."""
        return {"protocol": self.protocol, "model": self.model, "drivers": list(self.drivers),
                "site": list(self.site), "sq_err": self.sq_err.tolist(),
                "sq_obs": self.sq_obs.tolist(), "collisions": self.collisions,
                "episodes": self.episodes, "scored_steps": self.scored_steps}

    @classmethod
    def from_json(cls, d: dict) -> RowScore:
        """Inverse of :meth:`to_json`."""
        return cls(d["protocol"], d["model"], tuple(d["drivers"]), tuple(d["site"]),
                   np.asarray(d["sq_err"], float), np.asarray(d["sq_obs"], float),
                   int(d["collisions"]), int(d["episodes"]), int(d["scored_steps"]))


def score_runs(protocol: str, model: str, models: list[DriverModel], episodes: EpisodeSet,
               history: int) -> RowScore:
    """Roll out each model (one run each) on the episodes and keep the per-driver sums."""
    errs, collisions = [], 0
    for m in models:
        result = rollout(m, episodes, history)
        err, obs = driver_sums(result.speed_mps, episodes.speed_mps[:, history:],
                               episodes.driver_id)
        errs.append(err)
        collisions += int(result.collided.sum())
    drivers = np.unique(episodes.driver_id)
    site_of = dict(zip(episodes.driver_id, episodes.site, strict=True))
    return RowScore(protocol, model, tuple(drivers.tolist()),
                    tuple(str(site_of[d]) for d in drivers), np.stack(errs), obs, collisions,
                    len(episodes), episodes.n_steps - history)


def _per_row(z_of: dict[str, np.ndarray], keys: np.ndarray) -> np.ndarray:
    return np.stack([z_of[str(k)] for k in keys])


def population_protocol(policy: Policy, test: EpisodeSet, idm_cma: IDMParams,
                        config: ProtocolConfig = ProtocolConfig(),
                        name: str = "ATD3-pop") -> list[RowScore]:
    """IDM-CMA, the policy as the unknown driver, and (driver-conditioned policies) the
    policy as drivers drawn from its population."""
    T = warmup_steps(policy.history_steps)
    rows = [score_runs("population", "IDM-CMA", [IDMDriver(idm_cma)], test, T),
            score_runs("population", f"{name}, z = prior mean" if policy.driver_dim else name,
                       [policy], test, T)]
    if policy.drivers is not None:
        rng = np.random.default_rng(config.seed)
        draws = [policy.as_drivers(policy.drivers.sample(rng, len(test)))
                 for _ in range(config.population_samples)]
        rows.append(score_runs("population", f"{name}, z drawn from the population", draws,
                               test, T))
    return rows


def personal_protocol(policy: Policy, test: EpisodeSet, idm_cma: IDMParams,
                      config: ProtocolConfig = ProtocolConfig(),
                      name: str = "ATD3-pop") -> list[RowScore]:
    """z and IDM fitted on each episode's first ``observe_s``, scored on the rest."""
    T = warmup_steps(policy.history_steps)
    observe = int(round(config.observe_s / test.dt_s))
    if not T < observe <= test.n_steps - 1:
        raise ValueError(f"--observe-s {config.observe_s:g} gives {observe} observed rows: "
                         f"it must be more than the {T} warm-up rows and leave a step of the "
                         f"{test.n_steps}-row episodes to score")
    observed, scored = test.steps(0, observe), test.steps(observe - T)
    z = fit_driver_vectors(policy, observed, test.episode_id, config.fit)
    personal_idm = [calibrate_cma(observed.subset([i]), config.idm_cma, T, idm_cma).params
                    for i in range(len(test))]
    idm_rows = IDMDriver(IDMParams(*np.stack([p.as_array() for p in personal_idm]).T))
    return [score_runs("personal", "IDM-CMA", [IDMDriver(idm_cma)], scored, T),
            score_runs("personal", "IDM personal", [idm_rows], scored, T),
            score_runs("personal", f"{name}, z personal",
                       [policy.as_drivers(_per_row(z, test.episode_id))], scored, T)]


def oracle_protocol(policy: Policy, test: EpisodeSet, config: ProtocolConfig = ProtocolConfig(),
                    name: str = "ATD3-pop") -> list[RowScore]:
    """z and IDM fitted per test driver on the scored episodes themselves."""
    T = warmup_steps(policy.history_steps)
    z = fit_driver_vectors(policy, test, test.driver_id, config.oracle_fit)
    per_driver = {d: calibrate_cma(test.subset(test.driver_id == d), config.idm_cma, T).params
                  for d in np.unique(test.driver_id)}
    idm_rows = IDMDriver(IDMParams(*np.stack([per_driver[d].as_array()
                                              for d in test.driver_id]).T))
    return [score_runs("oracle", "IDM-oracle", [idm_rows], test, T),
            score_runs("oracle", f"{name}, z oracle",
                       [policy.as_drivers(_per_row(z, test.driver_id))], test, T)]


def run_protocol(protocol: str, policy: Policy, test: EpisodeSet, idm_cma: IDMParams,
                 config: ProtocolConfig = ProtocolConfig(),
                 name: str = "ATD3-pop") -> list[RowScore]:
    """One protocol's rows; personal and oracle need a driver-conditioned policy."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {list(PROTOCOLS)}")
    if protocol != "population" and not policy.driver_dim:
        raise ValueError(f"the {protocol} protocol fits a driver vector z, and this policy "
                         "is not driver-conditioned (architecture "
                         f"{policy.spec.architecture!r}): use --driver population")
    if protocol == "population":
        return population_protocol(policy, test, idm_cma, config, name)
    if protocol == "personal":
        return personal_protocol(policy, test, idm_cma, config, name)
    return oracle_protocol(policy, test, config, name)


def protocol_table(rows: list[RowScore]) -> list[dict]:
    """Per row and site (and all): RMSPE % (mean over runs), its spread over runs, the 95 %
    interval over drivers, and the ratio to IDM-CMA on the same protocol's steps."""
    base = {r.protocol: r for r in rows if r.model == "IDM-CMA"}
    out = []
    for r in rows:
        entry = {"protocol": r.protocol, "model": r.model, "runs": int(r.sq_err.shape[0]),
                 "episodes": r.episodes, "scored_steps": r.scored_steps,
                 "drivers": len(r.drivers), "collisions": r.collisions, "sites": {}}
        for site in (*sorted(set(r.site)), None):
            runs = 100 * r.runs_rmspe(site)
            lo, hi = r.rmspe_ci95(site)
            ref = base.get(r.protocol, base.get("population"))
            ratio = (float(runs.mean() / (100 * ref.runs_rmspe(site).mean()))
                     if ref is not None and ref.drivers == r.drivers else None)
            entry["sites"]["all" if site is None else site] = {
                "rmspe_pct": float(runs.mean()),
                "rmspe_pct_sd_runs": float(runs.std(ddof=1)) if len(runs) > 1 else 0.0,
                "ci95_pct": [100 * lo, 100 * hi], "x_idm_cma": ratio}
        out.append(entry)
    return out


def _cell(entry: dict, site: str, spread_sep: str) -> tuple[str, str]:
    """(RMSPE % [± spread over runs] [95 % CI], ratio to IDM-CMA) of one row at one site."""
    c = entry["sites"][site]
    spread = f"{spread_sep}{c['rmspe_pct_sd_runs']:.2f}" if entry["runs"] > 1 else ""
    value = f"{c['rmspe_pct']:.2f}{spread} [{c['ci95_pct'][0]:.2f}, {c['ci95_pct'][1]:.2f}]"
    return value, "" if c["x_idm_cma"] is None else f"{c['x_idm_cma']:.2f}"


def format_protocol_table(table: list[dict], runs_label: str = "runs") -> str:
    """The table as aligned text (the CLI's) with one column pair per site."""
    sites = [s for s in table[0]["sites"] if s != "all"] + ["all"]
    head = f"{'protocol':<11}{'model':<38}" + "".join(
        f"{s + ' RMSPE %':>28}{'xIDM-CMA':>9}" for s in sites) + f"{'collisions':>11}"
    lines = [head]
    for e in table:
        cells = "".join(f"{v:>28}{r:>9}" for v, r in (_cell(e, s, " ±") for s in sites))
        lines.append(f"{e['protocol']:<11}{e['model']:<38}{cells}{e['collisions']:>11}")
    lines.append(f"(± is the spread over {runs_label} where a row has several; intervals "
                 "resample test drivers; xIDM-CMA is against IDM-CMA on the same steps)")
    return "\n".join(lines)


def protocol_markdown(table: list[dict], header: str) -> str:
    """The table as Markdown (the benchmark's ``drivers.md``): per site RMSPE % (± the
    spread over runs) [95 % CI over drivers] and the ratio to IDM-CMA on the same steps."""
    sites = [s for s in table[0]["sites"] if s != "all"]
    lines = [header, "", "| protocol | model | " + " | ".join(
        f"{s} RMSPE % | ×IDM-CMA" for s in sites) + " | collisions |",
        "|---|---|" + "---|---|" * len(sites) + "---|"]
    for e in table:
        cells = " | ".join(f"{v} | {r or 'n/a'}" for v, r in (_cell(e, s, " ± ")
                                                            for s in sites))
        lines.append(f"| {e['protocol']} | {e['model']} | {cells} | {e['collisions']} |")
    return "\n".join(lines) + "\n"
