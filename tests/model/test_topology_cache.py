"""MeshTopology (meshlab_filters.model.topology) and its cache: per topology, dropped with it, same bits."""
from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest

from meshlab_filters.model.body_model import BONE_JOINT_INDICES
from meshlab_filters.model.topology import MeshTopology, TopologyCache, mesh_topology, unique_edge_keys, unique_edges
from meshlab_filters.segmentation import _kernels as K
from meshlab_filters.segmentation.segment_by_skeleton import segment_by_skeleton, vertex_bone_distances

_BI = np.array(BONE_JOINT_INDICES)


@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(3, motion="walk", frames=40, vertices=4000)


def _bones(skeleton):
    j = skeleton.joints
    return j[_BI[:, 0]], j[_BI[:, 1]]


# -- the cache itself ------------------------------------------------------------------------------
def test_cache_matches_same_inputs_by_identity_and_equal_inputs_by_value():
    c = TopologyCache()
    big, small = np.zeros((100, 3)), np.arange(6.0)
    assert c.get("x", same=(big,), equal=(small,)) is None
    value = c.put("x", np.ones(4), same=(big,), equal=(small,))
    assert c.get("x", same=(big,), equal=(small,)) is value
    assert c.get("x", same=(big,), equal=(small.copy(),)) is value         # equal by value
    assert c.get("x", same=(big.copy(),), equal=(small,)) is None          # another array object
    small[0] = 9.0                                                          # changed in place: a copy was kept
    assert c.get("x", same=(big,), equal=(small,)) is None
    assert c.get("x", same=(big,), equal=(np.arange(5.0),)) is None        # other shape
    assert c.get("x", same=(big,), equal=(None,)) is None
    c.put("x", 1, same=(None,))                                             # one entry per name
    assert c.get("x", same=(None,)) == 1 and len(c) == 1 and "x" in c
    c.clear()
    assert len(c) == 0 and c.get("x", same=(None,)) is None


def test_cache_repr_and_size():
    c = TopologyCache()
    assert "empty" in repr(c) and c.nbytes == 0
    c.put("a", (np.zeros(1000), None), equal=(np.zeros(10),))
    assert c.nbytes == 8000 + 80 and c.names == ("a",)
    assert "1 entries (a)" in repr(c)


# -- on a frame ------------------------------------------------------------------------------------
def test_topology_has_its_own_empty_cache(frame):
    t1 = mesh_topology(frame.vertices, frame.faces)
    t2 = mesh_topology(frame.vertices, frame.faces)
    assert isinstance(t1, MeshTopology) and isinstance(t1.cache, TopologyCache)
    assert len(t1.cache) == 0 and t1.cache is not t2.cache
    segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, topology=t1)
    assert {"bone_distance_terms", "label_patches", "sorted_edges"} <= set(t1.cache.names)
    assert len(t2.cache) == 0
    assert "cache" not in repr(t1)


def test_distance_terms_are_kept_on_the_topology(frame):
    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    nrm = topo.vertex_normals
    a, b = _bones(frame.skeleton)
    d1, r1 = K.cached_bone_distance_terms(v, a, b, nrm, cache=topo.cache)
    assert K.cached_bone_distance_terms(v, a, b, nrm, cache=topo.cache)[0] is d1        # same inputs: kept
    assert K.cached_bone_distance_terms(v, a.copy(), b.copy(), nrm, cache=topo.cache)[0] is d1   # bones by value
    d0, r0 = K.cached_bone_distance_terms(v, a, b, None, cache=topo.cache)
    assert d0 is d1 and r0 is None                    # plain distances from the entry with normals
    with pytest.raises(ValueError):
        d1[0, 0] = 0.0                                # shared: read-only
    a2 = a.copy()
    a2[3] += 0.02                                     # one bone moved: recomputed
    d2, _ = K.cached_bone_distance_terms(v, a2, b, nrm, cache=topo.cache)
    assert d2 is not d1 and np.array_equal(d2, K.bone_distance_terms(v, a2, b, nrm)[0])
    d3, r3 = K.cached_bone_distance_terms(v, a2, b, -nrm, cache=topo.cache)     # other normals: recomputed
    assert np.array_equal(r3, K.bone_distance_terms(v, a2, b, -nrm)[1])
    d4, _ = K.cached_bone_distance_terms(v.copy(), a2, b, None, cache=topo.cache)   # another vertex array
    assert d4 is not d3 and np.array_equal(d4, d3)
    assert K.cached_bone_distance_terms(v, a, b, nrm)[0] is not d1                  # no cache: nothing kept


def test_vertex_bone_distances_with_and_without_the_topology_are_equal(frame):
    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    for kw in (dict(vertex_normals=topo.vertex_normals), dict(inward_rays=False),
               dict(vertex_normals=topo.vertex_normals, inward_cosine=0.35)):
        with_cache = vertex_bone_distances(v, frame.skeleton, topology=topo, **kw)
        again = vertex_bone_distances(v, frame.skeleton, topology=topo, **kw)
        assert np.array_equal(with_cache, vertex_bone_distances(v, frame.skeleton, **kw))
        assert np.array_equal(with_cache, again) and with_cache.flags.writeable


def test_the_cache_is_dropped_with_the_topology(frame):
    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    dist, _ = K.cached_bone_distance_terms(v, *_bones(frame.skeleton), topo.vertex_normals, cache=topo.cache)
    alive = weakref.ref(dist)
    del dist, topo
    gc.collect()
    assert alive() is None


def test_large_meshes_are_not_cached(frame, monkeypatch):
    monkeypatch.setattr(K, "CACHE_MAX_VERTICES", 10)
    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    K.cached_bone_distance_terms(v, *_bones(frame.skeleton), None, cache=topo.cache)
    K.cached_kdtree(v, cache=topo.cache)
    assert "bone_distance_terms" not in topo.cache and "kdtree" not in topo.cache


def test_kdtree_is_kept_for_the_same_vertex_array(frame):
    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    t1 = K.cached_kdtree(v, cache=topo.cache)
    assert K.cached_kdtree(v, cache=topo.cache) is t1
    t2 = K.cached_kdtree(v + 1.0, cache=topo.cache)
    assert t2 is not t1 and np.array_equal(t2.data, v + 1.0)
    assert K.cached_kdtree(v) is not K.cached_kdtree(v)                 # no cache: a new tree


def test_realignment_with_the_topology_is_identical_and_builds_one_tree(frame):
    from meshlab_filters.skeleton.realign_to_segmentation import realign_skeleton, realignment_reference

    v = np.ascontiguousarray(frame.vertices, np.float64)
    topo = mesh_topology(v, frame.faces)
    seg = segment_by_skeleton(v, frame.faces, frame.skeleton, topology=topo)
    ref = realignment_reference(v, seg.labels, frame.skeleton, vertex_areas=topo.vertex_areas)
    kw = dict(reference=ref, vertex_areas=topo.vertex_areas, rigid_head=True)
    a = realign_skeleton(v, seg.labels, frame.skeleton, topology=topo, **kw)
    tree = topo.cache.get("kdtree", same=(v,))
    b = realign_skeleton(v, seg.labels, frame.skeleton, topology=topo, **kw)
    c = realign_skeleton(v, seg.labels, frame.skeleton, **kw)
    assert tree is not None and topo.cache.get("kdtree", same=(v,)) is tree
    assert np.array_equal(a.skeleton.joints, b.skeleton.joints) and np.array_equal(a.skeleton.joints, c.skeleton.joints)


def test_segmentation_reusing_a_topology_is_bit_identical(frame):
    v = np.ascontiguousarray(frame.vertices, np.float64)
    reused = mesh_topology(v, frame.faces)
    for kw in (dict(), dict(inward_cosine=0.35), dict(hierarchy=False)):
        first = segment_by_skeleton(v, frame.faces, frame.skeleton, topology=reused, **kw)
        second = segment_by_skeleton(v, frame.faces, frame.skeleton, topology=reused, **kw)
        fresh = segment_by_skeleton(v, frame.faces, frame.skeleton, topology=mesh_topology(v, frame.faces), **kw)
        for r in (second, fresh):
            assert np.array_equal(first.labels, r.labels) and np.array_equal(first.part_areas, r.part_areas)


def test_no_module_global_cache_is_left():
    for name in ("_LAST_TERMS", "_LAST_TREE", "_LAST_PATCHES", "_EDGES", "clear_caches"):
        assert not hasattr(K, name), name


# -- unique edges: the one implementation ---------------------------------------------------------------
def test_unique_edges_and_counts():
    f = np.array([[0, 1, 2], [2, 1, 3], [0, 0, 3], [3, 1, 2]])       # a degenerate face, a repeated face
    keys, counts = unique_edge_keys(f, 4, return_counts=True)
    e = unique_edges(f, 4)
    assert e.tolist() == [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]
    assert np.array_equal(keys, e[:, 0] * 4 + e[:, 1])
    assert counts.tolist() == [1, 1, 2, 3, 2, 2]                 # (0, 3) twice from the degenerate face
    e2, c2 = unique_edges(f, 4, return_counts=True)
    assert np.array_equal(e2, e) and np.array_equal(c2, counts)
    ref = np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    ref = ref[ref[:, 0] != ref[:, 1]]
    u, uc = np.unique(ref, axis=0, return_counts=True)
    assert np.array_equal(u, e) and np.array_equal(uc, counts)
    empty, ec = unique_edges(np.zeros((0, 3), np.int64), 0, return_counts=True)
    assert empty.shape == (0, 2) and len(ec) == 0
    assert unique_edges(f.astype(np.int32), 4).dtype == np.int64
