"""``meshlab-filters register RUN [--method chain|thesis] --window t --feature-percentile 20``: rotations of the parts.

Runs :func:`meshlab_filters.pipeline.register_folder.register_tracked_folder`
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

from meshlab_filters.cli.types import int_at_least, number_in, plural, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``meshlab-filters register``.

    Every default is that of :class:`~meshlab_filters.registration.options.TemporalRegistrationOptions`,
    and every option is spelled as its field (``--feature-percentile`` is ``feature_percentile``;
    the older spellings ``--features``, ``--icp-normal-smoothing`` and ``--refinement-features``
    still work, hidden from the help).
    """
    from meshlab_filters.registration.icp import ERRORS, UPDATES
    from meshlab_filters.registration.options import METHODS, TemporalRegistrationOptions

    d = TemporalRegistrationOptions()
    percent = number_in(0, 100, include_low=False, include_high=True)
    parser.add_argument("out", metavar="RUN", help="output folder of a 'track' run (skeletons/ and meshes/); "
                                                   "its skeletons are updated")
    parser.add_argument("--method", choices=METHODS, default=d.method,
                        help="chain (default): rotations from the kinematic chain of the tracked joints, ICP only for "
                             "the twist of each limb part about its bone (where its features constrain it) and for the "
                             "head; no gaps. thesis: every part by the multi-temporal ICP of thesis 6.3 (parts it "
                             "cannot measure are left out)")
    parser.add_argument("--window", "-t", type=int_at_least(1), default=d.window,
                        help="frames on each side registered with each frame, t of eq. 6.4 (default: %(default)s; "
                             "t = 1 accumulates the small bias of each step, see docs/benchmarks/registration.md)")
    parser.add_argument("--icp-window", type=int_at_least(1), default=d.icp_window,
                        help="method chain: t of eq. 6.4 for the head's multi-temporal ICP (default: %(default)s; "
                             "the limbs' twists keep --window)")
    parser.add_argument("--torso-smoothing", type=int_at_least(0), default=d.torso_smoothing,
                        help="method chain: half-window in frames of the local quadratic fit smoothing the torso "
                             "frames of the joint triads (default: %(default)s; 0 = the triads as they are)")
    parser.add_argument("--head-smoothing", type=int_at_least(0), default=d.head_smoothing,
                        help="method chain: half-window in frames of the local quadratic fit smoothing the head's "
                             "rotations measured by ICP (default: %(default)s; 0 = as measured)")
    parser.add_argument("--feature-percentile", type=percent, default=d.feature_percentile,
                        help="percentage of lowest-curvature vertices used as ICP source (default: %(default)s)")
    parser.add_argument("--error", choices=ERRORS, default=d.error,
                        help="ICP error: eq. 6.3 (normal_weighted), eq. 6.2 or point to plane (default: %(default)s)")
    parser.add_argument("--update", choices=UPDATES, default=d.update,
                        help="ICP rigid step: symmetric point-to-plane (default of normal_weighted), linearised point-to-plane (default of point_to_plane) or SVD (Besl-McKay; default of point_to_point)")
    parser.add_argument("--max-iterations", type=int_at_least(1), default=d.criteria.max_iterations,
                        help="maximum ICP updates per registration (default: %(default)s)")
    parser.add_argument("--parts", default="", help="comma-separated part names (default: every part present)")
    parser.add_argument("--keep-skeleton-joints", action="store_true", default=d.keep_skeleton_joints,
                        help="take each part's two joint markers from the tracked skeleton; registration decides only "
                             "the rotation about the bone (default: all three markers from eq. 6.4, as the thesis)")
    parser.add_argument("--normal-smoothing", type=int_at_least(0), default=d.normal_smoothing,
                        help="smooth normals over the 1-ring this many times before eq. 6.1 "
                             "(default: %(default)s; 0 = eq. 6.1 as published)")
    parser.add_argument("--objective-normal-smoothing", type=int_at_least(0), default=d.objective_normal_smoothing,
                        help="smooth the normals the ICP error uses this many times (default: %(default)s; 0 = raw)")
    parser.add_argument("--refinement-iterations", type=int_at_least(0), default=d.refinement_iterations,
                        help="after converging on the features, this many updates on a larger share of the part "
                             "(default: %(default)s; 0 = features only, as the thesis)")
    parser.add_argument("--refinement-percentile", type=percent, default=d.refinement_percentile,
                        help="lowest percentage of eq. 6.1 per part used by the refinement updates "
                             "(default: %(default)s)")
    # the spellings until issue 14 (one name per knob since): hidden, still read
    for old, dest, kind in (("--features", "feature_percentile", percent),
                            ("--icp-normal-smoothing", "objective_normal_smoothing", int_at_least(0)),
                            ("--refinement-features", "refinement_percentile", percent)):
        parser.add_argument(old, dest=dest, type=kind, default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    parser.add_argument("--force", action="store_true", help="recompute and rewrite frames already registered")
    parser.add_argument("--json", action="store_true",
                        help="also print the summary as one JSON line on stdout (frames, written, seconds, ...)")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def registration_options(args: argparse.Namespace):
    """The :class:`~meshlab_filters.registration.options.TemporalRegistrationOptions` the parsed ``args`` give."""
    from meshlab_filters.registration.options import TemporalRegistrationOptions

    d = TemporalRegistrationOptions()
    parts = tuple(p.strip() for p in args.parts.split(",") if p.strip()) or None
    return TemporalRegistrationOptions.from_keywords(
        None, method=getattr(args, "method", "chain"), window=args.window, feature_percentile=args.feature_percentile, parts=parts, error=args.error,
        update=args.update, max_iterations=args.max_iterations,
        keep_skeleton_joints=args.keep_skeleton_joints, normal_smoothing=args.normal_smoothing,
        objective_normal_smoothing=args.objective_normal_smoothing, refinement_iterations=args.refinement_iterations,
        refinement_percentile=args.refinement_percentile, icp_window=getattr(args, "icp_window", d.icp_window),
        torso_smoothing=getattr(args, "torso_smoothing", d.torso_smoothing),
        head_smoothing=getattr(args, "head_smoothing", d.head_smoothing))


def run(args) -> int:
    """Run the command; return the exit status (0 on success)."""
    from meshlab_filters.pipeline.register_folder import register_tracked_folder

    summary = register_tracked_folder(args.out, options=registration_options(args), force=args.force,
                                      progress=progress_wanted(args))
    log.info("register: %s", summary_line(summary, args.out))
    if args.json:
        sys.stdout.write(json.dumps(summary) + "\n")
    return 0


def summary_line(summary: dict, out) -> str:
    """``"20 frames: 20 registered in 9.6 s; 41 part rotations not measured -> OUT/skeletons"``."""
    from meshlab_filters.io.run_folder import RunLayout

    written, skipped = summary["written"], summary["skipped"]
    counts = [f"{written} registered"] if written or not skipped else []
    if skipped:
        counts.append(f"{skipped} already registered")
    text = f"{plural(summary['frames'], 'frame')}: {', '.join(counts)} in {summary['seconds']:.1f} s"
    unmeasured = summary.get("unmeasured_part_frames", 0)
    if unmeasured:
        text += f"; {plural(unmeasured, 'part rotation')} not measured (see report.json)"
    from_chain = summary.get("twist_from_chain_part_frames", 0)
    if from_chain:
        text += f"; twist from the chain in {plural(from_chain, 'part-frame')}"
    uncertain = summary.get("uncertain_part_frames", 0)
    if uncertain:
        text += f", {uncertain} uncertain (see report.json)"
    return f"{text} -> {RunLayout(out).skeletons_dir}"
