"""Run a scenario headless with libsumo and write its outputs into a folder.

SUMO runs with: 0.1 s steps (the policy's), ``--step-method.ballistic`` (position moves by
the trapezoid of the speeds, as in the replay physics), a seed always, collisions detected
on physical contact only (``--collision.mingap-factor 0``, junctions too) and kept
(``--collision.action warn``: no teleport, no removal hides one), jam teleports off, an SSM
device on every vehicle (TTC, DRAC, PET). Everything is written into a temporary folder
next to ``out_dir`` and moved into place only when the run has finished: a failed run
leaves nothing half-written.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.controller import ControllerConfig, LearnedDriverController
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.outputs import (
    COLLISION_COLUMNS,
    HANDOVER_REASONS,
    TraceRecorder,
    collision_record,
    read_ssm_conflicts,
    ssm_summary,
    write_table,
)
from atd3_sumo.sumo.scenario import LEARNED_TYPE, Scenario, write_demand
from atd3_sumo.sumo.sumo_drivers import MaxSpeedCaps, SumoDriverEffects
from atd3_sumo.torch_threads import one_torch_thread

DT_S = 0.1
"""Simulation step, s (the policy's step)."""


def require_libsumo():
    """Import libsumo, or say how to install it."""
    try:
        import libsumo
    except ImportError as exc:
        raise RuntimeError("libsumo is not installed: `pip install libsumo eclipse-sumo "
                           "sumolib` (versions >= 1.20)") from exc
    return libsumo


@dataclass(frozen=True)
class SSMConfig:
    """The SSM device's settings."""

    range_m: float = 50.0
    """Distance within which other vehicles are scanned for conflicts, m."""
    ttc_threshold_s: float = 3.0
    """A conflict is logged when TTC falls below this, s."""
    drac_threshold_mps2: float = 3.0
    """... or DRAC rises above this, m/s²."""
    pet_threshold_s: float = 2.0
    """... or PET falls below this, s."""


@dataclass(frozen=True)
class RunConfig:
    """One headless run."""

    seed: int = 0
    """SUMO's and the glance processes' seed."""
    share: float | None = None
    """Share of learned drivers among inserted vehicles; None = the scenario's default."""
    duration_s: float | None = None
    """Simulated time, s; None = the scenario's default."""
    csv: bool = False
    """Write traces as CSV instead of Parquet."""
    progress: bool = True
    """Show a progress bar on stderr."""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """Learned-driver control settings."""
    ssm: SSMConfig = field(default_factory=SSMConfig)
    """Surrogate safety measures."""


class StepHook:
    """Scenario-specific actions around SUMO's steps (e.g. replaying a recorded leader)."""

    def sumo_args(self) -> list[str]:
        """Extra SUMO options."""
        return []

    def before_step(self, k: int) -> None:
        """Called before simulation step k (0-based)."""

    def after_step(self, k: int, controller: LearnedDriverController) -> None:
        """Called after step k, before the controller observes it."""


def sumo_command(scenario: Scenario, demand: Path, staging: Path, cfg: RunConfig,
                 duration_s: float) -> list[str]:
    """The SUMO command line of a run."""
    s = cfg.ssm
    return [
        "sumo", "--net-file", str(scenario.net_path), "--route-files", str(demand),
        "--begin", "0", "--end", str(duration_s), "--step-length", str(DT_S),
        "--step-method.ballistic", "true", "--seed", str(int(cfg.seed)),
        "--collision.action", "warn", "--collision.mingap-factor", "0",
        "--collision.check-junctions", "true", "--collision-output",
        str(staging / "collisions.xml"), "--time-to-teleport", "-1",
        "--fcd-output", str(staging / "fcd.parquet"),
        "--device.ssm.probability", "1", "--device.ssm.deterministic", "true",
        "--device.ssm.measures", "TTC DRAC PET",
        "--device.ssm.thresholds", f"{s.ttc_threshold_s} {s.drac_threshold_mps2} "
                                   f"{s.pet_threshold_s}",
        "--device.ssm.range", str(s.range_m), "--device.ssm.trajectories", "false",
        "--device.ssm.file", str(staging / "ssm.xml"),
        "--no-step-log", "true", "--duration-log.disable", "true",
        "--message-log", str(staging / "sumo.log"), "--error-log", str(staging / "sumo.log"),
    ]


def run_scenario(scenario: Scenario, policy: Policy, out_dir: str | Path,
                 cfg: RunConfig | None = None, hook: StepHook | None = None) -> dict:
    """Run, write traces.parquet, fcd.parquet, ssm.xml, ssm_conflicts.csv, collisions.xml,
    collisions.csv and summary.json into ``out_dir``; returns the summary."""
    cfg = cfg or RunConfig()
    hook = hook or StepHook()
    share = scenario.learned_share if cfg.share is None else float(cfg.share)
    if not 0.0 <= share <= 1.0 or math.isnan(share):
        raise ValueError(f"learned share {share} is outside [0, 1]")
    duration = scenario.duration_s if cfg.duration_s is None else float(cfg.duration_s)
    if not duration > 0:
        raise ValueError(f"duration {duration} s must be positive")
    libsumo = require_libsumo()
    out_dir = Path(out_dir).resolve()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.partial-"))
    try:
        summary = _simulate(libsumo, scenario, policy, staging, cfg, hook, share, duration)
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        _replace_dir(staging, out_dir)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return summary


def _replace_dir(new: Path, target: Path) -> None:
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{time.time_ns()}")
        target.rename(old)
    new.rename(target)
    if old is not None:
        shutil.rmtree(old)


def _simulate(libsumo, scenario, policy, staging, cfg, hook, share, duration) -> dict:
    corridor = Corridor.of(scenario)
    demand = write_demand(scenario, share, staging / "demand.rou.xml", duration,
                          corridor.edge_length_m)
    caps = MaxSpeedCaps(scenario.zones)
    steps = int(round(duration / DT_S))
    with one_torch_thread():
        libsumo.start(sumo_command(scenario, demand, staging, cfg, duration) + hook.sumo_args())
        wall0 = time.perf_counter()
        try:
            controller = LearnedDriverController(policy, scenario, corridor, caps,
                                                 seed=cfg.seed * 2 + 1, dt_s=DT_S,
                                                 config=cfg.controller)
            effects = SumoDriverEffects(scenario, corridor, caps, DT_S, seed=cfg.seed * 2 + 2)
            recorder = TraceRecorder(policy.history_steps)
            collisions, departed, learned = [], 0, 0
            from tqdm import tqdm

            for k in tqdm(range(steps), desc=f"{scenario.name}", unit="step",
                          disable=not cfg.progress, mininterval=1.0):
                hook.before_step(k)
                libsumo.simulationStep()
                # getTime() has moved on to the next step; FCD labels this state a step earlier
                t = round(libsumo.simulation.getTime() - DT_S, 6)
                for vid in libsumo.simulation.getDepartedIDList():
                    departed += 1
                    learned += libsumo.vehicle.getTypeID(vid) == LEARNED_TYPE
                hook.after_step(k, controller)
                effects.step()
                recorder.append(controller.step(t))
                collisions += [collision_record(c, t) for c in libsumo.simulation.getCollisions()]
            wall = time.perf_counter() - wall0
        finally:
            libsumo.close()
    trace = recorder.frame()
    write_table(trace, staging / "traces", cfg.csv)
    conflicts = read_ssm_conflicts(staging / "ssm.xml")
    conflicts.to_csv(staging / "ssm_conflicts.csv", index=False)
    import pandas as pd

    coll = pd.DataFrame(collisions, columns=list(COLLISION_COLUMNS))
    coll.to_csv(staging / "collisions.csv", index=False)
    pairs = {tuple(sorted((c["collider"], c["victim"]))) for c in collisions}
    learned_pairs = {tuple(sorted((c["collider"], c["victim"]))) for c in collisions
                     if LEARNED_TYPE in (c["collider_type"], c["victim_type"])}
    reasons = trace["reason"].value_counts().to_dict()
    return {
        "scenario": scenario.name,
        "policy": {k: policy.metadata.get(k) for k in ("name", "data_digest", "trained")
                   if k in policy.metadata} | {"architecture": policy.spec.architecture,
                                               "history_steps": policy.history_steps},
        "seed": cfg.seed,
        "duration_s": duration,
        "steps": steps,
        "vehicles": departed,
        "learned_vehicles": learned,
        "learned_share_requested": share,
        "learned_share_realised": learned / departed if departed else None,
        "learned_vehicle_steps": int(len(trace)),
        "learned_control_steps": int((trace["control"] == "learned").sum()),
        "max_learned_at_once": int(trace.groupby("time_s").size().max()) if len(trace) else 0,
        "handovers_to_sumo": {r: int(reasons.get(r, 0)) for r in HANDOVER_REASONS},
        "interventions": {r: int(n) for r, n in reasons.items()
                          if r and r not in HANDOVER_REASONS},
        "glances": {"learned": controller.glances.glances_started,
                    "sumo": effects.glances.glances_started},
        "collisions": len(pairs),
        "collisions_involving_learned": len(learned_pairs),
        "ssm": ssm_summary(conflicts),
        "wall_time_s": wall,
        "real_time_factor": duration / wall if wall > 0 else None,
        "run_config": asdict(cfg),
    }
