"""Argument types for option values with a range: argparse reports a value outside it as
``argument --NAME: ...`` and exits with code 2 before any work starts."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path


def _ranged(kind: type, ok: Callable[[float], bool], must: str, doc: str):
    """An argparse type: ``kind`` (int, or a finite float) for which ``ok`` holds."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{value} {must}")
        return value

    parse.__doc__ = doc
    return parse


positive_int = _ranged(int, lambda v: v >= 1, "must be at least 1",
                       "An integer >= 1 (epochs, steps, seeds to run).")
seed = _ranged(int, lambda v: 0 <= v < 2**31, "is outside [0, 2147483647]",
               "A random seed: an integer that SUMO and numpy both accept.")
positive_float = _ranged(float, lambda v: v > 0, "must be positive",
                         "A finite number > 0 (durations, s).")
non_negative_float = _ranged(float, lambda v: v >= 0, "must not be negative",
                             "A finite number >= 0 (offsets, s).")
share = _ranged(float, lambda v: 0 <= v <= 1, "is outside [0, 1]",
                "A share in [0, 1] (of learned drivers).")


def add_cache(p: argparse.ArgumentParser, use: str) -> None:
    """``--cache DIR``, the one name of the prepared-episode cache in every command; ``use``
    says what the command does with it."""
    from atd3_sumo.data.paths import default_cache_dir

    p.add_argument("--cache", type=Path, metavar="DIR",
                   help=f"prepared-episode cache, {use} (default {default_cache_dir()}: "
                   "$ATD3_DATA_DIR if set, else data/cache of the source checkout, or "
                   "$XDG_CACHE_HOME/atd3-sumo, ~/.cache/atd3-sumo, when installed)")
