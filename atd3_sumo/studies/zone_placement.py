"""Deceleration-zone placement study: where should a zone end before a hotspot?

The grid: placements (no zone, and the scenario's zone ending each offset of seconds of
driving before the hotspot, always including the paper's 0.3 s) × seeds × demand scales
× learned shares. Every run is one SUMO run (a Ray task, :mod:`atd3_sumo.studies.ray_runs`)
whose measures (:mod:`atd3_sumo.studies.zone_measures`) are cached under
``<out>/runs/`` by a key of everything that decides them: the scenario variant (its
description, network file, zone, demand scale), seed, share, duration, warm-up, SSM
settings, the policy file's digest and the code's digest. Adding seeds later runs only the
new ones; an interrupted study resumes.

Common random numbers: a run's seed alone fixes SUMO's random draws (which flow vehicle is
learned, its speed factor, its depart lane) and the glance processes. Arrivals are the
flows' regular insertions. So, for one seed, every placement sees the same vehicles
arriving at the same times, and placements are compared by seed (paired).

The report (:mod:`atd3_sumo.studies.zone_report`) is written when every run is done.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import pandas as pd

from atd3_sumo import __version__
from atd3_sumo.policy_file import Policy
from atd3_sumo.shipped import PACKAGE_DIR
from atd3_sumo.studies.paired_stats import BootstrapConfig
from atd3_sumo.studies.ray_runs import Outcome, ParallelConfig, ResultCache, run_all
from atd3_sumo.studies.zone_measures import (
    ConflictThresholds,
    Sites,
    Window,
    fcd_frame,
    run_measures,
)
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.runner import DT_S, RunConfig, SSMConfig, run_scenario
from atd3_sumo.sumo.scenario import Scenario
from atd3_sumo.sumo.ssm import read_ssm_conflicts
from atd3_sumo.sumo.zones import DEFAULT_OFFSETS_S, PAPER_OFFSET_S, placed_zone

NO_ZONE = "no zone"
"""Label of the reference placement."""
NOT_IN_RUNS = frozenset({"studies/ray_runs.py", "studies/paired_stats.py",
                         "studies/zone_report.py"})
"""Modules a run's measures do not depend on (left out of the code digest)."""
FOLDERS_NOT_IN_RUNS = frozenset({"cli", "shipped"})
"""Package folders left out of the code digest: the command line, and the shipped data's
locator (with networks/build.py in a wheel; the network files enter the run key by hash)."""


@dataclass(frozen=True)
class StudyConfig:
    """A placement study's grid and measurement settings."""

    offsets_s: tuple[float, ...] = DEFAULT_OFFSETS_S
    """Zone end before the hotspot, s of driving at the zone speed (0.3 s and no zone are
    always added)."""
    seeds: tuple[int, ...] = tuple(range(10))
    """Seeds; each is run in every placement (common random numbers)."""
    demand_scales: tuple[float, ...] = (1.0,)
    """Factors on every flow of the scenario."""
    shares: tuple[float, ...] = (0.2,)
    """Shares of learned drivers."""
    duration_s: float | None = 180.0
    """Simulated time per run, s (the warm-up included); None = the scenario's default.
    180 s lets the default grid (80 runs) finish within about 30 minutes on 2 shared cores."""
    warmup_s: float = 60.0
    """Dropped from every measure at the start of each run, s."""
    section_upstream_m: float = 900.0
    """Travel time and delay are measured from this far upstream of the hotspot to its
    end, m (every zone placed must start inside, so each placement's cost is counted)."""
    ssm: SSMConfig = field(default_factory=SSMConfig)
    """Conflict thresholds (TTC, DRAC, PET) and scan range; SSAM's are added."""
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)
    """Confidence intervals over seeds."""
    keep_outputs: bool = False
    """Keep every run's SUMO outputs under ``<out>/runs/<key>/`` (the workers must share
    the file system); otherwise only the measures are kept."""

    def __post_init__(self):
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ValueError(f"seeds must be distinct and non-negative: {self.seeds}")
        if any(not o >= 0 for o in self.offsets_s):
            raise ValueError(f"offsets must not be negative: {self.offsets_s}")
        if not self.demand_scales or any(not (d > 0 and math.isfinite(d))
                                         for d in self.demand_scales):
            raise ValueError(f"demand scales must be positive: {self.demand_scales}")
        if not self.shares or any(not 0 <= s <= 1 for s in self.shares):
            raise ValueError(f"learned shares must lie in [0, 1]: {self.shares}")
        if self.duration_s is not None and not self.duration_s > self.warmup_s:
            raise ValueError(f"duration {self.duration_s} s must exceed the warm-up "
                             f"{self.warmup_s} s")
        if not self.warmup_s >= 0:
            raise ValueError(f"warm-up {self.warmup_s} s must not be negative")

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

    def device_ssm(self) -> SSMConfig:
        """The SSM device logs every conflict that any criterion counts (PET up to SSAM's
        5 s, TTC up to the larger threshold)."""
        th = self.thresholds
        return replace(self.ssm, ttc_threshold_s=max(th.ttc_s, th.ssam_ttc_s),
                       pet_threshold_s=max(th.pet_s, th.ssam_pet_s))


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid."""

    offset_s: float | None
    """Zone end before the hotspot, s of driving (None: no zone)."""
    demand_scale: float
    """Factor on every flow."""
    share: float
    """Share of learned drivers."""
    seed: int
    """Seed (the same in every placement)."""

    @property
    def placement(self) -> str:
        """'no zone' or e.g. '0.3 s'."""
        return NO_ZONE if self.offset_s is None else f"{self.offset_s:g} s"


def placement_variant(scenario: Scenario, spec: RunSpec) -> Scenario:
    """The scenario as one run of the grid drives it."""
    zones = [] if spec.offset_s is None else [placed_zone(scenario, spec.offset_s)]
    return replace(scenario.with_zones(zones),
                   demand_scale=scenario.demand_scale * spec.demand_scale)


def grid(cfg: StudyConfig) -> list[RunSpec]:
    """Every run, by demand, share, seed, then placement."""
    return [RunSpec(o, d, s, seed) for d in cfg.demand_scales for s in cfg.shares
            for seed in cfg.seeds for o in cfg.placements_s]


def study_sites(scenario: Scenario, cfg: StudyConfig) -> Sites:
    """The hotspot, and the travel-time section ending with it; checks that every zone
    placed fits the road and starts inside the section."""
    if scenario.hotspot is None or not scenario.zones:
        raise ValueError(f"scenario {scenario.name} needs a hotspot and a zone to place")
    h = scenario.hotspot
    section_start = max(0.0, h.position_m - cfg.section_upstream_m)
    for o in cfg.placements_s:
        if o is not None and placed_zone(scenario, o).start_m < section_start:
            raise ValueError(f"a zone ending {o:g} s before the hotspot starts upstream of the "
                             f"travel-time section ({cfg.section_upstream_m:g} m before the "
                             "hotspot): lengthen the section or drop the offset")
    return Sites(hotspot_start_m=h.position_m, hotspot_end_m=h.position_m + h.length_m,
                 section_start_m=section_start, free_speed_mps=_speed_limit_mps(scenario))


def _speed_limit_mps(scenario: Scenario) -> float:
    import sumolib

    net = sumolib.net.readNet(str(scenario.net_path))
    return float(max(lane.getSpeed() for lane in net.getEdge(scenario.mainline[0]).getLanes()))


def _sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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


def run_key(scenario: Scenario, spec: RunSpec, cfg: StudyConfig, sites: Sites,
            policy_digest: str, code: str) -> str:
    """Cache key of a run: readable prefix, digest of everything that decides its result."""
    variant = placement_variant(scenario, spec)
    decided_by = {
        "scenario": {**asdict(variant), "directory": None},
        "network_sha256": _sha256_file(variant.net_path),
        "seed": spec.seed, "share": spec.share,
        "duration_s": _duration(scenario, cfg), "warmup_s": cfg.warmup_s,
        "sites": asdict(sites),
        "ssm": asdict(cfg.ssm), "policy_sha256": policy_digest, "code": code,
    }
    digest = hashlib.sha256(json.dumps(decided_by, sort_keys=True, default=str).encode())
    name = "no-zone" if spec.offset_s is None else f"offset{spec.offset_s:g}s"
    return (f"{name}-demand{spec.demand_scale:g}-share{spec.share:g}-seed{spec.seed}-"
            f"{digest.hexdigest()[:12]}")


def _duration(scenario: Scenario, cfg: StudyConfig) -> float:
    duration = scenario.duration_s if cfg.duration_s is None else cfg.duration_s
    if not duration > cfg.warmup_s:
        raise ValueError(f"duration {duration} s must exceed the warm-up {cfg.warmup_s} s")
    return float(duration)


def measure_run(variant: Scenario, run_cfg: RunConfig, sites: Sites, warmup_s: float,
                thresholds: ConflictThresholds, keep_dir: str | None, code: str,
                policy: Policy) -> dict:
    """One run of the grid and its measures (the Ray task; outputs go to ``keep_dir``, or
    to a temporary folder that is deleted)."""
    if code != code_digest():
        raise RuntimeError("this worker's atd3-sumo differs from the one that started the "
                           "study: install the same version on every node")
    with tempfile.TemporaryDirectory(prefix="atd3-zone-run-") as tmp:
        out = Path(keep_dir) if keep_dir else Path(tmp) / "run"
        summary = run_scenario(variant, policy, out, run_cfg)
        raw = pd.read_parquet(out / "fcd.parquet", columns=[
            "timestep_time", "vehicle_id", "vehicle_type", "vehicle_speed", "vehicle_lane",
            "vehicle_pos"])
        fcd = fcd_frame(raw, Corridor.of(variant).edge_start_m)
        measures = run_measures(
            fcd, read_ssm_conflicts(out / "ssm.xml"), pd.read_csv(out / "collisions.csv"),
            pd.read_parquet(out / "traces.parquet"), sites,
            Window(warmup_s, summary["duration_s"]), thresholds, policy.history_steps,
            policy.envelope, DT_S)
    return measures | {"vehicles_inserted": summary["vehicles"],
                       "learned_vehicles": summary["learned_vehicles"],
                       "wall_time_s": summary["wall_time_s"]}


@dataclass(frozen=True)
class StudyResult:
    """What a study produced."""

    runs: pd.DataFrame
    """One row per run of the grid: its spec, status ('ok' or 'failed'), error, measures."""
    summary: pd.DataFrame
    """One row per demand, share and placement: means, intervals, paired differences."""
    executed: int
    """Runs executed by this invocation (the others came from the cache)."""
    out_dir: Path
    """Where the report is."""

    @property
    def failed(self) -> pd.DataFrame:
        """Runs that failed after their retry."""
        return self.runs[self.runs["status"] == "failed"]


def placement_study(scenario: Scenario, policy_path: str | Path, out_dir: str | Path,
                    cfg: StudyConfig | None = None,
                    parallel: ParallelConfig | None = None) -> StudyResult:
    """Run the grid (what the cache lacks), then write placement.csv, summary.csv,
    summary.md, placement.png and tradeoff.png into ``out_dir``."""
    from atd3_sumo.policy_file import load_policy
    from atd3_sumo.studies.zone_report import summarise, write_report

    cfg = cfg or StudyConfig()
    parallel = parallel or ParallelConfig()
    policy = load_policy(policy_path)
    duration = _duration(scenario, cfg)
    sites = study_sites(scenario, cfg)  # also checks every placement fits the road
    out_dir = Path(out_dir).resolve()
    policy_digest, code = _sha256_file(Path(policy_path)), code_digest()
    specs = grid(cfg)
    keys = [run_key(scenario, s, cfg, sites, policy_digest, code) for s in specs]
    run_cfg = RunConfig(duration_s=duration, progress=False, ssm=cfg.device_ssm())
    jobs = {key: {"variant": placement_variant(scenario, spec),
                  "run_cfg": replace(run_cfg, seed=spec.seed, share=spec.share),
                  "sites": sites, "warmup_s": cfg.warmup_s, "thresholds": cfg.thresholds,
                  "keep_dir": str(out_dir / "runs" / key) if cfg.keep_outputs else None,
                  "code": code}
            for key, spec in zip(keys, specs, strict=True)}
    outcomes = run_all(measure_run, jobs, ResultCache(out_dir / "runs"), parallel,
                       shared={"policy": policy})
    runs = _run_table(scenario, specs, outcomes)
    summary = summarise(runs, cfg.bootstrap, cfg.thresholds)
    write_report(out_dir, scenario, cfg, sites, duration, runs, summary,
                 policy_name=Path(policy_path).name)
    return StudyResult(runs, summary, sum(not o.cached for o in outcomes), out_dir)


def _run_table(scenario: Scenario, specs: list[RunSpec], outcomes: list[Outcome]):
    rows = []
    zone = scenario.zones[0]
    for spec, o in zip(specs, outcomes, strict=True):
        start = None if spec.offset_s is None else placed_zone(scenario, spec.offset_s).start_m
        rows.append({"placement": spec.placement, "offset_s": spec.offset_s,
                     "offset_m": None if spec.offset_s is None
                     else spec.offset_s * zone.speed_mps,
                     "zone_start_m": start, "demand_scale": spec.demand_scale,
                     "share": spec.share, "seed": spec.seed,
                     "status": "failed" if o.result is None else "ok", "error": o.error or "",
                     "key": o.key, **(o.result or {})})
    return pd.DataFrame(rows)
