"""Surface-curvature matching features (thesis section 6.1, eq. 6.1).

Each vertex gets the mean, over its 1-ring, of the dot product of its normal
with its neighbours' normals::

    c_i = (1 / K_i) * sum_j n_i . n_ij                           (eq. 6.1)

``c`` lies in [-1, 1]: 1 on flat surface, low on ridges, creases and cone
tips. The vertices with the lowest ``p`` percent of ``c`` are the matching
features used by the normal-weighted ICP (:mod:`meshlab_filters.registration`).
The percentile is taken per body part, and parts that are to be matched
against each other (the same part in neighbouring frames) share one threshold,
so the value range of ``c`` is the same on both sides of a match.

Everything is vectorised over the mesh (no Python loop over vertices); this
module does not import pymeshlab.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 6.1 (eq. 6.1, Fig. 6.1).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.geometry import vertex_normals
from meshlab_filters.model.topology import unique_edge_keys
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex

log = logging.getLogger(__name__)

__all__ = ["FeatureSelection", "compute_vertex_normals", "smooth_vertex_normals", "surface_curvature_feature",
           "feature_thresholds", "matched_feature_thresholds", "select_features",
           "compute_curvature_features"]


def compute_vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int

    Returns
    -------
    normals : (n, 3) ndarray of float64
        Unit normals; a vertex in no face (or with a degenerate fan) gets
        ``(0, 0, 0)``.
    """
    v, f = validate_mesh(vertices, faces)
    return vertex_normals(v, f)


def _unit_normals(normals, n: int) -> np.ndarray:
    a = np.asarray(validate_per_vertex(normals, n, what="vertex normals", columns=3), np.float64)
    length = np.linalg.norm(a, axis=1, keepdims=True)
    out = np.zeros_like(a)
    np.divide(a, length, out=out, where=length > 0)
    return out


def _one_ring_edges(f: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Both ends of the distinct undirected edges (:func:`~meshlab_filters.model.topology.unique_edge_keys`)."""
    key = unique_edge_keys(f, n)
    return key // n, key % n


def smooth_vertex_normals(vertices, faces, vertex_normals, *, iterations: int) -> np.ndarray:
    """Average each normal with its 1-ring ``iterations`` times (renormalised).

    Used to evaluate eq. 6.1 at a coarser scale, so that the features are the
    shape's ridges (nose, ears, chin) rather than facet creases of a
    reconstructed surface.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    vertex_normals : (n, 3) array_like of float
    iterations : int >= 0

    Returns
    -------
    (n, 3) ndarray of float64
    """
    from scipy.sparse import coo_matrix

    v, f = validate_mesh(vertices, faces)
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 0:
        raise InvalidMeshError(f"expected normal-smoothing iterations as an integer >= 0, got {iterations!r}")
    n = _unit_normals(vertex_normals, len(v))
    if iterations == 0:
        return n
    a, b = _one_ring_edges(f, len(v))
    A = coo_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(len(v),) * 2).tocsr()
    for _ in range(int(iterations)):
        n = A @ n + n
        length = np.linalg.norm(n, axis=1, keepdims=True)
        np.divide(n, length, out=n, where=length > 0)
    return n


def surface_curvature_feature(vertices, faces, *, vertex_normals=None, normal_smoothing: int = 0) -> np.ndarray:
    """Per-vertex surface-curvature feature ``c`` of eq. 6.1.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    vertex_normals : (n, 3) array_like of float, optional
        Normals to use (normalised here). Default: area-weighted normals from
        the faces (:func:`compute_vertex_normals`).
    normal_smoothing : int
        Smooth the normals over the 1-ring this many times first
        (:func:`smooth_vertex_normals`); 0 (default) is eq. 6.1 as published.

    Returns
    -------
    c : (n,) ndarray of float64
        Mean of ``n_i . n_j`` over the distinct 1-ring neighbours ``j`` of each
        vertex, in [-1, 1]. A vertex with no neighbour (isolated) gets 1.0
        (flat, never a feature).

    References
    ----------
    .. [1] N. S. Lee, 2008, thesis section 6.1, eq. 6.1.
    """
    v, f = validate_mesh(vertices, faces)
    n = len(v)
    normals = compute_vertex_normals(v, f) if vertex_normals is None else _unit_normals(vertex_normals, n)
    if normal_smoothing:
        normals = smooth_vertex_normals(v, f, normals, iterations=normal_smoothing)
    # distinct undirected edges of the triangles = the 1-ring relation
    a, b = _one_ring_edges(f, n)
    dots = np.einsum("ij,ij->i", normals[a], normals[b])
    total = np.bincount(a, dots, minlength=n) + np.bincount(b, dots, minlength=n)
    degree = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    c = np.ones(n)
    np.divide(total, degree, out=c, where=degree > 0)
    return np.clip(c, -1.0, 1.0)


def _check_percentile(percentile) -> float:
    p = float(percentile)
    if not (0.0 < p <= 100.0):
        raise InvalidMeshError(f"expected a feature percentile in (0, 100], got {percentile!r}")
    return p


def _labels_or_zero(labels, n: int) -> np.ndarray:
    if labels is None:
        return np.zeros(n, np.int64)
    lab = np.asarray(validate_per_vertex(labels, n, what="per-vertex part labels"))
    if lab.dtype.kind == "f":
        if not np.all(np.mod(lab, 1) == 0):
            raise InvalidMeshError("expected integer part labels, found non-integer values")
    return lab.astype(np.int64)


def feature_thresholds(curvature, labels=None, *, percentile: float = 20.0) -> dict[int, float]:
    """Per-part curvature threshold: the ``percentile``-th percentile of ``c``.

    Parameters
    ----------
    curvature : (n,) array_like of float
        Values of eq. 6.1.
    labels : (n,) array_like of int, optional
        Part id per vertex; ``None`` treats the mesh as one part (id 0).
    percentile : float in (0, 100]

    Returns
    -------
    dict of int to float
        ``part id -> threshold``; a vertex is a feature when ``c <= threshold``.
    """
    c = np.asarray(curvature, np.float64).ravel()
    p = _check_percentile(percentile)
    lab = _labels_or_zero(labels, len(c))
    return {int(k): float(np.percentile(c[lab == k], p)) for k in np.unique(lab)}


def matched_feature_thresholds(curvatures, labels, *, percentile: float = 20.0) -> dict[int, float]:
    """One threshold per part, shared by several meshes that are matched together.

    The thesis keeps "the range of c values constant across segments that are
    to be matched": the percentile is taken over the pooled values of the same
    part in every mesh given, so the same ``c`` threshold selects the features
    on both sides of a registration.

    Parameters
    ----------
    curvatures : sequence of (n_k,) array_like of float
    labels : sequence of (n_k,) array_like of int or None
        Per-vertex part ids of each mesh (``None``: one part, id 0).
    percentile : float in (0, 100]

    Returns
    -------
    dict of int to float
        ``part id -> threshold`` for every part present in any mesh.
    """
    if len(curvatures) != len(labels):
        raise InvalidMeshError(f"expected one label array per curvature array, got {len(curvatures)} and {len(labels)}")
    p = _check_percentile(percentile)
    cs = [np.asarray(c, np.float64).ravel() for c in curvatures]
    ls = [_labels_or_zero(lab, len(c)) for c, lab in zip(cs, labels)]
    c_all, l_all = np.concatenate(cs), np.concatenate(ls)
    return {int(k): float(np.percentile(c_all[l_all == k], p)) for k in np.unique(l_all)}


def select_features(curvature, labels=None, *, percentile: float = 20.0, thresholds: dict | None = None,
                    per_part: bool = True) -> np.ndarray:
    """Boolean mask of the feature vertices (lowest ``c`` per part).

    Parameters
    ----------
    curvature : (n,) array_like of float
    labels : (n,) array_like of int, optional
        Part id per vertex. Ignored when ``per_part`` is false.
    percentile : float in (0, 100]
        Lowest ``percentile`` percent of each part are selected.
    thresholds : dict of int to float, optional
        Precomputed thresholds (e.g. :func:`matched_feature_thresholds`);
        parts missing from it fall back to their own percentile.
    per_part : bool
        Take the percentile per part (thesis) or over the whole mesh.

    Returns
    -------
    selected : (n,) ndarray of bool
    """
    c = np.asarray(curvature, np.float64).ravel()
    lab = _labels_or_zero(labels if per_part else None, len(c))
    own = feature_thresholds(c, lab, percentile=percentile)
    thr = dict(own)
    if thresholds:
        thr.update({int(k): float(v) for k, v in thresholds.items() if int(k) in own})
    keys = np.array(sorted(thr))
    values = np.array([thr[k] for k in keys])
    per_vertex_threshold = values[np.searchsorted(keys, lab)]
    return c <= per_vertex_threshold


@dataclass(eq=False)
class FeatureSelection:
    """Curvature features of one mesh.

    Attributes
    ----------
    curvature : (n,) ndarray of float64
        Eq. 6.1 per vertex.
    selected : (n,) ndarray of bool
        Feature vertices.
    thresholds : dict of int to float
        ``part id -> c threshold`` used.
    percentile : float
    """

    curvature: np.ndarray
    selected: np.ndarray
    thresholds: dict = field(default_factory=dict)
    percentile: float = 20.0

    @property
    def n_selected(self) -> int:
        return int(self.selected.sum())

    @property
    def indices(self) -> np.ndarray:
        return np.flatnonzero(self.selected)

    def __repr__(self) -> str:
        n = len(self.curvature)
        rng = f"c in [{self.curvature.min():.3f}, {self.curvature.max():.3f}]" if n else "empty"
        return (f"<FeatureSelection {self.n_selected}/{n} vertices ({100.0 * self.n_selected / max(n, 1):.1f}%) "
                f"at p={self.percentile:g}%, {len(self.thresholds)} part threshold(s), {rng}>")


def compute_curvature_features(vertices, faces, *, vertex_normals=None, labels=None, percentile: float = 20.0,
                               per_part: bool = True, thresholds: dict | None = None) -> FeatureSelection:
    """Eq. 6.1 and the lowest-``percentile`` selection in one call.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    vertex_normals : (n, 3) array_like of float, optional
    labels : (n,) array_like of int, optional
        Part id per vertex (percentile per part when ``per_part``).
    percentile : float in (0, 100]
    per_part : bool
    thresholds : dict of int to float, optional
        Shared thresholds of matched parts (:func:`matched_feature_thresholds`).

    Returns
    -------
    FeatureSelection

    References
    ----------
    .. [1] N. S. Lee, 2008, thesis section 6.1.
    """
    c = surface_curvature_feature(vertices, faces, vertex_normals=vertex_normals)
    lab = _labels_or_zero(labels if per_part else None, len(c))
    sel = select_features(c, lab, percentile=percentile, thresholds=thresholds, per_part=True)
    own = feature_thresholds(c, lab, percentile=percentile)
    if thresholds:
        own.update({int(k): float(v) for k, v in thresholds.items() if int(k) in own})
    log.debug("curvature features: %d of %d vertices at p=%g%%", int(sel.sum()), len(c), percentile)
    return FeatureSelection(c, sel, own, float(percentile))
