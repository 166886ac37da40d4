"""`train`, `evaluate` and `attention`: learn an ATD3 driver, judge it, read its attention."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from atd3_sumo.cli import options
from atd3_sumo.driver_population import PROTOCOLS
from atd3_sumo.training.overrides import merged

TRAINERS = ("closed-loop", "population", "ensemble", "distil", "closed-loop+td3", "td3")
"""closed-loop: the ATD3 actor trained on full-horizon closed-loop rollouts; population: the
same recipe with the driver-conditioned actor (a learned vector per training driver);
ensemble: K population members cross-validated over drivers in one file; distil: smaller
students of an ensemble's members (``--teacher``), cross-validated as it is;
closed-loop+td3: then TD3 from that actor (critics warmed up, actor anchored); td3: the
paper's ATD3, TD3 from a random actor."""


def register(sub) -> None:
    p = sub.add_parser("train", help="train a car-following driver on the training split")
    p.add_argument("--trainer", choices=TRAINERS, default="closed-loop",
                   help="closed-loop (default), population (the same with a driver vector "
                        "per training driver), ensemble (K population members "
                        "cross-validated over drivers: the default's teacher), distil "
                        "(smaller students of --teacher's members: the default), "
                        "closed-loop+td3, or td3 (the paper's ATD3 from scratch)")
    p.add_argument("--teacher", type=Path,
                   help="distil: the ensemble policy file to distil, trained on the same "
                        "prepared cache (train --trainer ensemble)")
    p.add_argument("--config", type=Path,
                   help="JSON file of config fields to override (ClosedLoopConfig for "
                        "closed-loop and population, EnsembleConfig for ensemble, "
                        "DistillConfig for distil, TD3Config "
                        'for td3; for closed-loop+td3 {"closed_loop": {...}, "td3": {...}})')
    p.add_argument("--seed", type=options.seed, help="random seed (overrides the config)")
    p.add_argument("--epochs", type=options.positive_int,
                   help="TD3 epochs (overrides the config)")
    options.add_cache(p, "prepared on first use")
    p.add_argument("--resume", action="store_true", help="continue from OUT's checkpoint")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=_train)

    p = sub.add_parser("evaluate", help="closed-loop RMSPE, spacing error and collisions")
    p.add_argument("policy", type=Path, help="policy file (.pt)")
    _add_data_args(p)
    p.add_argument("--driver", choices=PROTOCOLS,
                   help="what is known of each driver, beside IDMs that know as much: "
                        "population (nothing; z = prior mean, and z drawn), personal (z and "
                        "IDM fitted on the first --observe-s of each episode, the rest "
                        "scored), oracle (z and IDM fitted on the scored data); default: the "
                        "plain table")
    p.add_argument("--observe-s", type=options.positive_float, default=10.0, metavar="K",
                   help="personal: seconds observed per episode (default 10)")
    p.add_argument("--json", type=Path, help="write the metrics as JSON here")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("attention", help="attention β of every test driver, and the findings")
    p.add_argument("policy", type=Path, help="policy file (.pt) of an attention model")
    _add_data_args(p)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=_attention)


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, action="append", metavar="PATH",
                   help="an NGSIM file or directory (any layout of ../shared/ngsim) instead "
                        "of the prepared split; repeat for several")
    p.add_argument("--split", default="test", choices=("train", "validation", "test"),
                   help="prepared split to use without --data (default test)")
    p.add_argument("--episode-steps", type=options.positive_int, default=400, metavar="N",
                   help="simulated steps per episode after the 10 observed warm-up rows "
                        "(default 400 = the paper's 40 s); shorter events are windows of "
                        "10 + N rows")
    options.add_cache(p, "prepared on first use")


def load_prepared(name: str, cache: Path | None):
    """A prepared split, preparing the cache from the default NGSIM sources on first use."""
    from atd3_sumo.data.paths import default_cache_dir
    from atd3_sumo.data.prepare import MANIFEST_FILE, format_summary, load_split, prepare

    cache_dir = Path(cache or default_cache_dir())
    if not (cache_dir / f"{name}.npz").is_file() and not (cache_dir / MANIFEST_FILE).is_file():
        print(f"no prepared episodes in {cache_dir}: preparing them first "
              "(atd3-sumo data prepare)", flush=True)
        print(format_summary(prepare(out=cache_dir, progress=True)), flush=True)
    return load_split(name, cache_dir)


def _episodes(args):
    """The episodes to score; files or pairs of --data left out are said on stderr."""
    from atd3_sumo.data.config import EpisodeConfig, PrepareConfig
    from atd3_sumo.data.episodes import rewindow
    from atd3_sumo.data.prepare import load_episodes
    from atd3_sumo.data.table import IngestReport

    episode = EpisodeConfig(sim_steps=args.episode_steps)
    if not args.data:
        return rewindow(load_prepared(args.split, args.cache), episode)
    report = IngestReport()
    episodes = load_episodes(args.data, PrepareConfig(episodes=episode), report=report)
    for i in report.of_kind("rejected_file") + report.of_kind("rejected_pair"):
        print(f"atd3-sumo {args.command}: left out {i.describe()}", file=sys.stderr)
    return episodes


def _train(args) -> int:
    from atd3_sumo.evaluation.report import evaluate_by_site, format_metrics, model_card
    from atd3_sumo.interrupt import Interrupted, StopRequest

    try:
        overrides = json.loads(args.config.read_text()) if args.config else {}
        if not isinstance(overrides, dict):
            raise TypeError("the file holds no JSON object")
    except (TypeError, ValueError) as exc:  # not JSON, not an object
        raise ValueError(f"--config {args.config}: not a configuration ({exc})") from exc
    if (args.trainer == "distil") != (args.teacher is not None):
        raise ValueError("--teacher names the ensemble to distil, and only --trainer distil "
                         "takes one")
    try:
        configs = None if args.trainer in ("ensemble", "distil") else _stage_configs(
            args, overrides)
        ensemble = _ensemble_config(args, overrides) if args.trainer == "ensemble" else None
        distil = _distil_config(args, overrides) if args.trainer == "distil" else None
    except ValueError as exc:
        raise ValueError(f"--config {args.config}: {exc}") from exc
    train, validation, test = (load_prepared(s, args.cache)
                               for s in ("train", "validation", "test"))
    if distil is not None:  # refused before anything is written
        from atd3_sumo.training.distillation import load_teacher

        try:
            load_teacher(args.teacher, train)
        except ValueError as exc:
            raise ValueError(f"--teacher {exc}") from exc
    args.out.mkdir(parents=True, exist_ok=True)
    if ensemble is not None:
        policy, stages = _train_ensemble(args, ensemble, train, validation)
    elif distil is not None:
        policy, stages = _train_distilled(args, distil, train, validation)
    else:
        with StopRequest("training stops at its next checkpoint, keeping it") as stop:
            try:
                policy, stages = _train_stages(args, *configs, train, validation, stop)
            except Interrupted as exc:
                print(f"atd3-sumo train: {exc}; continue with the same command and --resume",
                      file=sys.stderr)
                return 128 + stop.signum
    metrics = evaluate_by_site(policy, test)
    wall_s = sum(w for _, w in stages)
    policy.metadata.update({"train_wall_s": wall_s, "test_metrics": metrics,
                            "stages": [{"trainer": t, "wall_s": w} for t, w in stages]})
    policy.save(args.out / "policy.pt")
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (args.out / "model_card.md").write_text(model_card(policy, metrics))
    md = policy.metadata
    them = "students" if "distillation" in md else "members"  # of an ensemble's file
    if "best_update" in md:
        kept = f"update {md['best_update']}"
    elif "members" in md:
        kept = f"{them}' updates " + ", ".join(str(m["best_update"]) for m in md["members"])
    else:
        kept = f"epoch {md.get('best_epoch')}" + (
            " (the starting actor: TD3 did not improve on it)" if md.get("best_epoch") == -1
            else "")
    took = (f"trained in {wall_s:.0f} s" if "members" not in md else
            f"{them} trained in {wall_s:.0f} s of compute in all ({md['ensemble_wall_s']:.0f}"
            f" s wall in this run, finished {them} kept)")
    print(f"{took}; best validation RMSPE {100 * md['val_rmspe']:.2f} % ({kept})")
    print(format_metrics(metrics, "test split"))
    history = f"{them[:-1]}_k/history.jsonl" if "members" in md else "history.jsonl"
    print(f"wrote {args.out / 'policy.pt'}, {history}, metrics.json, model_card.md")
    return 0


def _stage_configs(args, overrides: dict):
    """The closed-loop config (None without that stage) and the TD3 fields (None without
    TD3) of ``args.trainer``; a --config a stage would refuse raises ValueError here,
    before any data is read."""
    from atd3_sumo.training.closed_loop import ClosedLoopConfig, population_recipe
    from atd3_sumo.training.td3 import TD3Config

    both = args.trainer == "closed-loop+td3"
    cl, td3 = None, None
    if args.trainer.startswith("closed-loop") or args.trainer == "population":
        base = population_recipe() if args.trainer == "population" else ClosedLoopConfig()
        cl = ClosedLoopConfig.from_dict(merged(base.to_dict(),
                                                overrides.get("closed_loop", {}) if both
                                                else overrides))
        if args.seed is not None:
            cl = replace(cl, seed=args.seed)
    if args.trainer.endswith("td3"):
        td3 = overrides.get("td3", {}) if both else overrides
        TD3Config.from_dict(merged(TD3Config().to_dict(), td3))
    return cl, td3


def _ensemble_config(args, overrides: dict):
    """The ensemble recipe of ``--config`` and ``--seed``, checked before any data is read."""
    from atd3_sumo.training.ensemble import EnsembleConfig

    config = EnsembleConfig.from_dict(overrides)
    return replace(config, seed=args.seed) if args.seed is not None else config


def _train_ensemble(args, config, train, validation):
    """Train (or resume: finished members are kept in OUT/member_k) and calibrate."""
    from atd3_sumo.training.ensemble import train_ensemble

    print(f"training an ensemble of {config.members} driver-conditioned members, each "
          f"without one of {config.members} folds of the {len(set(train.driver_id))} training "
          f"drivers and kept by it (seeds {config.seed}..{config.seed + config.members - 1}, "
          f"{config.member.updates} updates each, {config.workers} at a time); then the "
          f"combination and spread threshold are chosen on the {len(validation)} validation "
          "episodes", flush=True)
    policy = train_ensemble(config, train, validation, args.out, args.cache)
    _print_calibration(policy)
    # a member's time is its own (members run side by side): their sum is the compute
    return policy, [(f"{config.members} closed-loop members, summed",
                     policy.metadata["train_time_s"])]


def _print_calibration(policy) -> None:
    """What the validation split chose for an ensemble."""
    c = policy.metadata["calibration"]
    t = c["spread_threshold"]
    drawn = t.get("drawn_threshold_mps2")
    print(f"combination: {c['combine']} (validation driver-mean RMSPE "
          + ", ".join(f"{k} {100 * v['rmspe_driver_mean']:.2f} %"
                      for k, v in c["validation"].items())
          + f"); spread threshold {t['threshold_mps2']:.3f} m/s² "
          + ("" if drawn is None else f"(unknown driver), {drawn:.3f} m/s² (drawn drivers) ")
          + f"(p{t['percentile']:g} of {t['rows']} closed-loop validation decisions)",
          flush=True)


def _distil_config(args, overrides: dict):
    """The distillation of ``--config`` and ``--seed``, checked before any data is read."""
    from atd3_sumo.training.distillation import DistillConfig

    config = DistillConfig.from_dict(overrides)
    return replace(config, seed=args.seed) if args.seed is not None else config


def _train_distilled(args, config, train, validation):
    """Distil (keeping finished students in OUT/student_k), join and calibrate."""
    from atd3_sumo.training.distillation import distil_ensemble

    print(f"distilling each member of {args.teacher} into a student of hidden "
          f"{config.hidden_size} ({config.updates} updates each, {config.workers} at a time, "
          "on its member's training drivers, kept by the member's held-out fold); then the "
          "combination "
          f"and spread threshold are chosen on the {len(validation)} validation episodes",
          flush=True)
    policy = distil_ensemble(args.teacher, config, train, validation, args.out, args.cache)
    _print_calibration(policy)
    return policy, [(f"{policy.members} students, summed", policy.metadata["train_time_s"])]


def _train_stages(args, cl_config, td3_fields, train, validation, stop):
    """The stages of :func:`_stage_configs`: (the final policy, [(stage, wall s), ...])."""
    from atd3_sumo.training.closed_loop import train_closed_loop, window_source
    from atd3_sumo.training.td3 import TD3Config, train_td3, write_history

    policy, stages = None, []
    both = cl_config is not None and td3_fields is not None
    if cl_config is not None:
        config = cl_config
        what = (f"driver-conditioned attention actor (a vector of {config.actor.driver_dim} "
                "per training driver)" if config.actor.driver_dim else "attention actor")
        print(f"training the {what} closed loop (seed {config.seed}, "
              f"{config.updates} updates in phases {list(config.phases)} of (rollout steps, "
              f"updates)) on {len(train)} training episodes"
              f"{' and every other recorded row of their drivers' if config.all_rows else ''}"
              f", validating on {len(validation)}", flush=True)
        cl_dir = args.out / "closed_loop" if both else args.out
        done = both and (cl_dir / "policy.pt").is_file() and args.resume
        if done:  # a resumed two-stage run whose first stage had finished
            from atd3_sumo.policy_file import load_policy

            policy = load_policy(cl_dir / "policy.pt")
            stages.append(("closed-loop", policy.metadata["train_time_s"]))
        else:
            result = train_closed_loop(config, window_source(config, train, args.cache), train,
                                       validation, out_dir=cl_dir, stop=stop,
                                       resume=args.resume and (cl_dir / "checkpoint.pt").is_file())
            policy = result.policy
            stages.append(("closed-loop", result.wall_s))
            write_history(cl_dir / "history.jsonl", result.history)
            if both:
                policy.save(cl_dir / "policy.pt")
    if td3_fields is not None:
        base = (TD3Config.from_closed_loop(actor=policy.spec) if policy is not None
                else TD3Config())
        config = TD3Config.from_dict(merged(base.to_dict(), td3_fields))
        if args.seed is not None:
            config = replace(config, seed=args.seed)
        if args.epochs is not None:
            config = replace(config, epochs=args.epochs)
        start = "from the closed-loop actor" if policy is not None else "from a random actor"
        print(f"training with TD3 {start} (seed {config.seed}, {config.epochs} epochs) on "
              f"{len(train)} episodes, validating on {len(validation)}", flush=True)
        td3_dir = args.out / "td3" if policy is not None else args.out
        result = train_td3(config, train, validation, out_dir=td3_dir, init_policy=policy,
                           resume=args.resume and (td3_dir / "checkpoint.pt").is_file(),
                           stop=stop)
        policy = result.policy
        stages.append(("td3", result.wall_s))
        write_history(td3_dir / "history.jsonl", result.history)
    return policy, stages


def _evaluate(args) -> int:
    from atd3_sumo.evaluation.report import evaluate_by_site, format_metrics
    from atd3_sumo.policy_file import load_policy

    policy = load_policy(args.policy)
    if args.driver not in (None, "population") and not policy.driver_dim:
        raise ValueError(f"--driver {args.driver} fits a driver vector z, and {args.policy} is "
                         f"not driver-conditioned (architecture {policy.spec.architecture!r})")
    episodes = _episodes(args)
    where = (", ".join(map(str, args.data)) if args.data else f"prepared {args.split} split")
    if args.driver is not None:
        return _evaluate_protocol(args, policy, episodes, where)
    metrics = evaluate_by_site(policy, episodes)
    print(format_metrics(metrics, where))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2))
        print(f"wrote {args.json}")
    return 0


def _evaluate_protocol(args, policy, episodes, where: str) -> int:
    """``evaluate --driver``: one protocol's table beside IDM-CMA (calibrated once on the
    prepared training split, then kept in the cache)."""
    from atd3_sumo.data.paths import default_cache_dir
    from atd3_sumo.evaluation.driver_protocols import (
        ProtocolConfig,
        format_protocol_table,
        protocol_table,
        run_protocol,
    )
    from atd3_sumo.training.idm_calibration import calibrate_cma_cached

    train = load_prepared("train", args.cache)
    print(f"IDM-CMA: calibrated on the {len(train)} training episodes (once; kept in the "
          "cache)", flush=True)
    idm = calibrate_cma_cached(train, Path(args.cache or default_cache_dir()))
    print(f"{args.driver} protocol on {where}: {len(episodes)} episodes", flush=True)
    rows = run_protocol(args.driver, policy, episodes, idm,
                        ProtocolConfig(observe_s=args.observe_s))
    table = protocol_table(rows)
    print(format_protocol_table(table, "draws of a driver"))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"protocol": args.driver, "observe_s": args.observe_s,
                                         "rows": table}, indent=2))
        print(f"wrote {args.json}")
    return 0


def _attention(args) -> int:
    from atd3_sumo.envs.rollout import rollout
    from atd3_sumo.evaluation.attention import attention_findings, attention_table, plot_attention
    from atd3_sumo.evaluation.attention_faithfulness import (
        faithfulness_findings,
        faithfulness_table,
        plot_faithfulness,
    )
    from atd3_sumo.observation import warmup_steps
    from atd3_sumo.policy_file import load_policy

    policy = load_policy(args.policy)
    episodes = _episodes(args)
    result = rollout(policy, episodes, warmup_steps(policy.history_steps),
                     policy.accel_bounds_mps2)
    table = attention_table(result, episodes)
    findings = attention_findings(table)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_parquet(args.out / "attention.parquet", index=False)
    pngs = plot_attention(table, findings, args.out)
    faithful = faithfulness_table(policy, result.states, episodes.driver_id)
    findings["faithfulness"] = faithfulness_findings(faithful)
    (args.out / "findings.json").write_text(json.dumps(findings, indent=2))
    pngs.append(plot_faithfulness(findings["faithfulness"], faithful,
                                  args.out / "attention_faithfulness.png"))
    r = findings["regimes"]
    print(f"{findings['decision_steps']} decisions of {table.driver_id.nunique()} drivers")
    print(f"attention on the last 8 of {findings['history_steps']} observations: "
          f"{100 * findings['share_last8']:.1f} % "
          f"(uniform {100 * findings['share_last8_uniform']:.0f} %)")
    for name in ("sudden_drop", "smooth", "other"):
        if name in r:
            print(f"  {name:12s} {r[name]['steps']:7d} steps  last-3 mass "
                  f"{r[name]['last3_mass']:.3f}  entropy {r[name]['entropy']:.3f} nats")
    for measure, t in findings["drop_vs_smooth"].items():
        if "wilcoxon_p" in t:
            print(f"  {measure}: drop - smooth median {t['median_drop_minus_smooth']:+.4f} over "
                  f"{t['drivers']} drivers, Wilcoxon p = {t['wilcoxon_p']:.2g}")
    f = findings["faithfulness"]
    print(f"is β faithful? {f['decisions']} decisions of {f['drivers']} drivers; β puts "
          f"{100 * f['beta_mass_oldest']:.0f} % on the {f['oldest_positions']} oldest "
          "observations")
    for name, label in (("occlusion", "occlusion"), ("grad_x_input", "gradient x input")):
        m = f[name]
        print(f"  {label:16s} {100 * m['mass_oldest']:3.0f} % of the sensitivity there; "
              f"Spearman rho of beta with it: median {m['rho_median']:+.2f}, per-driver "
              f"mean {m['rho_driver_mean']:+.2f} [{m['rho_driver_ci'][0]:+.2f}, "
              f"{m['rho_driver_ci'][1]:+.2f}]; top-1 agreement "
              f"{100 * m['top1_agreement']:.0f} % (chance {100 * f['top1_chance']:.0f} %)")
        print(f"  {'':16s} the mean beta profile alone: median rho "
              f"{m['rho_mean_profile_median']:+.2f}; beta per decision adds "
              f"{m['rho_over_profile_driver_mean']:+.2f} "
              f"[{m['rho_over_profile_driver_ci'][0]:+.2f}, "
              f"{m['rho_over_profile_driver_ci'][1]:+.2f}] per driver")
    print(f"wrote {args.out / 'attention.parquet'}, findings.json, "
          + ", ".join(p.name for p in pngs))
    return 0
