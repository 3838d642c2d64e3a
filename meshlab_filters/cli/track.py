"""``meshlab-filters track FRAMES_DIR --out OUT``: markerless tracking of a whole sequence.

Segments every frame into the 15 parts, realigns the skeleton to it and
carries the pose to the next frame (:func:`meshlab_filters.pipeline.track_folder.track_folder`).
Writes the contract output folder: ``skeletons/``, ``labels/`` (on the input
files' vertices), ``meshes/``, ``areas.csv``, ``report.json``. Resumable: a
second run skips finished frames. A frame that fails is recorded and tracking
continues from its prediction; the exit status stays 0 (1 only when no frame
could be tracked, 2 when the run cannot start).

``--follow`` tracks a live capture: each new frame as soon as it is completely
written, ``report.json`` and ``areas.csv`` kept current, until Ctrl-C or
``--idle SECONDS`` without a new frame. ``--idle`` ends with status 0 (the
capture is over; as a plain run, 1 when no frame could be tracked). Ctrl-C
ends with status 130 (128 + SIGINT, what a shell reports for an interrupted
command and what every other ``meshlab-filters`` command returns on Ctrl-C), so
that a script ``track --follow && register`` does not go on as if the capture
had ended by itself; the frame being tracked is finished first, every file is
complete, and a later ``track`` resumes. A second Ctrl-C stops at once (files
are still never half-written: every output is written atomically).
"""
from __future__ import annotations

import argparse
import logging
import signal
import threading
from typing import TYPE_CHECKING

from meshlab_filters.cli.types import failures_summary, frames_summary, int_at_least, number_in, progress_wanted

if TYPE_CHECKING:  # imported where used: 'track --help' stays cheap
    from meshlab_filters.io.run_folder import RunLayout

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``meshlab-filters track``."""
    parser.add_argument("frames_dir", metavar="FRAMES_DIR", help="folder of frames (natural order of file name)")
    parser.add_argument("--out", required=True, help="output folder (never inside FRAMES_DIR)")
    parser.add_argument("--follow", action="store_true",
                        help="live capture: watch FRAMES_DIR and track each new frame once it is completely written "
                             "(size and time unchanged for --settle seconds, and it parses); stop with Ctrl-C "
                             "(status 130) or --idle; a later 'track' resumes the folder")
    parser.add_argument("--idle", type=number_in(0.0), default=None, metavar="SECONDS",
                        help="with --follow: stop (status 0) after this many seconds without a new frame "
                             "(default: only Ctrl-C stops)")
    parser.add_argument("--settle", type=number_in(0.0), default=0.2, metavar="SECONDS",
                        help="with --follow: seconds a frame's size and modification time must stay unchanged "
                             "before it is read (default: %(default)s)")
    add_tracking_arguments(parser)


def add_tracking_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``track`` other than its folders (also parsed by ``batch --track-args``).

    Every field of :class:`~meshlab_filters.tracking.track_frame.TrackingOptions` (and of its
    segmentation and realignment) is an option, its default and help taken from the class
    (:func:`meshlab_filters.cli.options.add_option_arguments`): ``--max-iterations`` (also
    spelled ``--iterations``), ``--no-inward-rays``, ``--no-rigid-head``, ...
    """
    from meshlab_filters.cli.options import add_option_arguments
    from meshlab_filters.tracking.options import TrackingOptions

    parser.add_argument("--skeleton", metavar="INIT.json", default=None,
                        help="skeleton JSON of the first frame (default: automatic initialisation from geodesic bands)")
    parser.add_argument("--preset", default=None,
                        help="MLX preset (file or shipped name, e.g. cleanup_then_segment) run on each frame first; "
                             "labels are still written on the input file's vertices")
    parser.add_argument("--force", action="store_true", help="redo frames already done")
    parser.add_argument("--workers", type=int_at_least(1), default=1,
                        help="processes: with 2 or more, loading, checks and the preset of the next frames run "
                             "ahead in parallel while tracking stays in frame order (default: %(default)s)")
    add_option_arguments(parser, TrackingOptions, aliases={"max_iterations": ["--iterations"]})


def track_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`~meshlab_filters.pipeline.track_folder.track_folder` that the options
    declared by :func:`add_tracking_arguments` give (folders and progress left out)."""
    from meshlab_filters.cli.options import options_from_arguments
    from meshlab_filters.tracking.options import TrackingOptions

    return {"skeleton": args.skeleton, "preset": args.preset, "options": options_from_arguments(args, TrackingOptions),
            "force": args.force, "workers": args.workers}


def run(args) -> int:
    """Run ``track``: 0 when the run went on to the end (failed frames are recorded in
    report.json and listed here), 1 when no frame could be tracked; with ``--follow``,
    130 when Ctrl-C ended it."""
    from meshlab_filters.pipeline.track_folder import track_folder

    if getattr(args, "follow", False):
        return _run_follow(args, track_folder)
    if getattr(args, "idle", None) is not None:
        log.warning("--idle only applies with --follow; ignored")
    summary = track_folder(args.frames_dir, args.out, **track_options(args), progress=progress_wanted(args))
    return _report(args, summary)


def _run_follow(args, track_folder) -> int:
    """``track --follow``: the first Ctrl-C asks the loop to stop after the current frame, a second one
    interrupts at once (KeyboardInterrupt, status 130 as for any command)."""
    stop = threading.Event()
    previous = None

    def on_sigint(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        log.warning("track --follow: stopping after the current frame (Ctrl-C again to stop at once)")

    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        summary = track_folder(args.frames_dir, args.out, **track_options(args), progress=False, follow=True,
                               idle=args.idle, settle=args.settle, stop=stop)
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
    status = _report(args, summary)
    return 130 if stop.is_set() else status


def _report(args, summary) -> int:
    from meshlab_filters.io.run_folder import RunLayout

    out = RunLayout(args.out)
    log.info("track: %s -> %s (skeletons/, labels/, meshes/, areas.csv)", frames_summary(summary, "tracked"), out.path)
    for sentence in _tracking_events(out):
        log.info("track: %s", sentence)
    for stem, why in summary.failed.items():
        log.warning("frame %s failed: %s", stem, why)
    failures = failures_summary(summary, "tracked")
    if failures:
        (log.warning if summary.exit_status == 0 else log.error)("track: %s (details in %s)", failures,
                                                                 out.report_json)
    return summary.exit_status


def _tracking_events(out: RunLayout) -> list:
    """What the tracker recovered and where it is unsure, from the run's ``report.json`` (nothing if unreadable)."""
    import json

    try:
        report = json.loads(out.report_json.read_text())
    except (OSError, ValueError):
        return []
    from meshlab_filters.io.write_report import tracking_events_sentences

    return tracking_events_sentences(report)
