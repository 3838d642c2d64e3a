"""``meshlab-filters export-bvh OUT --out motion.bvh [--fps F]``: the tracked motion as BVH."""
from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", metavar="OUT", help="output folder of a 'track' (and 'register') run")
    parser.add_argument("--out", required=True, help="BVH file to write")
    parser.add_argument("--fps", type=float, help="frame rate (default: the run's, else 10)")


def run(args) -> int:
    from .export_bvh import export_run_bvh

    export_run_bvh(args.out_dir, args.out, fps=args.fps)
    return 0
