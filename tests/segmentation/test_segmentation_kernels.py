"""The fast segmentation kernels (meshlab_filters.segmentation._kernels) give the same bits as straightforward code.

Each ``_ref_*`` function below is the plain numpy implementation the kernel
replaced (the code of ``segment_by_skeleton.py`` before the speed follow-up).
The kernels must agree exactly (``np.array_equal``, not ``allclose``): labels
and skeletons of a frame may not change with the speed-up. End to end,
:func:`segment_by_skeleton` and :func:`track_frame` are run once with the
kernels and once with the references swapped in, and compared.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from meshlab_filters.model import topology as T
from meshlab_filters.segmentation import _kernels as K
from meshlab_filters.segmentation import segment_by_skeleton as S
from meshlab_filters.skeleton import realign_to_segmentation as R
from meshlab_filters.model.body_model import BONE_JOINT_INDICES, N_PARTS
from meshlab_filters.skeleton.realign_to_segmentation import realignment_reference
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.tracking.track_frame import track_frame

_BI = np.array(BONE_JOINT_INDICES)


# -- straightforward references (the code before the speed follow-up) --------------------------------
def _dot3(x, y):
    out = np.multiply(x[:, 0:1], y[None, :, 0])
    out += x[:, 1:2] * y[None, :, 1]
    out += x[:, 2:3] * y[None, :, 2]
    return out


def _ref_terms(v, a, b, nrm=None):
    """Distances (with the 1e-7 overshoot tie-break) and inward-ray terms, whole arrays at once."""
    d = b - a
    l2 = np.einsum("ij,ij->i", d, d)
    va = _dot3(v, d)
    va -= np.einsum("ij,ij->i", a, d)[None, :]
    t = va / l2[None, :]
    inv_len = 1.0 / np.sqrt(l2)[None, :]
    overshoot = np.maximum(-va, 0.0) * inv_len + np.maximum(va - l2[None, :], 0.0) * inv_len
    np.clip(t, 0.0, 1.0, out=t)
    dist = _dot3(v, -2.0 * a)
    dist += np.einsum("ij,ij->i", v, v)[:, None]
    dist += np.einsum("ij,ij->i", a, a)[None, :]
    va *= 2.0
    va -= t * l2[None, :]
    va *= t
    dist -= va
    np.maximum(dist, 0.0, out=dist)
    np.sqrt(dist, out=dist)
    dist *= 1.0 + 1e-7 * overshoot / np.maximum(dist, 1e-300)
    if nrm is None:
        return dist, None
    ray = _dot3(nrm, d)
    ray *= t
    ray += _dot3(nrm, a)
    ray -= np.einsum("ij,ij->i", v, nrm)[:, None]
    return dist, ray


def _ref_inward(dist, ray, cosine):
    dist = dist.copy()
    outward = ray > -cosine * dist
    none = outward.all(axis=1)
    if none.any():
        outward[none] = ray[none] > 0.0
        outward[outward.all(axis=1)] = False
    dist[outward] = np.inf
    return dist


def _ref_edges(f, n):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e[:, 0] * n + e[:, 1])


def _ref_label_patches(labels, topology):
    e = topology.edges
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    keep = (la == lb) & (la != 0)
    n = len(labels)
    g = sp.coo_matrix((np.ones(int(keep.sum()), np.int8), (e[keep, 0], e[keep, 1])), shape=(n, n))
    count, comp = connected_components(g, directed=False)
    comp = comp.astype(np.int64)
    comp[labels == 0] = -1
    return count, comp


def _ref_face_labels(labels, faces):
    l0, l1, l2 = labels[faces[:, 0]], labels[faces[:, 1]], labels[faces[:, 2]]
    return np.where((l0 == l1) | (l0 == l2), l0, np.where(l1 == l2, l1, 0))


def _ref_relabel(labels, topology, *, allowed=None, n_labels=N_PARTS + 1, max_rounds=10_000):
    lab = labels.copy()
    faces = topology.faces
    n = len(lab)
    un = lab == 0
    if not un.any():
        return lab
    e = topology.edges
    keep = un[e[:, 0]] & un[e[:, 1]]
    _, upatch = connected_components(sp.coo_matrix((np.ones(int(keep.sum()), np.int8), (e[keep, 0], e[keep, 1])),
                                                   shape=(n, n)), directed=False)
    for _ in range(max_rounds):
        un = lab == 0
        if not un.any():
            break
        idx = np.flatnonzero(un & (topology.adjacency @ (~un).astype(np.float32) > 0))
        if not len(idx):
            break
        inc = topology.incidence[idx]
        row = np.repeat(np.arange(len(idx)), np.diff(inc.indptr))
        fl = _ref_face_labels(lab, faces[inc.indices])
        keep = fl > 0
        counts1 = np.bincount(row[keep] * n_labels + fl[keep], minlength=len(idx) * n_labels)
        counts1 = counts1.reshape(len(idx), n_labels).astype(np.float32)
        adj = topology.adjacency[idx]
        row = np.repeat(np.arange(len(idx)), np.diff(adj.indptr))
        nl = lab[adj.indices]
        keep = nl > 0
        counts2 = np.bincount(row[keep] * n_labels + nl[keep], minlength=len(idx) * n_labels)
        counts2 = counts2.reshape(len(idx), n_labels).astype(np.float32)
        if allowed is not None:
            counts1 *= allowed[idx]
            counts2 *= allowed[idx]
        counts1[:, 0] = counts2[:, 0] = 0
        has1 = counts1.max(axis=1) > 0
        has2 = counts2.max(axis=1) > 0
        patch_has1 = np.bincount(upatch[idx], weights=has1, minlength=upatch.max() + 1) > 0
        use2 = ~has1 & has2 & ~patch_has1[upatch[idx]]
        new = np.zeros(len(idx), np.int64)
        new[has1] = counts1[has1].argmax(axis=1)
        new[use2] = counts2[use2].argmax(axis=1)
        moved = new > 0
        if not moved.any():
            use2 = ~has1 & has2
            new[use2] = counts2[use2].argmax(axis=1)
            moved = new > 0
            if not moved.any():
                break
        lab[idx[moved]] = new[moved]
    return lab


def _ref_topology_arrays(v, f):
    n = len(v)
    key = _ref_edges(f, n)
    e = np.stack([key // n, key % n], axis=1)
    rows, cols = np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]]
    order = np.argsort(rows, kind="stable")
    adj = (cols[order], np.searchsorted(rows[order], np.arange(n + 1)))
    fo = np.argsort(f.ravel(), kind="stable")
    inc = (fo // 3, np.searchsorted(f.ravel()[fo], np.arange(n + 1)))
    return e, adj, inc


# -- fixtures --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(3, motion="walk", frames=40, vertices=4000)


@pytest.fixture(scope="module")
def fused_frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(24, motion="touch", frames=40, vertices=3000)


def _perturbed(skel: Skeleton, seed: int, scale: float = 0.03) -> Skeleton:
    rng = np.random.default_rng(seed)
    return Skeleton(skel.joints + rng.normal(scale=scale * skel.height(), size=skel.joints.shape))


# -- kernels against references ------------------------------------------------------------------------
def test_stable_argsort_equals_numpys_stable_argsort():
    rng = np.random.default_rng(0)
    for x in (rng.integers(0, 7, 5000), rng.integers(0, 10 ** 6, 3001), np.zeros(10, np.int64), np.arange(5)[::-1]):
        assert np.array_equal(K.stable_argsort(x), np.argsort(x, kind="stable"))
    x = rng.integers(-5, 5, 100)                                   # negative values: numpy's own sort
    assert np.array_equal(K.stable_argsort(x), np.argsort(x, kind="stable"))
    assert len(K.stable_argsort(np.zeros(0, np.int64))) == 0


def test_row_uniqueness_helpers_equal_np_unique_axis0(frame):
    f = frame.faces
    n = len(frame.vertices)
    edges = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges = np.vstack([edges, edges[:7]])                       # a few edges used 3 and 4 times
    assert np.array_equal(K.unique_row_counts(edges, n), np.unique(edges, axis=0, return_counts=True)[1])
    faces = np.sort(np.vstack([f, f[[3, 3, 9]], f[:2, ::-1]]), axis=1)   # duplicated faces
    assert np.array_equal(K.first_row_occurrences(faces, n), np.sort(np.unique(faces, axis=0, return_index=True)[1]))
    huge = np.array([[0, 3 * 10 ** 9], [1, 2], [0, 3 * 10 ** 9]])   # keys would overflow: np.unique's answer
    assert np.array_equal(K.unique_row_counts(huge, 4 * 10 ** 9), [2, 1])
    assert np.array_equal(K.first_row_occurrences(huge, 4 * 10 ** 9), [0, 1])


def test_mesh_topology_is_unchanged(frame):
    v, f = frame.vertices, frame.faces
    f2 = np.vstack([f, [[0, 0, 1]], f[:5]])                      # a degenerate face and repeated faces
    for faces in (f, f2):
        topo = S.mesh_topology(v, faces)
        e, (ai, ap), (ii, ip) = _ref_topology_arrays(v, faces)
        assert np.array_equal(K.unique_edge_keys(faces, len(v)), _ref_edges(faces, len(v)))
        assert np.array_equal(topo.edges, e)
        assert np.array_equal(topo.adjacency.indices, ai) and np.array_equal(topo.adjacency.indptr, ap)
        assert np.array_equal(topo.incidence.indices, ii) and np.array_equal(topo.incidence.indptr, ip)


@pytest.mark.parametrize("block", [1, 257, 4096])
def test_bone_distance_terms_are_bit_identical(frame, block):
    v, j = frame.vertices, _perturbed(frame.skeleton, 1).joints
    topo = S.mesh_topology(v, frame.faces)
    a, b = j[_BI[:, 0]], j[_BI[:, 1]]
    d0, r0 = _ref_terms(v, a, b, topo.vertex_normals)
    d1, r1 = K.bone_distance_terms(v, a, b, topo.vertex_normals, block=block)
    assert np.array_equal(d0, d1) and np.array_equal(r0, r1)
    d2, r2 = K.bone_distance_terms(v, a, b, None, block=block)
    assert np.array_equal(d0, d2) and r2 is None


def test_vertex_bone_distances_are_bit_identical_for_every_cone(frame):
    v = frame.vertices
    topo = S.mesh_topology(v, frame.faces)
    rng = np.random.default_rng(2)
    bad = rng.normal(size=v.shape)                      # random normals: rows with no bone in the cone
    bad /= np.linalg.norm(bad, axis=1, keepdims=True)
    for seed in (0, 1):
        sk = _perturbed(frame.skeleton, seed)
        j = sk.joints
        a, b = j[_BI[:, 0]], j[_BI[:, 1]]
        assert np.array_equal(S.vertex_bone_distances(v, sk, inward_rays=False), _ref_terms(v, a, b)[0])
        for normals in (topo.vertex_normals, bad, -topo.vertex_normals):
            dist, ray = _ref_terms(v, a, b, normals)
            for cosine in (0.0, 0.35, 0.65, 0.99):
                got = S.vertex_bone_distances(v, sk, vertex_normals=normals, inward_cosine=cosine)
                assert np.array_equal(got, _ref_inward(dist, ray, cosine))
                assert got.flags.writeable
        pd = S.part_distances(S.vertex_bone_distances(v, sk, vertex_normals=topo.vertex_normals))
        ref = np.minimum.reduceat(_ref_inward(*_ref_terms(v, a, b, topo.vertex_normals), 0.65),
                                  np.flatnonzero(np.r_[True, np.diff(S._BONE_PART) != 0]), axis=1)
        assert np.array_equal(pd, ref)


def test_label_patches_equal_reference_and_cache_is_safe(frame):
    topo = S.mesh_topology(frame.vertices, frame.faces)
    rng = np.random.default_rng(3)
    labels = [frame.labels.astype(np.int64), rng.integers(0, 4, len(frame.vertices)),
              np.where(rng.random(len(frame.vertices)) < 0.3, 0, frame.labels).astype(np.int64)]
    for lab in labels:
        c0, p0 = _ref_label_patches(lab, topo)
        c1, p1 = S.label_patches(lab, topo)
        assert c0 == c1 and np.array_equal(p0, p1)
        p1[:] = 99                                                       # the caller's copy, not the cache's
        c2, p2 = S.label_patches(lab, topo)
        assert c2 == c0 and np.array_equal(p2, p0)
    lab = labels[0].copy()
    S.label_patches(lab, topo)
    lab[: len(lab) // 2] = 1                                            # changed in place: recomputed
    assert np.array_equal(S.label_patches(lab, topo)[1], _ref_label_patches(lab, topo)[1])


def test_relabel_from_neighbours_equals_reference(frame, fused_frame):
    for fr in (frame, fused_frame):
        topo = S.mesh_topology(fr.vertices, fr.faces)
        rng = np.random.default_rng(4)
        truth = fr.labels.astype(np.int64)
        truth[truth == 0] = 1
        sub = S.SUBPART_OF_PART_ID[truth]
        allowed = (S.SUBPART_OF_PART_ID[None, :] == sub[:, None])
        allowed[:, 0] = False
        seeds = rng.choice(len(truth), 30, replace=False)
        holes = np.zeros(len(truth), bool)
        holes[seeds] = True
        for _ in range(4):                                              # grow the holes into patches
            holes |= (topo.adjacency @ holes.astype(np.float32)) > 0
        scattered = rng.random(len(truth)) < 0.2
        for mask in (holes, scattered, holes | scattered):
            lab = np.where(mask, 0, truth)
            assert np.array_equal(S.relabel_from_neighbours(lab, topo), _ref_relabel(lab, topo))
            assert np.array_equal(S.relabel_from_neighbours(lab, topo, allowed=allowed),
                                  _ref_relabel(lab, topo, allowed=allowed))
            slab = np.where(mask, 0, sub)
            assert np.array_equal(S.relabel_from_neighbours(slab, topo, n_labels=7), _ref_relabel(slab, topo, n_labels=7))
            assert np.array_equal(S.relabel_from_neighbours(lab, topo, max_rounds=2), _ref_relabel(lab, topo, max_rounds=2))
    assert np.array_equal(S.relabel_from_neighbours(truth, topo), truth)          # nothing to relabel


def test_min_over_column_groups_equals_reduceat():
    rng = np.random.default_rng(5)
    x = rng.random((500, 19))
    x[rng.random(x.shape) < 0.1] = np.inf
    starts = np.flatnonzero(np.r_[True, np.diff(S._BONE_PART) != 0])
    for arr in (x, np.asfortranarray(x)):
        assert np.array_equal(K.min_over_column_groups(arr, starts), np.minimum.reduceat(arr, starts, axis=1))


# -- end to end: same labels and skeletons with the kernels and with the references ------------------
def _swap(m):
    m.setattr(K, "cached_bone_distance_terms", lambda v, a, b, nrm, cache=None: _ref_terms(v, a, b, nrm))
    m.setattr(K, "apply_inward_rays", _ref_inward)
    m.setattr(K, "min_over_column_groups", lambda values, starts: np.minimum.reduceat(values, np.asarray(starts), axis=1))
    m.setattr(K, "label_patches", _ref_label_patches)
    m.setattr(K, "relabel_from_neighbours", _ref_relabel)
    for module in (K, T, R):
        m.setattr(module, "stable_argsort", lambda x: np.argsort(x, kind="stable"))
    m.setattr(T, "unique_edge_keys", lambda faces, n, return_counts=False: _ref_edges(faces, n))
    m.setattr(K, "cached_kdtree", lambda points, cache=None: cKDTree(points))


def _segment_cases(frame, fused_frame):
    out = []
    for fr in (frame, fused_frame):
        topo = S.mesh_topology(fr.vertices, fr.faces)
        for seed in (None, 7):
            sk = fr.skeleton if seed is None else _perturbed(fr.skeleton, seed)
            for kw in (dict(), dict(inward_cosine=0.35), dict(hierarchy=False), dict(intersections=False),
                       dict(inward_rays=False, filtering=False)):
                out.append((fr, topo, sk, kw))
    return out


def _segment_all(cases):
    return [S.segment_by_skeleton(fr.vertices, fr.faces, sk, topology=topo, **kw) for fr, topo, sk, kw in cases]


def test_segmentation_is_identical_with_the_reference_code(frame, fused_frame, monkeypatch):
    cases = _segment_cases(frame, fused_frame)
    fast = _segment_all(cases)
    with monkeypatch.context() as m:
        _swap(m)
        slow = _segment_all(cases)
    for a, b in zip(fast, slow):
        assert np.array_equal(a.labels, b.labels)
        assert a.fused_regions == b.fused_regions and a.restored_parts == b.restored_parts
        assert np.array_equal(a.part_areas, b.part_areas) and a.n_relabelled == b.n_relabelled


def test_recursion_is_identical_with_the_reference_code(frame, monkeypatch):
    from meshlab_filters.synthetic import generate_frame

    nxt = generate_frame(5, motion="walk", frames=40, vertices=4000)

    def run():
        topo1 = S.mesh_topology(frame.vertices, frame.faces)
        seg1 = S.segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, topology=topo1)
        ref = realignment_reference(frame.vertices, seg1.labels, frame.skeleton, vertex_areas=topo1.vertex_areas)
        topo = S.mesh_topology(nxt.vertices, nxt.faces)
        return track_frame(nxt.vertices, nxt.faces, frame.skeleton, reference=ref, previous=frame.skeleton,
                           topology=topo, max_iterations=3, tolerance=0.0)

    fast = run()
    with monkeypatch.context() as m:
        _swap(m)
        slow = run()
    assert np.array_equal(fast.segmentation.labels, slow.segmentation.labels)
    assert np.array_equal(fast.skeleton.joints, slow.skeleton.joints)
    assert fast.moves == slow.moves
