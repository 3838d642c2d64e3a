"""``meshlab-filters batch SEQUENCES_DIR --out OUT [--workers N] [--scheduler tcp://host:port]``."""
from __future__ import annotations

import argparse
import logging
import shlex
from pathlib import Path

from meshlab_filters.cli.types import plural, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    from meshlab_filters.cli.types import int_at_least, number_in
    from meshlab_filters.registration.options import TemporalRegistrationOptions

    d = TemporalRegistrationOptions()
    percent = number_in(0, 100, include_low=False, include_high=True)
    parser.add_argument("sequences_dir", metavar="SEQUENCES_DIR", help="folder whose sub-folders are sequences")
    parser.add_argument("--out", required=True, help="output folder (one sub-folder per sequence)")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default: %(default)s)")
    parser.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://10.0.0.5:8786")
    parser.add_argument("--no-register", action="store_true", help="track only")
    parser.add_argument("--window", type=int_at_least(1), default=d.window,
                        help="registration window t (default: %(default)s)")
    parser.add_argument("--feature-percentile", type=percent, default=d.feature_percentile,
                        help="registration feature percentage (default: %(default)s)")
    parser.add_argument("--features", dest="feature_percentile", type=percent, default=argparse.SUPPRESS,
                        help=argparse.SUPPRESS)  # the spelling until issue 14
    parser.add_argument("--track-args", default="", help="extra options for 'track', quoted (e.g. \"--predictor linear\")")


def track_options(text: str) -> dict:
    """The keyword arguments of :func:`~meshlab_filters.pipeline.track_folder.track_folder` that the
    ``track`` options in ``text`` (``--track-args``) give; a bad option is a usage error (exit status 2)."""
    from meshlab_filters.cli import track as track_command

    parser = argparse.ArgumentParser(prog="meshlab-filters batch --track-args", add_help=False)
    track_command.add_tracking_arguments(parser)
    return track_command.track_options(parser.parse_args(shlex.split(text)))


def run(args) -> int:
    from meshlab_filters.pipeline.run_batch import BATCH_REPORT_NAME, run_batch
    from meshlab_filters.registration.options import TemporalRegistrationOptions

    summary = run_batch(args.sequences_dir, args.out, workers=args.workers, scheduler=args.scheduler,
                        track_options=track_options(args.track_args), register=not args.no_register,
                        registration=TemporalRegistrationOptions(window=args.window,
                                                                 feature_percentile=args.feature_percentile),
                        progress=progress_wanted(args))
    statuses = [r.get("status") for r in summary.results.values()]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in ("done", "partial", "failed") if statuses.count(s))
    log.info("batch: %s: %s in %.1f s on %s -> %s", plural(len(statuses), "sequence"), counts or "nothing to do",
             summary.seconds, summary.backend, Path(args.out) / BATCH_REPORT_NAME)
    return 0 if summary.ok else 1
