"""The shared array geometry: known answers and invariants."""
import numpy as np
import pytest

from meshlab_filters.model.geometry import (best_rigid_transform, best_rotation, face_areas, point_segment_distance,
                                            rotation_angle_degrees, rotation_between, vertex_areas, vertex_normals)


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


def test_rotation_between_equal_and_nearly_opposite_directions():
    assert np.array_equal(rotation_between([1, 2, 3], [2, 4, 6]), np.eye(3))
    a = np.array([0.0, 0.0, 1.0])
    b = np.array([1e-6, 0.0, -1.0])                 # within the half-turn threshold
    R = rotation_between(a, b)
    assert np.allclose(R @ a, -a, atol=1e-5) and np.isclose(np.linalg.det(R), 1)


def test_rotation_angle_at_every_scale_of_angle():
    from scipy.spatial.transform import Rotation

    axis = np.array([0.3, 0.5, -0.8]) / np.linalg.norm([0.3, 0.5, -0.8])
    for deg in (0.0, 1e-9, 1e-7, 0.01, 1.0, 45.0, 90.0, 179.9, 179.9999, 180.0):
        R = Rotation.from_rotvec(np.radians(deg) * axis).as_matrix()
        assert rotation_angle_degrees(R) == pytest.approx(deg, rel=1e-9, abs=1e-12)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(30) * axis).as_matrix()
    assert rotation_angle_degrees(T) == pytest.approx(30.0)            # the block of a transform
    stack = Rotation.from_rotvec(np.radians([[10, 0, 0], [0, 20, 0], [0, 0, 170]])).as_matrix()
    assert np.allclose(rotation_angle_degrees(stack), [10, 20, 170])
    assert isinstance(rotation_angle_degrees(np.eye(3)), float)


def test_best_rotation_fits_vectors_without_centring():
    rng = np.random.default_rng(3)
    R0 = rotation_between([1, 0, 0], [0.2, -0.7, 0.6])
    P = rng.normal(size=(5, 3))
    assert np.allclose(best_rotation(P, P @ R0.T), R0)
    Q = P @ R0.T + 5.0                              # a translation is not removed: another rotation
    assert not np.allclose(best_rotation(P, Q), R0)
    M = np.diag([1.0, 1.0, -1.0])                   # a mirror: the nearest proper rotation
    R = best_rotation(P, P @ M.T)
    assert np.isclose(np.linalg.det(R), 1.0)
    R, t = best_rigid_transform(P, P, np.zeros(5))   # no weight: the identity
    assert np.array_equal(R, np.eye(3)) and np.array_equal(t, np.zeros(3))
