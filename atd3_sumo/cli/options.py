"""Argument types for option values with a range: argparse reports a value outside it as
``argument --NAME: ...`` and exits with code 2 before any work starts."""

from __future__ import annotations

import argparse
import math


def _number(text: str, kind: type) -> float | int:
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (epochs, steps, seeds to run)."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def seed(text: str) -> int:
    """A random seed: an integer in [0, 2**31 - 1] (what SUMO and numpy both accept)."""
    value = _number(text, int)
    if not 0 <= value < 2**31:
        raise argparse.ArgumentTypeError(f"seed {value} is outside [0, 2147483647]")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (durations, s)."""
    value = _number(text, float)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be positive")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (offsets, s)."""
    value = _number(text, float)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must not be negative")
    return value


def share(text: str) -> float:
    """A share in [0, 1] (of learned drivers)."""
    value = _number(text, float)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"share {value} is outside [0, 1]")
    return value
