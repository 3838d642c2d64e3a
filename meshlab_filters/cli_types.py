"""Argument types for the command line: numbers checked against their range, with one clear message."""
from __future__ import annotations

import argparse
import math


def int_at_least(low: int):
    """An argparse type: an integer ``>= low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {v}")
        return v
    return parse


def number_in(low: float, high: float = math.inf, *, include_low: bool = True, include_high: bool = False):
    """An argparse type: a number in the interval from ``low`` to ``high`` (ends as given)."""
    span = f"{'[' if include_low else '('}{low:g}, {high:g}{']' if include_high else ')'}"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {span}, got {text!r}") from None
        ok_low = v >= low if include_low else v > low
        ok_high = v <= high if include_high else v < high
        if not (ok_low and ok_high):
            raise argparse.ArgumentTypeError(f"expected a number in {span}, got {v:g}")
        return v
    return parse
