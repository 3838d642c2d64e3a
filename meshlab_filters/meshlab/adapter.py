"""The one module that converts between :class:`pymeshlab.MeshSet` and arrays.

Everything else in the package works on numpy arrays (:class:`MeshData`); this
module reads meshes out of a MeshSet, writes results back where MeshLab users
look for them (vertex quality, colour, selection, named custom attributes, new
layers, layer transforms), and loads and saves mesh files atomically.

Mesh files in the layouts :mod:`meshlab_filters.io.read_mesh` and
:mod:`meshlab_filters.io.write_mesh` handle (PLY, OBJ, OFF of triangles) are
read and written with numpy where the caller does not need a MeshSet
(``load_frame(..., meshset=False)``, ``load_mesh(..., normals=False)``,
:func:`save_mesh`), giving the same arrays and bytes as pymeshlab; pymeshlab
reads and writes everything else, and is then imported.
"""
from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import threading
from pathlib import Path

import numpy as np

from meshlab_filters.meshlab import array_document as _arrays
from meshlab_filters.io.atomic import atomic_path
from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.mesh_data import MeshData

class _LazyModule:
    """``pymeshlab``, imported on first use.

    Inside the MeshLab GUI process (the bridge plugin, ``meshlab_plugin/``)
    pymeshlab must never be imported; there the functions below receive an
    :class:`~meshlab_filters.meshlab.array_document.ArrayDocument` and never touch it.
    """

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def __getattr__(self, attr):
        if self._module is None:
            import importlib

            self._module = importlib.import_module(self._name)
        return getattr(self._module, attr)


pymeshlab = _LazyModule("pymeshlab")

log = logging.getLogger(__name__)

# pymeshlab changes the process's working directory to a file's folder while it
# loads it, and leaves it there when the load fails; one lock for every guarded
# call, so that no thread records another one's temporary directory.
_WORKING_DIRECTORY_LOCK = threading.RLock()


@contextlib.contextmanager
def kept_working_directory():
    """Run pymeshlab file I/O (load, save, filter scripts) without it changing the working directory.

    pymeshlab 2025.7 changes the process's working directory to the folder of
    a file it fails to load and does not change it back, so every relative
    path used afterwards (the next frames of a sequence) points elsewhere.
    Inside this context the working directory is restored on the way out,
    whatever happened; the calls are serialised between threads (the working
    directory is shared by the whole process). Paths given to pymeshlab
    should still be absolute.
    """
    with _WORKING_DIRECTORY_LOCK:
        try:
            before = os.getcwd()
        except OSError:  # the working directory was removed: nothing to restore
            before = None
        try:
            yield
        finally:
            if before is not None:
                try:
                    now = os.getcwd()
                except OSError:
                    now = None
                if now != before:
                    log.debug("pymeshlab changed the working directory to %s; restoring %s", now, before)
                    os.chdir(before)

# Formats pymeshlab reads (by extension), used to pick frames out of a folder.
MESH_EXTENSIONS = (".ply", ".obj", ".off", ".stl", ".vmi", ".ptx", ".gltf", ".glb", ".3ds", ".dae", ".wrl", ".x3d", ".x3dv", ".nxs", ".nxz", ".e57", ".pts", ".apts", ".xyz", ".asc", ".tri", ".bre", ".ctm", ".fbx", ".gts", ".json", ".las", ".laz", ".wrz", ".xyz")


@contextlib.contextmanager
def quiet_stdout():
    """Silence C-level stdout and stderr (pymeshlab reports every filter-script read there)."""
    import sys

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    fds = [1, 2]  # the C-level descriptors, whatever Python's streams are (pytest replaces those)
    _c_flush()
    saved = [os.dup(fd) for fd in fds]
    with open(os.devnull, "w") as devnull:
        for fd in fds:
            os.dup2(devnull.fileno(), fd)
    try:
        yield
    finally:
        _c_flush()
        for fd, s in zip(fds, saved):
            os.dup2(s, fd)
            os.close(s)


def _c_flush() -> None:
    """Flush the C library's stdout buffer (where MeshLab's messages wait)."""
    import ctypes

    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


# --------------------------------------------------------------------------
# MeshSet -> arrays
def mesh_to_data(mesh: "pymeshlab.Mesh", *, attributes=(), name: str | None = None) -> MeshData:
    """Copy a :class:`pymeshlab.Mesh` into :class:`MeshData`.

    Parameters
    ----------
    mesh : pymeshlab.Mesh
    attributes : iterable of str
        Names of custom per-vertex scalar attributes to copy (missing ones are
        skipped).
    """
    v = mesh.vertex_matrix()
    f = mesh.face_matrix() if mesh.face_number() else np.zeros((0, 3), np.int64)
    normals = mesh.vertex_normal_matrix() if mesh.vertex_number() else None
    colors = mesh.vertex_color_matrix() if mesh.has_vertex_color() else None
    quality = mesh.vertex_scalar_array() if mesh.has_vertex_scalar() else None
    sel = mesh.vertex_selection_array() if mesh.selected_vertex_number() else None
    attrs = {}
    for a in attributes:
        try:
            attrs[a] = mesh.vertex_custom_scalar_attribute_array(a)
        except Exception:  # attribute absent
            pass
    return MeshData(v, f, normals, colors, quality, sel, attrs, name=name or mesh.label())


def current_data(ms: "pymeshlab.MeshSet", *, attributes=()) -> MeshData:
    """The current mesh of ``ms`` as :class:`MeshData` (raises on an empty MeshSet)."""
    if ms.mesh_number() == 0:
        raise InvalidMeshError("expected a MeshSet with a current mesh, found an empty MeshSet")
    return mesh_to_data(ms.current_mesh(), attributes=attributes)


def data_to_mesh(data: MeshData) -> "pymeshlab.Mesh":
    """Build a :class:`pymeshlab.Mesh` from :class:`MeshData` (attributes included)."""
    kw = {}
    if data.vertex_normals is not None:
        kw["v_normals_matrix"] = np.asarray(data.vertex_normals, np.float64)
    if data.vertex_quality is not None:
        kw["v_scalar_array"] = np.asarray(data.vertex_quality, np.float64)
    if data.vertex_colors is not None:
        kw["v_color_matrix"] = np.clip(np.asarray(data.vertex_colors, np.float64), 0, 1)
    m = pymeshlab.Mesh(vertex_matrix=data.vertices, face_matrix=np.asarray(data.faces, np.int32), **kw)
    for k, a in data.vertex_attributes.items():
        a = np.asarray(a, np.float64)
        if a.ndim == 1:
            m.add_vertex_custom_scalar_attribute(a, k)
        else:
            m.add_vertex_custom_point_attribute(a, k)
    return m


# --------------------------------------------------------------------------
# history: internal built-in calls must not appear in the user's filter script
@contextlib.contextmanager
def preserved_filter_script(ms: "pymeshlab.MeshSet"):
    """Run built-in filters inside without them being recorded in ``ms``'s script."""
    if _arrays.is_array_document(ms):
        yield
        return
    fd, snap = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        with kept_working_directory():
            ms.save_filter_script(snap)
        yield
    finally:
        ms.clear_filter_script()
        with quiet_stdout(), kept_working_directory():
            ms.load_filter_script(snap)
        os.unlink(snap)


def write_vertex_results(ms: "pymeshlab.MeshSet", *, mesh_id: int | None = None, quality=None, colors=None,
                         selection=None, attributes: dict | None = None) -> None:
    """Write per-vertex results into a layer of ``ms`` in place.

    Parameters
    ----------
    mesh_id : int, optional
        Layer to write to (default: the current one, which stays current).
    quality : (n,) array_like of float, optional
        Written to vertex quality.
    colors : (n, 3) or (n, 4) array_like of float in [0, 1], optional
        Written to vertex colour.
    selection : (n,) array_like of bool, optional
        Becomes the vertex selection.
    attributes : dict of str to (n,) array_like, optional
        Named custom per-vertex scalar attributes, created or overwritten.

    Notes
    -----
    pymeshlab has no setters for these arrays, so values travel through a
    temporary point layer with the same vertex positions and MeshLab's own
    *Vertex Attribute Transfer* filter; the temporary layer is then deleted.
    None of these internal steps is recorded in the MeshSet's filter script.
    An :class:`~meshlab_filters.meshlab.array_document.ArrayDocument` is written directly.
    """
    if _arrays.is_array_document(ms):
        return _arrays.write_vertex_results(ms, mesh_id=mesh_id, quality=quality, colors=colors,
                                            selection=selection, attributes=attributes)
    previous = ms.current_mesh_id()
    if mesh_id is not None:
        ms.set_current_mesh(mesh_id)
    target = ms.current_mesh_id()
    mesh = ms.current_mesh()
    n = mesh.vertex_number()

    def col(v, what, width=None):
        a = np.asarray(v, np.float64)
        want = (n,) if width is None else (n, width)
        if a.shape != want and not (width == 4 and a.shape == (n, 3)):
            raise InvalidMeshError(f"{what}: expected shape {want} for layer '{mesh.label()}', got {a.shape}")
        return a

    with preserved_filter_script(ms):
        pending = {}
        for name, vals in (attributes or {}).items():
            vals = col(vals, f"attribute {name!r}")
            try:
                mesh.add_vertex_custom_scalar_attribute(vals, name)
            except Exception:  # exists already: overwritten below
                pending[name] = vals
        if quality is not None or colors is not None:
            c = None if colors is None else col(colors, "vertex colours", 4)
            if c is not None and c.shape[1] == 3:
                c = np.hstack([c, np.ones((n, 1))])
            _transfer(ms, target, None if quality is None else col(quality, "vertex quality"), c)
        if pending:
            kept = ms.current_mesh().vertex_scalar_array().copy() if ms.current_mesh().has_vertex_scalar() else None
            for name, vals in pending.items():
                _transfer(ms, target, vals, None)
                ms.compute_new_custom_scalar_attribute_per_vertex(name=name, expr="q")
            if kept is not None:
                _transfer(ms, target, kept, None)
        if selection is not None:
            _transfer(ms, target, col(selection, "vertex selection").astype(bool).astype(np.float64), None, as_selection=True)
    ms.set_current_mesh(previous if mesh_id is not None else target)


def _transfer(ms, target: int, scalar, colors, *, as_selection: bool = False) -> None:
    """Copy quality/colour/selection from a temporary point layer onto ``target``."""
    kw = {}
    if scalar is not None:
        kw["v_scalar_array"] = scalar
    if colors is not None:
        kw["v_color_matrix"] = np.clip(colors, 0.0, 1.0)
    ms.set_current_mesh(target)
    tmp = pymeshlab.Mesh(vertex_matrix=ms.current_mesh().vertex_matrix(), **kw)
    ms.add_mesh(tmp, "_meshlab_filters_transfer", set_as_current=True)
    tid = ms.current_mesh_id()
    if as_selection:
        ms.compute_selection_by_condition_per_vertex(condselect="q > 0.5")
    ms.transfer_attributes_per_vertex(sourcemesh=tid, targetmesh=target,
                                      colortransfer=colors is not None,
                                      qualitytransfer=scalar is not None and not as_selection,
                                      selectiontransfer=as_selection,
                                      upperbound=pymeshlab.PercentageValue(0.001))
    ms.set_current_mesh(tid)
    ms.delete_current_mesh()
    ms.set_current_mesh(target)


def _mesh_ids(ms) -> list[int]:
    ids, cur = [], ms.current_mesh_id()
    for i in range(0, 10_000):
        if ms.mesh_id_exists(i):
            ids.append(i)
            if len(ids) == ms.mesh_number():
                break
    ms.set_current_mesh(cur)
    return ids


def mesh_ids(ms: "pymeshlab.MeshSet") -> list[int]:
    """Ids of all layers of ``ms`` in increasing order."""
    if _arrays.is_array_document(ms):
        return ms.layer_ids()
    return _mesh_ids(ms)


def add_layer(ms: "pymeshlab.MeshSet", data: MeshData, name: str, *, edges=None, set_as_current: bool = False) -> int:
    """Add ``data`` as a new layer (edges optional, for skeletons); return its id."""
    if _arrays.is_array_document(ms):
        return _arrays.add_layer(ms, data, name, edges=edges, set_as_current=set_as_current)
    kw = {}
    if edges is not None:
        kw["edge_matrix"] = np.asarray(edges, np.int32)
    if data.vertex_colors is not None:
        kw["v_color_matrix"] = np.clip(data.vertex_colors, 0, 1)
    m = pymeshlab.Mesh(vertex_matrix=data.vertices, face_matrix=np.asarray(data.faces, np.int32), **kw)
    cur = ms.current_mesh_id() if ms.mesh_number() else None
    ms.add_mesh(m, name, set_as_current=True)
    new = ms.current_mesh_id()
    if not set_as_current and cur is not None:
        ms.set_current_mesh(cur)
    return new


def replace_current_mesh(ms: "pymeshlab.MeshSet", data: MeshData) -> int:
    """Replace the current layer by ``data`` (same label, layer transform kept); return the new id.

    pymeshlab cannot change a layer's topology from Python, so a filter that
    changes connectivity (decimation) adds the result as a layer with the same
    label and removes the old one. An
    :class:`~meshlab_filters.meshlab.array_document.ArrayDocument` (the MeshLab
    plugin) is changed in place and keeps its id.
    """
    if _arrays.is_array_document(ms):
        return _arrays.replace_current_mesh(ms, data)
    old = ms.current_mesh()
    label, T = old.label(), old.transform_matrix()
    with preserved_filter_script(ms):
        ms.delete_current_mesh()
        ms.add_mesh(data_to_mesh(data), label, set_as_current=True)
        if not np.allclose(T, np.eye(4)):
            ms.set_matrix(transformmatrix=T, freeze=False)
    return ms.current_mesh_id()


def set_layer_transform(ms: "pymeshlab.MeshSet", mesh_id: int, matrix) -> None:
    """Set a layer's 4×4 transform (not frozen), as MeshLab's alignment filters do."""
    if _arrays.is_array_document(ms):
        return _arrays.set_layer_transform(ms, mesh_id, matrix)
    cur = ms.current_mesh_id()
    ms.set_current_mesh(mesh_id)
    with preserved_filter_script(ms):
        ms.set_matrix(transformmatrix=np.asarray(matrix, np.float64), freeze=False)
    ms.set_current_mesh(cur)


# --------------------------------------------------------------------------
# files
def load_mesh(path, *, attributes=(), normals: bool = True) -> MeshData:
    """Load a mesh file into :class:`MeshData`.

    Parameters
    ----------
    path : path-like
    attributes : iterable of str
        Custom per-vertex attributes to read (pymeshlab).
    normals : bool
        With False the vertex normals are not needed: a file of a layout
        :mod:`meshlab_filters.io.read_mesh` reads (with finite coordinates) is
        read with numpy, giving the same vertices, faces, colours and quality as
        pymeshlab, and normals only if the file has them. With True (default)
        pymeshlab reads the file and computes normals when it has none.

    Raises
    ------
    InvalidMeshError
        Missing or unreadable file, or not a mesh.
    """
    if not normals and not attributes:
        _check_mesh_file(path)
        arrays = read_mesh_arrays(path)
        if arrays is not None and np.isfinite(arrays.vertices).all():
            return arrays_to_data(arrays, Path(path).name)
    ms = load_meshset(path)
    return mesh_to_data(ms.current_mesh(), attributes=attributes, name=Path(path).name)


def arrays_to_data(arrays, name: str | None) -> MeshData:
    """:class:`MeshData` of :class:`~meshlab_filters.io.read_mesh.MeshArrays` (finite coordinates), as
    :func:`current_data` gives it for the same file loaded by pymeshlab (normals only if the file has them)."""
    return MeshData(arrays.vertices, arrays.faces, arrays.vertex_normals, arrays.vertex_colors, arrays.vertex_quality,
                    name=name)


def read_mesh_arrays(path):
    """:func:`meshlab_filters.io.read_mesh.read_mesh_arrays` (imported here on first use)."""
    from meshlab_filters.io.read_mesh import read_mesh_arrays as read

    return read(path)


def _check_mesh_file(path) -> Path:
    """The absolute path of a mesh file that exists, is a non-empty readable regular file; else InvalidMeshError."""
    path = Path(path)
    full = path.absolute()
    if not full.exists():
        raise InvalidMeshError(f"{path}: no such file (expected a mesh file)")
    if full.is_dir():
        raise InvalidMeshError(f"{path}: a folder, expected a mesh file")
    if not full.is_file():
        raise InvalidMeshError(f"{path}: not a regular file, expected a mesh file")
    if full.stat().st_size == 0:
        raise InvalidMeshError(f"{path}: empty file, expected a mesh")
    if not os.access(full, os.R_OK):
        raise InvalidMeshError(f"{path}: permission denied, the mesh file is not readable")
    return full


def load_meshset(path) -> "pymeshlab.MeshSet":
    """A new MeshSet with the mesh file at ``path`` loaded.

    The path is made absolute first and the working directory is kept (see
    :func:`kept_working_directory`), so a file that fails to load does not
    change how the next relative path is read.

    Raises
    ------
    InvalidMeshError
        One sentence naming the file and what is wrong with it: missing, a
        folder, empty, not readable, an unknown format, or contents pymeshlab
        cannot read (with pymeshlab's reason).
    """
    path = Path(path)
    full = _check_mesh_file(path)
    ms = pymeshlab.MeshSet()
    try:
        with kept_working_directory():
            ms.load_new_mesh(str(full))
    except pymeshlab.PyMeshLabException as exc:
        raise InvalidMeshError(unreadable_mesh_message(path, str(exc))) from None
    return ms


def unreadable_mesh_message(path, pymeshlab_text: str) -> str:
    """One sentence for a mesh file pymeshlab failed to load, from its multi-line message.

    Parameters
    ----------
    path : path
        The file, as the caller named it.
    pymeshlab_text : str
        ``str()`` of the :class:`pymeshlab.PyMeshLabException`: five lines
        for a file it cannot parse (``Unable to open file: …``, ``Error
        encountered while loading file:``, the quoted file name, an empty
        line, ``Error details: Header not found``), one line for an unknown
        format (``Unknown format for load: qqq``).

    Returns
    -------
    str
        e.g. ``"f.ply: cannot read as a mesh: not a valid PLY file (pymeshlab: header not found)"``.
    """
    path = Path(path)
    ext = path.suffix.lower()
    text = " ".join(pymeshlab_text.split()) if pymeshlab_text else ""
    if text.startswith("Unknown format for load"):
        known = ", ".join(MESH_EXTENSIONS[:6])
        if not ext:
            return f"{path}: no file extension, so the mesh format is unknown (expected one of {known}, ...)"
        return f"{path}: unknown mesh format '{ext}' (expected one of {known}, ...)"
    reasons = []
    for line in pymeshlab_text.splitlines():
        line = line.strip()
        if (not line or line.startswith("Unable to open file") or line.startswith("Error encountered while loading")
                or line.strip('"') in (path.name, str(path))):
            continue
        if line.startswith("Error details:"):
            line = line[len("Error details:"):].strip()
        if line:
            reasons.append(line.rstrip("."))
    reason = "; ".join(reasons) or "no reason given"
    reason = reason[0].lower() + reason[1:] if reason[:2] != reason[:2].upper() else reason
    kind = f"a valid {ext[1:].upper()} file" if ext else "a mesh file"
    return f"{path}: cannot read as a mesh: not {kind} (pymeshlab: {reason})"


def save_current_mesh_atomic(ms: "pymeshlab.MeshSet", path, **kwargs) -> None:
    """``ms.save_current_mesh`` to a temporary file (absolute path, working directory kept), then rename onto ``path``."""
    with atomic_path(Path(path).absolute()) as tmp:
        with kept_working_directory():
            ms.save_current_mesh(str(tmp), **kwargs)


def save_mesh(path, data: MeshData, *, binary: bool = True) -> None:
    """Save :class:`MeshData` to ``path`` (format by extension), atomically.

    Vertex colours and quality are saved when present (PLY keeps both;
    normals are not saved). A binary PLY without custom attributes is written
    with numpy, byte for byte as pymeshlab writes it
    (:mod:`meshlab_filters.io.write_mesh`); anything else with pymeshlab.
    """
    from meshlab_filters.io import write_mesh

    if write_mesh.can_write(path, data, binary=binary):
        write_mesh.write_ply(path, data)
        return
    ms = pymeshlab.MeshSet()
    ms.add_mesh(data_to_mesh(data), Path(path).stem)
    kw = {}
    if Path(path).suffix.lower() == ".ply":
        kw = dict(binary=binary, save_vertex_color=data.vertex_colors is not None,
                  save_vertex_quality=data.vertex_quality is not None)
    save_current_mesh_atomic(ms, path, **kw)


def load_raw_arrays(path) -> tuple:
    """``(vertices, faces, vertex_colors or None)`` of a mesh file, unvalidated (NaN kept).

    For :func:`meshlab_filters.preprocessing.check_frame.check_frame`, which decides what a
    broken frame needs. Raises :class:`InvalidMeshError` for a missing, empty
    or unreadable file.
    """
    return load_frame(path)[1:]


def load_frame(path, *, meshset: bool = True) -> tuple:
    """Read a mesh file once: ``(source, vertices, faces, vertex_colors or None)``.

    With ``meshset`` (default) ``source`` is what :func:`load_meshset` gives.
    With ``meshset=False`` (the caller needs no MeshSet: ``track`` without a
    preset) a file of a layout :mod:`meshlab_filters.io.read_mesh` reads is read
    with numpy and ``source`` is its
    :class:`~meshlab_filters.io.read_mesh.MeshArrays` (same arrays as pymeshlab
    gives, pymeshlab not imported); any other file is loaded with pymeshlab and
    ``source`` is a MeshSet. :func:`frame_data` gives the working mesh of
    either. The arrays are those of
    :func:`load_raw_arrays` (unvalidated, NaN kept, file vertex order), taken
    from that same load, so a caller that needs both reads the file once. For a
    PLY file only its header is read again (a few hundred bytes), to see
    whether pymeshlab dropped vertices with NaN/Inf coordinates; the vertex
    block is re-read only then.

    Raises
    ------
    InvalidMeshError
        Missing, empty or unreadable file.
    """
    if not meshset:
        _check_mesh_file(path)
        arrays = read_mesh_arrays(path)
        if arrays is not None:
            return arrays, arrays.vertices, arrays.faces, arrays.vertex_colors
    ms = load_meshset(path)
    m = ms.current_mesh()
    v = m.vertex_matrix()
    f = m.face_matrix().astype(np.int64) if m.face_number() else np.zeros((0, 3), np.int64)
    c = m.vertex_color_matrix() if m.has_vertex_color() else None
    if Path(path).suffix.lower() == ".ply" and (_ply_vertex_count(path) or 0) > len(v):
        # pymeshlab silently drops vertices with NaN/Inf coordinates when it reads a
        # PLY; put them back so that indices follow the file's vertex order
        file_v = _ply_vertex_positions(path)
        if file_v is not None and len(file_v) > len(v):
            ok = np.isfinite(file_v).all(axis=1)
            if int(ok.sum()) == len(v) and np.allclose(file_v[ok], v):
                idx = np.flatnonzero(ok)
                f = idx[f]
                if c is not None:
                    full = np.zeros((len(file_v), 4))
                    full[idx] = c
                    c = full
                v = file_v
    return ms, v, f, c


def frame_data(source, name: str | None = None) -> MeshData:
    """The working mesh of a :func:`load_frame` ``source``: :func:`current_data` of a MeshSet, or the
    :class:`MeshData` of numpy-read arrays (finite coordinates; normals only when the file has them)."""
    if hasattr(source, "current_mesh"):
        return current_data(source)
    return arrays_to_data(source, name)


def frame_meshset(source, path) -> "pymeshlab.MeshSet":
    """A MeshSet of a :func:`load_frame` ``source``: the MeshSet itself, or ``path`` loaded by pymeshlab."""
    if hasattr(source, "current_mesh"):
        return source
    return load_meshset(path)


def _ply_vertex_count(path):
    """The vertex count a PLY file's header declares (None when it cannot be read)."""
    try:
        with open(path, "rb") as fh:
            for _ in range(200):
                line = fh.readline()
                if not line:
                    return None
                words = line.decode("ascii", "replace").split()
                if words[:2] == ["element", "vertex"] and len(words) > 2:
                    return int(words[2])
                if words[:1] == ["end_header"]:
                    return None
    except (OSError, ValueError):
        return None
    return None


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
              "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}


def _ply_vertex_positions(path):
    """x, y, z of every vertex of a PLY file in file order, or None when the layout is not a simple one."""
    try:
        with open(path, "rb") as fh:
            header = []
            while True:
                line = fh.readline()
                if not line:
                    return None
                line = line.decode("ascii", "replace").strip()
                header.append(line)
                if line == "end_header":
                    break
            fmt = next((h.split()[1] for h in header if h.startswith("format ")), None)
            elements = [h for h in header if h.startswith("element ")]
            if not elements or elements[0].split()[1] != "vertex":
                return None
            n = int(elements[0].split()[2])
            props = []
            for h in header[header.index(elements[0]) + 1:]:
                if h.startswith("element "):
                    break
                if h.startswith("property "):
                    parts = h.split()
                    if parts[1] == "list" or parts[1] not in _PLY_TYPES:
                        return None
                    props.append((parts[2], _PLY_TYPES[parts[1]]))
            names = [p for p, _ in props]
            if not {"x", "y", "z"} <= set(names):
                return None
            if fmt == "ascii":
                rows = [fh.readline().split() for _ in range(n)]
                arr = np.array([[float(r[names.index(k)]) for k in "xyz"] for r in rows])
                return arr
            order = "<" if fmt == "binary_little_endian" else ">" if fmt == "binary_big_endian" else None
            if order is None:
                return None
            dt = np.dtype([(p, order + t) for p, t in props])
            data = np.frombuffer(fh.read(dt.itemsize * n), dtype=dt, count=n)
            return np.stack([data["x"], data["y"], data["z"]], axis=1).astype(np.float64)
    except (OSError, ValueError, IndexError):
        return None
