"""Decimation with fast-simplification (quadric edge collapse), attributes carried along.

References
----------
.. [1] M. Garland and P. S. Heckbert, "Surface simplification using quadric
   error metrics", SIGGRAPH 1997.
.. [2] S. Forstmann, "Fast-Quadric-Mesh-Simplification"; Python wrapper
   ``fast-simplification`` (PyVista).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.validation import validate_mesh

log = logging.getLogger(__name__)


@dataclass(eq=False)
class DecimationResult:
    """Result of :func:`decimate_mesh`.

    Attributes
    ----------
    vertices : (k, 3) ndarray of float64
    faces : (l, 3) ndarray of int64
    source_vertex : (k,) ndarray of int64
        For each new vertex, the nearest vertex of the input mesh (used to carry
        colours and attributes over).
    target_face_count : int
    """

    vertices: np.ndarray
    faces: np.ndarray
    source_vertex: np.ndarray
    target_face_count: int

    def __repr__(self) -> str:
        return f"<DecimationResult {len(self.vertices)} vertices, {len(self.faces)} faces (target {self.target_face_count})>"


def decimate_mesh(vertices, faces, *, target_face_count: int | None = None, target_ratio: float | None = None,
                  aggressiveness: float = 7.0) -> DecimationResult:
    """Decimate a triangle mesh to a target face count or ratio.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    target_face_count : int, optional
        Wanted number of faces; exactly one of this and ``target_ratio``.
    target_ratio : float, optional
        Wanted fraction of the input faces, in (0, 1].
    aggressiveness : float
        fast-simplification's ``agg`` (higher: faster, lower quality).

    Returns
    -------
    DecimationResult

    Notes
    -----
    fast-simplification usually lands on the target; when it misses by more
    than 1 % the reduction is corrected and the call repeated (at most 4
    times).
    """
    import fast_simplification

    v, f = validate_mesh(vertices, faces)
    m = len(f)
    if (target_face_count is None) == (target_ratio is None):
        raise InvalidMeshError("expected exactly one of target_face_count and target_ratio")
    if target_ratio is not None:
        if not 0 < target_ratio <= 1:
            raise InvalidMeshError(f"expected target_ratio in (0, 1], got {target_ratio}")
        target = max(1, int(round(m * target_ratio)))
    else:
        if target_face_count < 1:
            raise InvalidMeshError(f"expected target_face_count ≥ 1, got {target_face_count}")
        target = int(target_face_count)
    if target >= m:
        return DecimationResult(v.copy(), f.copy(), np.arange(len(v)), target)
    ask = target
    best = None
    for _ in range(5):
        vo, fo = fast_simplification.simplify(v, f, target_reduction=1.0 - ask / m, agg=aggressiveness)
        if best is None or abs(len(fo) - target) < abs(len(best[1]) - target):
            best = (vo, fo)
        if abs(len(fo) - target) <= 0.01 * target:
            break
        ask = int(np.clip(round(ask * target / max(len(fo), 1)), 1, m - 1))
    vo, fo = best
    vo = np.ascontiguousarray(vo, np.float64)
    fo = np.ascontiguousarray(fo, np.int64)
    used = np.unique(fo)
    if len(used) < len(vo):  # drop unreferenced vertices
        remap = np.full(len(vo), -1, np.int64)
        remap[used] = np.arange(len(used))
        vo, fo = vo[used], remap[fo]
    _, src = cKDTree(v).query(vo)
    log.debug("decimated %d -> %d faces (target %d)", m, len(fo), target)
    return DecimationResult(vo, fo, np.asarray(src, np.int64), target)
