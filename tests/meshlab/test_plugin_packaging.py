"""The MeshLab bridge plugin's C++ sources ship with the package (issue 13, item 6).

``pip install .`` (a wheel) must be enough for ``meshlab-filters meshlab-plugin
install``. These tests build a wheel from a copy of the source tree, unpack it
as pip would install it, and run the installed package in a subprocess that
cannot see the checkout (pytest's own imports come from the checkout).
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PLUGIN_FILES = sorted(p.name for p in (ROOT / "meshlab_plugin").iterdir()
                      if p.name == "CMakeLists.txt" or p.suffix in (".h", ".cpp"))
# what a fresh clone does not need to build a wheel (and what a working tree may hold besides)
_SKIP = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build", "dist", ".pytest_cache",
                               "docs", "tests", "benchmarks", "*_out", "meshlab_filters_demo")


def _wheel(tmp: Path) -> Path:
    """``pip wheel . --no-deps`` on a copy of the source tree (the checkout itself is not written to)."""
    tree = tmp / "tree"
    shutil.copytree(ROOT, tree, ignore=_SKIP)
    cmd = [sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "-q", "-w", str(tmp / "dist")]
    # offline when this Python can build wheels itself; else pip fetches setuptools into an isolated env
    if importlib.util.find_spec("setuptools") and importlib.util.find_spec("wheel"):
        cmd.append("--no-build-isolation")
    proc = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("meshlab_filters-*.whl")
    return wheel


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    return _wheel(tmp_path_factory.mktemp("wheel"))


@pytest.fixture(scope="module")
def site(wheel, tmp_path_factory) -> Path:
    """The wheel unpacked as pip installs it (a purelib wheel: its contents go into site-packages as they are)."""
    site = tmp_path_factory.mktemp("site-packages")
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    return site


def _installed_python(site: Path, code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``code`` with the unpacked wheel first on sys.path and the checkout nowhere on it."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    # an editable install of the checkout (pip install -e) maps the package's names onto the checkout through a
    # finder on sys.meta_path: drop it, so that only the unpacked wheel is seen
    no_editable = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path "
                   "if '__editable__' not in str(getattr(f, '__module__', ''))]\n")
    return subprocess.run([sys.executable, "-c", no_editable + code, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


_WHERE = """
import json, meshlab_filters
from meshlab_filters.meshlab import plugin_build as mpc
print(json.dumps({"package": meshlab_filters.__file__, "sources": str(mpc.plugin_source_dir())}))
"""


def test_the_wheel_ships_the_plugins_cpp_sources_and_cmake_file(wheel):
    assert "CMakeLists.txt" in PLUGIN_FILES and "python_embed.cpp" in PLUGIN_FILES
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    missing = [f for f in PLUGIN_FILES if f"meshlab_filters/meshlab_plugin_sources/{f}" not in names]
    assert not missing, f"not in {wheel.name}: {missing}"
    # and the presets, shipped the same way
    assert "meshlab_filters/presets/cleanup_then_segment.mlx" in names


def test_the_installed_package_finds_its_plugin_sources_without_a_checkout(site, tmp_path):
    proc = _installed_python(site, _WHERE, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    where = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(where["package"]).is_relative_to(site)
    sources = Path(where["sources"])
    assert sources == site / "meshlab_filters" / "meshlab_plugin_sources"
    assert sorted(p.name for p in sources.iterdir() if p.name in PLUGIN_FILES) == PLUGIN_FILES
    # the installed files are the checkout's
    assert (sources / "CMakeLists.txt").read_bytes() == (ROOT / "meshlab_plugin" / "CMakeLists.txt").read_bytes()


def test_an_installation_without_the_sources_says_so_in_one_sentence(site, tmp_path):
    broken = tmp_path / "site-packages"
    shutil.copytree(site, broken, ignore=shutil.ignore_patterns("meshlab_plugin_sources"))
    proc = _installed_python(broken, _WHERE, cwd=tmp_path)
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("meshlab_filters.meshlab.plugin_build.PrerequisiteError: the plugin's C++ sources "
                           "were not found: expected CMakeLists.txt in the installed package data "
                           "meshlab_filters.meshlab_plugin_sources")
    assert "pip install ." in last


def test_meshlab_plugin_build_from_the_installed_package_uses_its_sources(site, tmp_path):
    """``meshlab-filters meshlab-plugin build`` of the installed package compiles the installed sources."""
    from meshlab_filters.meshlab import plugin_build as mpc

    try:
        mpc.check_prerequisites("meshlab")
    except mpc.PrerequisiteError as exc:
        pytest.skip(f"the plugin cannot be built here: {exc}")
    build = tmp_path / "build"
    code = "import sys; from meshlab_filters.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = _installed_python(site, code, "meshlab-plugin", "build", "--build-dir", str(build), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert (build / mpc.PLUGIN_FILE).is_file()
    cache = (build / "CMakeCache.txt").read_text(encoding="utf-8")
    assert f"CMAKE_HOME_DIRECTORY:INTERNAL={site / 'meshlab_filters' / 'meshlab_plugin_sources'}\n" in cache


def test_a_build_folder_configured_for_other_sources_is_reconfigured(tmp_path):
    """A checkout, then an installed package (or another venv): CMake would refuse the old cache."""
    from meshlab_filters.meshlab import plugin_build as mpc

    build = tmp_path / "build"
    (build / "CMakeFiles").mkdir(parents=True)
    (build / "CMakeCache.txt").write_text(f"CMAKE_HOME_DIRECTORY:INTERNAL={tmp_path / 'elsewhere'}\n")
    (build / "keep.txt").write_text("x")
    mpc._forget_other_source_tree(build, tmp_path / "sources")
    assert not (build / "CMakeCache.txt").exists() and not (build / "CMakeFiles").exists()
    assert (build / "keep.txt").is_file()
    same = tmp_path / "sources"
    (build / "CMakeCache.txt").write_text(f"CMAKE_HOME_DIRECTORY:INTERNAL={same}\n")
    mpc._forget_other_source_tree(build, same)
    assert (build / "CMakeCache.txt").is_file()
