"""The shared array geometry: known answers and invariants."""
import numpy as np

from meshlab_filters.geometry import (best_rigid_transform, face_areas, point_segment_distance, rotation_between,
                                      vertex_areas, vertex_normals)


def _octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return v, f


def test_areas_and_normals_of_an_octahedron():
    v, f = _octahedron()
    assert np.allclose(face_areas(v, f), np.sqrt(3) / 2)
    assert np.isclose(vertex_areas(v, f).sum(), 4 * np.sqrt(3))
    n = vertex_normals(v, f)
    assert np.allclose(n, v)                       # outward, unit, along the vertex by symmetry
    lonely = vertex_normals(np.vstack([v, [[5, 5, 5]]]), f)
    assert np.array_equal(lonely[-1], [0, 0, 0])   # a vertex in no face


def test_point_segment_distance_inside_beyond_and_degenerate():
    a, b = np.zeros(3), np.array([2.0, 0, 0])
    p = np.array([[1, 1, 0], [3, 0, 0], [-1, 0, 1]], float)
    assert np.allclose(point_segment_distance(p, a, b), [1, 1, np.sqrt(2)])
    assert np.allclose(point_segment_distance(p, a, a), np.linalg.norm(p, axis=1))


def test_rotation_between_directions_including_opposite():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x, y = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(x, y)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
        assert np.allclose(R @ (x / np.linalg.norm(x)), y / np.linalg.norm(y))
    R = rotation_between([0, 0, 1], [0, 0, -1])
    assert np.allclose(R @ [0, 0, 1], [0, 0, -1]) and np.isclose(np.linalg.det(R), 1)


def test_best_rigid_transform_recovers_a_known_motion():
    rng = np.random.default_rng(2)
    P = rng.normal(size=(30, 3))
    R0 = rotation_between([1, 0, 0], [0.3, 0.9, -0.2])
    t0 = np.array([0.5, -1.0, 2.0])
    R, t = best_rigid_transform(P, P @ R0.T + t0)
    assert np.allclose(R, R0) and np.allclose(t, t0)
    w = np.r_[np.ones(20), np.zeros(10)]
    Q = P @ R0.T + t0
    Q[20:] += 10.0                                  # outliers with zero weight do not count
    R, t = best_rigid_transform(P, Q, w)
    assert np.allclose(R, R0) and np.allclose(t, t0)
