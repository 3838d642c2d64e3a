"""``meshlab-filters report RUN [--gt GT_DIR] [--out DIR]``: the HTML report of a run."""
from __future__ import annotations

import logging

from meshlab_filters.cli.types import add_deprecated_alias

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    parser.add_argument("out", metavar="RUN", help="output folder of a 'track' run")
    parser.add_argument("--gt", metavar="GT_DIR", help="ground-truth folder (labels/, skeletons/), e.g. a synthetic sequence's gt/")
    parser.add_argument("--out", dest="output", metavar="DIR", help="where to write the report (default: RUN/report)")
    add_deprecated_alias(parser, "--output", replacement="--out", dest="output", metavar="DIR")


def run(args) -> int:
    from meshlab_filters.io.write_report import write_report

    path = write_report(args.out, gt_dir=args.gt, output_dir=args.output)
    log.info("report: open %s", path.resolve())
    return 0
