"""Vectorised kernels behind the per-frame segmentation (thesis section 4.2), tuned for speed.

Every function here computes exactly what the straightforward numpy code it
replaces in :mod:`meshlab_filters.segmentation.segment_by_skeleton` computes (same floating
point operations in the same order, so the same bits; the test
``tests/test_segmentation_speedups.py`` checks them against reference
implementations). What changes is how the work is laid out:

* :func:`bone_distance_terms` evaluates the point-to-bone distances and the
  inward-ray terms bone-major (long contiguous rows) in blocks of vertices
  that fit in the CPU cache, with preallocated buffers, instead of a dozen
  ``(n, 19)`` temporaries; :func:`cached_bone_distance_terms` keeps the
  result in the frame's topology cache, so the two segmentations of a frame with the same skeleton (the
  recursion's last one and the final one, which differ only in the inward
  cone) and the lost-part restoration (plain distances) share it;
* :func:`min_over_column_groups` replaces ``np.minimum.reduceat(axis=1)``
  (slow across short rows) by column-wise minima;
* :func:`unique_row_counts` and :func:`first_row_occurrences` sort packed
  integer keys (``np.sort`` is vectorised, like
  :func:`~meshlab_filters.model.topology.unique_edge_keys` and
  :func:`~meshlab_filters.model.topology.stable_argsort`) instead of
  ``np.unique(axis=0)``;
* :func:`label_patches` builds the graph of equal-label edges directly in CSR
  form from the sorted edge list (no COO conversion) and keeps the last
  answer in the topology cache (the subpart labels are filtered twice per
  segmentation);
* :func:`relabel_from_neighbours` works, round after round, only on the
  unassigned vertices and their rings (about 5% of a frame) instead of
  multiplying the whole adjacency matrix and slicing sparse rows every round;
* :func:`cached_kdtree` builds the k-d tree of a frame's vertices once for all
  the realignments of the frame.

Nothing is cached in this module: the values are kept in the
:class:`~meshlab_filters.model.topology.TopologyCache` of the frame's
:class:`~meshlab_filters.model.topology.MeshTopology` (``topology.cache``), one
entry per kind, and dropped with the topology (``topology.cache.clear()``
frees them earlier).

This module is private: no validation here, the public functions of
:mod:`~meshlab_filters.segmentation.segment_by_skeleton` validate their inputs.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 4.2.1-4.2.2.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.model.topology import TopologyCache, stable_argsort, unique_edge_keys  # noqa: F401 (re-exported)

#: Vertices per block of :func:`bone_distance_terms` (19 bones x 4096 x 8 bytes = 623 kB per buffer).
DISTANCE_BLOCK = 4096


# ---------------------------------------------------------------------------
# row helpers
def _packed_rows(rows: np.ndarray, n: int) -> np.ndarray | None:
    """Rows of integers in ``[0, n)`` packed into one int64 each (lexicographic order kept); None on overflow."""
    rows = np.asarray(rows)
    c = rows.shape[1]
    if len(rows) == 0 or n <= 0 or float(n) ** c >= 2.0 ** 62 or rows.min() < 0 or rows.max() >= n:
        return None
    key = rows[:, 0].astype(np.int64)
    for j in range(1, c):
        key = key * n + rows[:, j]
    return key


def unique_row_counts(rows: np.ndarray, n: int) -> np.ndarray:
    """``np.unique(rows, axis=0, return_counts=True)[1]`` for rows of integers in ``[0, n)``, by packed keys.

    ``np.unique(axis=0)`` sorts a structured view; on the 90,000 edges of a
    30,000-vertex frame it takes ~0.25 s here, this ~2 ms.
    """
    key = _packed_rows(rows, n)
    if key is None:
        return np.unique(rows, axis=0, return_counts=True)[1]
    key.sort()
    return np.diff(np.flatnonzero(np.r_[True, key[1:] != key[:-1], True]))


def first_row_occurrences(rows: np.ndarray, n: int) -> np.ndarray:
    """Sorted indices of the first occurrence of every distinct row (``np.sort(np.unique(rows, axis=0,
    return_index=True)[1])``) for rows of integers in ``[0, n)``, by packed keys."""
    key = _packed_rows(rows, n)
    if key is None:
        return np.sort(np.unique(rows, axis=0, return_index=True)[1])
    order = stable_argsort(key)
    sk = key[order]
    return np.sort(order[np.r_[True, sk[1:] != sk[:-1]]])


# ---------------------------------------------------------------------------
# 4.2.1 distances
def bone_distance_terms(vertices: np.ndarray, bone_starts: np.ndarray, bone_ends: np.ndarray,
                        vertex_normals: np.ndarray | None = None, *,
                        block: int = DISTANCE_BLOCK) -> tuple[np.ndarray, np.ndarray | None]:
    """Point-to-segment distances of every vertex to every bone, and the inward-ray term.

    Computed bone-major (one contiguous row of ``block`` vertices per bone,
    so that every numpy loop runs over a long contiguous row), block by block.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    bone_starts, bone_ends : (k, 3) ndarray of float64
        Joints at either end of each bone.
    vertex_normals : (n, 3) ndarray of float64, optional
    block : int
        Vertices per block.

    Returns
    -------
    distances : (n, k) ndarray of float64
        Distance to the nearest point of each bone, times ``1 + 1e-7 *
        overshoot / distance`` (the tie-break of
        :func:`~meshlab_filters.segment_by_skeleton.vertex_bone_distances`).
        Fortran-ordered (a transposed ``(k, n)`` array).
    ray : (n, k) ndarray of float64 or None
        ``(a + t d - v) . normal`` with ``t`` the clipped foot parameter:
        positive when the bone's nearest point lies on the outer side of the
        vertex. ``None`` without normals. Fortran-ordered.
    """
    v = vertices
    a = bone_starts
    d = bone_ends - a
    l2 = np.einsum("ij,ij->i", d, d)
    ad = np.einsum("ij,ij->i", a, d)
    aa = np.einsum("ij,ij->i", a, a)
    inv_len = 1.0 / np.sqrt(l2)
    m2a = -2.0 * a
    vv = np.einsum("ij,ij->i", v, v)
    n, k = len(v), len(d)
    vt = np.ascontiguousarray(v.T)
    dist_t = np.empty((k, n))
    ray_t = None
    if vertex_normals is not None:
        nt = np.ascontiguousarray(vertex_normals.T)
        vn = np.einsum("ij,ij->i", v, vertex_normals)
        ray_t = np.empty((k, n))
    dc = [d[:, i:i + 1] for i in range(3)]
    ac = [a[:, i:i + 1] for i in range(3)]
    mc = [m2a[:, i:i + 1] for i in range(3)]
    l2c, adc, aac, ilc = l2[:, None], ad[:, None], aa[:, None], inv_len[:, None]
    b = max(1, min(block, n))
    va, t, tmp, ov = (np.empty((k, b)) for _ in range(4))
    for s in range(0, n, b):
        e = min(n, s + b)
        c = e - s
        x0, x1, x2 = vt[0, s:e], vt[1, s:e], vt[2, s:e]
        va_, t_, tm, o = va[:, :c], t[:, :c], tmp[:, :c], ov[:, :c]
        dd = dist_t[:, s:e]
        # (v - a) . d, as v . d - a . d
        np.multiply(x0, dc[0], out=va_)
        np.multiply(x1, dc[1], out=tm)
        va_ += tm
        np.multiply(x2, dc[2], out=tm)
        va_ += tm
        va_ -= adc
        np.divide(va_, l2c, out=t_)
        # how far the foot lies beyond the bone (0 inside)
        np.negative(va_, out=o)
        np.maximum(o, 0.0, out=o)
        o *= ilc
        np.subtract(va_, l2c, out=tm)
        np.maximum(tm, 0.0, out=tm)
        tm *= ilc
        o += tm
        np.clip(t_, 0.0, 1.0, out=t_)
        # |v - a|^2 - t (2 (v - a).d - t |d|^2)
        np.multiply(x0, mc[0], out=dd)
        np.multiply(x1, mc[1], out=tm)
        dd += tm
        np.multiply(x2, mc[2], out=tm)
        dd += tm
        dd += vv[s:e]
        dd += aac
        va_ *= 2.0
        np.multiply(t_, l2c, out=tm)
        va_ -= tm
        va_ *= t_
        dd -= va_
        np.maximum(dd, 0.0, out=dd)
        np.sqrt(dd, out=dd)
        # dd *= 1 + 1e-7 * overshoot / max(dd, 1e-300)
        o *= 1e-7
        np.maximum(dd, 1e-300, out=tm)
        o /= tm
        o += 1.0
        dd *= o
        if ray_t is not None:
            y0, y1, y2 = nt[0, s:e], nt[1, s:e], nt[2, s:e]
            r = ray_t[:, s:e]
            np.multiply(y0, dc[0], out=r)
            np.multiply(y1, dc[1], out=tm)
            r += tm
            np.multiply(y2, dc[2], out=tm)
            r += tm
            r *= t_
            np.multiply(y0, ac[0], out=o)
            np.multiply(y1, ac[1], out=tm)
            o += tm
            np.multiply(y2, ac[2], out=tm)
            o += tm
            r += o
            r -= vn[s:e]
    return dist_t.T, (None if ray_t is None else ray_t.T)


def apply_inward_rays(distances: np.ndarray, ray: np.ndarray, inward_cosine: float) -> np.ndarray:
    """A copy of ``distances`` with ``inf`` for the bones outside the inward cone of each vertex.

    A vertex with no bone inside the cone falls back to the half-space test;
    one with every bone outward keeps its plain distances. The copy has the
    memory layout of ``distances``.
    """
    outward = ray > -inward_cosine * distances
    none = outward.all(axis=1)
    if none.any():
        rows = np.flatnonzero(none)
        half = ray[rows] > 0.0
        half[half.all(axis=1)] = False
        outward[rows] = half
    return np.where(outward, np.inf, distances)


def min_over_column_groups(values: np.ndarray, starts) -> np.ndarray:
    """``np.minimum.reduceat(values, starts, axis=1)`` for increasing ``starts``, column by column.

    Returns
    -------
    (n, len(starts)) ndarray
        Fortran-ordered (contiguous columns, fast when ``values`` is Fortran-ordered too).
    """
    starts = [int(s) for s in starts]
    ends = starts[1:] + [values.shape[1]]
    out = np.empty((len(starts), values.shape[0]), values.dtype).T
    for g, (s, e) in enumerate(zip(starts, ends)):
        col = out[:, g]
        if e - s == 1:
            col[...] = values[:, s]
            continue
        np.minimum(values[:, s], values[:, s + 1], out=col)
        for c in range(s + 2, e):
            np.minimum(col, values[:, c], out=col)
    return out


#: Largest mesh whose distance terms and k-d tree are kept in its topology's cache
#: (2 arrays of 19 float64 per vertex: ~61 MB at this size).
CACHE_MAX_VERTICES = 200_000


def cached_bone_distance_terms(vertices: np.ndarray, bone_starts: np.ndarray, bone_ends: np.ndarray,
                               vertex_normals: np.ndarray | None, *,
                               cache: TopologyCache | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`bone_distance_terms`, kept in a topology's cache.

    The entry is for these ``vertices`` and ``vertex_normals`` arrays (by
    identity: the frame's arrays, see :class:`~meshlab_filters.model.topology.TopologyCache`)
    and these bones (by value). A call without normals is answered from the
    entry computed with normals (the distances do not depend on them). The
    returned arrays are shared with the cache and read-only. Without a cache,
    or above :data:`CACHE_MAX_VERTICES` vertices, nothing is kept.
    """
    if cache is not None:
        hit = cache.get("bone_distance_terms", same=(vertices,), equal=(bone_starts, bone_ends))
        if hit is not None:
            normals, dist, ray = hit
            if vertex_normals is None:
                return dist, None
            if normals is vertex_normals:
                return dist, ray
    dist, ray = bone_distance_terms(vertices, bone_starts, bone_ends, vertex_normals)
    dist.flags.writeable = False
    if ray is not None:
        ray.flags.writeable = False
    if cache is not None and len(vertices) <= CACHE_MAX_VERTICES:
        cache.put("bone_distance_terms", (vertex_normals, dist, ray), same=(vertices,), equal=(bone_starts, bone_ends))
    return dist, ray


def cached_kdtree(points: np.ndarray, *, cache: TopologyCache | None = None):
    """A :class:`scipy.spatial.cKDTree` of ``points``, kept in a topology's cache.

    The realignment fits the trunk to the whole mesh at every iteration of a
    frame: with the frame's topology cache, the tree of its vertices is built
    once instead of once per iteration (the same points give the same tree,
    hence the same answers). Without a cache, or above
    :data:`CACHE_MAX_VERTICES` points, nothing is kept.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, np.float64)
    if cache is not None:
        hit = cache.get("kdtree", same=(points,))
        if hit is not None:
            return hit
    tree = cKDTree(p)
    if cache is not None and len(p) <= CACHE_MAX_VERTICES:
        cache.put("kdtree", tree, same=(points,))
    return tree


# ---------------------------------------------------------------------------
# 4.2.2 patches and relabelling
def sorted_edges(topology) -> tuple[np.ndarray, np.ndarray]:
    """``topology.edges`` ordered by first vertex, as two arrays (kept in the topology's cache)."""
    e = topology.edges
    hit = topology.cache.get("sorted_edges", same=(e,))
    if hit is not None:
        return hit
    e0, e1 = e[:, 0], e[:, 1]
    if len(e0) > 1 and not np.all(e0[1:] >= e0[:-1]):
        order = stable_argsort(e0)
        e0, e1 = e0[order], e1[order]
    return topology.cache.put("sorted_edges", (np.ascontiguousarray(e0), np.ascontiguousarray(e1)), same=(e,))


def _graph_components(n: int, rows: np.ndarray, cols: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the undirected graph with edges ``rows[i] - cols[i]`` (rows ascending)."""
    indptr = np.zeros(n + 1, dtype=np.int64 if len(rows) >= 2 ** 31 else np.int32)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    import scipy.sparse as sp  # here, not at the top: frame checks use this module and must start fast
    from scipy.sparse.csgraph import connected_components

    g = sp.csr_matrix((np.ones(len(rows), np.float64), cols.astype(indptr.dtype, copy=False), indptr), shape=(n, n))
    return connected_components(g, directed=False)


def label_patches(labels: np.ndarray, topology) -> tuple[int, np.ndarray]:
    """Connected patches of equal non-zero label: ``(count, patch id per vertex)`` (-1 for label 0).

    Patch ids number the patches in the order of their smallest vertex index
    (the numbering of :func:`scipy.sparse.csgraph.connected_components`), so
    the answer does not depend on how the graph is assembled. The last answer
    is kept in the topology's cache (labels compared by value); the returned
    array is a copy.
    """
    lab = np.asarray(labels)
    hit = topology.cache.get("label_patches", equal=(lab,))
    if hit is not None:
        return hit[0], hit[1].copy()
    e0, e1 = sorted_edges(topology)
    la = lab[e0]
    keep = (la == lab[e1]) & (la != 0)
    count, comp = _graph_components(len(lab), e0[keep], e1[keep])
    comp = comp.astype(np.int64)
    comp[lab == 0] = -1
    topology.cache.put("label_patches", (count, comp.copy()), equal=(lab,))
    return count, comp


def _face_labels(labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    l0, l1, l2 = labels[faces[:, 0]], labels[faces[:, 1]], labels[faces[:, 2]]
    return np.where((l0 == l1) | (l0 == l2), l0, np.where(l1 == l2, l1, 0))


def relabel_from_neighbours(labels: np.ndarray, topology, *, allowed: np.ndarray | None = None,
                            n_labels: int = 16, max_rounds: int = 10_000) -> np.ndarray:
    """Relabel unassigned vertices (0) front by front; see the public function of the same name.

    Exactly the rounds of
    :func:`meshlab_filters.segment_by_skeleton.relabel_from_neighbours`, but
    each round only touches the unassigned vertices, their adjacency rows and
    their incident faces, extracted once.
    """
    lab = labels.copy()
    U = np.flatnonzero(lab == 0)
    if not len(U):
        return lab
    nu = len(U)
    n = len(lab)
    adj = topology.adjacency
    # neighbour lists of the unassigned vertices
    a_start, a_end = adj.indptr[U], adj.indptr[U + 1]
    a_len = a_end - a_start
    a_row = np.repeat(np.arange(nu), a_len)
    a_idx = adj.indices[np.repeat(a_start - np.r_[0, np.cumsum(a_len)[:-1]], a_len) + np.arange(int(a_len.sum()))]
    inc = topology.incidence
    i_start, i_end = inc.indptr[U], inc.indptr[U + 1]
    i_len = i_end - i_start
    i_row = np.repeat(np.arange(nu), i_len)
    i_face = inc.indices[np.repeat(i_start - np.r_[0, np.cumsum(i_len)[:-1]], i_len) + np.arange(int(i_len.sum()))]
    i_faces = topology.faces[i_face]                          # (k, 3) vertex ids
    # patches of unassigned vertices (only which vertices share a patch matters, not the patch ids)
    nb_un = lab[a_idx] == 0
    pos = np.full(n, -1, np.int64)
    pos[U] = np.arange(nu)
    n_up, upatch = _graph_components(nu, a_row[nb_un], pos[a_idx[nb_un]])
    allowed_u = None if allowed is None else allowed[U]
    for _ in range(max_rounds):
        lu = lab[U]
        act = lu == 0
        if not act.any():
            break
        nl = lab[a_idx]
        has_lab = np.bincount(a_row[nl > 0], minlength=nu) > 0
        fr = np.flatnonzero(act & has_lab)               # positions in U, ascending like the vertex ids
        if not len(fr):
            break
        m = len(fr)
        fpos = np.full(nu, -1, np.int64)
        fpos[fr] = np.arange(m)
        # case 1: labels of the labelled faces around each frontier vertex
        r1 = fpos[i_row]
        sel = r1 >= 0
        fl = _face_labels(lab, i_faces[sel])
        r1 = r1[sel]
        keep = fl > 0
        counts1 = np.bincount(r1[keep] * n_labels + fl[keep], minlength=m * n_labels)
        counts1 = counts1.reshape(m, n_labels).astype(np.float32)
        # case 2: labels of the neighbouring vertices
        r2 = fpos[a_row]
        keep = (r2 >= 0) & (nl > 0)
        counts2 = np.bincount(r2[keep] * n_labels + nl[keep], minlength=m * n_labels)
        counts2 = counts2.reshape(m, n_labels).astype(np.float32)
        if allowed_u is not None:
            counts1 *= allowed_u[fr]
            counts2 *= allowed_u[fr]
        counts1[:, 0] = counts2[:, 0] = 0
        has1 = counts1.max(axis=1) > 0
        has2 = counts2.max(axis=1) > 0
        patch_has1 = np.bincount(upatch[fr], weights=has1, minlength=n_up) > 0
        use2 = ~has1 & has2 & ~patch_has1[upatch[fr]]
        new = np.zeros(m, np.int64)
        new[has1] = counts1[has1].argmax(axis=1)
        new[use2] = counts2[use2].argmax(axis=1)
        moved = new > 0
        if not moved.any():
            use2 = ~has1 & has2
            new[use2] = counts2[use2].argmax(axis=1)
            moved = new > 0
            if not moved.any():
                break
        lab[U[fr[moved]]] = new[moved]
    return lab


__all__ = ["DISTANCE_BLOCK", "CACHE_MAX_VERTICES", "unique_row_counts", "first_row_occurrences",
           "bone_distance_terms", "apply_inward_rays", "min_over_column_groups", "cached_bone_distance_terms",
           "cached_kdtree", "sorted_edges", "label_patches", "relabel_from_neighbours"]
