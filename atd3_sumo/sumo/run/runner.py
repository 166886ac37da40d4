"""Run a scenario headless with libsumo and write its outputs into a folder: a shipped
scenario (:func:`run_scenario`), or a user's own .sumocfg as it is (:func:`run_sumocfg`:
the configuration's options are honoured, its own outputs are written where it says, and
the summary states the collision settings in force).

A shipped scenario's SUMO runs with: 0.1 s steps (the policy's), ``--step-method.ballistic``
(position moves by the trapezoid of the speeds, as in the replay physics), a seed always,
collisions detected on physical contact only (``--collision.mingap-factor 0``, junctions too)
and handled as
``RunConfig.collision_action`` says (default ``warn``: kept, so no teleport or removal hides
one), jam teleports off (by default), an SSM device on every vehicle (TTC, DRAC, PET).
Faults are survived and counted in the summary: teleports, vehicles removed mid-run,
leaders that vanish, invalid actor outputs, emergency braking, collisions.

Outputs are streamed (:mod:`atd3_sumo.sumo.outputs.traces`): traces and FCD go to disk in blocks
as the run goes, so memory stays flat in run length. Everything is written into a staging
folder ``.<out>.partial-*`` next to ``out_dir`` and moved into place only at the end: a
failed run leaves nothing half-written. SIGINT or SIGTERM stop the run cleanly at the end of
the current step; it keeps every row up to that step, and its ``summary.json`` says
``"interrupted": true`` with ``completed_steps`` (a complete run says ``false``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import threading
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

from atd3_sumo.interrupt import replace_dir, staging_dir
from atd3_sumo.policy_file import Policy
from atd3_sumo.sumo.control.controller import ControllerConfig, LearnedDriverController
from atd3_sumo.sumo.control.learned_drivers import LearnedDrivers
from atd3_sumo.sumo.outputs.fcd import fcd_rows, fcd_schema
from atd3_sumo.sumo.outputs.following_conflicts import FollowingConflicts
from atd3_sumo.sumo.outputs.safety_events import COLLISION_COLUMNS, emergency_braking_warnings
from atd3_sumo.sumo.outputs.ssm import read_ssm_conflicts, ssm_summary
from atd3_sumo.sumo.outputs.tables import CsvToParquet
from atd3_sumo.sumo.outputs.time_space import write_run_time_space
from atd3_sumo.sumo.scenario.description import LEARNED_TYPE, Scenario, write_demand
from atd3_sumo.sumo.scenario.geometry import Corridor
from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles, SumoScenario
from atd3_sumo.sumo.scenario.sumocfg import RouteScan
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


SSM_ENGINES = ("following", "sumo")
"""Who measures conflicts: :mod:`atd3_sumo.sumo.outputs.following_conflicts` (following, merging
and lane-change conflicts with TET and TIT, flat memory, no PET; the default), or SUMO's
SSM device."""


@dataclass(frozen=True)
class SSMConfig:
    """Surrogate safety measures: who measures them, and their settings."""

    engine: str = "following"
    """'following': following, merging and lane-change conflicts with TET and TIT, measured
    as the run goes in memory that does not grow (no PET, no crossing conflicts); 'sumo':
    SUMO's SSM device (crossing conflicts and PET too; it keeps every encounter's history,
    most of a long congested run's memory)."""
    range_m: float = 50.0
    """Distance within which other vehicles are scanned for conflicts, m."""
    ttc_threshold_s: float = 3.0
    """A conflict is logged when TTC falls below this, s."""
    drac_threshold_mps2: float = 3.0
    """... or DRAC rises above this, m/s²."""
    pet_threshold_s: float = 2.0
    """... or PET falls below this, s (SUMO's device only)."""

    def __post_init__(self):
        if self.engine not in SSM_ENGINES:
            raise ValueError(f"SSM engine {self.engine!r} is not one of {SSM_ENGINES}")


COLLISION_ACTIONS = ("none", "warn", "teleport", "remove")
"""SUMO's --collision.action values."""


@dataclass(frozen=True)
class RunConfig:
    """One headless run."""

    seed: int | None = 0
    """SUMO's and the glance processes' seed; None (a user's .sumocfg only): the
    configuration's own."""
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
    ssm: SSMConfig | None = field(default_factory=SSMConfig)
    """Surrogate safety measures; None: no SSM device (SUMO's device keeps the history of
    every pair of vehicles within its range, most of a long congested run's memory)."""
    collision_action: str = "warn"
    """What SUMO does on a collision (one of COLLISION_ACTIONS); reported in the summary."""
    block_steps: int = 100
    """Steps between two writes of the streamed outputs (FCD, traces)."""
    time_to_teleport_s: float = -1.0
    """SUMO's --time-to-teleport: a vehicle stuck this long jumps ahead; -1 = never."""
    drivers: str = "population"
    """Who drives the learned vehicles of a driver-conditioned policy: 'population' (each
    draws a training driver, fixed by the seed and its id) or 'mean' (the unknown driver,
    one behaviour for all); a vehicle's or vType's ``atd3.driver`` parameter pins one."""
    time_space: bool = True
    """Draw ``time_space.png`` at the end, where the scenario or overlay names a corridor
    (off for runs whose outputs are not kept, e.g. a study's)."""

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


def output_options(staging: Path, ssm: SSMConfig | None, taken=frozenset(),
                   precision: bool = True) -> list[str]:
    """atd3-sumo's SUMO outputs, written into ``staging``; an output the user's own
    configuration sets (an option in ``taken``) is left to it; ``ssm`` None: no SSM;
    ``precision``: 6 decimals in every output (SUMO's precision is global: a user's
    configuration keeps its own)."""
    opts = []
    if "fcd-output" not in taken:
        # FCD as CSV, converted to Parquet as it grows (SUMO's own Parquet writer keeps the
        # whole file in memory); 6 decimals keep float32 precision
        opts += ["--fcd-output", str(staging / FCD_CSV)]
        if precision:
            opts += ["--precision", "6"]
    if "collision-output" not in taken:
        opts += ["--collision-output", str(staging / "collisions.xml")]
    if ssm is not None and ssm.engine == "sumo" and \
            not any(o.startswith("device.ssm.") for o in taken):
        opts += ["--device.ssm.probability", "1", "--device.ssm.deterministic", "true",
                 "--device.ssm.measures", "TTC DRAC PET",
                 "--device.ssm.thresholds", f"{ssm.ttc_threshold_s} {ssm.drac_threshold_mps2} "
                                            f"{ssm.pet_threshold_s}",
                 "--device.ssm.range", str(ssm.range_m), "--device.ssm.trajectories", "false",
                 "--device.ssm.file", str(staging / "ssm.xml")]
    if not taken & {"log", "message-log", "error-log"}:
        opts += ["--message-log", str(staging / SUMO_LOG), "--error-log",
                 str(staging / SUMO_LOG)]
    return opts + ["--no-step-log", "true", "--duration-log.disable", "true"]


def sumo_command(scenario: Scenario, demand: Path, staging: Path, cfg: RunConfig,
                 duration_s: float) -> list[str]:
    """The SUMO command line of a shipped scenario's run."""
    return [
        "sumo", "--net-file", str(scenario.net_path), "--route-files", str(demand),
        "--begin", "0", "--end", str(duration_s), "--step-length", str(DT_S),
        "--step-method.ballistic", "true", "--seed", str(int(cfg.seed)),
        "--collision.action", cfg.collision_action, "--collision.mingap-factor", "0",
        "--collision.check-junctions", "true", "--time-to-teleport", str(cfg.time_to_teleport_s),
        *output_options(staging, cfg.ssm),
    ]


FCD_CSV = "fcd.csv"
"""SUMO's FCD output while the run goes (removed once converted to fcd.parquet)."""
SUMO_LOG = "sumo.log"
"""SUMO's message and error log of a run."""
SAVE_STATE_LOG = "save_state.log"
"""What SUMO said while saving the run's state (``save_state``)."""


def run_scenario(scenario: Scenario, policy: Policy, out_dir: str | Path,
                 cfg: RunConfig | None = None, hook: StepHook | None = None,
                 gui: bool = False) -> dict:
    """Run, write traces.parquet, fcd.parquet, ssm.xml, ssm_conflicts.csv, collisions.xml,
    collisions.csv, learned_vehicles.csv, summary.json and time_space.png into ``out_dir``;
    returns the summary. SIGINT/SIGTERM end the run after the current step; the summary then says
    ``"interrupted": true``. ``gui``: watch it in sumo-gui (not with a hook, which drives
    libsumo itself)."""
    if gui and hook is not None:
        raise ValueError(f"scenario {scenario.name} drives SUMO through libsumo from a hook "
                         "(a replayed recording) and cannot be watched in sumo-gui")
    cfg = cfg or RunConfig()
    hook = hook or StepHook()
    share = scenario.learned_share if cfg.share is None else float(cfg.share)
    if not 0.0 <= share <= 1.0 or math.isnan(share):
        raise ValueError(f"learned share {share} is outside [0, 1]")
    duration = scenario.duration_s if cfg.duration_s is None else float(cfg.duration_s)
    if not duration > 0:
        raise ValueError(f"duration {duration} s must be positive")
    if cfg.seed is None:
        raise ValueError("a shipped scenario's run needs a seed")

    def setup(staging: Path) -> Launch:
        demand = write_demand(scenario, share, staging / "demand.rou.xml", duration,
                              Corridor.of(scenario).edge_length_m)
        return Launch(sumo_command(scenario, demand, staging, cfg, duration) + hook.sumo_args(),
                      int(round(duration / DT_S)), vtypes=(LEARNED_TYPE,), share=None,
                      device_param=False, gui=gui)

    return _run(setup, scenario, policy, out_dir, cfg, hook, {"scenario": scenario.name},
                {"learned_share_requested": share})


@dataclass(frozen=True)
class Launch:
    """How one run starts SUMO and chooses its learned drivers."""

    command: list
    """SUMO's command line."""
    steps: int | None
    """Steps to run; None: until every vehicle has left."""
    vtypes: tuple = ()
    """vTypes whose vehicles are learned."""
    share: float | None = None
    """Seeded share of the other vehicles that are learned."""
    device_param: bool = True
    """Whether has.atd3.device marks learned drivers."""
    routes: RouteScan | None = None
    """What the route and additional files define (None: LearnedDrivers scans them)."""
    taken: frozenset = frozenset()
    """Output options the user's configuration sets itself (left to it)."""
    gui: bool = False
    """Run in sumo-gui through TraCI, learned vehicles coloured by attention entropy."""
    own_collisions: bool = False
    """The configuration's own collision and teleport options are in force, not the
    RunConfig's (a user's configuration)."""
    save_state: Path | None = None
    """Save SUMO's state (random number generators included) here after the last step."""


def run_sumocfg(scenario: SumoScenario | str | Path, policy: Policy, out_dir: str | Path,
                cfg: RunConfig | None = None, vtypes=(), overlay: str | Path | None = None,
                gui: bool = False, *, load_state: str | Path | None = None,
                save_state: str | Path | None = None, sumo_args=()) -> dict:
    """Run a user's own SUMO configuration as it is, with learned drivers chosen by
    ``vtypes``, ``cfg.share`` and the has.atd3.device parameter; zones, ads and a hotspot
    from the overlay. ``scenario``: the configuration read once
    (:meth:`~atd3_sumo.sumo.scenario.scenario_files.ScenarioFiles.read`), or its path,
    read here with ``overlay``. The configuration's own outputs are written where it says;
    atd3-sumo's (as for :func:`run_scenario`) into ``out_dir``. ``cfg.seed`` None keeps the
    configuration's seed; ``cfg.duration_s`` sets the end (begin + duration).

    ``load_state``: start from a state SUMO saved (the run then begins at its time; the
    learned drivers take over the chosen vehicles on the road, each with a fresh
    observation window); ``save_state``: save the state after the last step (with the
    random number generators, so a run loading it goes on as this one would; in a process
    that has run a simulation before, SUMO's saved generator counts include that one's
    draws, so the state loads to other draws than a fresh process's would: a warning
    says so, and the zone study saves each warm-up in a process of its own);
    ``sumo_args``: further SUMO options (outputs, detectors, ``--scale``)."""
    if not isinstance(scenario, SumoScenario):
        scenario = ScenarioFiles(Path(scenario).resolve(), None if overlay is None
                                 else Path(overlay)).read()
    elif overlay is not None:
        raise ValueError("give the overlay with the scenario's files, not beside a scenario "
                         "already read")
    cfg = cfg or RunConfig()
    sumocfg, scan = scenario.config, scenario.routes
    sumocfg.check_step_length(policy.dt_s)
    vtypes = tuple(vtypes)
    scan.check_selected(vtypes, str(sumocfg.path))
    if not vtypes and cfg.share is None and not (scan.device_ids or scan.device_vtypes):
        raise ValueError(f"{sumocfg.path}: no learned drivers chosen: pass --learned-vtype, "
                         "--share, or mark vTypes or vehicles with <param "
                         'key="has.atd3.device" value="true"/>')
    begin = sumocfg.begin_s if load_state is None else state_time_s(load_state)
    if load_state is not None and cfg.duration_s is None:
        raise ValueError("a run from a saved state needs a duration")
    end = sumocfg.end_s if cfg.duration_s is None else begin + cfg.duration_s
    layout = replace(scenario.layout, duration_s=math.inf if end is None else end - begin)
    taken = frozenset(sumocfg.options)

    def setup(staging: Path) -> Launch:
        command = ["sumo", "-c", str(sumocfg.path),
                   *output_options(staging, cfg.ssm, taken, precision=False)]
        if cfg.seed is not None:
            command += ["--seed", str(int(cfg.seed))]
        if load_state is not None:
            command += ["--load-state", str(Path(load_state).resolve()), "--begin", str(begin)]
        if cfg.duration_s is not None:
            command += ["--end", str(end)]
        if save_state is not None:
            command += ["--save-state.rng", "true"]
        command += [str(a) for a in sumo_args]
        steps = None if end is None else int(round((end - begin) / DT_S))
        return Launch(command, steps, vtypes=vtypes, share=cfg.share,
                      routes=scan, taken=taken, gui=gui, own_collisions=True,
                      save_state=None if save_state is None else Path(save_state).resolve())

    return _run(setup, layout, policy, out_dir, cfg, StepHook(),
                {"scenario": str(sumocfg.path)},
                {"learned_share_requested": cfg.share,
                 "selection": {"vtypes": list(vtypes), "share": cfg.share,
                               "device_param": "has.atd3.device"},
                 "outputs_left_to_the_configuration": sorted(
                     o for o in taken if o.endswith("-output") or o.startswith("device.ssm.")
                     or o in ("log", "message-log", "error-log"))})


def _run(setup, scenario: Scenario, policy: Policy, out_dir, cfg: RunConfig,
         hook: StepHook, head: dict, tail: dict) -> dict:
    """Stage, simulate, move into place (see the module docstring); the summary is
    ``head``, the simulation's, ``tail``."""
    out_dir = Path(out_dir).resolve()
    staging = staging_dir(out_dir)
    try:
        with StopSignals() as stop:
            summary = {**head, **_simulate(setup(staging), scenario, policy, staging, cfg,
                                           hook, stop), **tail}
        (staging / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if cfg.time_space:  # time_space.png, where the scenario names a corridor
            write_run_time_space(staging, scenario)
        replace_dir(staging, out_dir)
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


def _simulate(launch: Launch, scenario: Scenario, policy: Policy, staging: Path,
              cfg: RunConfig, hook: StepHook, stop: StopSignals) -> dict:
    command = launch.command
    if launch.gui:
        import traci as sumo

        from atd3_sumo.sumo.run.gui import gui_command

        command = gui_command(command)
    else:
        sumo = require_libsumo()
    fcd = None if "fcd-output" in launch.taken else \
        CsvToParquet(staging / FCD_CSV, staging / "fcd.parquet", fcd_schema(),
                     transform=fcd_rows)
    seed = cfg.seed
    completed = 0
    with one_torch_thread():
        _start(sumo, command, staging, launch.gui, saves_state=launch.save_state is not None)
        wall0 = time.perf_counter()
        try:
            if seed is None:
                seed = int(sumo.simulation.getOption("seed"))
            collision = _collision_settings(sumo)
            colour = None
            if launch.gui:
                from atd3_sumo.sumo.run.gui import attention_colours

                colour = partial(attention_colours, history_steps=policy.history_steps)
            meter = (FollowingConflicts(cfg.ssm.range_m, cfg.ssm.ttc_threshold_s,
                                        cfg.ssm.drac_threshold_mps2, sumo)
                     if cfg.ssm is not None and cfg.ssm.engine == "following" else None)
            drivers = LearnedDrivers(policy, launch.vtypes, launch.share, seed=seed,
                                     scenario=scenario, traces_dir=staging, csv=cfg.csv,
                                     config=cfg.controller, sumo=sumo,
                                     device_param=launch.device_param,
                                     routes=launch.routes, colour=colour,
                                     drivers=cfg.drivers)
            collision |= drivers.collision_rule.describe()
            from tqdm import tqdm

            bar = tqdm(total=launch.steps, desc=f"{scenario.name}", unit="step",
                       disable=not cfg.progress, mininterval=1.0)
            k = 0
            while launch.steps is None or k < launch.steps:
                if launch.steps is None and sumo.simulation.getMinExpectedNumber() == 0:
                    break
                hook.before_step(k)
                try:
                    sumo.simulationStep()
                except sumo.FatalTraCIError:  # the sumo-gui window was closed
                    stop.signal = signal.SIGTERM
                    break
                hook.after_step(k, drivers.controller)
                drivers.step()
                if meter is not None:
                    meter.step(drivers.time_s)
                completed = k = k + 1
                bar.update()
                if fcd is not None and completed % cfg.block_steps == 0:
                    fcd.pump()
                if stop.signal is not None:
                    break
            bar.close()
            if launch.save_state is not None and stop.signal is None:
                # SUMO warns once per vehicle whose device keeps no state (a driverstate
                # device is made afresh on loading): kept in the run's folder, not the console
                with stderr_to(staging / SAVE_STATE_LOG):
                    sumo.simulation.saveState(str(launch.save_state))
            wall = time.perf_counter() - wall0
            finalize0 = time.perf_counter()
            drivers.close()  # gives the speed modes back while SUMO still runs
        finally:
            try:
                sumo.close()
            except Exception:  # noqa: BLE001 - a closed sumo-gui has nothing left to close
                if not launch.gui:
                    raise
    if fcd is not None:
        fcd.pump(final=True)
        (staging / FCD_CSV).unlink(missing_ok=True)
    s = cfg.ssm
    if s is None:
        ssm = "off (no SSM device in this run)"
    elif meter is not None or (staging / "ssm.xml").is_file():
        conflicts = meter.close() if meter is not None else \
            read_ssm_conflicts(staging / "ssm.xml")
        conflicts.to_csv(staging / "ssm_conflicts.csv", index=False)
        ssm = {"engine": s.engine} | ssm_summary(
            conflicts, s.ttc_threshold_s, s.drac_threshold_mps2, s.pet_threshold_s,
            pet_measured=meter is None)
    else:
        ssm = "the configuration's own SSM device (its own file)"
    import pandas as pd

    pd.DataFrame(drivers.collisions, columns=list(COLLISION_COLUMNS)).to_csv(
        staging / "collisions.csv", index=False)
    drivers.learned_vehicles().to_csv(staging / "learned_vehicles.csv", index=False)
    finalize = time.perf_counter() - finalize0
    steps = launch.steps if launch.steps is not None else completed
    run = drivers.summary()
    run["emergency_braking"] = {
        "sumo_warnings": emergency_braking_warnings(staging / SUMO_LOG),
        **run["emergency_braking"]}
    return {
        # what tells two policy files apart: their training data and run
        "policy": {k: policy.metadata[k] for k in ("trainer", "train_digest", "best_update")
                   if k in policy.metadata}
                  | {"seed": (policy.metadata.get("config") or policy.metadata.get(
                      "distillation") or {}).get("seed"),
                     "architecture": policy.spec.architecture,
                     "history_steps": policy.history_steps},
        "seed": seed,
        "duration_s": steps * DT_S,
        "steps": steps,
        "completed_steps": completed,
        "interrupted": stop.signal is not None,
        **run,
        "collision_action": collision["action"],
        "collision_definition": collision,
        "ssm": ssm,
        "wall_time_s": wall,
        "output_finalize_s": finalize,
        "real_time_factor": completed * DT_S / wall if wall > 0 else None,
        "run_config": _run_config_in_force(cfg, launch),
    }


def _run_config_in_force(cfg: RunConfig, launch: Launch) -> dict:
    """The run's settings; a user's configuration keeps its own collision and teleport
    options (stated in ``collision_definition``), so the RunConfig's are left out."""
    out = asdict(cfg)
    if launch.own_collisions:
        del out["collision_action"], out["time_to_teleport_s"]
    return out


def state_time_s(path: str | Path) -> float:
    """The simulated time a SUMO state file (plain or gzipped XML) was saved at, s."""
    import gzip
    import re

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"SUMO state {p} does not exist")
    with (gzip.open(p, "rt") if p.suffix == ".gz" else p.open()) as f:
        head = f.read(1 << 16)
    found = re.search(r'<snapshot\b[^>]*\btime="([^"]+)"', head)
    if found is None:
        raise ValueError(f"{p} is not a SUMO state file (no <snapshot time=...>)")
    return float(found.group(1))


GUI_CONNECT_RETRIES = 10
"""Seconds (one try each) TraCI waits for sumo-gui to accept its connection."""


_LIBSUMO_STARTS = 0
"""Simulations this process has started in libsumo (its random generator counts are per
process, not per simulation)."""


def _start(sumo, command: list, staging: Path, gui: bool = False,
           saves_state: bool = False) -> None:
    """Start SUMO; a configuration that does not load raises ValueError with SUMO's own
    message (which libsumo prints on the process's stderr before its logs are open; its
    last lines are kept). ``saves_state``: warn if libsumo ran a simulation before."""
    global _LIBSUMO_STARTS
    if not gui and _LIBSUMO_STARTS and saves_state:
        warnings.warn("saving a state in a process that ran a simulation before: SUMO counts "
                      "the random draws of every simulation of the process, so the saved "
                      "state loads to other random draws than one saved by a fresh process "
                      "(save states from a fresh process for a reproducible start)",
                      stacklevel=3)
    if not gui:
        _LIBSUMO_STARTS += 1
    said = staging / "sumo_start.err"
    try:
        with stderr_to(said):
            if gui:
                sumo.start(command, numRetries=GUI_CONNECT_RETRIES)
            else:
                sumo.start(command)
    except (sumo.TraCIException, sumo.FatalTraCIError) as exc:
        log = staging / SUMO_LOG
        text = "\n".join(p.read_text(errors="replace").strip() for p in (said, log)
                         if p.is_file()).strip()
        text = "\n".join(text.splitlines()[-8:])[-1500:]
        raise ValueError(f"SUMO could not load the simulation: {text or exc}") from exc
    finally:
        if said.is_file():
            sys.stderr.write(said.read_text(errors="replace"))  # warnings stay visible
            said.unlink()


@contextmanager
def stderr_to(path: Path):
    """Within the block, file descriptor 2 (C++ code's stderr too) writes into ``path``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with path.open("wb") as f:
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _collision_settings(sumo) -> dict:
    """The collision options in force (the rule each vType's learned drivers keep is added
    by :meth:`CollisionRule.describe`)."""
    get = sumo.simulation.getOption
    return {"action": get("collision.action"),
            "mingap_factor": float(get("collision.mingap-factor")),
            "check_junctions": get("collision.check-junctions") == "true",
            "time_to_teleport_s": float(get("time-to-teleport"))}
