"""Command-line option types: range-checked numbers and the shared output flags.

Used as ``type=`` of ``argparse`` options, so a bad number is refused while the
command line is parsed, before any work; the CLI prints the message as one
line with exit status 2 (``jspartan.cli``).
"""

from __future__ import annotations

import argparse
import math


def _number(kind, text: str):
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"expects {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expects a finite number, got {text!r}")
    return value


def int_at_least(lo: int):
    """An integer >= ``lo``."""

    def parse(text: str) -> int:
        value = _number(int, text)
        if value < lo:
            raise argparse.ArgumentTypeError(f"must be >= {lo}, got {value}")
        return value

    parse.__name__ = f"integer >= {lo}"
    return parse


def float_in(lo: float, hi: float | None = None, low_open: bool = False):
    """A finite float in [lo, hi] (``(lo, hi]`` when ``low_open``; no upper bound if None)."""

    def parse(text: str) -> float:
        value = _number(float, text)
        too_low = value <= lo if low_open else value < lo
        if too_low or (hi is not None and value > hi):
            left = "(" if low_open else "["
            right = f"{hi}]" if hi is not None else "inf)"
            raise argparse.ArgumentTypeError(f"must be in {left}{lo}, {right}, got {value}")
        return value

    parse.__name__ = "number"
    return parse


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)
positive_float = float_in(0.0, None, low_open=True)


def add_overwrite(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace an existing {what}")
