"""`atd3-sumo benchmark`: train and score ATD3 and the seven baselines (the paper's Table 1)."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from atd3_sumo.cli import options
from atd3_sumo.cli.learn_cmd import load_prepared


def register(subparsers) -> None:
    """Add the `benchmark` command."""
    p = subparsers.add_parser(
        "benchmark",
        help="train and score every method on one split; write table1.csv/.md and figures",
        description="Train IDM (GA and CMA-ES), the per-driver oracle IDM, ANN, ANNRT, RNN, "
        "Attn (open loop), Attn-CL (closed-loop rollouts), DDPG, DDPGRT, ATD3-scratch (the "
        "paper's ATD3) and ATD3 (TD3 from Attn-CL) on the prepared training drivers, select on "
        "the validation drivers, score closed loop on the test drivers with bootstrap "
        "intervals over drivers. Results of finished (method, seed) runs under --out are "
        "reused when their configuration, data and code version are unchanged.",
    )
    # the method names are checked in _benchmark: importing them here would load torch and
    # the trainers for every command
    p.add_argument("--models", nargs="+", metavar="NAME",
                   help="methods to run (default all of Table 1; an unknown name lists them)")
    p.add_argument("--seeds", type=options.positive_int,
                   help="seeds per method (default 3; --quick: 1)")
    p.add_argument("--first-seed", type=options.seed, default=0,
                   help="first seed (default 0); to spread seeds over several processes")
    p.add_argument("--quick", action="store_true",
                   help="tiny smoke configuration (a few episodes, a few updates)")
    options.add_cache(p, "prepared on first use")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--no-progress", action="store_true", help="no per-epoch output")
    p.set_defaults(func=_benchmark)


def _benchmark(args: argparse.Namespace) -> int:
    from atd3_sumo.evaluation.benchmark import METHODS, BenchmarkConfig, run_benchmark

    models = args.models or list(METHODS)
    unknown = [m for m in models if m not in METHODS]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; choose from {list(METHODS)}")
    config = BenchmarkConfig.quick() if args.quick else BenchmarkConfig()
    config = replace(config, methods=tuple(m for m in METHODS if m in models),
                     seeds=args.seeds or config.seeds, first_seed=args.first_seed)
    train, validation, test = (load_prepared(s, args.cache)
                               for s in ("train", "validation", "test"))
    run_benchmark(config, train, validation, test, args.out, progress=not args.no_progress,
                  cache_dir=args.cache)
    print((args.out / "table1.md").read_text(), end="")
    print(f"written: {args.out}/table1.csv, table1.md, runs.csv, fig*.png, runs/, models/")
    return 0
