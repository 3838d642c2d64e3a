"""pymeshlab is fenced in ``meshlab/``: every other module imports with pymeshlab blocked.

Modules outside ``meshlab/`` work on arrays and files; the few that read or write
mesh files do it through :mod:`meshlab_filters.meshlab.adapter`, which imports
pymeshlab on first use only. ``import meshlab_filters`` installs the MeshSet
methods when pymeshlab is imported, not before.
"""
from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "meshlab_filters"

#: a finder that refuses pymeshlab, put first on sys.meta_path of a fresh interpreter
BLOCK = """
import importlib.abc, sys
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "pymeshlab" or name.startswith("pymeshlab."):
            raise ImportError(f"{name} is blocked by test_pymeshlab_fence")
sys.meta_path.insert(0, _Block())
"""

#: import every module of the package (walking it with pkgutil) and report what failed
WALK = """
import importlib, json, pkgutil, sys, traceback
import meshlab_filters
names, failed = [], {}
def onerror(name):
    failed[name] = traceback.format_exc(limit=3)
for info in pkgutil.walk_packages(meshlab_filters.__path__, "meshlab_filters.", onerror=onerror):
    if info.name.rsplit(".", 1)[-1] == "__main__":
        continue  # python -m entry points run the command line
    names.append(info.name)
    try:
        importlib.import_module(info.name)
    except Exception:
        failed[info.name] = traceback.format_exc(limit=3)
print(json.dumps({"names": names, "failed": failed, "pymeshlab_loaded": "pymeshlab" in sys.modules}))
"""


def _run(code: str, **env) -> dict:
    environment = {k: v for k, v in os.environ.items() if k != "MESHLAB_FILTERS_NO_PYMESHLAB"}
    environment.update(env)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environment, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _in_meshlab(name: str) -> bool:
    return name == "meshlab_filters.meshlab" or name.startswith("meshlab_filters.meshlab.")


def test_every_module_outside_meshlab_imports_with_pymeshlab_blocked():
    out = _run(BLOCK + WALK)
    outside = [n for n in out["names"] if not _in_meshlab(n)]
    assert len(outside) > 40, outside  # the walk did find the package
    failed = {n: tb for n, tb in out["failed"].items() if not _in_meshlab(n)}
    assert not failed, "\n".join(f"{n}:\n{tb}" for n, tb in failed.items())
    assert not out["pymeshlab_loaded"]


def test_importing_the_core_does_not_load_pymeshlab():
    """Without blocking: importing any module outside meshlab/ leaves pymeshlab unloaded."""
    for module in ("meshlab_filters", "meshlab_filters.registration.icp", "meshlab_filters.tracking.track_frame",
                   "meshlab_filters.segmentation.segment_by_skeleton",
                   "meshlab_filters.skeleton.initialise_from_geodesic_bands", "meshlab_filters.io.run_data",
                   "meshlab_filters.cli.main"):
        code = f"import json, sys\nimport {module}\nprint(json.dumps({{'loaded': 'pymeshlab' in sys.modules}}))\n"
        assert _run(code) == {"loaded": False}, module
    out = _run(WALK.replace("    if info.name.rsplit", "    if info.name.startswith('meshlab_filters.meshlab'):\n"
                                                       "        continue\n    if info.name.rsplit"))
    assert not out["failed"], out["failed"]
    assert not out["pymeshlab_loaded"]


def test_only_meshlab_modules_name_pymeshlab_in_an_import():
    """No ``import pymeshlab`` outside meshlab/ (mesh files go through meshlab.adapter's lazy pymeshlab)."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.relative_to(PACKAGE).parts[0] == "meshlab":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n == "pymeshlab" or n.startswith("pymeshlab.") for n in names):
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert not offenders, offenders


HOOK = """
import json, sys
{first}
from meshlab_filters.meshlab import pymeshlab_hook
before = "pymeshlab" in sys.modules
{second}
import pymeshlab
print(json.dumps({{"loaded_before": before,
                  "method": hasattr(pymeshlab.MeshSet, "compute_segmentation_by_skeleton_per_vertex"),
                  "alias": hasattr(pymeshlab.MeshSet, "compute_skeleton_by_segmentation_realignment"),
                  "waiting": pymeshlab_hook.waiting(),
                  "own_loader": type(pymeshlab.__spec__.loader).__module__.startswith("_frozen_importlib"),
                  "loader_is_spec_loader": pymeshlab.__loader__ is pymeshlab.__spec__.loader}}))
"""


@pytest.mark.parametrize("order", ["meshlab_filters first", "pymeshlab first"])
def test_the_meshset_methods_appear_whichever_is_imported_first(order):
    first, second = ("import meshlab_filters", "") if order == "meshlab_filters first" else \
        ("import pymeshlab", "import meshlab_filters")
    out = _run(HOOK.format(first=first, second=second))
    assert out["loaded_before"] == (order == "pymeshlab first")
    assert out["method"] and out["alias"]
    assert not out["waiting"]  # the finder removed itself
    assert out["own_loader"] and out["loader_is_spec_loader"]  # pymeshlab got its own loader back


def test_no_meshset_methods_when_meshlab_filters_no_pymeshlab_is_set():
    out = _run(HOOK.format(first="import meshlab_filters", second=""), MESHLAB_FILTERS_NO_PYMESHLAB="1")
    assert not out["method"] and not out["waiting"]


def test_top_level_names_are_read_lazily():
    code = ("import json, sys\nimport meshlab_filters as mf\n"
            "loaded = sorted(m for m in sys.modules if m.startswith('meshlab_filters'))\n"
            "names = mf.filter_list()\n"
            "ok = all(callable(getattr(mf, n)) for n in ('run_preset', 'save_filter_script', 'read_preset', "
            "'write_preset', 'print_filter_list', 'print_filter_parameter_list', 'install_filters', 'load_run'))\n"
            "print(json.dumps({'loaded': loaded, 'names': names, 'ok': ok, 'pymeshlab': 'pymeshlab' in sys.modules}))\n")
    out = _run(code)
    assert len(out["loaded"]) <= 4, out["loaded"]  # the package and its pymeshlab hook
    assert "generate_skeleton_by_segmentation_realignment" in out["names"] and out["ok"]
    assert not out["pymeshlab"]
