"""Geodesic distances over a triangle mesh, and the band graph of a distance field.

The geodesic distance used by the skeleton stages (initialisation, thesis
section 4.1, after Tadano et al. 2007; fused limbs, section 4.3.1) is the
*graph* distance: the shortest path along mesh edges weighted by their
lengths (Dijkstra, :func:`scipy.sparse.csgraph.dijkstra`). It is never
shorter than the true surface distance and exceeds it by a bounded factor
that depends on the triangulation (at most about √2 on a right-triangle grid
for directions between the edges; exact along edge directions).

Two ways to call it, in the manner of potpourri3d:

* :func:`geodesic_distance` — one call, ``(n,)`` distances from the nearest
  of a set of source vertices;
* :class:`GeodesicSolver` — builds the edge graph once and answers many
  queries on it (``compute_distance`` from the nearest of some sources,
  ``compute_distance_per_source`` one row per source), as the
  initialisation does five times on one frame.

:func:`geodesic_band_graph` quantises a distance field into bands of equal
width and joins the touching patches of neighbouring bands: the unstructured
skeleton graph (a Reeb-graph-like tree) of both skeleton stages.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 4.1 and 4.3.1 (Figs. 3.3, 4.11).
.. [2] R. Tadano, T. Yamasaki, K. Aizawa, "Fast and robust motion tracking for
   time-varying mesh featuring Reeb-graph-based skeleton fitting and its
   application to motion retrieval", IEEE ICME 2007.
.. [3] N. Sharp, potpourri3d (``MeshHeatMethodDistanceSolver``,
   ``compute_distance``, ``compute_distance_multisource``): the solver-object API.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.model.topology import unique_edges
from meshlab_filters.model.validation import validate_mesh, validate_vertices

__all__ = ["METHODS", "GeodesicSolver", "geodesic_distance", "edge_length_graph", "geodesic_band_graph"]

#: Geodesic distance methods: ``"dijkstra"`` (shortest paths along the mesh edges).
METHODS = ("dijkstra",)


def edge_length_graph(vertices, edges) -> sp.csr_matrix:
    """Symmetric sparse graph of the mesh edges, weighted by their lengths.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    edges : (e, 2) ndarray of int
        Unique undirected edges (each listed once).

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of float64
        Entry ``(i, j)`` and ``(j, i)`` is the length of edge ``i - j``.
    """
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    return _graph(len(vertices), e, _edge_lengths(vertices, e))


def _edge_lengths(vertices, e) -> np.ndarray:
    return np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)


def _graph(n: int, e: np.ndarray, w: np.ndarray) -> sp.csr_matrix:
    return sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                   np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n)).tocsr()


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise InvalidParameterError(f"expected a geodesic method among {METHODS}, got {method!r}")


class GeodesicSolver:
    """Geodesic distances on one mesh, the edge graph built once for many queries.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int, optional
        Triangles; their unique edges make the graph.
    edges : (e, 2) array_like of int, optional
        Unique undirected edges, instead of ``faces`` (e.g. the edges of a
        region of a mesh, renumbered; or :attr:`MeshTopology.edges`).
    method : str
        One of :data:`METHODS`.

    Attributes
    ----------
    vertices : (n, 3) ndarray of float64
    edges : (e, 2) ndarray of int64
    edge_lengths : (e,) ndarray of float64
    graph : (n, n) scipy.sparse.csr_matrix
        The symmetric edge-length graph (:func:`edge_length_graph`).

    Examples
    --------
    >>> solver = GeodesicSolver(V, F)                                  # doctest: +SKIP
    >>> d = solver.compute_distance(0)                                  # doctest: +SKIP
    >>> d_ring = solver.compute_distance([3, 4, 5])      # from the nearest source  # doctest: +SKIP
    >>> rows = solver.compute_distance_per_source([3, 4, 5])            # doctest: +SKIP
    """

    def __init__(self, vertices, faces=None, *, edges=None, method: str = "dijkstra"):
        _check_method(method)
        if (faces is None) == (edges is None):
            raise InvalidParameterError("expected either faces or edges for a GeodesicSolver, "
                                       f"got {'both' if faces is not None else 'neither'}")
        if faces is not None:
            v, f = validate_mesh(vertices, faces)
            e = unique_edges(f, len(v))
        else:
            v = validate_vertices(vertices)
            e = np.asarray(edges, np.int64).reshape(-1, 2)
            if len(e) and (e.min() < 0 or e.max() >= len(v)):
                raise InvalidMeshError(f"expected edges between vertices 0..{len(v) - 1}, "
                                       f"found indices {int(e.min())}..{int(e.max())}")
        self.vertices = v
        self.edges = e
        self.method = method
        self.edge_lengths = _edge_lengths(v, e)
        self.graph = _graph(len(v), e, self.edge_lengths)
        # The graph is symmetric entry for entry when its edges are unique (a mesh's always are): Dijkstra
        # then runs on it as a directed graph, the same distances bit for bit as directed=False without
        # scipy transposing the graph at every query. Edges given twice are summed in an order that may
        # differ by direction: then the undirected search, as before.
        self._directed = faces is not None or (self.graph != self.graph.T).nnz == 0

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    def _sources(self, sources):
        s = np.asarray(sources)
        if s.size == 0:
            raise InvalidMeshError("expected at least one source vertex, got none")
        if s.dtype.kind not in "iu" or s.ndim > 1:
            raise InvalidMeshError(f"expected source vertex indices (an int or a 1-D array of ints), "
                                   f"got {s.dtype} of shape {s.shape}")
        if s.min() < 0 or s.max() >= self.n_vertices:
            raise InvalidMeshError(f"expected source vertices in 0..{self.n_vertices - 1}, "
                                   f"found {int(s.min())}..{int(s.max())}")
        return s

    def compute_distance(self, sources) -> np.ndarray:
        """Distance of every vertex from the nearest source vertex.

        Parameters
        ----------
        sources : int or (k,) array_like of int
            Source vertex indices.

        Returns
        -------
        (n,) ndarray of float64
            ``inf`` for vertices no source reaches (another connected component).
        """
        s = self._sources(sources)
        if s.ndim == 0:
            return dijkstra(self.graph, directed=self._directed, indices=int(s))
        return dijkstra(self.graph, directed=self._directed, indices=s, min_only=True)

    def compute_distance_per_source(self, sources) -> np.ndarray:
        """Distance of every vertex from each source vertex separately.

        Parameters
        ----------
        sources : (k,) array_like of int

        Returns
        -------
        (k, n) ndarray of float64
            Row ``i`` is the distance from ``sources[i]``.
        """
        s = np.atleast_1d(self._sources(sources))
        return dijkstra(self.graph, directed=self._directed, indices=s)

    def __repr__(self) -> str:
        return (f"<GeodesicSolver {self.method}: {self.n_vertices} vertices, {len(self.edges)} edges, "
                f"mean edge {float(self.edge_lengths.mean()) if len(self.edges) else 0.0:.4g}>")


def geodesic_distance(vertices, faces, sources, *, method: str = "dijkstra") -> np.ndarray:
    """Geodesic distance of every vertex of a triangle mesh from the nearest source vertex.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    sources : int or (k,) array_like of int
        Source vertex indices.
    method : str
        ``"dijkstra"``: shortest paths along the mesh edges (see the module).

    Returns
    -------
    (n,) ndarray of float64
        ``inf`` for vertices in another connected component than every source.

    See Also
    --------
    GeodesicSolver : the same, the edge graph kept for further queries.

    Examples
    --------
    >>> d = geodesic_distance(V, F, [0])                               # doctest: +SKIP
    """
    return GeodesicSolver(vertices, faces, method=method).compute_distance(sources)


# ---------------------------------------------------------------------------
def geodesic_band_graph(vertices, edges, areas, dist, width):
    """Quantise a distance field into bands and join the touching patches (thesis Fig. 3.3, 4.11).

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    edges : (e, 2) ndarray of int64
        Unique undirected mesh edges.
    areas : (n,) ndarray of float64
        Vertex areas (weights of the centres of mass).
    dist : (n,) ndarray of float64
        Geodesic distance of every vertex from the source (all finite).
    width : float
        Band width, in mesh units.

    Returns
    -------
    graph : networkx.Graph
        One node per connected patch of each band, with ``position`` (area-weighted
        centre of mass), ``band``, ``n_vertices``, ``area``, ``dmax``, ``far_vertex``
        and ``members``; edges join touching patches of neighbouring bands.
    patch : (n,) ndarray of int
        Node of every vertex.
    """
    import networkx as nx

    band = np.floor(dist / width).astype(np.int64)
    same = band[edges[:, 0]] == band[edges[:, 1]]
    n = len(vertices)
    e_in = edges[same]
    A = sp.coo_matrix((np.ones(len(e_in)), (e_in[:, 0], e_in[:, 1])), shape=(n, n))
    n_comp, comp = connected_components(A, directed=False)
    area = np.bincount(comp, weights=areas, minlength=n_comp)
    count = np.bincount(comp, minlength=n_comp)
    safe = np.where(area > 0, area, 1.0)
    centroid = np.stack([np.bincount(comp, weights=areas * vertices[:, k], minlength=n_comp) for k in range(3)], 1) / safe[:, None]
    no_area = area <= 0
    if no_area.any():
        centroid[no_area] = np.stack([np.bincount(comp, weights=vertices[:, k], minlength=n_comp) for k in range(3)], 1)[no_area] / count[no_area, None]
    comp_band = np.zeros(n_comp, np.int64)
    comp_band[comp] = band
    comp_dmax = np.full(n_comp, -np.inf)
    np.maximum.at(comp_dmax, comp, dist)
    far_vertex = np.zeros(n_comp, np.int64)
    is_far = dist >= comp_dmax[comp]
    far_vertex[comp[is_far]] = np.flatnonzero(is_far)
    cross = edges[~same]
    cp = np.sort(np.stack([comp[cross[:, 0]], comp[cross[:, 1]]], 1), axis=1)
    keys = np.unique(cp[:, 0] * np.int64(n_comp) + cp[:, 1])
    pairs = np.stack([keys // n_comp, keys % n_comp], axis=1)
    G = nx.Graph()
    for c in range(n_comp):
        G.add_node(c, position=centroid[c], band=int(comp_band[c]), n_vertices=int(count[c]), area=float(area[c]),
                   dmax=float(comp_dmax[c]), far_vertex=int(far_vertex[c]), members=[c])
    # edges between bands k and k + 1; an edge longer than a band width may
    # skip a band: such edges only count when they keep the graph connected
    step = np.abs(comp_band[pairs[:, 0]] - comp_band[pairs[:, 1]])
    for a, b in pairs[step == 1]:
        G.add_edge(int(a), int(b))
    skip = pairs[step > 1]
    if len(skip):
        ccs = {u: i for i, cc in enumerate(nx.connected_components(G)) for u in cc}
        for a, b in skip:
            if ccs[int(a)] != ccs[int(b)]:
                G.add_edge(int(a), int(b))
                ccs = {u: i for i, cc in enumerate(nx.connected_components(G)) for u in cc}
    return G, comp
