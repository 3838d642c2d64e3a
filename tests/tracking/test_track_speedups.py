"""The speed-ups of ``track``'s per-frame stages (issue 15) give the same bits as the code they replace.

Each ``_ref_*`` function is the straightforward code before the follow-up; results are compared with
``np.array_equal`` (not ``allclose``): the golden pipeline guard must not move. End to end, a frame's
confidence and limb recovery are computed with the fast helpers and with the references swapped in.
Run time: about 3 s.
"""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.model import geometry as G
from meshlab_filters.model.geometry import point_segment_distance, point_segment_distances
from meshlab_filters.model.topology import mesh_topology
from meshlab_filters.preprocessing import check_frame as C
from meshlab_filters.segmentation import segment_by_skeleton as S
from meshlab_filters.tracking import confidence as CF
from meshlab_filters.tracking import find_limbs_from_extremities as FL


# -- references (the code before the follow-up) ----------------------------------------------------------
def _ref_distances(points, starts, ends):
    return np.stack([point_segment_distance(points, starts[b], ends[b]) for b in range(len(starts))], axis=1)


def _ref_neighbour_max(values, adjacency, rings):
    indptr, idx = adjacency.indptr, adjacency.indices
    has = np.diff(indptr) > 0
    starts = indptr[:-1][has]
    out = values.copy()
    for _ in range(rings):
        red = np.maximum.reduceat(out[idx], starts) if len(idx) else np.zeros(0)
        nxt = out.copy()
        nxt[has] = np.maximum(out[has], red)
        if np.array_equal(nxt, out):
            break
        out = nxt
    return out


def _ref_explained(points, skeleton, *, cap):
    a, b, _ = skeleton.bone_segments()
    d = np.full(len(points), np.inf)
    for i in range(len(a)):
        d = np.minimum(d, point_segment_distance(points, a[i], b[i]))
    return float(np.minimum(d, cap).mean())


@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(3, motion="walk", frames=40, vertices=4000)


# -- helpers against references --------------------------------------------------------------------------
@pytest.mark.parametrize("n", [1, 2, 17, 3001])
def test_point_segment_distances_are_the_stacked_columns_bit_for_bit(n):
    rng = np.random.default_rng(n)
    P = rng.normal(size=(n, 3)) * 0.7
    A, B = rng.normal(size=(19, 3)), rng.normal(size=(19, 3))
    B[4] = A[4]                                   # a zero-length segment is its start point
    got = point_segment_distances(P, A, B)
    assert got.shape == (n, 19)
    assert np.array_equal(got, _ref_distances(P, A, B))
    assert np.allclose(got[:, 4], np.linalg.norm(P - A[4], axis=1))
    assert point_segment_distances(np.zeros((0, 3)), A, B).shape == (0, 19)


def test_point_segment_distances_known_values():
    p = np.array([[0.0, 1, 0], [2, 0, 0], [-1, -1, 0]])
    d = point_segment_distances(p, [[0.0, 0, 0]], [[1.0, 0, 0]])
    assert np.allclose(d[:, 0], [1, 1, np.sqrt(2)])


def test_sorted_rows_and_edges_of_check_frame_equal_np_sort():
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 30, size=(5000, 3))
    assert np.array_equal(C._sorted_rows3(rows), np.sort(rows, axis=1))


def test_smallest_equals_stable_argsort_prefix():
    rng = np.random.default_rng(2)
    for i in range(100):
        x = rng.integers(0, 15, size=300).astype(float) if i % 2 else rng.normal(size=300)
        if i % 7 == 0:
            x[rng.integers(0, 300, 5)] = np.nan
        k = int(rng.integers(1, 40))
        assert np.array_equal(FL._smallest(x, k), np.argsort(x, kind="stable")[:k])


def test_neighbour_max_equals_reference(frame):
    topo = mesh_topology(frame.vertices, frame.faces)
    d = np.random.default_rng(3).random(len(frame.vertices))
    for rings in (1, 4, 30):
        assert np.array_equal(FL._neighbour_max(d, topo.adjacency, rings), _ref_neighbour_max(d, topo.adjacency, rings))


def test_explained_distance_equals_reference(frame):
    sk = frame.skeleton
    pts = frame.vertices[::3]
    for cap in (0.01, 0.1, np.inf):
        assert FL.explained_distance(pts, sk, cap=cap) == _ref_explained(pts, sk, cap=cap)


# -- end to end ------------------------------------------------------------------------------------------
def test_confidence_and_recovery_identical_with_reference_code(frame, monkeypatch):
    v, f, sk = frame.vertices, frame.faces, frame.skeleton
    moved = sk.copy()
    moved.joints[moved.joints[:, 0] > np.median(moved.joints[:, 0])] += 0.05 * sk.height()

    def run():
        topo = mesh_topology(v, f)
        labels = S.segment_by_skeleton(v, f, sk, topology=topo).labels
        conf = CF.part_confidence(v, f, labels, sk, previous=moved, topology=topo)
        got = FL.recover_limbs(v, moved, topo, lengths=sk.bone_lengths())
        return labels, conf.confidence, conf.measures, got[0].joints, got[1]

    fast = run()
    monkeypatch.setattr(CF, "point_segment_distances", _ref_distances)
    monkeypatch.setattr(FL, "_neighbour_max", _ref_neighbour_max)
    monkeypatch.setattr(FL, "_smallest", lambda x, k: np.argsort(x, kind="stable")[:k])
    monkeypatch.setattr(FL, "explained_distance", _ref_explained)
    monkeypatch.setattr(G, "point_segment_distances", _ref_distances)
    slow = run()
    assert np.array_equal(fast[0], slow[0])
    assert fast[1] == slow[1]
    assert fast[2] == slow[2]
    assert np.array_equal(fast[3], slow[3]) and fast[4] == slow[4]


def test_repeated_segmentation_is_answered_from_the_frame_cache_and_is_a_copy(frame):
    v, f, sk = frame.vertices, frame.faces, frame.skeleton
    topo = mesh_topology(v, f)
    first = S.segment_by_skeleton(v, f, sk, topology=topo)
    again = S.segment_by_skeleton(v, f, sk, topology=topo)
    assert np.array_equal(first.labels, again.labels) and again.labels is not first.labels
    again.labels[:] = 0                                   # the caller's copy: the cache is not touched
    third = S.segment_by_skeleton(v, f, sk, topology=topo)
    assert np.array_equal(third.labels, first.labels)
    # other options, fused regions or skeleton: computed, and equal to a fresh topology's answer
    other = sk.copy()
    other.joints[5] += 0.02
    for kw in ({"inward_cosine": 0.2}, {"fused_regions": [("l_arm", "torso")]}):
        a = S.segment_by_skeleton(v, f, sk, topology=topo, **kw)
        b = S.segment_by_skeleton(v, f, sk, topology=mesh_topology(v, f), **kw)
        assert np.array_equal(a.labels, b.labels) and a.fused_regions == b.fused_regions
    a = S.segment_by_skeleton(v, f, other, topology=topo)
    b = S.segment_by_skeleton(v, f, other, topology=mesh_topology(v, f))
    assert np.array_equal(a.labels, b.labels)


def test_dijkstra_on_the_symmetric_edge_graph_runs_directed_with_the_same_bits(frame):
    from scipy.sparse.csgraph import dijkstra

    from meshlab_filters.model.geodesic import GeodesicSolver

    topo = mesh_topology(frame.vertices, frame.faces)
    g = FL._edge_graph(frame.vertices, topo)
    assert (g != g.T).nnz == 0
    for kw in ({"indices": [0, 50, 900], "limit": 0.5}, {"indices": [3, 4, 5], "min_only": True}, {"indices": 17}):
        assert np.array_equal(dijkstra(g, directed=True, **kw), dijkstra(g, directed=False, **kw))
    solver = GeodesicSolver(frame.vertices, frame.faces)
    assert solver._directed
    assert np.array_equal(solver.compute_distance_per_source([1, 2]), dijkstra(solver.graph, directed=False, indices=[1, 2]))
    # edges listed twice (both directions): summed weights, the undirected search kept
    e = topo.edges
    twice = GeodesicSolver(frame.vertices, edges=np.vstack([e, e[:, ::-1], e[:7]]))
    assert np.array_equal(twice.compute_distance(0), dijkstra(twice.graph, directed=False, indices=0))


def test_face_cross_products_and_topology_areas_normals_equal_np_cross(frame):
    v, f = frame.vertices, frame.faces
    ref = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.array_equal(G.face_cross_products(v, f), ref)
    assert np.array_equal(G.face_areas(v, f), 0.5 * np.linalg.norm(ref, axis=1))
    topo = mesh_topology(v, f)
    assert np.array_equal(topo.face_areas, 0.5 * np.linalg.norm(ref, axis=1))
    vn = np.stack([np.bincount(f.ravel(), weights=np.repeat(ref[:, k], 3), minlength=len(v)) for k in range(3)], axis=1)
    norm = np.linalg.norm(vn, axis=1)
    vn[norm > 0] /= norm[norm > 0, None]
    assert np.array_equal(topo.vertex_normals, vn)
    assert G.face_cross_products(np.zeros((3, 3)), np.zeros((0, 3), np.int64)).shape == (0, 3)


def test_segment_fused_regions_equals_the_segmentations_fused_regions():
    from meshlab_filters.synthetic import generate_frame

    touch = generate_frame(24, motion="touch", frames=40, vertices=3000)
    walk = generate_frame(3, motion="walk", frames=40, vertices=3000)
    seen = set()
    for fr in (touch, walk):
        for seed in range(3):
            sk = fr.skeleton.copy()
            sk.joints += np.random.default_rng(seed).normal(scale=0.02 * sk.height(), size=sk.joints.shape)
            for kw in ({}, {"inward_cosine": -0.3}, {"fused_regions": [("l_arm", "r_leg")]}, {"filtering": False},
                       {"hierarchy": False}, {"intersections": False}):
                want = S.segment_by_skeleton(fr.vertices, fr.faces, sk, topology=mesh_topology(fr.vertices, fr.faces),
                                             **kw).fused_regions
                got = S.segment_fused_regions(fr.vertices, fr.faces, sk, **kw)
                assert got == want, (kw, got, want)
                seen.add(bool(want))
    assert seen == {True, False}          # both fused and unfused frames were compared
    with pytest.raises(Exception, match="unknown subpart"):
        S.segment_fused_regions(walk.vertices, walk.faces, walk.skeleton, fused_regions=[("l_arm", "tail")])
