"""One validator per kind of input, called at every public boundary.

Each raises an error that says what was expected and what was found.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.errors import InvalidMeshError


def _where(name: str | None) -> str:
    return f" in {name}" if name else ""


def validate_vertices(vertices, *, name: str | None = None) -> np.ndarray:
    """Return ``vertices`` as a C-contiguous ``(n, 3)`` float64 array or raise.

    Raises
    ------
    InvalidMeshError
        Wrong shape or dtype, or non-finite coordinates.
    """
    try:
        v = np.ascontiguousarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidMeshError(f"expected vertices as an (n, 3) array of numbers{_where(name)}, got {type(vertices).__name__}: {exc}") from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise InvalidMeshError(f"expected vertices of shape (n, 3){_where(name)}, got shape {v.shape}")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise InvalidMeshError(
            f"expected finite vertex coordinates{_where(name)}, found {int(bad.sum())} vertices with NaN/Inf (first: vertex {int(np.flatnonzero(bad)[0])})")
    return v


def validate_faces(faces, n_vertices: int, *, name: str | None = None, allow_empty: bool = False) -> np.ndarray:
    """Return ``faces`` as a C-contiguous ``(m, 3)`` int64 array or raise."""
    try:
        f = np.asarray(faces)
    except (TypeError, ValueError) as exc:
        raise InvalidMeshError(f"expected faces as an (m, 3) array of vertex indices{_where(name)}, got {type(faces).__name__}: {exc}") from None
    if f.dtype == object:
        raise InvalidMeshError(f"expected faces as an (m, 3) array of vertex indices{_where(name)}, got ragged or non-numeric data")
    if f.size == 0:
        if allow_empty:
            return np.zeros((0, 3), dtype=np.int64)
        raise InvalidMeshError(f"expected a triangle mesh{_where(name)}, found no faces (a point cloud?)")
    if f.ndim != 2 or f.shape[1] != 3:
        raise InvalidMeshError(f"expected faces of shape (m, 3){_where(name)}, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.mod(f, 1) == 0):
            raise InvalidMeshError(f"expected integer vertex indices in faces{_where(name)}, got dtype {f.dtype}")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.min() < 0 or f.max() >= n_vertices:
        raise InvalidMeshError(
            f"expected face indices in [0, {n_vertices - 1}]{_where(name)}, found range [{int(f.min())}, {int(f.max())}]")
    return f


def validate_mesh(vertices, faces, *, name: str | None = None, allow_empty_faces: bool = False):
    """Validate a triangle mesh given as arrays; return ``(vertices, faces)``.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    name : str, optional
        What the mesh is called in error messages (file name, layer).
    allow_empty_faces : bool
        Accept a point cloud.

    Returns
    -------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    """
    v = validate_vertices(vertices, name=name)
    if len(v) == 0:
        raise InvalidMeshError(f"expected at least one vertex{_where(name)}, found an empty mesh")
    f = validate_faces(faces, len(v), name=name, allow_empty=allow_empty_faces)
    return v, f


def validate_per_vertex(values, n_vertices: int, *, what: str, columns: int | None = None, name: str | None = None) -> np.ndarray:
    """Check a per-vertex array: ``(n,)`` or ``(n, columns)`` of finite numbers."""
    a = np.asarray(values)
    want = (n_vertices,) if columns is None else (n_vertices, columns)
    if a.shape != want:
        raise InvalidMeshError(f"expected {what} of shape {want}{_where(name)}, got shape {a.shape}")
    if a.dtype.kind in "fc" and not np.isfinite(a).all():
        raise InvalidMeshError(f"expected finite {what}{_where(name)}, found NaN/Inf")
    return a


def validate_points(points, *, what: str = "points", name: str | None = None) -> np.ndarray:
    """Return ``points`` as ``(n, 3)`` float64 with at least one finite row, or raise."""
    p = validate_vertices(points, name=name).copy()
    if len(p) == 0:
        raise InvalidMeshError(f"expected at least one of the {what}{_where(name)}, got none")
    return p
