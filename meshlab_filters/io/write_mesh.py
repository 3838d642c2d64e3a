"""Write a triangle mesh as binary PLY with numpy alone, byte for byte as pymeshlab writes it.

``track`` saves every tracked mesh (``meshes/<stem>.ply``: vertex colour = part colour, vertex
quality = part id). Through pymeshlab that costs its import and a MeshSet per frame;
:func:`write_ply` writes the same bytes as
:func:`meshlab_filters.meshlab.adapter.save_mesh` did with pymeshlab 2025.7 (VCG's PLY exporter,
little-endian): header ``comment VCGLIB generated``, ``double`` coordinates, ``uchar`` RGBA colours
(``floor(255 c)`` of the colour clipped to [0, 1], as pymeshlab's ``Mesh`` stores it), ``double``
quality, faces as ``list uchar int``. ``tests/io/test_numpy_mesh_io.py`` compares the bytes with
pymeshlab's.

Only what that layout holds is written here; :func:`can_write` says whether a mesh fits it (a
``.ply`` path, binary, no custom attributes; normals and selection are left out, as pymeshlab's save
in the adapter leaves them out), and the adapter uses pymeshlab for anything else.
The write is atomic (:func:`meshlab_filters.io.atomic.atomic_path`).

The module never imports pymeshlab.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from meshlab_filters.io.atomic import atomic_path

__all__ = ["can_write", "ply_bytes", "write_ply"]


def can_write(path, data, *, binary: bool = True) -> bool:
    """Whether :func:`write_ply` writes ``data`` (a :class:`~meshlab_filters.model.mesh_data.MeshData`)
    to ``path`` exactly as pymeshlab would: a binary ``.ply`` of vertices, triangles, and optionally
    vertex colours and quality."""
    # normals and the selection are not written by adapter.save_mesh's pymeshlab call either (its PLY
    # exporter leaves normals out unless asked; data_to_mesh drops the selection): they are ignored
    return binary and Path(path).suffix.lower() == ".ply" and not data.vertex_attributes and len(data.vertices) > 0


def ply_bytes(vertices, faces, *, vertex_colors=None, vertex_quality=None) -> bytes:
    """The bytes of a binary little-endian PLY file as pymeshlab writes it.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    vertex_colors : (n, 4) array_like of float in [0, 1], optional
        RGBA (values outside [0, 1] are clipped, as pymeshlab does).
    vertex_quality : (n,) array_like of float, optional

    Returns
    -------
    bytes
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces).reshape(-1, 3)
    n, m = len(v), len(f)
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    header = ["ply", "format binary_little_endian 1.0", "comment VCGLIB generated", f"element vertex {n}",
              "property double x", "property double y", "property double z"]
    if vertex_colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
        header += ["property uchar red", "property uchar green", "property uchar blue", "property uchar alpha"]
    if vertex_quality is not None:
        fields.append(("quality", "<f8"))
        header.append("property double quality")
    header += [f"element face {m}", "property list uchar int vertex_indices", "end_header"]
    table = np.empty(n, np.dtype(fields))
    table["x"], table["y"], table["z"] = v[:, 0], v[:, 1], v[:, 2]
    if vertex_colors is not None:
        c = np.asarray(vertex_colors, np.float64)
        if c.shape[1] == 3:
            c = np.hstack([c, np.ones((n, 1))])
        # pymeshlab's Mesh keeps colours as bytes: floor(255 c) of the clipped value
        b = np.floor(np.clip(c, 0.0, 1.0) * 255.0).astype(np.uint8)
        for i, name in enumerate(("red", "green", "blue", "alpha")):
            table[name] = b[:, i]
    if vertex_quality is not None:
        table["quality"] = np.asarray(vertex_quality, np.float64)
    tri = np.empty(m, np.dtype([("n", "u1"), ("i", "<i4", (3,))]))
    tri["n"] = 3
    tri["i"] = f
    return ("\n".join(header) + "\n").encode("ascii") + table.tobytes() + tri.tobytes()


def write_ply(path, data) -> None:
    """Write ``data`` (:class:`~meshlab_filters.model.mesh_data.MeshData`) to ``path`` as pymeshlab would, atomically.

    Raises
    ------
    ValueError
        ``data`` has what this layout cannot hold (see :func:`can_write`).
    """
    if not can_write(path, data):
        raise ValueError(f"{path}: expected a .ply path and a mesh with vertices and without custom attributes; "
                         "write it with pymeshlab")
    blob = ply_bytes(data.vertices, data.faces, vertex_colors=data.vertex_colors, vertex_quality=data.vertex_quality)
    with atomic_path(Path(path).absolute()) as tmp:
        Path(tmp).write_bytes(blob)
