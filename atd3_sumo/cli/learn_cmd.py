"""`train`, `evaluate` and `attention`: learn an ATD3 driver, judge it, read its attention."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from atd3_sumo.cli import options


def register(sub) -> None:
    p = sub.add_parser("train", help="train an ATD3 driver on the prepared training split")
    p.add_argument("--config", type=Path, help="JSON file of TD3Config fields to override")
    p.add_argument("--seed", type=options.seed, help="random seed (overrides the config)")
    p.add_argument("--epochs", type=options.positive_int,
                   help="training epochs (overrides the config)")
    p.add_argument("--cache", type=Path, help="prepared-data cache (default data/cache)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=_train)

    p = sub.add_parser("evaluate", help="closed-loop RMSPE, spacing error and collisions")
    p.add_argument("policy", type=Path, help="policy file (.pt)")
    _add_data_args(p)
    p.add_argument("--json", type=Path, help="write the metrics as JSON here")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("attention", help="attention β of every test driver, and the findings")
    p.add_argument("policy", type=Path, help="policy file (.pt) of an attention model")
    _add_data_args(p)
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=_attention)


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", type=Path, nargs="+", metavar="DIR",
                   help="NGSIM files or directories (any layout of ../shared/ngsim) instead "
                        "of the prepared split")
    p.add_argument("--split", default="test", choices=("train", "validation", "test"),
                   help="prepared split to use without --data (default test)")
    p.add_argument("--cache", type=Path, help="prepared-data cache (default data/cache)")


def _episodes(args):
    """The episodes to score; files or pairs of --data left out are said on stderr."""
    from atd3_sumo.data.prepare import load_episodes, load_split
    from atd3_sumo.data.table import IngestReport

    if not args.data:
        return load_split(args.split, args.cache)
    report = IngestReport()
    episodes = load_episodes(args.data, report=report)
    for i in report.of_kind("rejected_file") + report.of_kind("rejected_pair"):
        print(f"atd3-sumo {args.command}: left out {i.describe()}", file=sys.stderr)
    return episodes


def _train(args) -> int:
    from atd3_sumo.data.prepare import load_split
    from atd3_sumo.evaluation.report import evaluate_by_site, format_metrics, model_card
    from atd3_sumo.interrupt import Interrupted, StopRequest
    from atd3_sumo.training.td3 import TD3Config, train_td3, write_history

    config = TD3Config()
    if args.config:
        try:
            overrides = json.loads(args.config.read_text())
            config = TD3Config.from_dict({**config.to_dict(), **overrides})
        except (TypeError, ValueError) as exc:  # not JSON, not an object, a wrong value
            raise ValueError(f"--config {args.config}: not a TD3 configuration ({exc})") from exc
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    if args.epochs is not None:
        config = replace(config, epochs=args.epochs)
    train = load_split("train", args.cache)
    validation = load_split("validation", args.cache)
    test = load_split("test", args.cache)
    print(f"training ATD3 (seed {config.seed}, {config.epochs} epochs) on {len(train)} episodes, "
          f"validating on {len(validation)}")
    args.out.mkdir(parents=True, exist_ok=True)
    with StopRequest("training stops at the end of this epoch, keeping its checkpoint") as stop:
        try:
            result = train_td3(config, train, validation, out_dir=args.out, resume=args.resume,
                               stop=stop)
        except Interrupted as exc:
            print(f"atd3-sumo train: {exc}; continue with the same command and --resume",
                  file=sys.stderr)
            return 128 + stop.signum
    metrics = evaluate_by_site(result.policy, test)
    result.policy.metadata.update({"train_wall_s": result.wall_s, "test_metrics": metrics})
    result.policy.save(args.out / "policy.pt")
    write_history(args.out / "history.jsonl", result.history)
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (args.out / "model_card.md").write_text(model_card(result.policy, metrics))
    print(f"trained in {result.wall_s:.0f} s; best validation RMSPE "
          f"{100 * result.policy.metadata['val_rmspe']:.2f} % (epoch "
          f"{result.policy.metadata['best_epoch']})")
    print(format_metrics(metrics, "test split"))
    print(f"wrote {args.out / 'policy.pt'}, history.jsonl, metrics.json, model_card.md")
    return 0


def _evaluate(args) -> int:
    from atd3_sumo.evaluation.report import evaluate_by_site, format_metrics
    from atd3_sumo.policy_file import load_policy

    policy = load_policy(args.policy)
    episodes = _episodes(args)
    metrics = evaluate_by_site(policy, episodes)
    print(format_metrics(metrics, ", ".join(map(str, args.data)) if args.data else
                         f"prepared {args.split} split"))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics, indent=2))
        print(f"wrote {args.json}")
    return 0


def _attention(args) -> int:
    from atd3_sumo.evaluation.attention import attention_findings, attention_table, plot_attention
    from atd3_sumo.evaluation.closed_loop import rollout
    from atd3_sumo.observation import HISTORY_STEPS
    from atd3_sumo.policy_file import load_policy

    policy = load_policy(args.policy)
    episodes = _episodes(args)
    result = rollout(policy, episodes, max(HISTORY_STEPS, policy.history_steps),
                     policy.accel_bounds_mps2)
    table = attention_table(result, episodes)
    findings = attention_findings(table)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_parquet(args.out / "attention.parquet", index=False)
    (args.out / "findings.json").write_text(json.dumps(findings, indent=2))
    pngs = plot_attention(table, findings, args.out)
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
    print(f"wrote {args.out / 'attention.parquet'}, findings.json, "
          + ", ".join(p.name for p in pngs))
    return 0
