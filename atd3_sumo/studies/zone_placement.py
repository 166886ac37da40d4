"""Deceleration-zone placement study: where should a zone end before a hotspot?

The scenario is a SUMO configuration plus an overlay (:mod:`atd3_sumo.sumo.scenario.scenario_files`;
a shipped name is its own pair): the overlay names the hotspot, the zone to move (its
length and speed) and the corridor it moves along. The grid: placements (no zone, and the
zone ending each offset of seconds of driving at its speed before the hotspot, the paper's
0.3 s always included) × seeds × demand scales (SUMO's ``--scale``) × learned shares
(share 0: SUMO's drivers only).

Steady state, common random numbers: per seed, demand and share one *warm-up* run drives
the configuration from its begin for ``warmup_s`` without a zone, with the learned
drivers, and saves SUMO's state (random number generators included). Every placement of
that seed starts from that state, so every placement begins with the same vehicles at the
same places (tested) and the same draws after; the zone (if any) is on from that instant.
The first ``settle_s`` are dropped, then ``measured_s`` are measured.

Every run is a Ray task (:mod:`atd3_sumo.studies.ray_runs`) that receives the scenario's
files as bytes, so a cluster's nodes need atd3-sumo, not the same checkout or paths. Its
measures (:mod:`atd3_sumo.studies.zone_measures`) are cached under ``<out>/runs/`` by a key
of everything that decides them (the scenario's files and overlay, the placement, seed,
demand, share, the durations, the detectors, SSM settings, the policy file's and the
code's digests); warm-up states under ``<out>/states/``. Adding seeds later runs only the
new ones; an interrupted study resumes; a run stopped before its end is never cached.

The report (:mod:`atd3_sumo.studies.zone_report`) is written when every run is done.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import shutil
import sys
import tempfile
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import pandas as pd

from atd3_sumo import __version__
from atd3_sumo.driver_population import DRIVER_MODES
from atd3_sumo.paired_stats import StatsConfig
from atd3_sumo.policy_file import Policy
from atd3_sumo.shipped import PACKAGE_DIR
from atd3_sumo.studies.ray_runs import (
    Outcome,
    ParallelConfig,
    ResultCache,
    ray_session,
    run_all,
)
from atd3_sumo.studies.zone_measures import (
    ConflictThresholds,
    Sites,
    SumoMeasurements,
    Window,
    fcd_frame,
    run_measures,
)
from atd3_sumo.studies.zone_report import NO_ZONE, summarise, write_report
from atd3_sumo.sumo.run.runner import RunConfig, SSMConfig, run_sumocfg
from atd3_sumo.sumo.scenario.description import Scenario, ScenarioError
from atd3_sumo.sumo.scenario.geometry import Corridor, read_net
from atd3_sumo.sumo.scenario.scenario_files import Bundle, ScenarioFiles
from atd3_sumo.sumo.scenario.zones import PAPER_OFFSET_S, placed_zone

STUDY_OFFSETS_S = (PAPER_OFFSET_S,)
"""Placements a study compares with no zone by default: zone end before the hotspot, s of
driving. One placement, so that its seeds fit the default's time: on the shipped highway at
demand ×0.65, 20 seeds of no zone and the paper's 0.3 s took 25 min 3 s on 2 cores and
bound the conflict difference within ±29 % of the no-zone mean; each placement added costs
half as much again (docs/zone_study.md)."""
NOT_IN_RUNS = frozenset({"studies/ray_runs.py", "paired_stats.py",
                         "studies/zone_report.py"})
"""Modules a run's measures do not depend on (left out of the code digest)."""
FOLDERS_NOT_IN_RUNS = frozenset({"cli", "shipped"})
"""Package folders left out of the code digest: the command line, and the shipped data's
locator (the scenario's files enter the run key by content)."""
MEASURED_OUTPUTS = ("fcd-output",)
"""SUMO outputs the study reads as atd3-sumo writes them: a configuration that sets one
itself (or SUMO's SSM device) is refused. Its tripinfo and summary outputs are redirected
into the run's own folder for the study (SUMO's command line wins over a configuration)."""


@dataclass(frozen=True)
class StudyConfig:
    """A placement study's grid and measurement settings."""

    offsets_s: tuple[float, ...] = STUDY_OFFSETS_S
    """Zone end before the hotspot, s of driving at the zone speed (0.3 s and no zone are
    always added)."""
    seeds: tuple[int, ...] = tuple(range(20))
    """Seeds; each is run in every placement (common random numbers)."""
    demand_scales: tuple[float, ...] = (1.0,)
    """Factors on the configuration's demand (SUMO's ``--scale``)."""
    shares: tuple[float, ...] = (0.2,)
    """Shares of learned drivers, drawn per vehicle from the seed and its id (0: SUMO's
    drivers only)."""
    warmup_s: float = 300.0
    """Simulated from the configuration's begin, without a zone, before the saved state
    every placement starts from, s (the shipped highway below its capacity is stationary
    after about 150 s)."""
    settle_s: float = 60.0
    """Dropped after the start from the saved state (the zone switches on there), s."""
    measured_s: float = 1200.0
    """Measured per run, after settling, s."""
    detector_period_s: float = 60.0
    """Aggregation period of the detectors (E1, E3), s; ``settle_s`` and ``measured_s``
    are multiples of it."""
    occupancy_period_s: float = 10.0
    """Period of SUMO's summary output (vehicles running and waiting), s."""
    section_upstream_m: float = 900.0
    """Travel time and delay are measured from this far upstream of the hotspot to its
    end, m (every zone placed must start inside, so each placement's cost is counted)."""
    ssm: SSMConfig = field(default_factory=SSMConfig)
    """Conflict engine, thresholds (TTC, DRAC, PET) and scan range; SSAM's are added."""
    stats: StatsConfig = field(default_factory=StatsConfig)
    """Confidence intervals, tests and the power line over seeds."""
    drivers: str = "population"
    """Who drives the learned vehicles of a driver-conditioned policy: 'population' (each a
    training driver drawn by seed and vehicle id, the same in every placement) or 'mean'."""
    keep_outputs: bool = False
    """Keep every run's outputs under ``<out>/runs/<key>/`` (traces, the hotspot's FCD,
    conflicts; SUMO's detector, edge, trip and summary outputs in ``measurements/``; the
    workers must share the file system); otherwise only the measures are kept."""

    def __post_init__(self):
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ValueError(f"seeds must be distinct and non-negative: {self.seeds}")
        if self.drivers not in DRIVER_MODES:
            raise ValueError(f"drivers must be one of {DRIVER_MODES}, got {self.drivers!r}")
        if any(not o >= 0 for o in self.offsets_s):
            raise ValueError(f"offsets must not be negative: {self.offsets_s}")
        if not self.demand_scales or any(not (d > 0 and math.isfinite(d))
                                         for d in self.demand_scales):
            raise ValueError(f"demand scales must be positive: {self.demand_scales}")
        if not self.shares or any(not 0 <= s <= 1 for s in self.shares):
            raise ValueError(f"learned shares must lie in [0, 1]: {self.shares}")
        if not (self.warmup_s > 0 and self.settle_s >= 0 and self.measured_s > 0):
            raise ValueError(f"warm-up ({self.warmup_s} s) and measured time "
                             f"({self.measured_s} s) must be positive, settling "
                             f"({self.settle_s} s) not negative")
        p = self.detector_period_s
        for name in ("settle_s", "measured_s"):
            k = getattr(self, name) / p
            if not (p > 0 and abs(k - round(k)) < 1e-9):
                raise ValueError(f"{name} {getattr(self, name)} s must be a multiple of the "
                                 f"detector period {p} s")
        if not self.occupancy_period_s > 0:
            raise ValueError(f"occupancy period {self.occupancy_period_s} s must be positive")

    @property
    def placements_s(self) -> tuple[float | None, ...]:
        """None (no zone), then every offset in increasing order, 0.3 s included."""
        return (None, *sorted(set(self.offsets_s) | {PAPER_OFFSET_S}))

    @property
    def thresholds(self) -> ConflictThresholds:
        """The criteria conflicts are counted by: the SSM config's and SSAM's."""
        return ConflictThresholds(ttc_s=self.ssm.ttc_threshold_s,
                                  drac_mps2=self.ssm.drac_threshold_mps2,
                                  pet_s=self.ssm.pet_threshold_s)

    def run_ssm(self) -> SSMConfig:
        """The SSM settings of a run: every conflict any criterion counts is logged (PET up
        to SSAM's 5 s, TTC up to the larger threshold)."""
        th = self.thresholds
        return replace(self.ssm, ttc_threshold_s=max(th.ttc_s, th.ssam_ttc_s),
                       pet_threshold_s=max(th.pet_s, th.ssam_pet_s))


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid."""

    offset_s: float | None
    """Zone end before the hotspot, s of driving (None: no zone)."""
    demand_scale: float
    """Factor on the demand."""
    share: float
    """Share of learned drivers."""
    seed: int
    """Seed (the same in every placement)."""

    @property
    def placement(self) -> str:
        """'no zone' or e.g. '0.3 s'."""
        return NO_ZONE if self.offset_s is None else f"{self.offset_s:g} s"

    @property
    def start(self) -> tuple[float, float, int]:
        """What its warm-up is for: (demand, share, seed)."""
        return self.demand_scale, self.share, self.seed


def grid(cfg: StudyConfig) -> list[RunSpec]:
    """Every run, by demand, share, seed, then placement."""
    return [RunSpec(o, d, s, seed) for d in cfg.demand_scales for s in cfg.shares
            for seed in cfg.seeds for o in cfg.placements_s]


def placement_overlay(layout: Scenario, offset_s: float | None) -> dict:
    """The overlay of one placement: the layout's corridor, hotspot and ads, its zone moved
    to end ``offset_s`` of driving before the hotspot (None: no zone)."""
    from atd3_sumo.sumo.scenario.overlay import overlay_of

    zones = [] if offset_s is None else [placed_zone(layout, offset_s)]
    return overlay_of(replace(layout, zones=tuple(zones)), Corridor.of(layout))


def study_sites(layout: Scenario, cfg: StudyConfig) -> Sites:
    """The hotspot, and the travel-time section ending with it; checks that every zone
    placed fits the road and starts inside the section."""
    if layout.hotspot is None or not layout.zones:
        raise ScenarioError(f"scenario {layout.name}: its overlay needs a hotspot and a zone "
                            "to place")
    h = layout.hotspot
    section_start = max(0.0, h.position_m - cfg.section_upstream_m)
    for o in cfg.placements_s:
        if o is not None and placed_zone(layout, o).start_m < section_start:
            raise ValueError(f"a zone ending {o:g} s before the hotspot starts upstream of the "
                             f"travel-time section ({cfg.section_upstream_m:g} m before the "
                             "hotspot): lengthen the section or drop the offset")
    net = read_net(layout.net_path)
    free = max(lane.getSpeed() for lane in net.getEdge(layout.mainline[0]).getLanes())
    return Sites(hotspot_start_m=h.position_m, hotspot_end_m=h.position_m + h.length_m,
                 section_start_m=section_start, free_speed_mps=float(free))


def code_digest() -> str:
    """Digest of the package's version and of the source that decides a run's measures
    (all but the command line and the study's scheduling, statistics and report): a change
    there invalidates cached runs."""
    h = hashlib.sha256(__version__.encode())
    for p in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = p.relative_to(PACKAGE_DIR)
        if rel.as_posix() in NOT_IN_RUNS or rel.parts[0] in FOLDERS_NOT_IN_RUNS:
            continue
        h.update(str(rel).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def warmup_key(spec: RunSpec, cfg: StudyConfig, scenario_digest: str, policy_digest: str,
               code: str) -> str:
    """Cache key of the warm-up a run starts from (its seed, demand and share)."""
    digest = _digest({"scenario": scenario_digest, "start": spec.start,
                      "warmup_s": cfg.warmup_s, "policy_sha256": policy_digest,
                      "drivers": cfg.drivers, "code": code})
    return (f"warmup-demand{spec.demand_scale:g}-share{spec.share:g}-seed{spec.seed}-"
            f"{digest[:12]}")


def run_key(spec: RunSpec, cfg: StudyConfig, overlay: dict, sites: Sites, warmup: str,
            policy_digest: str, code: str) -> str:
    """Cache key of a run: readable prefix, digest of everything that decides its result."""
    digest = _digest({
        "warmup": warmup, "overlay": overlay, "sites": asdict(sites),
        "settle_s": cfg.settle_s, "measured_s": cfg.measured_s,
        "detector_period_s": cfg.detector_period_s,
        "occupancy_period_s": cfg.occupancy_period_s, "ssm": asdict(cfg.ssm),
        "policy_sha256": policy_digest, "drivers": cfg.drivers, "code": code})
    name = "no-zone" if spec.offset_s is None else f"offset{spec.offset_s:g}s"
    return (f"{name}-demand{spec.demand_scale:g}-share{spec.share:g}-seed{spec.seed}-"
            f"{digest[:12]}")


def _check_code(code: str) -> None:
    if code != code_digest():
        raise RuntimeError("this worker's atd3-sumo differs from the one that started the "
                           "study: install the same version on every node")


def _complete(summary: dict, what: str) -> None:
    if summary["interrupted"]:
        raise RuntimeError(f"{what} stopped after {summary['completed_steps']} of "
                           f"{summary['steps']} steps (a signal): not measured")


@contextmanager
def _sumo_console_to(path: Path, what: str):
    """Within the block SUMO's console (file descriptor 2: one warning per vehicle that
    brakes hard, and so on) goes to ``path``; after it, one line on the worker's stderr,
    which Ray passes to the driver, says how many lines there were (Python's own errors
    reach the driver as the task's exception)."""
    from atd3_sumo.sumo.run.runner import stderr_to

    try:
        with stderr_to(path):
            yield
    finally:
        said = path.read_text(errors="replace").splitlines() if path.is_file() else []
        warned = sum("Warning" in line for line in said)
        if said:
            print(f"{what}: SUMO wrote {len(said)} lines ({warned} warnings)",
                  file=sys.stderr, flush=True)


def warm_up(bundle: Bundle, overlay: dict, run_cfg: RunConfig, demand_scale: float,
            code: str, policy: Policy) -> dict:
    """One warm-up (a Ray task): the configuration from its begin for ``run_cfg``'s
    duration, without a zone; returns SUMO's saved state (gzipped XML, base64) and what
    the run saw."""
    _check_code(code)
    with tempfile.TemporaryDirectory(prefix="atd3-warmup-") as tmp:
        scenario = bundle.unpack(Path(tmp) / "scenario", overlay).read()
        state = Path(tmp) / "state.xml.gz"
        with _sumo_console_to(Path(tmp) / "console.log",
                              f"warm-up seed {run_cfg.seed}, share {run_cfg.share:g}"):
            summary = run_sumocfg(scenario, policy, Path(tmp) / "run", run_cfg,
                                  save_state=state,
                                  sumo_args=["--scale", repr(demand_scale)])
        _complete(summary, "the warm-up")
        return {"complete": True, "state_gz_b64": base64.b64encode(state.read_bytes()).decode(),
                "vehicles": summary["vehicles"], "learned_vehicles": summary["learned_vehicles"],
                "wall_time_s": summary["wall_time_s"]}


def measure_run(bundle: Bundle, overlay: dict, state_gz_b64: str, run_cfg: RunConfig,
                demand_scale: float, settle_s: float, detector_period_s: float,
                occupancy_period_s: float, sites: Sites, thresholds: ConflictThresholds,
                keep_dir: str | None, code: str, policy: Policy) -> dict:
    """One placement run from its warm-up's state and its measures (a Ray task; outputs go
    to ``keep_dir``, or to a temporary folder that is deleted)."""
    from atd3_sumo.sumo.outputs import measurement_outputs as mo
    from atd3_sumo.sumo.run.runner import state_time_s

    _check_code(code)
    with tempfile.TemporaryDirectory(prefix="atd3-zone-run-") as tmp:
        scenario = bundle.unpack(Path(tmp) / "scenario", overlay).read()
        state = Path(tmp) / "state.xml.gz"
        state.write_bytes(base64.b64decode(state_gz_b64))
        out = Path(keep_dir) if keep_dir else Path(tmp) / "run"
        meas = Path(tmp) / "measurements"
        meas.mkdir()
        layout = scenario.layout
        corridor = Corridor.of(layout)
        begin = state_time_s(state)
        window = Window(begin + settle_s, begin + run_cfg.duration_s)
        detectors = mo.detector_file(meas / "detectors.add.xml", corridor,
                                     read_net(layout.net_path), sites.section_start_m,
                                     sites.hotspot_end_m, detector_period_s,
                                     (window.start_s, window.end_s))
        hotspot_edges = mo.edge_selection(meas / "hotspot.sel.txt", corridor,
                                          sites.hotspot_start_m, sites.hotspot_end_m)
        additional = [*scenario.config.files("additional-files"), detectors]
        with _sumo_console_to(meas / "console.log", f"run seed {run_cfg.seed}, share "
                              f"{run_cfg.share:g}"):
            summary = run_sumocfg(
                scenario, policy, out, run_cfg, load_state=state,
                sumo_args=["--scale", repr(demand_scale),
                           "--additional-files", ",".join(str(a) for a in additional),
                           "--fcd-output.filter-edges.input-file", str(hotspot_edges),
                           "--tripinfo-output", str(meas / "tripinfo.xml"),
                           "--tripinfo-output.write-unfinished", "true",
                           "--summary-output", str(meas / "summary.xml"),
                           "--summary-output.period", repr(occupancy_period_s)])
        _complete(summary, "the run")
        raw = pd.read_parquet(out / "fcd.parquet", columns=[
            "timestep_time", "vehicle_id", "vehicle_type", "vehicle_speed", "vehicle_lane",
            "vehicle_pos"])
        sumo_measured = SumoMeasurements(
            e1=mo.read_e1(meas / mo.E1_FILE), e3=mo.read_e3(meas / mo.E3_FILE),
            edges=mo.read_edgedata(meas / mo.EDGE_FILE),
            trips=mo.read_tripinfo(meas / "tripinfo.xml"),
            occupancy=mo.read_summary(meas / "summary.xml"))
        measures = run_measures(
            fcd_frame(raw, corridor.edge_start_m), pd.read_csv(out / "ssm_conflicts.csv"),
            pd.read_csv(out / "collisions.csv"), pd.read_parquet(out / "traces.parquet"),
            sumo_measured, sites, window, thresholds, policy.history_steps)
        occupancy = sumo_measured.occupancy[["time_s", "running", "waiting"]]
        if keep_dir:
            shutil.copytree(meas, out / "measurements")
    start = occupancy[occupancy["time_s"] >= begin - 1e-6].iloc[0]
    return measures | {"complete": True, "vehicles_inserted": summary["vehicles"],
                       "learned_vehicles": summary["learned_vehicles"], "start_s": begin,
                       "initial_vehicles": int(start["running"]),
                       "initial_waiting": int(start["waiting"]),
                       "occupancy": occupancy.to_dict(orient="list"),
                       "wall_time_s": summary["wall_time_s"]}


@dataclass(frozen=True)
class StudyResult:
    """What a study produced."""

    runs: pd.DataFrame
    """One row per run of the grid: its spec, status ('ok' or 'failed'), error, measures."""
    summary: pd.DataFrame
    """One row per demand, share and placement: means, intervals, paired differences."""
    executed: int
    """Runs executed by this invocation, warm-ups included (the others came from the
    cache)."""
    out_dir: Path
    """Where the report is."""

    @property
    def failed(self) -> pd.DataFrame:
        """Runs that failed."""
        return self.runs[self.runs["status"] == "failed"]


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def placement_study(scenario: ScenarioFiles, policy_path: str | Path, out_dir: str | Path,
                    cfg: StudyConfig | None = None,
                    parallel: ParallelConfig | None = None) -> StudyResult:
    """Warm up every seed (what the cache lacks), run every placement from its seed's
    state, then write placement.csv, occupancy.csv, summary.csv, summary.md and the plots
    into ``out_dir``."""
    from atd3_sumo.policy_file import load_policy

    cfg = cfg or StudyConfig()
    parallel = parallel or ParallelConfig()
    policy = load_policy(policy_path)
    read = scenario.read()
    read.config.check_step_length(policy.dt_s)
    own = sorted(o for o in read.config.options if o in MEASURED_OUTPUTS
                 or o.startswith("device.ssm"))
    if own:
        raise ScenarioError(f"{scenario.config}: the study measures with its own {own}: "
                            "remove them from the configuration")
    layout = read.layout
    sites = study_sites(layout, cfg)  # also checks every placement fits the road
    bundle = read.bundle()
    out_dir = Path(out_dir).resolve()
    policy_digest, code = _sha256_file(Path(policy_path)), code_digest()
    scenario_digest = bundle.digest()
    specs = grid(cfg)
    overlays = {o: placement_overlay(layout, o) for o in cfg.placements_s}
    shared = {"policy": policy, "bundle": bundle}

    starts = list(dict.fromkeys(s.start for s in specs))
    warm_keys = {st: warmup_key(RunSpec(None, *st), cfg, scenario_digest, policy_digest, code)
                 for st in starts}
    warm_jobs = {warm_keys[(d, share, seed)]: {
        "overlay": overlays[None], "demand_scale": d, "code": code,
        "run_cfg": RunConfig(seed=seed, share=share, duration_s=cfg.warmup_s, progress=False,
                             ssm=None, drivers=cfg.drivers, time_space=False)}
        for d, share, seed in starts}
    states, results = ResultCache(out_dir / "states"), ResultCache(out_dir / "runs")
    run_keys = {spec: run_key(spec, cfg, overlays[spec.offset_s], sites,
                              warm_keys[spec.start], policy_digest, code) for spec in specs}
    missing = any(states.get(k) is None for k in warm_jobs) or any(
        results.get(k) is None for k in run_keys.values())
    # one Ray for both stages (none when every run is cached)
    with ray_session(parallel) if missing else nullcontext():
        # each warm-up in a fresh process: a state saved after an earlier simulation of
        # the process carries that one's random draws too (runner.save_state)
        warm = dict(zip(warm_jobs, run_all(warm_up, warm_jobs, states, parallel, shared,
                                           desc="warm-ups", fresh_process=True),
                        strict=True))
        run_cfg = RunConfig(duration_s=cfg.settle_s + cfg.measured_s, progress=False,
                            ssm=cfg.run_ssm(), drivers=cfg.drivers, time_space=False)
        jobs = {}
        for spec in specs:
            w = warm[warm_keys[spec.start]]
            if w.result is None:
                continue
            key = run_keys[spec]
            jobs[key] = {"overlay": overlays[spec.offset_s],
                         "state_gz_b64": w.result["state_gz_b64"],
                         "run_cfg": replace(run_cfg, seed=spec.seed, share=spec.share),
                         "demand_scale": spec.demand_scale, "settle_s": cfg.settle_s,
                         "detector_period_s": cfg.detector_period_s,
                         "occupancy_period_s": cfg.occupancy_period_s, "sites": sites,
                         "thresholds": cfg.thresholds,
                         "keep_dir": str(out_dir / "runs" / key) if cfg.keep_outputs else None,
                         "code": code}
        done = dict(zip(jobs, run_all(measure_run, jobs, results, parallel, shared,
                                      desc="runs"), strict=True))
    outcomes = []
    for spec in specs:
        key, w = run_keys[spec], warm[warm_keys[spec.start]]
        outcomes.append(done.get(key) or Outcome(key, None, error=f"its warm-up failed: "
                                                                  f"{w.error}"))
    runs, occupancy = _run_table(layout, specs, outcomes)
    summary = summarise(runs, cfg.stats, cfg.thresholds)
    write_report(out_dir, layout, cfg, sites, runs, occupancy, summary,
                 policy_name=Path(policy_path).name)
    executed = sum(not o.cached for o in [*warm.values(), *done.values()])
    return StudyResult(runs, summary, executed, out_dir)


def _run_table(layout: Scenario, specs: list[RunSpec], outcomes: list[Outcome]):
    """The per-run table, and the vehicles in the network over time (one row per run and
    summary period)."""
    rows, occupancy = [], []
    zone = layout.zones[0]
    for spec, o in zip(specs, outcomes, strict=True):
        start = None if spec.offset_s is None else placed_zone(layout, spec.offset_s).start_m
        result = dict(o.result or {})
        occ = result.pop("occupancy", None)
        result.pop("complete", None)
        head = {"placement": spec.placement, "offset_s": spec.offset_s,
                "demand_scale": spec.demand_scale, "share": spec.share, "seed": spec.seed}
        rows.append({**head, "offset_m": None if spec.offset_s is None
                     else spec.offset_s * zone.speed_mps, "zone_start_m": start,
                     "status": "failed" if o.result is None else "ok", "error": o.error or "",
                     "key": o.key, **result})
        if occ:
            occupancy.append(pd.DataFrame(occ).assign(**head))
    return pd.DataFrame(rows), (pd.concat(occupancy, ignore_index=True) if occupancy
                                else pd.DataFrame())
