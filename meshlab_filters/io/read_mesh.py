"""Read triangle meshes with numpy alone: PLY (binary and ASCII), OBJ and OFF, as pymeshlab reads them.

``track`` reads every input frame once; reading it with pymeshlab means importing pymeshlab (and
through its import hook the custom filters) before frame 1, and copying every array out of a MeshSet.
This module reads the layouts capture studios write into the same arrays pymeshlab gives the pipeline
(:func:`meshlab_filters.meshlab.adapter.load_frame`): vertices in file order as float64 (float32
coordinates widened exactly), triangles as int64, vertex colours as RGBA float64 ``k / 255``,
vertex quality as float64, vertex normals when the file has them. A PLY vertex with NaN/Inf
coordinates is kept in its place, with colour 0 and without the faces using it, as ``load_frame``
gives it (pymeshlab drops both; ``load_frame`` puts the vertex back); OBJ and OFF files with such
vertices are left to pymeshlab.

What it does not read with certainty it does not read: :func:`read_mesh_arrays` returns None for a
format or a layout outside what is described below (polygons other than triangles, colours that are
not ``uchar``, vertex properties pymeshlab might interpret, such as ``flags``, elements before the
vertices, OBJ materials or vertex colours, COFF/NOFF, ...), and the caller reads the file with
pymeshlab instead. A file of a handled layout that is truncated or malformed raises
:class:`~meshlab_filters.errors.InvalidMeshError` naming the file, what was expected and what was
found.

Handled layouts:

- PLY, ``binary_little_endian``, ``binary_big_endian`` and ``ascii``: an element ``vertex`` first,
  with scalar properties among ``x y z`` (required), ``nx ny nz``, ``red green blue [alpha]``
  (``uchar``), ``quality``; then optionally an element ``face`` with one list property
  ``vertex_indices`` (or ``vertex_index``) whose every count is 3, and scalar properties beside it
  (ignored); elements after these are ignored.
- OBJ: ``v x y z`` (exactly three numbers), ``f`` with three corners (``i``, ``i/t``, ``i//n``,
  ``i/t/n``, negative indices relative), and ``vt``, ``vn``, ``g``, ``o``, ``s``, comments ignored.
- OFF: the ``OFF`` keyword, counts, vertices with three coordinates, triangles ``3 a b c``.

The module never imports pymeshlab (nor scipy).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from meshlab_filters.errors import InvalidMeshError

log = logging.getLogger(__name__)

__all__ = ["MeshArrays", "READ_EXTENSIONS", "read_mesh_arrays"]

#: extensions :func:`read_mesh_arrays` tries (anything else: None, read with pymeshlab)
READ_EXTENSIONS = (".ply", ".obj", ".off")

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_VERTEX_PROPERTIES = ("x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha", "quality")
_FACE_LISTS = ("vertex_indices", "vertex_index")


@dataclass(eq=False)
class MeshArrays:
    """The arrays of one mesh file, unvalidated (NaN coordinates kept, see the module), in file order.

    Attributes
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    vertex_colors : (n, 4) ndarray of float64 in [0, 1] or None
        RGBA, ``k / 255`` of the file's bytes (alpha 1 when the file has none).
    vertex_quality : (n,) ndarray of float64 or None
    vertex_normals : (n, 3) ndarray of float64 or None
        Only when the file has them (pymeshlab computes them otherwise; the pipeline does not use them).
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray | None = None
    vertex_quality: np.ndarray | None = None
    vertex_normals: np.ndarray | None = None


class _NotHandled(Exception):
    """A layout this reader leaves to pymeshlab (the reason is logged at debug level)."""


def read_mesh_arrays(path) -> MeshArrays | None:
    """Read a PLY, OBJ or OFF file into :class:`MeshArrays`, or None when pymeshlab should read it.

    Parameters
    ----------
    path : path-like
        The mesh file.

    Returns
    -------
    MeshArrays or None
        None for another extension, or a layout outside those in the module's docstring.

    Raises
    ------
    InvalidMeshError
        A file of a handled layout that is truncated or malformed (the message names the file, what was
        expected and what was found), or a missing or unreadable file.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in READ_EXTENSIONS:
        return None
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InvalidMeshError(f"{path}: no such file (expected a mesh file)") from None
    except IsADirectoryError:
        raise InvalidMeshError(f"{path}: a folder, expected a mesh file") from None
    except PermissionError:
        raise InvalidMeshError(f"{path}: permission denied, the mesh file is not readable") from None
    if not data:
        raise InvalidMeshError(f"{path}: empty file, expected a mesh")
    try:
        if ext == ".ply":
            out = _read_ply(data, path)
        elif ext == ".obj":
            out = _read_obj(data, path)
        else:
            out = _read_off(data, path)
    except _NotHandled as why:
        log.debug("%s: left to pymeshlab (%s)", path, why)
        return None
    if len(out.faces) and (out.faces.min() < 0 or out.faces.max() >= len(out.vertices)):
        bad = int(out.faces.max()) if out.faces.max() >= len(out.vertices) else int(out.faces.min())
        raise InvalidMeshError(f"{path}: malformed mesh: expected face vertex indices in 0..{len(out.vertices) - 1}, "
                               f"found {bad}")
    return out


# --------------------------------------------------------------------------
# PLY
def _ply_header(data: bytes, path: Path):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        if data.startswith(b"ply"):
            raise InvalidMeshError(f"{path}: truncated PLY file: expected a header ending with 'end_header', "
                                   f"found none in {len(data)} bytes")
        raise _NotHandled("no PLY header")  # pymeshlab says what it is not
    eol = data.find(b"\n", end)
    body = len(data) if eol < 0 else eol + 1
    lines = data[:end].decode("ascii", "replace").replace("\r", "").split("\n")[1:]
    fmt, elements = None, []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                elements.append([words[1], int(words[2]), []])
            except ValueError:
                raise InvalidMeshError(f"{path}: malformed PLY header: expected an element count, found {line!r}") from None
        elif words[0] == "property" and elements:
            if len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], "list", words[2], words[3]))
            elif len(words) == 3:
                elements[-1][2].append((words[2], words[1]))
            else:
                raise InvalidMeshError(f"{path}: malformed PLY header: expected 'property TYPE NAME', found {line!r}")
        else:
            raise _NotHandled(f"header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise _NotHandled(f"format {fmt!r}")
    return fmt, elements, body


def _read_ply(data: bytes, path: Path) -> MeshArrays:
    fmt, elements, offset = _ply_header(data, path)
    if not elements or elements[0][0] != "vertex":
        raise _NotHandled("the first element is not 'vertex'")
    _, n, vprops = elements[0]
    face = elements[1] if len(elements) > 1 and elements[1][0] == "face" else None
    if len(elements) > 1 and face is None:
        raise _NotHandled(f"element {elements[1][0]!r} after the vertices")
    names = [p[0] for p in vprops]
    for p in vprops:
        if len(p) != 2 or p[1] not in _PLY_TYPES:
            raise _NotHandled(f"vertex property {p}")
        if p[0] not in _VERTEX_PROPERTIES:
            raise _NotHandled(f"vertex property {p[0]!r}")
    if len(set(names)) != len(names) or not {"x", "y", "z"} <= set(names):
        raise _NotHandled("vertex properties without x, y, z or repeated")
    color = [c for c in ("red", "green", "blue", "alpha") if c in names]
    if color and (color[:3] != ["red", "green", "blue"] or any(dict(vprops)[c] not in ("uchar", "uint8") for c in color)):
        raise _NotHandled("vertex colour not as uchar red, green, blue[, alpha]")
    if any(c in names for c in ("nx", "ny", "nz")) and not {"nx", "ny", "nz"} <= set(names):
        raise _NotHandled("incomplete normals")
    m, fprops, list_at = 0, [], None
    if face is not None:
        _, m, fprops = face
        lists = [i for i, p in enumerate(fprops) if p[1] == "list"]
        if len(lists) != 1 or fprops[lists[0]][0] not in _FACE_LISTS:
            raise _NotHandled("face element without exactly one vertex_indices list")
        list_at = lists[0]
        _, _, count_t, index_t = fprops[list_at]
        if count_t not in _PLY_TYPES or index_t not in _PLY_TYPES or _PLY_TYPES[index_t][0] == "f":
            raise _NotHandled(f"face list types {count_t}, {index_t}")
        if any(p[1] not in _PLY_TYPES for i, p in enumerate(fprops) if i != list_at):
            raise _NotHandled("face property of an unknown type")
    if fmt == "ascii":
        vert, faces = _ply_ascii(data[offset:], path, n, len(vprops), m, fprops, list_at)
        columns = {name: vert[:, i].astype(_PLY_TYPES[vprops[i][1]]) for i, name in enumerate(names)}
    else:
        order = "<" if fmt == "binary_little_endian" else ">"
        vdt = np.dtype([(name, order + _PLY_TYPES[t]) for name, t in vprops])
        need = vdt.itemsize * n
        if len(data) - offset < need:
            raise InvalidMeshError(f"{path}: truncated PLY file: expected {n} vertices ({need} bytes after the header), "
                                   f"found {len(data) - offset} bytes")
        vert = np.frombuffer(data, dtype=vdt, count=n, offset=offset)
        columns = {name: vert[name] for name in names}
        faces = np.zeros((0, 3), np.int64)
        if face is not None:
            fields = []
            for i, p in enumerate(fprops):
                if i == list_at:
                    fields += [("_count", order + _PLY_TYPES[p[2]]), ("_index", order + _PLY_TYPES[p[3]], (3,))]
                else:
                    fields.append((f"_p{i}", order + _PLY_TYPES[p[1]]))
            fdt = np.dtype(fields)
            start = offset + need
            have = len(data) - start
            if have < fdt.itemsize * m:
                # a polygon file is never shorter than its triangles would be, unless it is truncated too
                first = np.frombuffer(data, dtype=fdt, count=have // fdt.itemsize, offset=start)
                if np.any(first["_count"] != 3):
                    raise _NotHandled("faces that are not all triangles")
                raise InvalidMeshError(f"{path}: truncated PLY file: expected {m} triangles "
                                       f"({fdt.itemsize * m} bytes after the vertices), found {have} bytes")
            fa = np.frombuffer(data, dtype=fdt, count=m, offset=start)
            if np.any(fa["_count"] != 3):
                raise _NotHandled("faces that are not all triangles")
            faces = fa["_index"].astype(np.int64)
    v = np.stack([columns["x"], columns["y"], columns["z"]], axis=1).astype(np.float64)
    colors = None
    if color:
        rgba = [columns[c] for c in color] + ([] if "alpha" in color else [np.full(n, 255, np.uint8)])
        colors = np.stack(rgba, axis=1).astype(np.float64) / 255.0
    quality = columns["quality"].astype(np.float64) if "quality" in columns else None
    normals = (np.stack([columns["nx"], columns["ny"], columns["nz"]], axis=1).astype(np.float64)
               if "nx" in columns else None)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        # pymeshlab drops the vertices with NaN/Inf coordinates and the faces using them;
        # adapter.load_frame puts the vertices back (colour 0) in file order, not the faces
        if len(faces):
            faces = faces[~bad[faces].any(axis=1)]
        if colors is not None:
            colors[bad] = 0.0
    return MeshArrays(v, faces, colors, quality, normals)


def _ply_ascii(body: bytes, path: Path, n: int, k: int, m: int, fprops, list_at):
    """Vertex table ``(n, k)`` as float64 and triangles ``(m, 3)`` of an ASCII PLY body."""
    per_face = 0 if not fprops else len(fprops) - 1 + 4
    try:
        tokens = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise InvalidMeshError(f"{path}: malformed ASCII PLY: expected numbers after the header, found text") from None
    if len(tokens) < n * k:
        raise InvalidMeshError(f"{path}: truncated PLY file: expected {n} vertices of {k} numbers, found "
                               f"{len(tokens)} numbers")
    vert = tokens[:n * k].reshape(n, k)
    faces = np.zeros((0, 3), np.int64)
    if fprops:
        rest = tokens[n * k:]
        if len(rest) < per_face * m:
            if len(rest) > list_at and rest[list_at] != 3:
                raise _NotHandled("faces that are not all triangles")
            raise InvalidMeshError(f"{path}: truncated PLY file: expected {m} triangles of {per_face} numbers, found "
                                   f"{len(rest)} numbers")
        table = rest[:per_face * m].reshape(m, per_face)
        if np.any(table[:, list_at] != 3):
            raise _NotHandled("faces that are not all triangles")
        idx = table[:, list_at + 1:list_at + 4]
        if np.any(idx != np.rint(idx)):
            raise InvalidMeshError(f"{path}: malformed ASCII PLY: expected integer face vertex indices")
        faces = idx.astype(np.int64)
    return vert, faces


# --------------------------------------------------------------------------
# OBJ
_OBJ_IGNORED = (b"vt", b"vn", b"g", b"o", b"s", b"#")


def _read_obj(data: bytes, path: Path) -> MeshArrays:
    verts, faces = [], []
    for number, line in enumerate(data.splitlines(), 1):
        words = line.split()
        if not words or words[0].startswith(b"#"):
            continue
        key = words[0]
        if key == b"v":
            if len(words) != 4:
                raise _NotHandled("v line without exactly three coordinates")
            verts.append(words[1:])
        elif key == b"f":
            if len(words) != 4:
                raise _NotHandled("a face that is not a triangle")
            try:
                corner = [int(w.split(b"/", 1)[0]) for w in words[1:]]
            except ValueError:
                raise InvalidMeshError(f"{path}: malformed OBJ at line {number}: expected 'f i j k' with integer "
                                       f"indices, found {line.decode('ascii', 'replace')!r}") from None
            if 0 in corner:
                raise InvalidMeshError(f"{path}: malformed OBJ at line {number}: face index 0 (indices start at 1)")
            faces.append([c - 1 if c > 0 else len(verts) + c for c in corner])
        elif key not in _OBJ_IGNORED:
            raise _NotHandled(f"OBJ statement {key.decode('ascii', 'replace')!r}")
    try:
        v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise InvalidMeshError(f"{path}: malformed OBJ: expected numbers in the 'v' lines") from None
    if not len(v) or not np.isfinite(v).all():
        raise _NotHandled("no vertices, or NaN/Inf coordinates")
    return MeshArrays(v, np.array(faces, np.int64).reshape(-1, 3))


# --------------------------------------------------------------------------
# OFF
def _read_off(data: bytes, path: Path) -> MeshArrays:
    lines = [ln.split(b"#", 1)[0].split() for ln in data.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or lines[0][0] != b"OFF":
        raise _NotHandled("not a plain OFF header")
    head = lines[0][1:] or (lines[1] if len(lines) > 1 else [])
    start = 1 if lines[0][1:] else 2
    try:
        n, m = int(head[0]), int(head[1])
    except (IndexError, ValueError):
        raise InvalidMeshError(f"{path}: malformed OFF: expected 'vertex_count face_count edge_count' after OFF") from None
    body = lines[start:]
    if len(body) < n + m:
        raise InvalidMeshError(f"{path}: truncated OFF file: expected {n} vertex and {m} face lines, "
                               f"found {len(body)} lines")
    if any(len(ln) != 3 for ln in body[:n]):
        raise _NotHandled("vertex lines with other than three numbers (colours)")
    if any(len(ln) != 4 or ln[0] != b"3" for ln in body[n:n + m]):
        raise _NotHandled("faces that are not bare triangles")
    try:
        v = np.array(body[:n], dtype=np.float64).reshape(-1, 3)
        f = np.array([ln[1:] for ln in body[n:n + m]], dtype=np.int64).reshape(-1, 3)
    except ValueError:
        raise InvalidMeshError(f"{path}: malformed OFF: expected numbers") from None
    if not np.isfinite(v).all():
        raise _NotHandled("NaN/Inf coordinates")
    return MeshArrays(v, f)

