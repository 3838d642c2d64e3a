"""``meshlab-filters synth``: write a synthetic TVM sequence with ground truth.

Example::

    meshlab-filters synth --motion turn360 --frames 40 --out DIR [--body procedural|makehuman]
        [--vertices 30000] [--cameras 12] [--noise 0.002] [--scale 1000] [--up z] [--seed 7]
    meshlab-filters synth --motion bvh --bvh FILE [--start SECONDS] [--fps 10] [--bvh-mapping FILE.json]
        --frames 40 --out DIR [every option above]
"""
from __future__ import annotations

import argparse
import logging

from meshlab_filters.synthetic.generate_sequence import BODIES, BVH_MOTION, UP_AXES
from meshlab_filters.synthetic.motions import MOTIONS

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``synth`` options to ``parser`` and return it."""
    parser.add_argument("--motion", choices=MOTIONS + (BVH_MOTION,), default="turn360",
                        help="motion preset (default turn360), or 'bvh' for real motion capture from --bvh FILE")
    parser.add_argument("--bvh", metavar="FILE", default=None,
                        help="with --motion bvh: the BVH motion-capture file (MotionBuilder-, 3dsMax- or "
                             "Daz/Poser-style CMU joint names are recognised)")
    parser.add_argument("--start", type=float, default=0.0, metavar="SECONDS",
                        help="with --motion bvh: clip time of frame 1, in seconds after the clip's first captured "
                             "frame; frame k shows the clip at START + (k - 1) / FPS (default 0)")
    parser.add_argument("--bvh-mapping", metavar="FILE", default=None,
                        help="with --motion bvh: JSON mapping of our 20 joints to the file's joint names, for a "
                             "file in another convention (see docs/SYNTHETIC.md)")
    parser.add_argument("--frames", type=int, default=40, help="number of frames (default 40)")
    parser.add_argument("--out", required=True, help="output folder (created; re-runs fill in missing frames)")
    parser.add_argument("--body", choices=BODIES, default="procedural",
                        help="procedural body, or the MakeHuman base mesh (needs pip install .[makehuman])")
    parser.add_argument("--vertices", type=int, default=30000, help="target vertices per frame (default 30000)")
    parser.add_argument("--cameras", type=int, default=12, help="virtual cameras carving the visual hull (default 12)")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="vertex noise along normals, std as a fraction of the body height (default 0)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply every coordinate (1 = body of height 1.75; 1000 = millimetres)")
    parser.add_argument("--up", choices=UP_AXES, default="y", help="axis the body's up direction is mapped to")
    parser.add_argument("--seed", type=int, default=7, help="random seed (noise, colours, dance)")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second the motion is timed with")
    parser.add_argument("--no-progress", action="store_true", default=argparse.SUPPRESS,
                        help="no progress bar (as meshlab-filters --no-progress)")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run ``synth`` with parsed ``args``; return the process exit code."""
    from meshlab_filters.synthetic.generate_sequence import generate_sequence

    try:
        out = generate_sequence(args.out, motion=args.motion, frames=args.frames, body=args.body,
                                vertices=args.vertices, cameras=args.cameras, noise=args.noise, scale=args.scale,
                                up=args.up, seed=args.seed, fps=getattr(args, "fps", 10.0),
                                progress=not getattr(args, "no_progress", False),
                                bvh=getattr(args, "bvh", None), start=getattr(args, "start", 0.0),
                                bvh_mapping=getattr(args, "bvh_mapping", None))
    except (ValueError, FileExistsError, ImportError, OSError) as exc:
        log.debug("synth: %s", exc, exc_info=True)   # the one line for the user is the stderr line below
        import sys

        sys.stderr.write(f"meshlab-filters synth: error: {exc}\n")
        return 2
    log.info("synth: %s in %s (ground truth in %s)", f"{args.frames} frame{'' if args.frames == 1 else 's'}",
             out / "frames", out / "gt")
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m meshlab_filters.synthetic.command``)."""
    parser = add_arguments(argparse.ArgumentParser(prog="meshlab-filters synth", description=__doc__.splitlines()[0]))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
