"""``meshlab-filters register RUN --window t --features 20``: rotations of the parts of a tracked sequence.

Runs :func:`meshlab_filters.register_parts_over_time.register_tracked_folder`
on a tracked output folder and writes ``markers`` and ``rotations`` into every
``skeletons/<stem>.json``. Resumable: frames already registered with the same
parameters are skipped unless ``--force``. Shows progress over the frames and
the registered pairs; ends with a one-line summary (``--json``: the summary as
one JSON line on stdout, for scripts).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys

from .cli_types import int_at_least, number_in, plural, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``meshlab-filters register``."""
    from .registration import ERRORS, UPDATES

    parser.add_argument("out", metavar="RUN", help="output folder of a 'track' run (skeletons/ and meshes/); "
                                                   "its skeletons are updated")
    parser.add_argument("--window", "-t", type=int_at_least(1), default=2,
                        help="frames on each side registered with each frame, t of eq. 6.4 (default: %(default)s; "
                             "t = 1 accumulates the small bias of each step, see docs/benchmarks/registration.md)")
    parser.add_argument("--features", type=number_in(0, 100, include_low=False, include_high=True), default=20.0,
                        help="percentage of lowest-curvature vertices used as ICP source (default: %(default)s)")
    parser.add_argument("--error", choices=ERRORS, default="normal_weighted",
                        help="ICP error: eq. 6.3 (default), eq. 6.2 or point to plane")
    parser.add_argument("--update", choices=UPDATES, default=None,
                        help="ICP rigid step: symmetric point-to-plane (default of normal_weighted), linearised point-to-plane (default of point_to_plane) or SVD (Besl-McKay; default of point_to_point)")
    parser.add_argument("--max-iterations", type=int_at_least(1), default=50,
                        help="maximum ICP updates per registration (default: %(default)s)")
    parser.add_argument("--parts", default="", help="comma-separated part names (default: every part present)")
    parser.add_argument("--keep-skeleton-joints", action="store_true",
                        help="take each part's two joint markers from the tracked skeleton; registration decides only "
                             "the rotation about the bone (default: all three markers from eq. 6.4, as the thesis)")
    parser.add_argument("--normal-smoothing", type=int, default=20,
                        help="smooth normals over the 1-ring this many times before eq. 6.1 "
                             "(default: %(default)s; 0 = eq. 6.1 as published)")
    parser.add_argument("--icp-normal-smoothing", type=int_at_least(0), default=10,
                        help="smooth the normals the ICP error uses this many times (default: %(default)s; 0 = raw)")
    parser.add_argument("--refinement-iterations", type=int_at_least(0), default=1,
                        help="after converging on the features, this many updates on a larger share of the part "
                             "(default: %(default)s; 0 = features only, as the thesis)")
    parser.add_argument("--refinement-features", type=number_in(0, 100, include_low=False, include_high=True),
                        default=50.0, help="lowest percentage of eq. 6.1 per part used by the refinement updates "
                                           "(default: %(default)s)")
    parser.add_argument("--force", action="store_true", help="recompute and rewrite frames already registered")
    parser.add_argument("--json", action="store_true",
                        help="also print the summary as one JSON line on stdout (frames, written, seconds, ...)")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def run(args) -> int:
    """Run the command; return the exit status (0 on success)."""
    from .registration import ICPCriteria
    from .register_parts_over_time import register_tracked_folder

    parts = [p.strip() for p in args.parts.split(",") if p.strip()] or None
    summary = register_tracked_folder(args.out, window=args.window, percentile=args.features, force=args.force,
                                      error=args.error, criteria=ICPCriteria(max_iterations=args.max_iterations),
                                      update=args.update, parts=parts, keep_skeleton_joints=args.keep_skeleton_joints,
                                      normal_smoothing=args.normal_smoothing,
                                      objective_normal_smoothing=args.icp_normal_smoothing,
                                      refinement_iterations=args.refinement_iterations,
                                      refinement_percentile=args.refinement_features,
                                      progress=progress_wanted(args))
    log.info("register: %s", summary_line(summary, args.out))
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    return 0


def summary_line(summary: dict, out) -> str:
    """``"20 frames: 20 registered in 9.6 s; 41 part rotations not measured -> OUT/skeletons"``."""
    from pathlib import Path

    written, skipped = summary["written"], summary["skipped"]
    counts = [f"{written} registered"] if written or not skipped else []
    if skipped:
        counts.append(f"{skipped} already registered")
    text = f"{plural(summary['frames'], 'frame')}: {', '.join(counts)} in {summary['seconds']:.1f} s"
    unmeasured = summary.get("unmeasured_part_frames", 0)
    if unmeasured:
        text += f"; {plural(unmeasured, 'part rotation')} not measured (see report.json)"
    return f"{text} -> {Path(out) / 'skeletons'}"
