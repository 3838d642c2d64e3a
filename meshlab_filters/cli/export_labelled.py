"""``meshlab-filters export-labelled RUN [--frames FRAMES_DIR] [--out DIR]``: each input mesh with its labels."""
from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("out_dir", metavar="RUN", help="output folder of a 'track' run")
    parser.add_argument("--frames", metavar="FRAMES_DIR",
                        help="the folder of frames the run tracked (default: the one its report.json names)")
    parser.add_argument("--out", metavar="DIR",
                        help="folder for the labelled meshes (default: RUN/labelled; never the frames folder). "
                             "Each is written in its input's format with vertex colour = part colour, and in PLY "
                             "also vertex quality = part id; STL holds no colours, so STL frames are written as PLY")


def run(args) -> int:
    from meshlab_filters.cli.types import progress_wanted
    from meshlab_filters.io.export_labelled import export_labelled

    export_labelled(args.out_dir, args.out, frames_dir=args.frames, progress=progress_wanted(args))
    return 0
