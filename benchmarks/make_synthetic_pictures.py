"""Make docs/synthetic_<motion>.png: a few frames of each motion side by side, coloured by ground-truth label.

Run: python benchmarks/make_synthetic_pictures.py [--body procedural|makehuman] [--out docs]
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from meshlab_filters.synthetic import MOTIONS, generate_frame
from meshlab_filters.synthetic.preview import save_strip

FRAMES = {"arm_swing": (1, 5, 9, 13), "walk": (1, 4, 7, 10), "run": (1, 3, 5, 7),
          "turn360": (1, 6, 11, 16, 21, 31), "touch": (1, 7, 13, 30), "dance": (1, 10, 20, 30)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--body", default="procedural")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--motions", nargs="*", default=list(MOTIONS))
    ap.add_argument("--vertices", type=int, default=30000)
    ap.add_argument("--by", default="labels", choices=["labels", "colors"])
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    for m in args.motions:
        frames = [generate_frame(i, motion=m, frames=40, body=args.body, vertices=args.vertices) for i in FRAMES[m]]
        suffix = "" if args.body == "procedural" else f"_{args.body}"
        suffix += "" if args.by == "labels" else "_colors"
        path = Path(args.out) / f"synthetic_{m}{suffix}.png"
        title = (f"{m} ({args.body} body, {args.vertices} vertices, 12 cameras) - "
                 + ("ground-truth part labels, grey = phantom hull volume" if args.by == "labels" else "vertex colours"))
        save_strip(path, frames, by=args.by, title=title)
        logging.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
