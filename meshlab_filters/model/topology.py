"""Connectivity of a triangle mesh, computed once per frame, and the cache of what is derived from it.

:func:`mesh_topology` builds a :class:`MeshTopology`: the unique undirected
edges, the vertex adjacency and vertex-face incidence matrices, the face and
vertex areas and the area-weighted vertex normals. Every stage that works on
one frame (segmentation 4.2, realignment 4.3, fused limbs 4.3.1) takes the
frame's topology instead of recomputing it.

Derived values that are expensive and asked for again within a frame (the
point-to-bone distances of a skeleton, the k-d tree of the vertices, the
patches of a labelling) are kept in the topology's :class:`TopologyCache`
(``topology.cache``), in the manner of trimesh's per-mesh cache: computed once
per topology object, dropped with it. Nothing is kept in module globals.

:func:`unique_edge_keys` and :func:`unique_edges` are the package's one
implementation of "the unique edges of a triangle list" (mesh topology,
initialisation, curvature features, the synthetic hull's genus use them).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 4.2.
.. [2] trimesh's ``caching.Cache`` (values derived from a mesh, kept on the mesh).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from meshlab_filters.model.validation import validate_mesh

if TYPE_CHECKING:  # imported where used: frame checks import this module and must start fast
    import scipy.sparse as sp

__all__ = ["MeshTopology", "TopologyCache", "mesh_topology", "unique_edge_keys", "unique_edges", "stable_argsort"]


# ---------------------------------------------------------------------------
# sorting and edges
def stable_argsort(values: np.ndarray) -> np.ndarray:
    """``np.argsort(values, kind="stable")`` for non-negative integers, by sorting packed keys.

    Parameters
    ----------
    values : (k,) ndarray of int
        Non-negative (otherwise numpy's own stable sort is used).

    Returns
    -------
    (k,) ndarray of int64
        The stable sorting permutation (ties keep their input order).
    """
    x = np.asarray(values, np.int64)
    k = len(x)
    if k == 0:
        return np.zeros(0, np.int64)
    top = int(x.max()) + 1
    if x.min() < 0 or top > (2 ** 62) // max(k, 1):
        return np.argsort(x, kind="stable")
    key = x * k
    key += np.arange(k, dtype=np.int64)
    key.sort()
    key %= k
    return key


def unique_edge_keys(faces, n_vertices: int, *, return_counts: bool = False):
    """Sorted unique keys ``lo * n + hi`` of the undirected edges of a triangle list.

    Same result as ``np.unique`` of the keys of the sorted, non-degenerate
    edges (``np.sort`` of packed integers is vectorised; ``np.unique`` is hash
    based in numpy >= 2.3 and ~20x slower here).

    Parameters
    ----------
    faces : (m, 3) array_like of int
    n_vertices : int
    return_counts : bool
        Also return how many faces use each edge (1 on a boundary, 2 inside
        a manifold, more at a non-manifold edge).

    Returns
    -------
    keys : (e,) ndarray of int64
    counts : (e,) ndarray of int64
        Only with ``return_counts``.
    """
    f = np.asarray(faces, np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    ok = lo != hi
    key = lo[ok] * np.int64(n_vertices) + hi[ok]
    key.sort()
    first = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, bool)
    if not return_counts:
        return key[first]
    counts = np.diff(np.r_[np.flatnonzero(first), len(key)])
    return key[first], counts


def unique_edges(faces, n_vertices: int, *, return_counts: bool = False):
    """Unique undirected edges of a triangle list, as sorted vertex pairs.

    Parameters
    ----------
    faces : (m, 3) array_like of int
    n_vertices : int
    return_counts : bool
        Also return how many faces use each edge.

    Returns
    -------
    edges : (e, 2) ndarray of int64
        ``edges[:, 0] < edges[:, 1]``, ordered by ``(first, second)`` vertex
        (degenerate edges of a face with a repeated vertex are left out).
    counts : (e,) ndarray of int64
        Only with ``return_counts``.
    """
    out = unique_edge_keys(faces, n_vertices, return_counts=return_counts)
    key = out[0] if return_counts else out
    n = np.int64(n_vertices)
    edges = np.stack([key // n, key % n], axis=1)
    return (edges, out[1]) if return_counts else edges


# ---------------------------------------------------------------------------
class TopologyCache:
    """Values derived from one :class:`MeshTopology`, kept as long as the topology.

    Each entry has a name and remembers what it was computed from: ``same``
    inputs by identity (the frame's vertex and normal arrays: large, and the
    same objects all through a frame, so they are not copied or compared
    element by element) and ``equal`` inputs by value (small or freshly
    computed arrays: bone ends, a labelling; copies are kept). One entry per
    name: a new value replaces the old one.

    A topology describes one frame: its vertex arrays must not change in place
    while it is used (build a new topology for new positions); an array
    changed in place is not seen by an identity key. Threads may share a
    topology: an entry is at worst computed twice.

    Examples
    --------
    >>> cache = TopologyCache()
    >>> points = np.zeros((4, 3))
    >>> cache.get("centre", same=(points,)) is None
    True
    >>> cache.put("centre", points.mean(axis=0), same=(points,))
    array([0., 0., 0.])
    >>> cache.get("centre", same=(points,))
    array([0., 0., 0.])
    >>> cache.get("centre", same=(points.copy(),)) is None      # another array: not the same input
    True
    """

    __slots__ = ("_entries",)

    def __init__(self):
        self._entries: dict = {}

    def get(self, name: str, *, same=(), equal=()):
        """The value cached under ``name`` for these inputs, or None.

        Parameters
        ----------
        name : str
        same : tuple
            Inputs compared by identity (``is``); None entries match None.
        equal : tuple of ndarray or None
            Inputs compared by value (``np.array_equal``, shapes included).
        """
        hit = self._entries.get(name)
        if hit is None:
            return None
        s0, e0, value = hit
        if len(s0) != len(same) or len(e0) != len(equal):
            return None
        if any(a is not b for a, b in zip(s0, same)):
            return None
        for a, b in zip(e0, equal):
            if (a is None) != (b is None):
                return None
            if a is not None and (a.shape != np.shape(b) or not np.array_equal(a, b)):
                return None
        return value

    def put(self, name: str, value, *, same=(), equal=()):
        """Cache ``value`` under ``name`` for these inputs (see :meth:`get`); return ``value``."""
        copies = tuple(None if a is None else np.array(a, copy=True) for a in equal)
        self._entries[name] = (tuple(same), copies, value)
        return value

    def clear(self) -> None:
        """Forget every entry (frees their memory)."""
        self._entries.clear()

    def __contains__(self, name) -> bool:
        return name in self._entries

    def __len__(self) -> int:
        return len(self._entries)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    @property
    def nbytes(self) -> int:
        """Bytes of the cached arrays (values and ``equal`` copies; trees and other objects not counted)."""
        total = 0
        for _, copies, value in self._entries.values():
            for a in (*copies, *(value if isinstance(value, tuple) else (value,))):
                if isinstance(a, np.ndarray):
                    total += a.nbytes
        return total

    def __repr__(self) -> str:
        names = ", ".join(self._entries) or "empty"
        return f"<TopologyCache {len(self._entries)} entries ({names}), {self.nbytes / 1e6:.3g} MB of arrays>"


# ---------------------------------------------------------------------------
@dataclass(eq=False)
class MeshTopology:
    """Connectivity and per-vertex geometry of a triangle mesh (one frame).

    Build it with :func:`mesh_topology`.

    Attributes
    ----------
    faces : (m, 3) ndarray of int64
    edges : (e, 2) ndarray of int64
        Unique undirected edges (:func:`unique_edges`).
    adjacency : (n, n) scipy.sparse.csr_matrix
        Vertex adjacency (1 per edge, symmetric).
    incidence : (n, m) scipy.sparse.csr_matrix
        Vertex-face incidence.
    vertex_areas : (n,) ndarray of float64
        A third of the area of the faces around each vertex (sums to the surface area).
    vertex_normals : (n, 3) ndarray of float64
        Area-weighted unit vertex normals.
    face_areas : (m,) ndarray of float64
    cache : TopologyCache
        Values derived from this topology and its frame's arrays (distance
        terms, k-d tree, patches), dropped with the topology.
    """

    faces: np.ndarray
    edges: np.ndarray
    adjacency: sp.csr_matrix
    incidence: sp.csr_matrix
    vertex_areas: np.ndarray
    vertex_normals: np.ndarray
    face_areas: np.ndarray
    cache: TopologyCache = field(default_factory=TopologyCache, repr=False)

    @property
    def n_vertices(self) -> int:
        return self.adjacency.shape[0]

    @property
    def total_area(self) -> float:
        return float(self.face_areas.sum())

    def __repr__(self) -> str:
        return (f"<MeshTopology {self.n_vertices} vertices, {len(self.faces)} faces, "
                f"{len(self.edges)} edges, area {self.total_area:.4g}>")


def mesh_topology(vertices, faces) -> MeshTopology:
    """Build the :class:`MeshTopology` of a triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int

    Returns
    -------
    MeshTopology
        With an empty cache.
    """
    v, f = validate_mesh(vertices, faces)
    n, m = len(v), len(f)
    e = unique_edges(f, n)
    rows = np.r_[e[:, 0], e[:, 1]]
    cols = np.r_[e[:, 1], e[:, 0]]
    order = stable_argsort(rows)
    indptr = np.searchsorted(rows[order], np.arange(n + 1))
    import scipy.sparse as sp  # here, not at the top: frame checks import this module and must start fast

    adj = sp.csr_matrix((np.ones(len(rows), np.float32), cols[order], indptr), shape=(n, n))
    fo = stable_argsort(f.ravel())
    inc = sp.csr_matrix((np.ones(3 * m, np.float32), fo // 3, np.searchsorted(f.ravel()[fo], np.arange(n + 1))),
                        shape=(n, m))
    from meshlab_filters.model.geometry import _row_norms3, face_cross_products

    cross = face_cross_products(v, f)          # = np.cross(v[f1] - v[f0], v[f2] - v[f0]), the same bits
    farea = 0.5 * _row_norms3(cross)
    varea = np.bincount(f.ravel(), weights=np.repeat(farea / 3.0, 3), minlength=n)
    vn = np.stack([np.bincount(f.ravel(), weights=np.repeat(cross[:, k], 3), minlength=n) for k in range(3)], axis=1)
    norm = _row_norms3(vn)
    vn[norm > 0] /= norm[norm > 0, None]
    return MeshTopology(f, e, adj, inc, varea, vn, farea)
