"""Run a scenario headless with libsumo and write its outputs into a folder.

SUMO runs with: 0.1 s steps (the policy's), ``--step-method.ballistic`` (position moves by
the trapezoid of the speeds, as in the replay physics), a seed always, collisions detected
on physical contact only (``--collision.mingap-factor 0``, junctions too) and handled as
``RunConfig.collision_action`` says (default ``warn``: kept, so no teleport or removal hides
one), jam teleports off (by default), an SSM device on every vehicle (TTC, DRAC, PET).
Faults are survived and counted in the summary: teleports, vehicles removed mid-run,
leaders that vanish, invalid actor outputs, emergency braking, collisions.

Outputs are streamed (:mod:`atd3_sumo.sumo.outputs`): traces and FCD go to disk in blocks
as the run goes, so memory stays flat in run length. Everything is written into a staging
folder ``.<out>.partial-*`` next to ``out_dir`` and moved into place only at the end: a
failed run leaves nothing half-written. SIGINT or SIGTERM stop the run cleanly at the end of
the current step; it keeps every row up to that step, and its ``summary.json`` says
``"interrupted": true`` with ``completed_steps`` (a complete run says ``false``).
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from atd3_sumo.observation import FEATURES
from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.controller import ControllerConfig, LearnedDriverController
from atd3_sumo.sumo.geometry import Corridor
from atd3_sumo.sumo.outputs import (
    COLLISION_COLUMNS,
    CsvToParquet,
    RunTally,
    TraceWriter,
    collision_record,
    emergency_braking_warnings,
    fcd_schema,
    read_ssm_conflicts,
    ssm_summary,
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


COLLISION_ACTIONS = ("none", "warn", "teleport", "remove")
"""SUMO's --collision.action values."""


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
    """Learned-driver control settings (the envelope mode among them)."""
    ssm: SSMConfig = field(default_factory=SSMConfig)
    """Surrogate safety measures."""
    collision_action: str = "warn"
    """What SUMO does on a collision (one of COLLISION_ACTIONS); reported in the summary."""
    block_steps: int = 100
    """Steps between two writes of the streamed outputs (FCD, traces)."""
    time_to_teleport_s: float = -1.0
    """SUMO's --time-to-teleport: a vehicle stuck this long jumps ahead; -1 = never."""

    def __post_init__(self):
        if self.collision_action not in COLLISION_ACTIONS:
            raise ValueError(f"collision action {self.collision_action!r} is not one of "
                             f"{COLLISION_ACTIONS}")
        if self.block_steps < 1:
            raise ValueError(f"block_steps {self.block_steps} must be at least 1")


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
        "--collision.action", cfg.collision_action, "--collision.mingap-factor", "0",
        "--collision.check-junctions", "true", "--collision-output",
        str(staging / "collisions.xml"), "--time-to-teleport", str(cfg.time_to_teleport_s),
        # FCD as CSV, converted to Parquet as it grows (SUMO's own Parquet writer keeps the
        # whole file in memory); 6 decimals keep float32 precision
        "--fcd-output", str(staging / FCD_CSV), "--precision", "6",
        "--device.ssm.probability", "1", "--device.ssm.deterministic", "true",
        "--device.ssm.measures", "TTC DRAC PET",
        "--device.ssm.thresholds", f"{s.ttc_threshold_s} {s.drac_threshold_mps2} "
                                   f"{s.pet_threshold_s}",
        "--device.ssm.range", str(s.range_m), "--device.ssm.trajectories", "false",
        "--device.ssm.file", str(staging / "ssm.xml"),
        "--no-step-log", "true", "--duration-log.disable", "true",
        "--message-log", str(staging / "sumo.log"), "--error-log", str(staging / "sumo.log"),
    ]


FCD_CSV = "fcd.csv"
"""SUMO's FCD output while the run goes (removed once converted to fcd.parquet)."""


def run_scenario(scenario: Scenario, policy: Policy, out_dir: str | Path,
                 cfg: RunConfig | None = None, hook: StepHook | None = None) -> dict:
    """Run, write traces.parquet, fcd.parquet, ssm.xml, ssm_conflicts.csv, collisions.xml,
    collisions.csv and summary.json into ``out_dir``; returns the summary. SIGINT/SIGTERM
    end the run after the current step; the summary then says ``"interrupted": true``."""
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
        with StopSignals() as stop:
            summary = _simulate(libsumo, scenario, policy, staging, cfg, hook, share,
                                duration, stop)
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        _replace_dir(staging, out_dir)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return summary


class StopSignals:
    """Within the block, SIGINT and SIGTERM only set :attr:`signal` (the run loop ends
    after its current step); the previous handlers are restored after. Outside the main
    thread signals cannot be caught, and nothing is installed."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal: int | None = None
        self._previous = {}

    def _handle(self, signum, frame) -> None:
        self.signal = signum

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def _replace_dir(new: Path, target: Path) -> None:
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{time.time_ns()}")
        target.rename(old)
    new.rename(target)
    if old is not None:
        shutil.rmtree(old)


def _simulate(libsumo, scenario, policy, staging, cfg, hook, share, duration, stop) -> dict:
    corridor = Corridor.of(scenario)
    demand = write_demand(scenario, share, staging / "demand.rou.xml", duration,
                          corridor.edge_length_m)
    caps = MaxSpeedCaps(scenario.zones)
    steps = int(round(duration / DT_S))
    traces = TraceWriter(staging / "traces", policy.history_steps, cfg.csv)
    fcd = CsvToParquet(staging / FCD_CSV, staging / "fcd.parquet", fcd_schema())
    tally = RunTally()
    collisions, departed, learned, teleports, completed = [], 0, 0, 0, 0
    with one_torch_thread():
        libsumo.start(sumo_command(scenario, demand, staging, cfg, duration) + hook.sumo_args())
        wall0 = time.perf_counter()
        try:
            controller = LearnedDriverController(policy, scenario, corridor, caps,
                                                 seed=cfg.seed * 2 + 1, dt_s=DT_S,
                                                 config=cfg.controller)
            effects = SumoDriverEffects(scenario, corridor, caps, DT_S, seed=cfg.seed * 2 + 2)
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
                teleports += libsumo.simulation.getStartingTeleportNumber()
                hook.after_step(k, controller)
                effects.step()
                cols = controller.step(t)
                tally.add(cols)
                traces.append(cols)
                collisions += [collision_record(c, t) for c in libsumo.simulation.getCollisions()]
                completed = k + 1
                if completed % cfg.block_steps == 0:
                    fcd.pump()
                if stop.signal is not None:
                    break
            wall = time.perf_counter() - wall0
        finally:
            libsumo.close()
    finalize0 = time.perf_counter()
    traces.close()
    fcd.pump(final=True)
    (staging / FCD_CSV).unlink(missing_ok=True)
    conflicts = read_ssm_conflicts(staging / "ssm.xml")
    conflicts.to_csv(staging / "ssm_conflicts.csv", index=False)
    import pandas as pd

    coll = pd.DataFrame(collisions, columns=list(COLLISION_COLUMNS))
    coll.to_csv(staging / "collisions.csv", index=False)
    finalize = time.perf_counter() - finalize0
    pairs = {tuple(sorted((c["collider"], c["victim"]))) for c in collisions}
    learned_pairs = {tuple(sorted((c["collider"], c["victim"]))) for c in collisions
                     if LEARNED_TYPE in (c["collider_type"], c["victim_type"])}
    s = cfg.ssm
    return {
        "scenario": scenario.name,
        "policy": {k: policy.metadata.get(k) for k in ("name", "data_digest", "trained")
                   if k in policy.metadata} | {"architecture": policy.spec.architecture,
                                               "history_steps": policy.history_steps},
        "seed": cfg.seed,
        "duration_s": duration,
        "steps": steps,
        "completed_steps": completed,
        "interrupted": stop.signal is not None,
        "vehicles": departed,
        "learned_vehicles": learned,
        "learned_share_requested": share,
        "learned_share_realised": learned / departed if departed else None,
        "learned_vehicle_steps": tally.vehicle_steps,
        "learned_control_steps": tally.learned_control_steps,
        "max_learned_at_once": tally.max_at_once,
        **tally.reasons(),
        "envelope": envelope_summary(policy, cfg.controller.envelope, tally),
        "glances": {"learned": controller.glances.glances_started,
                    "sumo": effects.glances.glances_started},
        "collision_action": cfg.collision_action,
        "collisions": len(pairs),
        "collisions_involving_learned": len(learned_pairs),
        "emergency_braking": {
            "sumo_warnings": emergency_braking_warnings(staging / "sumo.log"),
            "learned_braking_beyond_decel_vehicle_steps": tally.hard_braking_steps,
            "learned_braking_beyond_decel_events": tally.hard_braking_events,
        },
        "faults": {"teleports": teleports,
                   **{k: int(controller.faults.get(k, 0)) for k in
                      ("removed_vehicles", "vanished_vehicles", "off_road_vehicle_steps",
                       "leader_vanished")},
                   "invalid_action_vehicle_steps":
                       tally.reason_steps.get("invalid_action", 0)},
        "ssm": ssm_summary(conflicts, s.ttc_threshold_s, s.drac_threshold_mps2,
                           s.pet_threshold_s),
        "trace_rows": traces.table.rows,
        "wall_time_s": wall,
        "output_finalize_s": finalize,
        "real_time_factor": completed * DT_S / wall if wall > 0 else None,
        "run_config": asdict(cfg),
    }


def envelope_summary(policy: Policy, mode: str, tally: RunTally) -> dict:
    """What was in force about the training envelope, and how many learned decisions fell
    inside it. ``decisions_tested`` are the decisions of warmed-up drivers with a leader;
    under 'handover' the ones outside were driven by SUMO (reason out_of_envelope), under
    'allow' the learned driver kept them."""
    env = policy.envelope
    if env is None:
        return {"in_force": "no envelope", "decisions_tested": 0}
    tested, inside = tally.decisions_tested, tally.decisions_inside
    return {
        "in_force": mode,
        "features": list(FEATURES),
        "low": [float(x) for x in env.low],
        "high": [float(x) for x in env.high],
        "bound_percentiles": list(env.bound_percentiles),
        "decisions_tested": tested,
        "decisions_inside": inside,
        "decisions_outside": tested - inside,
        "share_inside": inside / tested if tested else None,
    }
