"""``meshlab-filters transfer RUN --body makehuman|procedural --out DIR``: the tracked motion replayed on a synthetic body."""
from __future__ import annotations

import logging

from meshlab_filters.cli.types import int_at_least, number_in

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    from meshlab_filters.pipeline.transfer_motion import ANIMATION_FORMATS, BODIES

    parser.add_argument("out_dir", metavar="RUN", help="output folder of a 'track' (and 'register') run")
    parser.add_argument("--body", choices=BODIES, default="procedural",
                        help="the synthetic body to replay the motion on (default: procedural; makehuman needs "
                             "'pip install --no-deps anny')")
    parser.add_argument("--out", metavar="DIR", required=True,
                        help="new folder for the replayed meshes (meshes/), skeletons, the side-by-side animation "
                             "and motion.bvh; a folder an earlier transfer wrote is resumed")
    parser.add_argument("--animation", choices=ANIMATION_FORMATS, default="gif",
                        help="animation container (default: gif; mp4 needs imageio-ffmpeg: "
                             "pip install 'meshlab_filters[video]')")
    parser.add_argument("--fps", type=number_in(0, include_low=False),
                        help="frame rate of the animation and the BVH (default: the run's, else 10)")
    parser.add_argument("--size", type=int_at_least(32), default=360, help="animation height in pixels (default: 360)")
    parser.add_argument("--force", action="store_true", help="redo frames an earlier transfer finished")


def run(args) -> int:
    from meshlab_filters.cli.types import progress_wanted
    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    s = transfer_motion(args.out_dir, args.out, body=args.body, animation=args.animation, fps=args.fps,
                        size=args.size, force=args.force, progress=progress_wanted(args))
    log.info("transfer: %d frames on the %s body: %s, %s, %s/meshes", len(s.stems), s.body, s.animation, s.bvh, s.dest)
    return 0
