"""``meshlab-filters export-bvh RUN [--out motion.bvh] [--fps F]``: the tracked motion as BVH."""
from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", metavar="RUN", help="output folder of a 'track' (and 'register') run")
    parser.add_argument("--out", metavar="FILE", help="BVH file to write (default: RUN/motion.bvh)")
    parser.add_argument("--fps", type=float, help="frame rate (default: the run's, else 10)")
    parser.add_argument("--unit", choices=("m", "cm", "mm", "in", "ft"),
                        help="unit of the BVH offsets and positions (default: the meshes' own, no conversion)")
    parser.add_argument("--mesh-unit", choices=("m", "cm", "mm", "in", "ft"),
                        help="unit the meshes are in, to convert to --unit (default: told from the body height: "
                             "1-2.5 is m, 100-250 cm, 1000-2500 mm)")


def run(args) -> int:
    from meshlab_filters.io.export_bvh import export_run_bvh

    dest = Path(args.out) if args.out else Path(args.out_dir) / "motion.bvh"
    export_run_bvh(args.out_dir, dest, fps=args.fps, unit=args.unit, mesh_unit=args.mesh_unit)
    log.info("export-bvh: wrote %s", dest)
    return 0
