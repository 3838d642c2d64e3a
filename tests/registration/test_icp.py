"""Normal-weighted ICP: known rigid transforms recovered, determinism, stop criteria, bad input."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshlab_filters.registration.curvature_features import compute_curvature_features, compute_vertex_normals
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.model.geometry import best_rigid_transform, rotation_angle_degrees
from meshlab_filters.registration.icp import (ERRORS, ICPCriteria, RegistrationResult, apply_transform, make_transform,
                                          register_icp)

from conftest import precise_rotation_angle_deg, unit_sphere


def head(n=1500, seed=None):
    """A head-sized bumpy ellipsoid (nose, ears, chin), any unit; optional per-vertex jitter."""
    u, f = unit_sphere(n)
    r = np.ones(n)
    for d, a, s in [((1, 0, 0.1), 0.25, 0.01), ((0, 1, 0), 0.12, 0.01), ((0, -1, 0), 0.12, 0.01), ((0.7, 0, -0.6), 0.1, 0.03)]:
        d = np.asarray(d, float) / np.linalg.norm(d)
        r += a * np.exp(-(1 - u @ d) / s)
    if seed is not None:
        r += np.random.default_rng(seed).normal(scale=0.003, size=n)
    v = u * r[:, None] * np.array([0.09, 0.075, 0.11])
    return v, f.astype(np.int64)


def rigid(deg_zyx, t):
    return make_transform(Rotation.from_euler("zyx", deg_zyx, degrees=True).as_matrix(), t)


def features(v, f, p=20):
    n = compute_vertex_normals(v, f)
    return n, compute_curvature_features(v, f, vertex_normals=n, percentile=p).selected


def angle_error(T_est, T_true):
    return rotation_angle_degrees(T_est[:3, :3] @ T_true[:3, :3].T)


def test_best_rigid_transform_recovers_exact_transform():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(50, 3))
    T = rigid([30, -20, 45], [1, 2, 3])
    est = make_transform(*best_rigid_transform(P, apply_transform(T, P)))
    assert np.allclose(est, T, atol=1e-10)
    assert np.linalg.det(est[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("error", ERRORS)
def test_exact_copy_recovered(error):
    v, f = head(1500)
    n, sel = features(v, f)
    # plain closest-point ICP only converges from close by on this round shape
    T = rigid([9, 3, -2] if error != "point_to_point" else [1, 0.5, -0.5], [0.01, 0.003, -0.004])
    v2, n2 = apply_transform(T, v), n @ T[:3, :3].T
    res = register_icp(v[sel], n[sel], v2, n2, error=error, criteria=ICPCriteria(max_iterations=200))
    assert isinstance(res, RegistrationResult)
    assert angle_error(res.transformation, T) < 0.05
    assert np.linalg.norm(res.translation - T[:3, 3]) < 1e-3
    assert res.fitness == 1.0 and res.inlier_rmse < 1e-3


@pytest.mark.parametrize("deg", [[9, 0, 0], [15, 4, -3], [-12, -5, 6]])
def test_rotation_recovered_on_resampled_noisy_part(deg):
    """Different sampling and noise in the target, as between two frames."""
    v, f = head(1500, seed=1)
    v2, f2 = head(1700, seed=2)
    n, sel = features(v, f)
    T = rigid(deg, [0.01, -0.005, 0.002])
    n2 = compute_vertex_normals(v2, f2) @ T[:3, :3].T
    v2 = apply_transform(T, v2)
    res = register_icp(v[sel], n[sel], v2, n2)
    assert res.converged
    assert angle_error(res.transformation, T) < 1.5
    # the plain closest-point ICP stays stuck in the sliding motion of this round shape
    plain = register_icp(v[sel], n[sel], v2, n2, error="point_to_point")
    assert angle_error(plain.transformation, T) > angle_error(res.transformation, T)


def test_init_is_used():
    v, f = head(1200)
    n, sel = features(v, f)
    T = rigid([60, 0, 0], [0, 0, 0])
    v2, n2 = apply_transform(T, v), n @ T[:3, :3].T
    near = rigid([55, 0, 0], [0, 0, 0])
    res = register_icp(v[sel], n[sel], v2, n2, init=near)
    assert angle_error(res.transformation, T) < 0.05
    zero = register_icp(v[sel], n[sel], v2, n2, init=near, criteria=ICPCriteria(max_iterations=0))
    assert np.allclose(zero.transformation, near) and zero.n_iterations == 0


def test_deterministic():
    v, f = head(1500, seed=3)
    v2, f2 = head(1400, seed=4)
    n, sel = features(v, f)
    T = rigid([10, 2, 1], [0.002, 0, 0])
    n2 = compute_vertex_normals(v2, f2) @ T[:3, :3].T
    v2 = apply_transform(T, v2)
    a = register_icp(v[sel], n[sel], v2, n2)
    b = register_icp(v[sel].copy(), n[sel].copy(), v2.copy(), n2.copy())
    assert np.array_equal(a.transformation, b.transformation)
    assert a.error == b.error and a.n_iterations == b.n_iterations


def test_max_iterations_stops_exactly_there():
    v, f = head(1500, seed=5)
    n, sel = features(v, f)
    T = rigid([20, 5, 0], [0.02, 0, 0])
    v2, n2 = apply_transform(T, v), n @ T[:3, :3].T
    res = register_icp(v[sel], n[sel], v2, n2, criteria=ICPCriteria(max_iterations=3, relative_error_change=0.0))
    assert res.n_iterations == 3 and not res.converged


def test_relative_error_change_stops_when_disparity_stabilises():
    """Predict the stop from the error after i updates (runs with max_iterations = i)."""
    v, f = head(1500, seed=6)
    v2, f2 = head(1600, seed=7)
    n, sel = features(v, f)
    T = rigid([12, 3, -2], [0.004, 0.002, 0])
    n2 = compute_vertex_normals(v2, f2) @ T[:3, :3].T
    v2 = apply_transform(T, v2)
    errors = [register_icp(v[sel], n[sel], v2, n2, criteria=ICPCriteria(max_iterations=i, relative_error_change=0.0)).error
              for i in range(0, 30)]
    for r in (0.2, 0.02, 1e-3):
        expected = next(i for i in range(1, 30) if abs(errors[i - 1] - errors[i]) <= r * errors[i - 1])
        res = register_icp(v[sel], n[sel], v2, n2, criteria=ICPCriteria(max_iterations=100, relative_error_change=r))
        assert res.converged
        assert res.n_iterations == expected - 1 or res.n_iterations == expected
        # the stop is taken at the first pose whose error changed by at most r of the previous one
        assert res.error == pytest.approx(errors[res.n_iterations])
        assert abs(errors[res.n_iterations - 1] - errors[res.n_iterations]) <= r * errors[res.n_iterations - 1] or res.n_iterations == expected - 1


def test_error_definitions():
    v, f = head(800)
    n, sel = features(v, f, 100)
    shift = make_transform(None, [0.001, 0, 0])
    for error in ERRORS:
        res = register_icp(v, n, v, n, error=error, criteria=ICPCriteria(max_iterations=0))
        assert res.error == 0.0 and res.fitness == 1.0 and res.inlier_rmse == 0.0
    p2p = register_icp(v, n, apply_transform(shift, v), n, error="point_to_point", criteria=ICPCriteria(max_iterations=0))
    assert p2p.error == pytest.approx(0.001 * len(v), rel=0.3)  # eq. 6.2: sum of closest distances
    nw = register_icp(v, n, apply_transform(shift, v), n, criteria=ICPCriteria(max_iterations=0))
    assert 0 <= nw.error < p2p.error  # eq. 6.3 discounts pairs with similar normals


def test_max_correspondence_distance_excludes_outliers():
    v, f = head(1000)
    n, _ = features(v, f, 100)
    far = v[:100] + [5.0, 0, 0]
    res = register_icp(np.r_[v, far], np.r_[n, n[:100]], v, n, criteria=ICPCriteria(max_iterations=5),
                       max_correspondence_distance=0.05)
    assert res.fitness == pytest.approx(1000 / 1100)
    assert res.n_correspondences == 1000
    # the inliers are the target itself: the identity up to round-off (~1e-14 degrees with atan2, while
    # arccos of the trace, as in angle_error, resolves no better than ~1e-6 degrees)
    assert precise_rotation_angle_deg(res.rotation) < 1e-6


def test_repr_is_readable():
    v, f = head(500)
    n, _ = features(v, f, 100)
    r = repr(register_icp(v, n, v, n))
    assert "normal_weighted" in r and "converged" in r and "fitness" in r


def test_bad_input():
    v, f = head(300)
    n, _ = features(v, f, 100)
    with pytest.raises(InvalidParameterError, match="error"):
        register_icp(v, n, v, n, error="plane")
    with pytest.raises(InvalidMeshError, match="source normals"):
        register_icp(v, None, v, n)
    with pytest.raises(InvalidMeshError, match="target normals"):
        register_icp(v, None, v, None, error="point_to_plane")
    with pytest.raises(InvalidMeshError, match="normals"):
        register_icp(v, n[:10], v, n)
    bad = v.copy(); bad[3, 1] = np.nan
    with pytest.raises(InvalidMeshError, match="finite"):
        register_icp(bad, n, v, n)
    with pytest.raises(InvalidMeshError, match="shape"):
        register_icp(v[:, :2], n, v, n)
    with pytest.raises(InvalidParameterError, match="init"):
        register_icp(v, n, v, n, init=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(InvalidParameterError, match="max_iterations"):
        ICPCriteria(max_iterations=-1)
    with pytest.raises(InvalidParameterError, match="relative_error_change"):
        ICPCriteria(relative_error_change=math.nan)
    with pytest.raises(InvalidParameterError, match="max_correspondence_distance"):
        register_icp(v, n, v, n, max_correspondence_distance=0)
    register_icp(v, None, v, None, error="point_to_point")  # no normals needed


def test_filter_sets_source_layer_transform_like_meshlab_icp():
    pymeshlab = pytest.importorskip("pymeshlab")
    import meshlab_filters  # noqa: F401

    v, f = head(1500)
    T = rigid([8, 2, -3], [0.01, 0.0, 0.005])
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)), "reference")
    ms.add_mesh(pymeshlab.Mesh(apply_transform(T, v), f.astype(np.int32)), "source")
    out = ms.compute_matrix_by_normal_weighted_icp(reference_mesh=0, source_mesh=1)
    M = ms.mesh(1).transform_matrix()
    assert np.allclose(M, out["layer_transformation"])
    assert angle_error(M, np.linalg.inv(T)) < 0.05
    assert np.allclose(apply_transform(M, apply_transform(T, v)), v, atol=1e-3)
    assert np.allclose(ms.mesh(1).vertex_matrix(), apply_transform(T, v))  # not frozen
    with pytest.raises(Exception, match="same layer"):
        ms.compute_matrix_by_normal_weighted_icp(reference_mesh=1, source_mesh=1)


@pytest.fixture(scope="module")
def synthetic_head():
    """The head segment (ground-truth labels) of a synthetic visual-hull frame."""
    synthetic = pytest.importorskip("meshlab_filters.synthetic")
    fr = synthetic.generate_frame(1, motion="turn360", frames=40, vertices=12000)
    n = compute_vertex_normals(fr.vertices, fr.faces)
    m = fr.labels == 1
    keep = m[fr.faces].all(axis=1)
    remap = -np.ones(len(m), np.int64)
    remap[m] = np.arange(m.sum())
    return fr.vertices[m], n[m], remap[fr.faces[keep]]


@pytest.mark.parametrize("deg,shift", [([9.0, 3.0, -2.0], [0.01, 0.0, 0.005]), ([-15.0, 0.0, 5.0], [0.0, 0.02, 0.0])])
def test_known_transform_recovered_on_a_body_part(synthetic_head, deg, shift):
    v, n, f = synthetic_head
    assert len(v) > 300
    sel = compute_curvature_features(v, f, vertex_normals=n, percentile=20).selected
    c = v.mean(axis=0)  # rotate about the part, as between frames (not about the far-away origin)
    T = make_transform(None, c + np.asarray(shift)) @ rigid(deg, [0, 0, 0]) @ make_transform(None, -c)
    noisy = apply_transform(T, v) + np.random.default_rng(0).normal(scale=5e-4, size=v.shape)
    res = register_icp(v[sel], n[sel], noisy, n @ T[:3, :3].T)
    assert res.converged
    assert angle_error(res.transformation, T) < 0.3
    # the part lands where it should (translation alone depends on the lever arm from the origin)
    assert np.abs(apply_transform(res.transformation, v) - apply_transform(T, v)).max() < 2e-3


def test_degenerate_flat_part_does_not_diverge():
    """A nearly flat patch leaves its in-plane motion unconstrained: the update must not fly off."""
    rng = np.random.default_rng(3)
    xy = rng.uniform(-0.05, 0.05, size=(300, 2))
    P = np.c_[xy, 1e-6 * rng.normal(size=300)]
    N = np.tile([0.0, 0.0, 1.0], (300, 1)) + 1e-7 * rng.normal(size=(300, 3))
    Q = P + [0.002, 0.001, 0.003]
    res = register_icp(P, N, Q, N, error="point_to_plane")
    assert np.isfinite(res.transformation).all()
    assert np.linalg.norm(res.translation) < 0.1              # the patch's own size
    assert abs(res.translation[2] - 0.003) < 1e-4             # the constrained direction is still recovered
    assert res.rotation_angle < 5.0


@pytest.mark.parametrize("update", ["symmetric", "point_to_plane"])
def test_symmetric_and_point_to_plane_steps_recover_a_known_transform(update):
    v, f = head(1500, seed=1)
    v2, f2 = head(1700, seed=2)
    n, sel = features(v, f)
    T = rigid([12, -4, 5], [0.01, -0.005, 0.002])
    n2 = compute_vertex_normals(v2, f2) @ T[:3, :3].T
    res = register_icp(v[sel], n[sel], apply_transform(T, v2), n2, update=update)
    assert res.converged
    assert angle_error(res.transformation, T) < 1.0
    assert np.linalg.norm(res.translation - T[:3, 3]) < 2e-3


def test_symmetric_step_is_the_default_of_the_normal_weighted_error():
    v, f = head(800, seed=1)
    n, sel = features(v, f)
    T = rigid([8, 0, 0], [0, 0, 0])
    args = (v[sel], n[sel], apply_transform(T, v), n @ T[:3, :3].T)
    a = register_icp(*args)
    b = register_icp(*args, update="symmetric")
    assert np.array_equal(a.transformation, b.transformation)
    with pytest.raises(InvalidMeshError):
        register_icp(v[sel], None, v, n, error="point_to_plane", update="symmetric")
