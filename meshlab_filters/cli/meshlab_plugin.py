"""``meshlab-filters meshlab-plugin build|install|status|preset-2020``: the MeshLab bridge plugin.

Thin: the work is in :mod:`meshlab_filters.meshlab.plugin_build` (prerequisites,
CMake build, installation, ``meshlabserver`` checks, presets for MeshLab 2020.09).
"""
from __future__ import annotations

import logging
import subprocess
import time
from pathlib import Path

from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.meshlab import plugin_build as build

log = logging.getLogger(__name__)


def add_arguments(parser) -> None:
    """Arguments of ``meshlab-filters meshlab-plugin``."""
    sub = parser.add_subparsers(dest="plugin_command", required=True)
    b = sub.add_parser("build", help="build the bridge plugin with CMake and the system's compiler")
    b.add_argument("--build-dir", type=Path, default=None, help=f"build folder (default {build.DEFAULT_BUILD_DIR})")
    b.add_argument("--jobs", type=int, default=2)
    b.add_argument("--target", choices=build.TARGETS, default="meshlab",
                   help="meshlab: Debian 12's MeshLab 2020.09 (GUI, meshlabserver); pymeshlab: pymeshlab 2025.7 load_plugin")
    i = sub.add_parser("install", help="build (unless --plugin is given) and copy into MeshLab's plugin folder")
    i.add_argument("--build-dir", type=Path, default=None)
    i.add_argument("--plugin", type=Path, default=None, help="an already built plugin .so to install")
    i.add_argument("--plugin-dir", type=Path, default=None, help=f"MeshLab's plugin folder (default {build.DEBIAN_PLUGIN_DIR})")
    i.add_argument("--jobs", type=int, default=2)
    i.add_argument("--target", choices=build.TARGETS, default="meshlab",
                   help="pymeshlab: nothing is copied (pymeshlab loads the plugin from its build folder with "
                        "meshlab_filters.meshlab.plugin_build.load_pymeshlab_plugin())")
    s = sub.add_parser("status", help="prerequisites, installation, and the filters meshlabserver sees")
    s.add_argument("--target", choices=build.TARGETS, default="meshlab")
    s.add_argument("--plugin-dir", type=Path, default=None)
    p = sub.add_parser("preset-2020", help="rewrite an MLX preset for meshlabserver 2020.09")
    p.add_argument("preset", type=Path)
    p.add_argument("output", type=Path)


def run(args) -> int:
    """Run ``meshlab-filters meshlab-plugin ...``; returns the exit status."""
    try:
        if args.plugin_command == "build":
            t0 = time.perf_counter()
            out = build.build_plugin(args.build_dir, jobs=args.jobs, target=args.target)
            log.info("built %s in %.1f s", out, time.perf_counter() - t0)
            log.info("%s", out)
            return 0
        if args.plugin_command == "install" and args.target == "pymeshlab":
            built = args.plugin or build.build_plugin(args.build_dir, jobs=args.jobs, target="pymeshlab")
            log.info("built %s; load it with meshlab_filters.meshlab.plugin_build.load_pymeshlab_plugin() "
                     "or pymeshlab.load_plugin(path)", built)
            return 0
        if args.plugin_command == "install":
            built = args.plugin or build.build_plugin(args.build_dir, jobs=args.jobs)
            target = build.install_plugin(built, args.plugin_dir)
            log.info("installed %s", target)
            return 0
        if args.plugin_command == "status" and args.target == "pymeshlab":
            st = {}
            try:
                st["plugin"] = str(build.built_pymeshlab_plugin())
            except build.PrerequisiteError as exc:
                st["missing"] = str(exc)
            try:
                st["prerequisites"] = build.check_prerequisites("pymeshlab")
            except build.PrerequisiteError as exc:
                st["cannot_rebuild"] = str(exc)
            for k, v in st.items():
                log.info("%s: %s", k, v)
            return 1 if "missing" in st else 0
        if args.plugin_command == "status":
            st = build.plugin_status(args.plugin_dir)
            for k, v in st.items():
                log.info("%s: %s", k, v)
            return 0 if st["installed"] and "missing" not in st else 1
        if args.plugin_command == "preset-2020":
            if args.output.resolve().parent == args.preset.resolve().parent:
                log.error("write the 2020.09 preset into another folder than the input preset's")
                return 2
            atomic_write_text(args.output, build.preset_for_meshlab_2020(args.preset.read_text(encoding="utf-8")))
            return 0
    except build.PrerequisiteError as exc:
        log.error("%s", exc)
        return 2
    except subprocess.CalledProcessError as exc:
        log.error("build failed: %s", exc)
        return 1
    raise AssertionError(args.plugin_command)
