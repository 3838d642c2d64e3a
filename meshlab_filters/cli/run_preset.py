"""``meshlab-filters run-preset PRESET FRAMES_DIR --out DIR``: an MLX preset on every frame of a folder."""
from __future__ import annotations

import logging
from pathlib import Path

from meshlab_filters.cli.types import failures_summary, frames_summary, progress_wanted

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("preset", metavar="PRESET", help="an .mlx file or a shipped preset name (cleanup, decimate, ...)")
    parser.add_argument("frames_dir", metavar="FRAMES_DIR", help="folder of mesh frames (never written to)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--force", action="store_true", help="redo frames already done")
    parser.add_argument("--workers", type=int, default=1, help="frames processed in parallel (default: %(default)s)")


def run(args) -> int:
    from meshlab_filters.io.run_folder import RunLayout
    from meshlab_filters.pipeline.run_preset_on_sequence import run_preset_on_sequence

    summary = run_preset_on_sequence(args.preset, args.frames_dir, args.out, force=args.force, workers=args.workers,
                                     progress=progress_wanted(args))
    log.info("run-preset %s: %s -> %s", args.preset, frames_summary(summary, "processed"), Path(args.out))
    failures = failures_summary(summary, "processed")
    if failures:
        (log.warning if summary.exit_status == 0 else log.error)("run-preset: %s (details in %s)", failures,
                                                                 RunLayout(args.out).report_json)
    return summary.exit_status
