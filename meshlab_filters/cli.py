"""The ``meshlab-filters`` command line.

Thin: it parses arguments and calls the library. Errors the library raises on
purpose are printed as one line (no traceback) and exit with status 2; ``-v``
shows debug logging and tracebacks. Without a command it prints the help and
exits with status 2 (a usage error, as for any other missing argument). When
its output is cut short (``meshlab-filters filters | head -1``) it stops
quietly with status 141 (128 + SIGPIPE, as a shell reports for ``yes | head``).
"""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from pathlib import Path

from .cli_types import failures_summary, frames_summary, progress_wanted

log = logging.getLogger("meshlab_filters")

#: (subcommand, module with add_arguments/run, help) for stages that live in their own modules.
STAGE_COMMANDS = (
    ("synth", "meshlab_filters.synthetic.command", "generate a synthetic TVM sequence with exact ground truth"),
    ("init-skeleton", "meshlab_filters.skeleton_command", "initialise a skeleton from one frame (geodesic bands)"),
    ("track", "meshlab_filters.track_command", "segment and track every frame of a sequence"),
    ("register", "meshlab_filters.register_command", "part-wise multi-temporal registration of a tracked sequence"),
    ("report", "meshlab_filters.report_command", "write an HTML report with plots for a run"),
    ("export-bvh", "meshlab_filters.export_bvh_command", "export the tracked motion as BVH"),
    ("export-mlp", "meshlab_filters.export_mlp_command", "write MeshLab project files (and previews) for a run"),
    ("export-labelled", "meshlab_filters.export_labelled_command", "write each input mesh with its part labels, in its own format"),
    ("batch", "meshlab_filters.batch_command", "track many sequences in parallel (process pool or Dask cluster)"),
    ("meshlab-plugin", "meshlab_filters.meshlab_plugin_command", "build, install or check the MeshLab bridge plugin"),
)


def _cmd_run_preset(args) -> int:
    from .run_preset_on_sequence import run_preset_on_sequence

    summary = run_preset_on_sequence(args.preset, args.frames_dir, args.out, force=args.force, workers=args.workers,
                                     progress=progress_wanted(args))
    log.info("run-preset %s: %s -> %s", args.preset, frames_summary(summary, "processed"), Path(args.out))
    failures = failures_summary(summary, "processed")
    if failures:
        (log.warning if summary.exit_status == 0 else log.error)("run-preset: %s (details in %s)", failures,
                                                                 Path(args.out) / "report.json")
    return summary.exit_status


def _cmd_filters(args) -> int:
    from . import registry

    if args.name:
        registry.print_filter_parameter_list(args.name)
    else:
        for spec in registry.filter_specs():
            print(f"{spec.name}\n    {spec.display_name} [{spec.category}]")
    return 0


def _cmd_presets(args) -> int:
    from .mlx import read_preset, shipped_preset_path, shipped_presets

    for name in shipped_presets():
        p = read_preset(name)
        print(f"{name}  ({shipped_preset_path(name)})")
        for s in p.steps:
            print(f"    - {s.name}")
    return 0


def _cmd_demo(args) -> int:
    from .demo import run_demo

    run_demo(args.out, frames=args.frames, vertices=args.vertices, progress=progress_wanted(args))
    return 0


def package_version() -> str:
    """The installed distribution's version (the package's ``__version__`` when it is not installed)."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("meshlab_filters")
    except PackageNotFoundError:
        from . import __version__

        return __version__


class _VersionAction(argparse.Action):
    """``--version``: looked up only when asked (the metadata lookup costs a few milliseconds)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {package_version()}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="meshlab-filters",
        description="Structure and motion from Time-Varying Meshes: segmentation into 15 body parts, markerless "
                    "tracking and part registration, with custom pymeshlab filters.",
        epilog="Start with 'meshlab-filters demo --out demo_out'; 'meshlab-filters COMMAND --help' shows the "
               "options of a command.")
    parser.add_argument("--version", action=_VersionAction, help="print the version and exit")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging and tracebacks")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bars (nor, without a terminal, the progress lines in the log)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("run-preset", help="run an MLX preset on every frame of a folder")
    p.add_argument("preset", metavar="PRESET", help="an .mlx file or a shipped preset name (cleanup, decimate, ...)")
    p.add_argument("frames_dir", metavar="FRAMES_DIR", help="folder of mesh frames (never written to)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="redo frames already done")
    p.add_argument("--workers", type=int, default=1, help="frames processed in parallel (default: %(default)s)")
    p.set_defaults(func=_cmd_run_preset)

    p = sub.add_parser("filters", help="list the custom filters, or the parameters of one")
    p.add_argument("name", nargs="?", help="a filter name")
    p.set_defaults(func=_cmd_filters)

    p = sub.add_parser("presets", help="list the shipped MLX presets and their steps")
    p.set_defaults(func=_cmd_presets)

    p = sub.add_parser("demo", help="the main job on built-in synthetic data: generate, then run every stage")
    p.add_argument("--out", default="meshlab_filters_demo", help="output folder (default: %(default)s)")
    p.add_argument("--frames", type=int, default=20, help="number of frames (default: %(default)s)")
    p.add_argument("--vertices", type=int, default=15000, help="vertices per frame (default: %(default)s)")
    p.set_defaults(func=_cmd_demo)

    for name, module, help_text in STAGE_COMMANDS:
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            log.debug("subcommand %s unavailable: %s", name, exc)
            continue
        p = sub.add_parser(name, help=help_text)
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    return parser


def _stdout_to_devnull() -> None:
    """After a closed pipe: send what is still buffered for stdout to /dev/null, so that Python's
    flush at exit does not print a second BrokenPipeError."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (AttributeError, OSError, ValueError):  # not a real file (tests); nothing to protect
        pass


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); return the exit status."""
    try:
        return _main(argv)
    except BrokenPipeError:  # the reader went away (| head): stop quietly, as other Unix tools do
        _stdout_to_devnull()
        return 141


def _main(argv=None) -> int:
    from .errors import MeshlabFiltersError

    argv = sys.argv[1:] if argv is None else list(argv)
    verbose = "-v" in argv or "--verbose" in argv
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, format="%(levelname)s: %(message)s")
    parser = build_parser()
    if not argv:
        parser.print_help()
        return 2
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MeshlabFiltersError as exc:
        if verbose:
            raise
        print(f"meshlab-filters {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
