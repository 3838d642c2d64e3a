"""Build, install and check the MeshLab bridge plugin (issue 9).

The plugin (C++, ``meshlab_plugin/`` in the source tree, installed with the
package as ``meshlab_filters.meshlab_plugin_sources``) is one generic
MeshLab filter plugin that embeds CPython and exposes every filter of the
registry in MeshLab's Filters menu and to ``meshlabserver`` scripts. This
module finds its sources (:func:`plugin_source_dir`) and its prerequisites (a
C++ compiler, CMake, Qt 5 development files, MeshLab's headers and
``libmeshlab-common.so``, the Python headers), builds it with CMake and copies
it into the plugin folder of the MeshLab that will load it. Targets:

* ``meshlab`` (default): Debian 12's MeshLab 2020.09, GUI and ``meshlabserver``
  (headers from ``apt-get source meshlab``, its ``libmeshlab-common.so``);
* ``pymeshlab``: pymeshlab 2025.7.post1 through ``pymeshlab.load_plugin``
  (MeshLab 2025.07 headers from Debian's source package in its development
  suite, double precision, linked against the wheel's ``libmeshlab-common.so``,
  no RPATH). See :func:`load_pymeshlab_plugin`.

Also here: :func:`preset_for_meshlab_2020`, which renames the few built-in
filters whose MLX names changed between MeshLab 2020.09 and pymeshlab 2025.07
so that the shipped presets run in ``meshlabserver`` 2020.09.

The command ``meshlab-filters meshlab-plugin build|install|status|preset-2020``
is :mod:`meshlab_filters.cli.meshlab_plugin`.
"""
from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

log = logging.getLogger(__name__)

PLUGIN_FILE = "libfilter_meshlab_filters_bridge.so"
DEBIAN_PLUGIN_DIR = Path("/usr/lib/x86_64-linux-gnu/meshlab/plugins")
DEBIAN_COMMON_LIBRARY = Path("/usr/lib/x86_64-linux-gnu/meshlab/libmeshlab-common.so")
DEFAULT_BUILD_DIR = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "meshlab_filters" / "meshlab_plugin"
TARGETS = ("meshlab", "pymeshlab")


class PrerequisiteError(RuntimeError):
    """Something the build needs is missing; the message says what and how to get it."""


PLUGIN_SOURCES_PACKAGE = "meshlab_filters.meshlab_plugin_sources"


def plugin_source_dir() -> Path:
    """The folder of the plugin's C++ sources and ``CMakeLists.txt``.

    The installed package data ``meshlab_filters.meshlab_plugin_sources``
    (``pip install .`` or a wheel; found with ``importlib.resources``), else
    ``meshlab_plugin/`` beside the package (a source checkout on ``sys.path``,
    or an editable install made before the sources became package data).

    Raises
    ------
    PrerequisiteError
        Neither holds a ``CMakeLists.txt`` (a broken installation).
    """
    from importlib import resources

    looked = []
    try:
        root = resources.files(PLUGIN_SOURCES_PACKAGE)
    except ModuleNotFoundError:
        pass
    else:
        if isinstance(root, Path):  # a folder on disk (not a zip): CMake can read it
            looked.append(root)
    looked.append(Path(__file__).resolve().parents[2] / "meshlab_plugin")
    for folder in looked:
        if (folder / "CMakeLists.txt").is_file():
            return folder
    raise PrerequisiteError(f"the plugin's C++ sources were not found: expected CMakeLists.txt in the installed "
                            f"package data {PLUGIN_SOURCES_PACKAGE} or in {looked[-1]}, found neither "
                            "(reinstall meshlab_filters with pip install .)")


def _which(tool: str, hint: str) -> str:
    path = shutil.which(tool)
    if not path:
        raise PrerequisiteError(f"{tool} not found on PATH; {hint}")
    return path


def find_meshlab_sources(search=None) -> Path:
    """The unpacked MeshLab 2020.09 source package (``src/common/interfaces.h`` and ``vcglib/``).

    Looked for in ``$MESHLAB_SOURCE_DIR``, then in ``search`` folders (default:
    the build cache and the current directory) for a ``meshlab-2020.09*``
    folder, as ``apt-get source meshlab`` unpacks it.
    """
    env = os.environ.get("MESHLAB_SOURCE_DIR")
    candidates = [Path(env)] if env else []
    for folder in (search or [DEFAULT_BUILD_DIR.parent, Path.cwd()]):
        folder = Path(folder)
        if folder.is_dir():
            candidates += sorted(folder.glob("meshlab-2020.09*"))
    for c in candidates:
        root = c.parent if c.name == "src" else c
        if (root / "src" / "common" / "interfaces.h").is_file() and (root / "vcglib" / "vcg").is_dir():
            return root
    raise PrerequisiteError(
        "MeshLab 2020.09 sources not found (needed for its plugin headers). Get them with: add a deb-src entry "
        "(copy /etc/apt/sources.list.d/debian.sources with 'Types: deb-src'), apt-get update, then "
        f"'cd {DEFAULT_BUILD_DIR.parent} && apt-get source meshlab'; or set MESHLAB_SOURCE_DIR")


def find_meshlab_2025_sources(search=None) -> Path:
    """The unpacked MeshLab 2025.07 sources (``src/common/plugins/interfaces/filter_plugin.h``).

    ``$MESHLAB_2025_SOURCE_DIR``, else a ``meshlab-*`` folder with ``ML_VERSION``
    2025.07 under ``search`` (default: the build cache and the current directory),
    as unpacked from ``meshlab_2025.07~dfsg.orig.tar.xz`` (Debian's source
    package in its development suite: ``apt-get source --download-only
    meshlab=2025.07~dfsg-4`` with a ``deb-src`` entry for ``sid``).
    """
    env = os.environ.get("MESHLAB_2025_SOURCE_DIR")
    candidates = [Path(env)] if env else []
    for folder in (search or [DEFAULT_BUILD_DIR.parent, Path.cwd()]):
        folder = Path(folder)
        if folder.is_dir():
            candidates += sorted(folder.glob("meshlab-*")) + sorted(folder.glob("*/meshlab-*"))
    for c in candidates:
        root = c.parent if c.name == "src" else c
        version = root / "ML_VERSION"
        if (root / "src" / "common" / "plugins" / "interfaces" / "filter_plugin.h").is_file() and \
                version.is_file() and version.read_text().strip().startswith("2025.07"):
            return root
    raise PrerequisiteError(
        "MeshLab 2025.07 sources not found (needed for the pymeshlab target). Add a deb-src entry for Debian's "
        "development suite (copy /etc/apt/sources.list.d/debian.sources with 'Types: deb-src' and 'Suites: sid'), "
        f"apt-get update, then in {DEFAULT_BUILD_DIR.parent}: 'apt-get source --download-only meshlab=2025.07~dfsg-4' "
        "and unpack meshlab_2025.07~dfsg.orig.tar.xz with tar; or set MESHLAB_2025_SOURCE_DIR")


def pymeshlab_library_dir() -> Path:
    """pymeshlab's ``lib/`` (with ``libmeshlab-common.so``), found without importing pymeshlab."""
    import importlib.util

    spec = importlib.util.find_spec("pymeshlab")
    if spec is None or not spec.submodule_search_locations:
        raise PrerequisiteError("pymeshlab is not installed in this Python (pip install pymeshlab==2025.7.post1)")
    lib = Path(list(spec.submodule_search_locations)[0]) / "lib"
    if not (lib / "libmeshlab-common.so").is_file():
        raise PrerequisiteError(f"{lib}/libmeshlab-common.so not found (a pymeshlab wheel for Linux is needed)")
    return lib


def pymeshlab_plugin_version() -> str:
    """The version string MeshLab checks in a plugin, for the installed pymeshlab (``2025.07d``).

    pymeshlab checks the first characters of the version and the precision
    compiled into a plugin; its wheels are double precision ("d").
    """
    from importlib.metadata import version

    v = version("pymeshlab")
    m = re.match(r"^(\d{4})\.(\d+)", v)
    if not m:
        raise PrerequisiteError(f"cannot read a YYYY.M version from pymeshlab {v}")
    year, month = int(m.group(1)), int(m.group(2))
    if (year, month) != (2025, 7):
        raise PrerequisiteError(f"pymeshlab {v}: only pymeshlab 2025.7 (MeshLab 2025.07 API) is supported")
    return f"{year}.{month:02d}d"


def check_prerequisites(target: str = "meshlab") -> dict:
    """Every prerequisite of the build, or :class:`PrerequisiteError` naming the first one missing.

    Parameters
    ----------
    target : {"meshlab", "pymeshlab"}
    """
    if target not in TARGETS:
        raise PrerequisiteError(f"target: expected one of {TARGETS}, got {target!r}")
    found = {
        "cmake": _which("cmake", "install it with: apt-get install cmake"),
        "compiler": os.environ.get("CXX") or _which("g++", "install a C++ compiler: apt-get install g++"),
    }
    if not Path("/usr/lib/x86_64-linux-gnu/cmake/Qt5/Qt5Config.cmake").is_file() and not os.environ.get("Qt5_DIR"):
        raise PrerequisiteError("Qt 5 development files not found; apt-get install qtbase5-dev libqt5opengl5-dev "
                                "libqt5xmlpatterns5-dev (or set Qt5_DIR)")
    include = Path(sysconfig.get_paths()["include"])
    if not (include / "Python.h").is_file():
        raise PrerequisiteError(f"Python headers not found in {include}; install python3-dev (Debian) or use a "
                                "Python built with its headers")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise PrerequisiteError(f"{sys.executable} has no shared libpython (built without --enable-shared); "
                                "MeshLab can only embed a shared libpython")
    found["python"] = sys.executable
    if target == "pymeshlab":
        found["meshlab_common"] = str(pymeshlab_library_dir() / "libmeshlab-common.so")
        found["meshlab_version"] = pymeshlab_plugin_version()
        found["meshlab_sources"] = str(find_meshlab_2025_sources())
        return found
    lib = Path(os.environ.get("MESHLAB_COMMON_LIBRARY", DEBIAN_COMMON_LIBRARY))
    if not lib.is_file():
        raise PrerequisiteError(f"{lib} not found: install MeshLab 2020.09 (apt-get install meshlab) or set "
                                "MESHLAB_COMMON_LIBRARY")
    found["meshlab_common"] = str(lib)
    found["meshlab_sources"] = str(find_meshlab_sources())
    found["meshlabserver"] = shutil.which("meshlabserver") or ""
    return found


def build_plugin(build_dir=None, *, jobs: int = 2, target: str = "meshlab") -> Path:
    """Configure and build the plugin with CMake; return the path of the built ``.so``.

    Parameters
    ----------
    build_dir : path, optional
        Default: ``~/.cache/meshlab_filters/meshlab_plugin[_pymeshlab]``.
    target : {"meshlab", "pymeshlab"}
        MeshLab 2020.09 (Debian 12) or pymeshlab 2025.7.

    Raises
    ------
    PrerequisiteError
        A prerequisite is missing (see :func:`check_prerequisites`).
    subprocess.CalledProcessError
        CMake or the compiler failed (their output is in the log).
    """
    pre = check_prerequisites(target)
    src = Path(pre["meshlab_sources"])
    default = DEFAULT_BUILD_DIR if target == "meshlab" else DEFAULT_BUILD_DIR.with_name("meshlab_plugin_pymeshlab")
    build_dir = Path(build_dir or default)
    build_dir.mkdir(parents=True, exist_ok=True)
    sources = plugin_source_dir()
    _forget_other_source_tree(build_dir, sources)
    log.info("plugin sources: %s", sources)
    configure = [pre["cmake"], "-S", str(sources), "-B", str(build_dir),
                 f"-DMESHLAB_COMMON_LIBRARY={pre['meshlab_common']}", f"-DPython3_EXECUTABLE={sys.executable}",
                 f"-DMESHLAB_FILTERS_PYTHON={sys.executable}", "-DCMAKE_BUILD_TYPE=Release"]
    if target == "meshlab":
        configure += [f"-DMESHLAB_SOURCE_DIR={src / 'src'}", f"-DVCG_DIR={src / 'vcglib'}", "-DMESHLAB_API=2020",
                      "-DMESHLAB_SCALAR=float"]
    else:
        configure += [f"-DMESHLAB_SOURCE_DIR={src / 'src'}", f"-DVCG_DIR={src / 'src' / 'vcglib'}",
                      "-DMESHLAB_API=2025", f"-DMESHLAB_VERSION_STRING={pre['meshlab_version']}",
                      "-DMESHLAB_SCALAR=double", "-DMLF_SKIP_RPATH=ON"]
    log.info("configuring: %s", " ".join(configure))
    subprocess.run(configure, check=True)
    subprocess.run([pre["cmake"], "--build", str(build_dir), "-j", str(jobs)], check=True)
    out = build_dir / PLUGIN_FILE
    if not out.is_file():
        raise PrerequisiteError(f"the build finished but {out} is missing")
    return out


def _forget_other_source_tree(build_dir: Path, sources: Path) -> None:
    """Drop a CMake cache that was configured from another copy of the sources.

    CMake refuses to reuse a build folder configured for a different source
    folder (e.g. a checkout, then an installed package, or another venv).
    """
    cache = build_dir / "CMakeCache.txt"
    if not cache.is_file():
        return
    m = re.search(r"^CMAKE_HOME_DIRECTORY:INTERNAL=(.*)$", cache.read_text(encoding="utf-8", errors="replace"), re.M)
    if m and Path(m.group(1).strip()).resolve() != sources.resolve():
        log.info("the build folder %s was configured for the sources in %s: configuring it afresh for %s",
                 build_dir, m.group(1).strip(), sources)
        cache.unlink()
        shutil.rmtree(build_dir / "CMakeFiles", ignore_errors=True)


def built_pymeshlab_plugin(build_dir=None) -> Path:
    """Path of the plugin built for pymeshlab (``meshlab-filters meshlab-plugin build --target pymeshlab``)."""
    path = Path(build_dir or DEFAULT_BUILD_DIR.with_name("meshlab_plugin_pymeshlab")) / PLUGIN_FILE
    if not path.is_file():
        raise PrerequisiteError(f"{path} not found: run 'meshlab-filters meshlab-plugin build --target pymeshlab'")
    return path


def load_pymeshlab_plugin(path=None) -> Path:
    """``pymeshlab.load_plugin`` the bridge: our filters become pymeshlab filters.

    After this, ``MeshSet.apply_filter("compute_segmentation_by_skeleton_per_vertex")``,
    ``load_filter_script`` / ``apply_filter_script`` of MLX presets naming our
    filters, and ``save_filter_script`` go through pymeshlab's own machinery
    (the plugin calls back into this package's array code).
    """
    import pymeshlab

    path = Path(path) if path else built_pymeshlab_plugin()
    pymeshlab.load_plugin(str(path))
    return path


def install_plugin(built: Path, plugin_dir=None) -> Path:
    """Copy the built plugin into MeshLab's plugin folder (atomically: temp file then rename)."""
    plugin_dir = Path(plugin_dir or os.environ.get("MESHLAB_PLUGIN_DIR", DEBIAN_PLUGIN_DIR))
    if not plugin_dir.is_dir():
        raise PrerequisiteError(f"MeshLab's plugin folder {plugin_dir} does not exist (is MeshLab 2020.09 installed? "
                                "or set MESHLAB_PLUGIN_DIR)")
    if not os.access(plugin_dir, os.W_OK):
        raise PrerequisiteError(f"cannot write to {plugin_dir}: run the install as root (sudo)")
    target = plugin_dir / PLUGIN_FILE
    tmp = plugin_dir / f".{PLUGIN_FILE}.tmp{os.getpid()}"
    shutil.copy2(built, tmp)
    os.replace(tmp, target)
    return target


def plugin_status(plugin_dir=None) -> dict:
    """Whether the plugin is installed and what ``meshlabserver`` loads (runs it once under xvfb-run)."""
    plugin_dir = Path(plugin_dir or os.environ.get("MESHLAB_PLUGIN_DIR", DEBIAN_PLUGIN_DIR))
    target = plugin_dir / PLUGIN_FILE
    st = {"plugin": str(target), "installed": target.is_file(), "meshlabserver": shutil.which("meshlabserver"),
          "xvfb_run": shutil.which("xvfb-run"), "filters_in_meshlab": []}
    try:
        st["prerequisites"] = check_prerequisites()
    except PrerequisiteError as exc:
        st["missing"] = str(exc)
    if st["installed"] and st["meshlabserver"] and st["xvfb_run"]:
        from meshlab_filters.meshlab.registry import filter_specs

        wanted = {s.display_name for s in filter_specs()}
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            dump = Path(tmp) / "filters.txt"  # meshlabserver -d: every loaded filter, doxygen format
            proc = run_meshlabserver(["-d", str(dump)], check=False, timeout=120)
            text = dump.read_text(encoding="utf-8", errors="replace") if dump.is_file() else ""
        st["filters_in_meshlab"] = sorted(n for n in wanted if n in text)
        st["filters_missing_in_meshlab"] = sorted(wanted - set(st["filters_in_meshlab"]))
        if "MESHLAB_FILTERS_BRIDGE" in proc.stderr or "meshlab_filters bridge:" in proc.stderr:
            st["plugin_error"] = proc.stderr.strip()[-2000:]
    return st


def meshlabserver_environment() -> dict:
    env = dict(os.environ)
    env.setdefault("LIBGL_ALWAYS_SOFTWARE", "1")
    env["MESHLAB_FILTERS_NO_PYMESHLAB"] = "1"
    env.setdefault("MESHLAB_FILTERS_PYTHON", sys.executable)
    return env


def run_meshlabserver(args, *, check: bool = True, timeout: float = 600) -> subprocess.CompletedProcess:
    """``xvfb-run -a meshlabserver ARGS`` with software OpenGL; output captured."""
    cmd = [shutil.which("xvfb-run") or "xvfb-run", "-a", shutil.which("meshlabserver") or "meshlabserver", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=meshlabserver_environment(), timeout=timeout)
    if check and proc.returncode != 0:
        raise RuntimeError(f"meshlabserver failed ({proc.returncode}): {' '.join(cmd)}\n{proc.stdout[-3000:]}\n"
                           f"{proc.stderr[-3000:]}")
    return proc


# --------------------------------------------------------------------------
# MLX names that changed between MeshLab 2020.09 and pymeshlab 2025.07
_RENAMES_2020 = {"Re-Orient all faces coherently": "Re-Orient all faces coherentely"}
_ENUM_SPLITS_2020 = {  # 2025 filter with an enum -> one 2020.09 filter per value
    "Repair non Manifold Edges": ("method", ["Repair non Manifold Edges by removing faces",
                                             "Repair non Manifold Edges by splitting vertices"]),
}


def preset_for_meshlab_2020(text: str) -> str:
    """An MLX preset with built-in filter names as MeshLab 2020.09 spells them.

    Parameters
    ----------
    text : str
        MLX text as written for pymeshlab 2025.07 (the shipped presets).

    Returns
    -------
    str
        The same script for ``meshlabserver`` 2020.09: *Re-Orient all faces
        coherently* is spelled *coherentely* there, and *Repair non Manifold
        Edges* (enum ``method``) is two filters, and a ``RichOpenFile``
        parameter needs ``exts_cardinality`` (else 2020.09 ignores its value).
        Custom filters are otherwise unchanged.
    """
    for new, old in _RENAMES_2020.items():
        text = text.replace(f'name="{new}"', f'name="{old}"')
    for name, (param, names) in _ENUM_SPLITS_2020.items():
        pattern = re.compile(r'<filter name="%s">(.*?)</filter>' % re.escape(name), re.S)

        def repl(m, param=param, names=names):
            v = re.search(r'name="%s"[^>]*value="(\d+)"|value="(\d+)"[^>]*name="%s"' % (param, param), m.group(1))
            idx = int(next(g for g in v.groups() if g is not None)) if v else 0
            return f'<filter name="{names[idx]}"/>'

        text = pattern.sub(repl, text)
    # 2020.09 drops (silently: the default is used) a RichOpenFile without exts_cardinality
    text = re.sub(r'<Param type="RichOpenFile"(?![^>]*exts_cardinality)', '<Param type="RichOpenFile" exts_cardinality="0"', text)
    return text
