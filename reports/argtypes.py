"""argparse types and the usage error of the command line: every value checked, one line when it is wrong."""

from __future__ import annotations

import argparse

import numpy as np

from protocols.errors import SpringlikeError

#: The library's choices, written out so that parsing imports no reader (tests/test_startup.py checks them).
STOCHASTIC_KINDS = ("gaussian", "prbs")  # protocols.stochastic
TIME_SOURCES = ("header", "log")  # protocols.formats.mcap_read
PROFILES = ("ros2", "json")  # protocols.formats.mcap_write

__all__ = ["UsageError", "Parser", "seed", "positive", "fraction", "number", "path", "band", "ALPHA"]


class UsageError(SpringlikeError, ValueError):
    """Bad command-line usage."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit status 2 (via main)
        raise UsageError(f"{self.prog}: {message}")


def seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer seed, got {text!r}")
    return value


def positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def fraction(text: str) -> float:
    value = positive(text)
    if value >= 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}")
    return value


def number(lo: float, hi: float, *, integer: bool = False, lo_open: bool = False, unit: str = ""):
    """An argparse type: a finite number (an integer when `integer`) in [lo, hi] ((lo, hi] if `lo_open`)."""
    left = "(" if lo_open else "["
    want = f"{'an integer' if integer else 'a number'} in {left}{lo:g}, {hi:g}]{' ' + unit if unit else ''}"

    def parse(text: str):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        ok = np.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
        if integer:
            ok = ok and float(value).is_integer()
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return int(value) if integer else value

    return parse


def path(text: str) -> str:
    """An argparse type: a non-empty path (an empty one used to be ignored, or to mean the current folder)."""
    if text == "":
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return text


#: The level of a test: below 1e-12 the critical values leave double precision; above 0.5 it is no test.
ALPHA = number(1e-12, 0.5)


def band(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        lo, hi = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI in Hz (0 <= LO < HI), got {text!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi <= 1e4):
        raise argparse.ArgumentTypeError(f"expected LO,HI in Hz (0 <= LO < HI <= 10000), got {text!r}")
    return lo, hi
