"""`atd3-sumo data ...`: prepare the episode cache from NGSIM, OpenACC or plain-format data."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from atd3_sumo.cli import options
from atd3_sumo.data.config import (
    PAIR_UNIT_SCALE_M,
    EpisodeConfig,
    LoadConfig,
    PrepareConfig,
    SplitConfig,
)
from atd3_sumo.data.paths import default_source_dir


def register(subparsers) -> None:
    """Add the `data` command group."""
    data = subparsers.add_parser("data", help="car-following data ingestion and the episode cache")
    sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    p = sub.add_parser(
        "prepare",
        help="load NGSIM, OpenACC or plain-format sources, cut episodes, split by driver, "
        "cache them",
        description="Load every car-following file found under the sources (any mix of the "
        "layouts in docs/data_formats.md), "
        "validate it, cut fixed-length episodes, split train/validation/test by driver and "
        "cache them. Reuses the cache when sources and settings are unchanged.",
    )
    p.add_argument(
        "--source",
        action="append",
        type=Path,
        metavar="DIR",
        help="source file or directory, repeatable: NGSIM, OpenACC or the plain "
        f"leader-follower format, see docs/data_formats.md (default {default_source_dir()})",
    )
    p.add_argument(
        "--units",
        choices=sorted(PAIR_UNIT_SCALE_M),
        help="length unit of pair-column files (t, x_follower, ...) whose manifest.csv has no "
        "units column (default: ft, NGSIM's I-80 unit; a manifest's units always win)",
    )
    options.add_cache(p, "written here")
    p.add_argument(
        "--episode-steps",
        type=options.positive_int,
        default=EpisodeConfig.sim_steps,
        metavar="N",
        help="simulated steps per episode, after the warm-up (default %(default)s)",
    )
    p.add_argument(
        "--warmup-steps",
        type=options.positive_int,
        default=EpisodeConfig.warmup_steps,
        metavar="N",
        help="observed warm-up rows per episode (default %(default)s)",
    )
    p.add_argument(
        "--seed", type=options.seed, default=SplitConfig.seed, help="split seed (default 0)"
    )
    p.add_argument("--strict", action="store_true", help="stop at the first invalid pair or file")
    p.add_argument("--force", action="store_true", help="rebuild even when the cache matches")
    p.set_defaults(func=_prepare)
    data.set_defaults(func=lambda args: data.print_help() or 2)


def _prepare(args: argparse.Namespace) -> int:
    from atd3_sumo.data.prepare import format_summary, prepare

    config = PrepareConfig(
        load=replace(LoadConfig(), on_invalid="raise" if args.strict else "reject",
                     pair_units=args.units),
        episodes=EpisodeConfig(warmup_steps=args.warmup_steps, sim_steps=args.episode_steps),
        split=SplitConfig(seed=args.seed),
    )
    prepared = prepare(args.source, args.cache, config, progress=True, force=args.force)
    print(format_summary(prepared))
    return 0
