"""``meshlab-filters export-mlp OUT [--range A-B] [--previews]``: MeshLab projects (and preview pictures)."""
from __future__ import annotations

import argparse


def _range(text: str):
    try:
        a, b = (int(x) for x in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame range like 1-10, got {text!r}") from None
    return a, b


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", metavar="OUT", help="output folder of a 'track' run")
    parser.add_argument("--range", type=_range, metavar="A-B", help="also one project holding frames A..B (1-based)")
    parser.add_argument("--previews", action="store_true", help="also a front/side preview PNG per frame")


def run(args) -> int:
    from .export_meshlab_project import write_projects

    write_projects(args.out_dir, frame_range=args.range)
    if args.previews:
        from .render_previews import write_run_previews

        write_run_previews(args.out_dir)
    return 0
