"""`atd3-sumo` command line: thin commands over the Python API.

Each command group lives in its own module with a ``register(subparsers)`` function that
adds its sub-commands and sets ``func`` (args -> exit code) on each.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from atd3_sumo import __version__

# Command groups, imported when the parser is built.
COMMAND_MODULES = (
    "atd3_sumo.cli.data_cmd",
    "atd3_sumo.cli.learn_cmd",
    "atd3_sumo.cli.benchmark_cmd",
    "atd3_sumo.cli.sumo_cmd",
    "atd3_sumo.cli.time_space_cmd",
)
SUMO_ERRORS = ("TraCIException", "FatalTraCIError")
"""libsumo's exception types, matched by name so that libsumo is not imported here."""


def build_parser() -> argparse.ArgumentParser:
    """The full parser, one sub-command per registered command."""
    parser = argparse.ArgumentParser(
        prog="atd3-sumo",
        description="Learn car-following drivers from NGSIM (ATD3) and drive SUMO with them.",
    )
    parser.add_argument("--version", action="version", version=f"atd3-sumo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    command = " ".join(filter(None, (args.command, getattr(args, "data_command", None))))
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as exc:  # bad input: a value, a file, a path
        print(f"atd3-sumo {command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # the environment (e.g. libsumo missing), not the input
        print(f"atd3-sumo {command}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:  # SUMO refusing what the checks before it let through
        if type(exc).__name__ not in SUMO_ERRORS:
            raise
        print(f"atd3-sumo {command}: error: SUMO: {_one_line(exc)}", file=sys.stderr)
        return 1


def _one_line(exc: BaseException) -> str:
    """The message on one line (OSError without a message: its type and file)."""
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


if __name__ == "__main__":
    sys.exit(main())
