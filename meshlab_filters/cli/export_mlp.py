"""``meshlab-filters export-mlp RUN [--out DIR] [--range A-B] [--previews]``: MeshLab projects (and preview pictures)."""
from __future__ import annotations

import argparse


def _range(text: str):
    try:
        a, b = (int(x) for x in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame range like 1-10, got {text!r}") from None
    return a, b


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", metavar="RUN", help="output folder of a 'track' run")
    parser.add_argument("--out", metavar="DIR", help="folder for the .mlp projects (default: RUN/projects)")
    parser.add_argument("--range", type=_range, metavar="A-B", help="also one project holding frames A..B (1-based)")
    parser.add_argument("--previews", action="store_true", help="also a front/side preview PNG per frame")


def run(args) -> int:
    from meshlab_filters.cli.types import progress_wanted
    from meshlab_filters.io.export_meshlab_project import export_meshlab

    # every argument is checked against the run before anything is written
    export_meshlab(args.out_dir, frame_range=args.range, previews=args.previews, project_dir=args.out,
                   progress=progress_wanted(args))
    return 0
