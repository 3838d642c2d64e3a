"""``meshlab-filters track FRAMES_DIR --out OUT``: markerless tracking of a whole sequence.

Segments every frame into the 15 parts, realigns the skeleton to it and
carries the pose to the next frame (:func:`meshlab_filters.track_sequence.track_folder`).
Writes the contract output folder: ``skeletons/``, ``labels/`` (on the input
files' vertices), ``meshes/``, ``areas.csv``, ``report.json``. Resumable: a
second run skips finished frames. A frame that fails is recorded and tracking
continues from its prediction; the exit status stays 0 (1 only when no frame
could be tracked, 2 when the run cannot start).
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from .cli_types import failures_summary, frames_summary, int_at_least, number_in, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``meshlab-filters track``."""
    from .predict_motion import PREDICTORS

    parser.add_argument("frames_dir", metavar="FRAMES_DIR", help="folder of frames (natural order of file name)")
    parser.add_argument("--out", required=True, help="output folder (never inside FRAMES_DIR)")
    parser.add_argument("--skeleton", metavar="INIT.json", default=None,
                        help="skeleton JSON of the first frame (default: automatic initialisation from geodesic bands)")
    parser.add_argument("--preset", default=None,
                        help="MLX preset (file or shipped name, e.g. cleanup_then_segment) run on each frame first; "
                             "labels are still written on the input file's vertices")
    parser.add_argument("--predictor", choices=PREDICTORS, default="bezier",
                        help="motion predictor for the next frame's starting skeleton (default: %(default)s)")
    parser.add_argument("--iterations", type=int_at_least(0), default=8,
                        help="largest number of segmentation/realignment iterations per frame (default: %(default)s)")
    parser.add_argument("--tolerance", type=number_in(0, include_low=False), default=0.002,
                        help="stop iterating when no joint moves more than this fraction of body height "
                             "(default: %(default)s)")
    parser.add_argument("--color", action="store_true",
                        help="colour refinement of part boundaries from earlier frames' histograms (thesis 4.2.4)")
    parser.add_argument("--force", action="store_true", help="redo frames already done")
    parser.add_argument("--workers", type=int_at_least(1), default=1,
                        help="processes: with 2 or more, loading, checks and the preset of the next frames run "
                             "ahead in parallel while tracking stays in frame order (default: %(default)s)")


def run(args) -> int:
    """Run ``track``: 0 when the run went on to the end (failed frames are recorded in
    report.json and listed here), 1 when no frame could be tracked."""
    from .track_sequence import track_folder

    summary = track_folder(args.frames_dir, args.out, skeleton=args.skeleton, preset=args.preset,
                           predictor=args.predictor, max_iterations=args.iterations, tolerance=args.tolerance,
                           color=args.color, force=args.force, workers=args.workers, progress=progress_wanted(args))
    out = Path(args.out)
    log.info("track: %s -> %s (skeletons/, labels/, meshes/, areas.csv)", frames_summary(summary, "tracked"), out)
    for stem, why in summary.failed.items():
        log.warning("frame %s failed: %s", stem, why)
    failures = failures_summary(summary, "tracked")
    if failures:
        (log.warning if summary.exit_status == 0 else log.error)("track: %s (details in %s)", failures,
                                                                 out / "report.json")
    return summary.exit_status
