"""`atd3-sumo time-space`: draw a finished run's time-space diagram again."""

from __future__ import annotations

from pathlib import Path


def cmd_time_space(args) -> int:
    from atd3_sumo.sumo.outputs.time_space import draw_time_space, run_layout

    run_dir = Path(args.run_dir)
    out = draw_time_space(run_dir, run_layout(run_dir, args.overlay), args.out)
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    """Add the time-space command."""
    p = subparsers.add_parser("time-space", help="draw a run's time-space diagram again "
                              "(speed and attention entropy along the corridor)")
    p.add_argument("run_dir", metavar="RUN_DIR", help="the folder of an `atd3-sumo run` "
                   "(its fcd.parquet, traces.parquet and summary.json)")
    p.add_argument("--overlay", help="a run of your own .sumocfg: the overlay it ran with "
                   "(it names the corridor; a shipped scenario's run finds its own)")
    p.add_argument("--out", help="PNG file to write (default RUN_DIR/time_space.png)")
    p.set_defaults(func=cmd_time_space)
