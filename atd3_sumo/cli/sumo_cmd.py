"""`atd3-sumo run | demo | zones`: learned drivers in SUMO scenarios (headless, libsumo)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from atd3_sumo.cli import options
from atd3_sumo.driver_population import DRIVER_MODES
from atd3_sumo.shipped import POLICY_PATH as SHIPPED_POLICY
from atd3_sumo.sumo.control.controller import ENVELOPE_MODES, ENVELOPE_RULES
from atd3_sumo.sumo.run.runner import SSM_ENGINES, SSMConfig

DEMO_SCENARIO = "highway"


def _policy_path(given: str | None, named: str | Path | None = None) -> Path:
    """``--policy``; else the policy the scenario or its overlay names (said on stderr);
    else the shipped default."""
    if given is not None:
        return Path(given)
    if named is not None:
        if not Path(named).is_file():
            raise FileNotFoundError(f"the scenario names policy {named}, which does not "
                                    "exist: pass --policy, or mend its 'policy' key")
        print(f"learned drivers: {named} (named by the scenario; --policy chooses another)",
              file=sys.stderr)
        return Path(named)
    return SHIPPED_POLICY


def _policy(given: str | None, named: str | Path | None = None):
    """The policy of :func:`_policy_path`, loaded."""
    from atd3_sumo.policy_file import load_policy

    p = _policy_path(given, named)
    if not p.is_file():
        hint = ("the shipped policy is made by `atd3-sumo train --seed 0 --out DIR` (see the "
                "README) and "
                f"saved as {SHIPPED_POLICY}" if p == SHIPPED_POLICY else "check the path")
        raise FileNotFoundError(f"policy file {p} does not exist: {hint}")
    return load_policy(p)


def _overlay_policy(overlay: Path | None) -> Path | None:
    """The policy an overlay file names, or None."""
    from atd3_sumo.sumo.scenario.overlay import named_policy, read_overlay

    return None if overlay is None else named_policy(overlay, read_overlay(overlay))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", help="policy file (default: the one the scenario or its "
                   f"overlay names, else {SHIPPED_POLICY})")
    p.add_argument("--share", type=options.share, help="share of learned drivers (default: the "
                   "scenario's; for a .sumocfg: a seeded share of all vehicles, drawn per "
                   "vehicle at departure)")
    p.add_argument("--seed", type=options.seed,
                   help="SUMO and distraction seed (default 0; for a .sumocfg: its own seed)")
    p.add_argument("--duration", type=options.positive_float,
                   help="simulated seconds (default: the scenario's)")
    p.add_argument("--csv", action="store_true", help="traces as CSV instead of Parquet")
    p.add_argument("--ssm-range", type=options.positive_float, default=SSMConfig.range_m,
                   help="distance within which conflicts are looked for, m (default "
                   "%(default)g; with SUMO's device a shorter one holds less memory in long "
                   "congested runs)")
    p.add_argument("--ssm-engine", choices=SSM_ENGINES, default=SSMConfig.engine,
                   help="who measures conflicts: 'following' (following, merging and "
                   "lane-change conflicts, TTC, DRAC, TET and TIT, in memory that does not "
                   "grow; no PET) or 'sumo' (SUMO's SSM device: crossing conflicts and PET "
                   "too; its memory grows with every encounter's history) "
                   "(default %(default)s)")
    p.add_argument("--no-ssm", action="store_true", help="no conflicts measured (far less "
                   "memory in long congested runs with SUMO's device)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-time-space", action="store_true", help="draw no time_space.png at "
                   "the end (`atd3-sumo time-space RUN_DIR` draws it later)")
    _envelope_option(p)


def _envelope_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--envelope", choices=ENVELOPE_MODES, default="handover",
                   help="decisions outside the policy's training envelope: 'handover' (SUMO "
                   "drives that step; default) or 'allow' (learned control, counted)")
    p.add_argument("--envelope-rule", choices=ENVELOPE_RULES, default="auto",
                   help="which decisions are outside: 'box' (a feature outside the training "
                   "values' range), 'spread' (an ensemble's members disagree beyond the "
                   "policy's calibrated threshold: reason uncertain), 'both'; 'auto' "
                   "(default): 'spread' where the policy has a threshold, else 'box'")
    _drivers_option(p)


def _drivers_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--drivers", choices=DRIVER_MODES, default="population",
                   help="a driver-conditioned policy's learned vehicles: 'population' (each "
                   "draws one of the training drivers, fixed by the seed and its id; default) "
                   "or 'mean' (all the unknown driver); a vehicle's or vType's atd3.driver "
                   "parameter pins one")


def _run_config(args):
    from atd3_sumo.sumo.control.controller import ControllerConfig
    from atd3_sumo.sumo.run.runner import RunConfig

    ssm = None if args.no_ssm else SSMConfig(engine=args.ssm_engine, range_m=args.ssm_range)
    return RunConfig(seed=args.seed, share=args.share, duration_s=args.duration, csv=args.csv,
                     ssm=ssm,
                     progress=not args.no_progress, drivers=args.drivers,
                     time_space=not args.no_time_space,
                     controller=ControllerConfig(envelope=args.envelope,
                                                 envelope_rule=args.envelope_rule))


def _add_demand_scale(p: argparse.ArgumentParser) -> None:
    p.add_argument("--demand-scale", type=options.positive_float, default=1.0,
                   help="factor on every flow of the scenario (default 1.0)")


def run_one(scenario_name: str, policy: str | None, out: Path, cfg, episode: str | None = None,
            demand_scale: float = 1.0, gui: bool = False) -> dict:
    """Run a shipped-style scenario (a replay scenario with its recorded leader), its flows
    scaled by ``demand_scale``, with the policy file ``policy`` (None: the scenario's, else
    the shipped default), and return its summary."""
    from atd3_sumo.sumo.run.replay import ReplayHook, load_replay_episode
    from atd3_sumo.sumo.run.runner import run_scenario
    from atd3_sumo.sumo.scenario.description import load_scenario

    scenario = replace(load_scenario(scenario_name), demand_scale=demand_scale)
    policy = _policy(policy, scenario.policy_path)
    hook = None
    if scenario.replay:
        hook = ReplayHook(scenario, load_replay_episode(scenario, episode), policy.history_steps)
        cfg = replace(cfg, duration_s=hook.duration_s)
    elif episode:
        raise ValueError(f"--episode applies to replay scenarios; {scenario.name} is not one")
    return run_scenario(scenario, policy, out, cfg, hook, gui=gui)


def _print(summary: dict, out: Path) -> int:
    """Print the summary; the exit code is 130 for a run stopped by a signal."""
    shown = {k: v for k, v in summary.items() if k != "run_config"}
    print(json.dumps(shown, indent=2))
    if summary["interrupted"]:
        print(f"interrupted after {summary['completed_steps']} of {summary['steps']} steps; "
              f"partial outputs in {out}")
        return 130
    print(f"outputs in {out}")
    return 0


def cmd_run(args) -> int:
    from atd3_sumo.sumo.run.runner import run_sumocfg
    from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles
    from atd3_sumo.sumo.scenario.sumocfg import is_sumo_config

    cfg = _run_config(args)
    if is_sumo_config(args.scenario):
        if args.episode or args.demand_scale != 1.0:
            raise ValueError("--episode and --demand-scale apply to the shipped kind of "
                             "scenario; a .sumocfg runs with its own demand")
        source = Path(args.scenario)
        out = Path(args.out) if args.out else source.parent / f"{source.stem}.atd3"
        # read once: the overlay may name the policy
        scenario = ScenarioFiles.resolve(source, args.overlay).read()
        summary = run_sumocfg(scenario, _policy(args.policy, scenario.layout.policy_path), out,
                              cfg, args.learned_vtype or (), None, args.gui)
    else:
        if args.learned_vtype or args.overlay:
            raise ValueError("--learned-vtype and --overlay apply to a .sumocfg; a scenario "
                             "folder chooses its learned drivers by --share and places zones "
                             "in its scenario.json")
        out = Path(args.out) if args.out else Path("runs") / Path(args.scenario).name
        cfg = replace(cfg, seed=0 if cfg.seed is None else cfg.seed)
        summary = run_one(args.scenario, args.policy, out, cfg, args.episode,
                          args.demand_scale, args.gui)
    return _print(summary, out)


def cmd_demo(args) -> int:
    from atd3_sumo.sumo.control.controller import ControllerConfig
    from atd3_sumo.sumo.run.runner import RunConfig

    cfg = RunConfig(seed=args.seed, drivers=args.drivers,
                    controller=ControllerConfig(envelope=args.envelope,
                                                envelope_rule=args.envelope_rule))
    return _print(run_one(DEMO_SCENARIO, None, Path(args.out), cfg,
                          demand_scale=args.demand_scale), Path(args.out))


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value} must be positive")
    return value


def cmd_zones(args) -> int:
    from atd3_sumo.studies.ray_runs import ParallelConfig
    from atd3_sumo.studies.zone_placement import StudyConfig, placement_study
    from atd3_sumo.sumo.scenario.scenario_files import ScenarioFiles

    defaults = StudyConfig()
    cfg = StudyConfig(offsets_s=tuple(args.offsets), seeds=tuple(range(args.seeds)),
                      demand_scales=tuple(args.demand_scale), shares=tuple(args.shares),
                      warmup_s=args.warmup, settle_s=args.settle, measured_s=args.measure,
                      ssm=SSMConfig(engine=args.ssm_engine) if args.ssm_engine
                      else defaults.ssm, keep_outputs=args.keep_outputs,
                      drivers=args.drivers)
    parallel = ParallelConfig(workers=args.workers, address=args.address,
                              progress=not args.no_progress)
    scenario = ScenarioFiles.resolve(args.scenario, args.overlay)
    if scenario.overlay is None:
        raise ValueError(f"{scenario.config}: a zone study needs --overlay OVERLAY.json "
                         "naming the corridor, the hotspot and the zone to move")
    policy = _policy_path(args.policy, _overlay_policy(scenario.overlay))
    try:
        result = placement_study(scenario, policy, args.out, cfg, parallel)
    except KeyboardInterrupt:
        print(f"atd3-sumo zones: interrupted; finished runs are kept in "
              f"{Path(args.out) / 'runs'}: run the same command again to resume",
              file=sys.stderr)
        return 130
    md = (result.out_dir / "summary.md").read_text()
    print(md)
    print(f"{result.executed} runs executed (warm-ups included), the others from the cache; "
          f"report in {result.out_dir}")
    if len(result.failed):
        print(f"atd3-sumo zones: {len(result.failed)} runs failed (listed in summary.md); "
              "run the same command again to retry them", file=sys.stderr)
        return 1
    return 0


def register(subparsers) -> None:
    """Add the run, demo and zones commands."""
    p = subparsers.add_parser("run", help="run a SUMO scenario headless with learned drivers")
    p.add_argument("scenario", help="your own SUMO configuration (a .sumocfg or any file "
                   "sumo -c reads, run as it is), "
                   "a shipped scenario name (highway, motorway, ring, ngsim_replay) or a scenario "
                   "folder / scenario.json")
    p.add_argument("--out", help="output folder, replaced when the run is done (default: "
                   "runs/SCENARIO; for a .sumocfg: NAME.atd3 beside it)")
    p.add_argument("--learned-vtype", nargs="+", metavar="ID", help=".sumocfg: every vehicle "
                   "of these vTypes is a learned driver (also: --share, and the "
                   'has.atd3.device param on a vType or vehicle)')
    p.add_argument("--overlay", help=".sumocfg: JSON file of zones, ad segments and hotspot "
                   "placed by edge (or lane) and position")
    p.add_argument("--gui", action="store_true", help="watch the run in sumo-gui (through "
                   "TraCI), learned vehicles coloured by attention entropy")
    p.add_argument("--episode", help="replay scenarios: NGSIM pair file to replay")
    _add_demand_scale(p)
    _common(p)
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("demo", help="the shipped policy on the shipped highway scenario")
    p.add_argument("--out", default="runs/demo", help="output folder (default runs/demo)")
    p.add_argument("--seed", type=options.seed, default=0, help="seed (default 0)")
    _envelope_option(p)
    _add_demand_scale(p)
    p.set_defaults(func=cmd_demo)

    from atd3_sumo.studies.zone_placement import StudyConfig

    study = StudyConfig()
    p = subparsers.add_parser("zones", help="deceleration-zone placement study upstream of "
                              "the scenario's hotspot (parallel SUMO runs on Ray)")
    p.add_argument("scenario", help="your SUMO configuration (.sumocfg, or any file sumo -c "
                   "reads) with --overlay, or a shipped scenario name (highway)")
    p.add_argument("--overlay", help="JSON file naming the corridor, the hotspot and the zone "
                   "to move (its length and speed), placed by edge or lane and position "
                   "(a shipped scenario: its own)")
    p.add_argument("--out", required=True, help="output folder: the report, and the cache of "
                   "finished runs under runs/ and states/ (a rerun resumes from it)")
    p.add_argument("--offsets", type=options.non_negative_float, nargs="+",
                   default=list(study.offsets_s),
                   help="zone end before the hotspot, seconds of driving at the zone speed "
                   f"(default {' '.join(f'{o:g}' for o in study.offsets_s)}; no zone and the "
                   "paper's 0.3 are always run)")
    p.add_argument("--seeds", type=options.positive_int, default=len(study.seeds),
                   help=f"seeds 0..N-1, each run in every placement (default "
                   f"{len(study.seeds)})")
    p.add_argument("--demand-scale", type=options.positive_float, nargs="+", default=[1.0],
                   help="factors on the demand, SUMO's --scale (default 1.0)")
    p.add_argument("--shares", type=options.share, nargs="+", default=list(study.shares),
                   help="shares of learned drivers, 0 = SUMO's drivers only (default "
                   f"{' '.join(f'{s:g}' for s in study.shares)})")
    p.add_argument("--warmup", type=options.positive_float, default=study.warmup_s,
                   help="simulated seconds from the configuration's begin, without a zone, "
                   "before the saved state every placement of a seed starts from (default "
                   f"{study.warmup_s:g})")
    p.add_argument("--settle", type=options.non_negative_float, default=study.settle_s,
                   help="seconds dropped after that start, as the zone takes effect (default "
                   f"{study.settle_s:g})")
    p.add_argument("--measure", type=options.positive_float, default=study.measured_s,
                   help=f"seconds measured per run (default {study.measured_s:g})")
    p.add_argument("--ssm-engine", choices=SSM_ENGINES, help="who measures conflicts "
                   f"(default {study.ssm.engine})")
    p.add_argument("--workers", type=options.positive_int,
                   help="runs at once on a local Ray (default: the "
                   "number of cores)")
    p.add_argument("--address", help="join a running Ray cluster (e.g. 'auto' or HOST:6379) "
                   "instead of starting a local one")
    p.add_argument("--policy", help="policy file (default: the one the scenario or its "
                   f"overlay names, else {SHIPPED_POLICY})")
    p.add_argument("--keep-outputs", action="store_true", help="keep every run's SUMO outputs "
                   "under OUT/runs/ (large)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _drivers_option(p)
    p.set_defaults(func=cmd_zones)
