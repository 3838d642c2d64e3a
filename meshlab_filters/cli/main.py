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

#: (subcommand, module of this package with ``add_arguments(parser)`` and ``run(args)``, help), in the
#: order of the help. A module that fails to import makes :func:`build_parser` raise (never a silently
#: missing subcommand).
COMMANDS = (
    ("run-preset", "meshlab_filters.cli.run_preset", "run an MLX preset on every frame of a folder"),
    ("filters", "meshlab_filters.cli.filters", "list the custom filters, or the parameters of one"),
    ("presets", "meshlab_filters.cli.presets", "list the shipped MLX presets and their steps"),
    ("demo", "meshlab_filters.cli.demo", "the main job on built-in synthetic data: generate, then run every stage"),
    ("synth", "meshlab_filters.cli.synth", "generate a synthetic TVM sequence with exact ground truth"),
    ("init-skeleton", "meshlab_filters.cli.init_skeleton", "initialise a skeleton from one frame (geodesic bands)"),
    ("track", "meshlab_filters.cli.track", "segment and track every frame of a sequence"),
    ("register", "meshlab_filters.cli.register", "part-wise multi-temporal registration of a tracked sequence"),
    ("report", "meshlab_filters.cli.report", "write an HTML report with plots for a run"),
    ("export-bvh", "meshlab_filters.cli.export_bvh", "export the tracked motion as BVH"),
    ("export-mlp", "meshlab_filters.cli.export_mlp", "write MeshLab project files (and previews) for a run"),
    ("export-labelled", "meshlab_filters.cli.export_labelled", "write each input mesh with its part labels, in its own format"),
    ("transfer", "meshlab_filters.cli.transfer", "replay the tracked motion on a synthetic body: meshes, animation, BVH"),
    ("batch", "meshlab_filters.cli.batch", "track many sequences in parallel (process pool or Dask cluster)"),
    ("meshlab-plugin", "meshlab_filters.cli.meshlab_plugin", "build, install or check the MeshLab bridge plugin"),
)


def package_version() -> str:
    """The installed distribution's version (the package's ``__version__`` when it is not installed)."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("meshlab_filters")
    except PackageNotFoundError:
        from meshlab_filters import __version__

        return __version__


class _VersionAction(argparse.Action):
    """``--version``: looked up only when asked (the metadata lookup costs a few milliseconds)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {package_version()}")
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser, every subcommand with its options.

    With ``only`` (a subcommand's name) only that subcommand's module is
    imported and given its options; the others are listed with their help but
    take no options (what ``main`` needs for one command: ``track --help``
    does not import what ``synth`` or ``register`` need).
    """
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

    for name, module, help_text in COMMANDS:
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        try:
            mod = importlib.import_module(module)
        except ImportError as exc:  # a broken module is a bug, not a missing subcommand
            raise ImportError(f"subcommand {name}: cannot import {module}: {exc}") from exc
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


def _command_in(argv) -> str | None:
    """The subcommand ``argv`` names (the first word not an option: the main options take no value), or None."""
    names = {name for name, _, _ in COMMANDS}
    word = next((a for a in argv if not a.startswith("-")), None)
    return word if word in names else None


def _main(argv=None) -> int:
    from meshlab_filters.errors import MeshlabFiltersError

    argv = sys.argv[1:] if argv is None else list(argv)
    verbose = "-v" in argv or "--verbose" in argv
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO, format="%(levelname)s: %(message)s")
    parser = build_parser(only=_command_in(argv))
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
