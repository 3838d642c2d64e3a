"""``meshlab-filters report OUT [--gt GT_DIR]``: the HTML report of a run."""
from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("out", metavar="OUT", help="output folder of a 'track' run")
    parser.add_argument("--gt", metavar="GT_DIR", help="ground-truth folder (labels/, skeletons/), e.g. a synthetic sequence's gt/")
    parser.add_argument("--output", metavar="DIR", help="where to write (default: OUT/report)")


def run(args) -> int:
    from .write_report import write_report

    path = write_report(args.out, gt_dir=args.gt, output_dir=args.output)
    log.info("open %s", path.resolve())
    return 0
