"""``meshlab-filters batch SEQUENCES_DIR --out OUT [--workers N] [--scheduler tcp://host:port]``."""
from __future__ import annotations

import logging
from pathlib import Path

from .cli_types import plural, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("sequences_dir", metavar="SEQUENCES_DIR", help="folder whose sub-folders are sequences")
    parser.add_argument("--out", required=True, help="output folder (one sub-folder per sequence)")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes (default: %(default)s)")
    parser.add_argument("--scheduler", help="Dask distributed scheduler address, e.g. tcp://10.0.0.5:8786")
    parser.add_argument("--no-register", action="store_true", help="track only")
    parser.add_argument("--window", type=int, default=2, help="registration window t (default: %(default)s)")
    parser.add_argument("--features", type=float, default=20.0, help="registration feature percentage (default: %(default)s)")
    parser.add_argument("--track-args", default="", help="extra options for 'track', quoted (e.g. \"--predictor linear\")")


def run(args) -> int:
    import shlex

    from .run_batch import run_batch

    summary = run_batch(args.sequences_dir, args.out, workers=args.workers, scheduler=args.scheduler,
                        track_args=tuple(shlex.split(args.track_args)), register=not args.no_register,
                        window=args.window, features=args.features, progress=progress_wanted(args))
    statuses = [r.get("status") for r in summary.results.values()]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in ("done", "partial", "failed") if statuses.count(s))
    log.info("batch: %s: %s in %.1f s on %s -> %s", plural(len(statuses), "sequence"), counts or "nothing to do",
             summary.seconds, summary.backend, Path(args.out) / "batch_report.json")
    return 0 if summary.ok else 1
