"""``meshlab-filters init-skeleton FRAME --out skeleton.json``: automatic skeleton initialisation.

Loads one frame (any mesh format pymeshlab reads), runs
:func:`meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton` and
writes the contract skeleton JSON (atomically; optionally also a PLY edge mesh
to view in MeshLab). A frame that cannot be initialised (fused limbs, wrong
number of extremities, ...) exits with status 2 and the reason; give the
tracker a hand-made skeleton JSON instead.
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from meshlab_filters.errors import MeshlabFiltersError

from meshlab_filters.cli.types import int_at_least, number_in

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``meshlab-filters init-skeleton``."""
    parser.add_argument("frame", metavar="FRAME", help="one well-defined frame (genus 0, limbs apart), e.g. frames/f1.ply")
    parser.add_argument("--out", required=True, help="skeleton JSON file to write (not in FRAME's folder)")
    parser.add_argument("--ply", default=None, help="also write the skeleton as a PLY edge mesh (joints and bones)")
    parser.add_argument("--n-bands", type=int_at_least(8), default=40,
                        help="geodesic distance bands from the central cross-section (default: %(default)s)")
    parser.add_argument("--prune-fraction", type=number_in(0, 1), default=0.1,
                        help="prune leaf branches shorter than this fraction of the largest geodesic distance "
                             "(default: %(default)s)")
    parser.add_argument("--loop-tolerance", type=int_at_least(0), default=3,
                        help="loops of the band graph spanning at most this many bands are noise (default: %(default)s)")


def _check_not_in_input_folder(frame: Path, out: Path, what: str) -> None:
    if out.resolve().parent == frame.resolve().parent:
        raise MeshlabFiltersError(f"{out}: refusing to write the {what} into the input folder {frame.parent.resolve()}; "
                                  "choose --out elsewhere")


def run(args) -> int:
    """Run the command; return the exit status (0 on success)."""
    from meshlab_filters.meshlab.adapter import load_mesh
    from meshlab_filters.model.skeleton import write_skeleton, write_skeleton_ply
    from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

    frame, out = Path(args.frame), Path(args.out)
    _check_not_in_input_folder(frame, out, "skeleton")
    if args.ply:
        _check_not_in_input_folder(frame, Path(args.ply), "skeleton PLY")
    data = load_mesh(frame)
    res = initialise_skeleton(data.vertices, data.faces, n_bands=args.n_bands, prune_fraction=args.prune_fraction,
                              loop_tolerance=args.loop_tolerance)
    skel = res.skeleton
    skel.extra["initialisation"] = {"method": "geodesic_bands", "source": frame.name, "n_bands": res.n_bands,
                                    "band_width": res.band_width, "body_height": res.body_height,
                                    "extremities": res.extremities}
    write_skeleton(out, skel)
    if args.ply:
        write_skeleton_ply(args.ply, skel)
    log.info("init-skeleton: %s -> %s%s (body height %.4g, %d geodesic bands)", frame.name, out,
             f" and {args.ply}" if args.ply else "", res.body_height, res.n_bands)
    log.debug("%r", res)
    return 0
