"""``meshlab-filters synth``: write a synthetic TVM sequence with ground truth.

Example::

    meshlab-filters synth --motion turn360 --frames 40 --out DIR [--body procedural|makehuman]
        [--vertices 30000] [--cameras 12] [--noise 0.002] [--scale 1000] [--up z] [--seed 7]
"""
from __future__ import annotations

import argparse
import logging

from .generate_sequence import BODIES, UP_AXES
from .motions import MOTIONS

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``synth`` options to ``parser`` and return it."""
    parser.add_argument("--motion", choices=MOTIONS, default="turn360", help="motion preset (default turn360)")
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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run ``synth`` with parsed ``args``; return the process exit code."""
    from .generate_sequence import generate_sequence

    try:
        out = generate_sequence(args.out, motion=args.motion, frames=args.frames, body=args.body,
                                vertices=args.vertices, cameras=args.cameras, noise=args.noise, scale=args.scale,
                                up=args.up, seed=args.seed, fps=getattr(args, "fps", 10.0),
                                progress=not getattr(args, "no_progress", False))
    except (ValueError, FileExistsError, ImportError, OSError) as exc:
        log.error("synth: %s", exc)
        import sys

        sys.stderr.write(f"meshlab-filters synth: error: {exc}\n")
        return 2
    log.info("wrote %s", out)
    return 0


def main(argv=None) -> int:
    """Stand-alone entry point (``python -m meshlab_filters.synthetic.command``)."""
    parser = add_arguments(argparse.ArgumentParser(prog="meshlab-filters synth", description=__doc__.splitlines()[0]))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
