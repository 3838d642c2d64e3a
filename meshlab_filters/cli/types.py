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


def plural(n: int, noun: str, plural_form: str | None = None) -> str:
    """``"1 frame"``, ``"0 frames"``, ``"3 frames"`` (``plural_form`` for irregular nouns)."""
    return f"{n} {noun if n == 1 else (plural_form or noun + 's')}"


class _DeprecatedAlias(argparse.Action):
    """An old spelling of an option: hidden from the help, warns, then stores into the new option's ``dest``."""

    def __init__(self, option_strings, dest, *, replacement: str, **kwargs):
        kwargs["help"] = argparse.SUPPRESS
        super().__init__(option_strings, dest, **kwargs)
        self.replacement = replacement

    def __call__(self, parser, namespace, values, option_string=None):
        import logging

        logging.getLogger("meshlab_filters").warning("%s: %s is deprecated and will be removed; use %s", parser.prog,
                                                     option_string, self.replacement)
        setattr(namespace, self.dest, values)


def add_deprecated_alias(parser: argparse.ArgumentParser, *old: str, replacement: str, dest: str,
                         metavar: str | None = None) -> None:
    """Keep ``old`` spellings of the option ``replacement`` working for scripts, without showing them in the help.

    The value goes to ``dest`` (the new option's); using an old spelling logs a deprecation warning.
    """
    parser.add_argument(*old, dest=dest, action=_DeprecatedAlias, replacement=replacement, metavar=metavar,
                        default=argparse.SUPPRESS)


def progress_wanted(args: argparse.Namespace) -> bool | None:
    """The ``progress`` argument of the library functions: ``False`` after ``--no-progress``, else ``None``
    (a bar on a terminal, a line per step otherwise; see :mod:`meshlab_filters.progress`)."""
    return False if getattr(args, "no_progress", False) else None


def frames_summary(summary, verb: str) -> str:
    """One clause for a :class:`~meshlab_filters.pipeline.run_frames.RunSummary`: ``"20 frames: 18 tracked, 2 already done"``.

    ``verb`` is the past participle of the stage (``"tracked"``, ``"processed"``).
    """
    done, skipped, failed = len(summary.done), len(summary.skipped), len(summary.failed)
    counts = [f"{done} {verb}"] if done else []
    if skipped:
        counts.append(f"{skipped} already done")
    if failed:
        counts.append(f"{failed} failed")
    return f"{plural(done + skipped + failed, 'frame')}: {', '.join(counts) or 'nothing to do'}"


def failures_summary(summary, verb: str) -> str | None:
    """The sentence about failed frames (``None`` when none failed), right whether or not others succeeded."""
    failed, others = len(summary.failed), len(summary.done) + len(summary.skipped)
    if not failed:
        return None
    if not others:
        return f"no frame could be {verb}: {'the only frame' if failed == 1 else f'all {failed} frames'} failed"
    return f"{plural(failed, 'frame')} failed; the other {others} {'was' if others == 1 else 'were'} {verb}"
