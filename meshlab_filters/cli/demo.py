"""``meshlab-filters demo [--out DIR]``: the main job on built-in synthetic data, every stage."""
from __future__ import annotations

from meshlab_filters.cli.types import progress_wanted


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="meshlab_filters_demo", help="output folder (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=20, help="number of frames (default: %(default)s)")
    parser.add_argument("--vertices", type=int, default=15000, help="vertices per frame (default: %(default)s)")


def run(args) -> int:
    from meshlab_filters.pipeline.demo import run_demo

    run_demo(args.out, frames=args.frames, vertices=args.vertices, progress=progress_wanted(args))
    return 0
