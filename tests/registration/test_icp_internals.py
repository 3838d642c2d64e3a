"""ICP internals of issue 15: the normal equations of the step, the reported figures, bounded searches, criteria.

Each test checks the fast path against an independent plain computation (brute-force nearest neighbours,
a least-squares solve of the 6x6 system), so that a speed-up cannot change what the ICP computes.
"""
import numpy as np
import pytest
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.registration.curvature_features import compute_vertex_normals
from meshlab_filters.registration import icp
from meshlab_filters.registration.icp import ICPCriteria, apply_transform, make_transform, register_icp

from conftest import unit_sphere


def bumpy(n=600, seed=0):
    """A bumpy closed surface (points, vertex normals) with no symmetry, any unit; ``seed`` adds noise."""
    u, f = unit_sphere(n)
    r = 1.0 + 0.15 * u[:, 0] ** 3 + 0.1 * u[:, 1] * u[:, 2] + 0.05 * np.sin(4 * u[:, 2])
    v = u * r[:, None] * [0.09, 0.07, 0.11]
    if seed:
        v = v + np.random.default_rng(seed).normal(scale=1e-3, size=v.shape)
    return v, compute_vertex_normals(v, f.astype(np.int64))


def rigid(deg_zyx, t):
    return make_transform(Rotation.from_euler("zyx", deg_zyx, degrees=True).as_matrix(), t)


def reference_step(P, Q, M, w):
    """The linearised point-to-plane step by a plain least-squares solve (no centring, no truncation)."""
    A = np.c_[np.cross(P, M), M]
    b = np.einsum("ij,ij->i", Q - P, M)
    x = np.linalg.lstsq(A * np.sqrt(w)[:, None], b * np.sqrt(w), rcond=None)[0]
    return x[:3], x[3:]


def test_point_to_plane_step_solves_the_weighted_normal_equations():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(200, 3)) * 0.05 + [0.3, -0.1, 0.2]
    M = rng.normal(size=(200, 3))
    M /= np.linalg.norm(M, axis=1, keepdims=True)
    w = rng.uniform(0.2, 1.0, 200)
    # a small known motion: to first order the step must recover it exactly from exact pairs
    T = rigid([0.2, -0.1, 0.15], [1e-4, -2e-4, 5e-5])
    Q = apply_transform(T, P)
    omega, tau = reference_step(P, Q, M, w)
    dT = icp._point_to_plane_step(P, Q, M, w)
    R_ref = Rotation.from_rotvec(omega).as_matrix()
    assert np.allclose(dT[:3, :3], R_ref, atol=1e-9)
    # the step is solved about the centroid c: the same linear model p + w x p + tau, written as
    # c + R (p - c) + tau_c with tau_c = tau + w x c
    c = P.mean(axis=0)
    assert np.allclose(dT[:3, 3], c + tau + np.cross(omega, c) - R_ref @ c, atol=1e-12)
    # and from exact pairs of a small motion it recovers that motion up to second order
    assert np.abs(apply_transform(dT, P) - Q).max() < 1e-5


def test_point_to_plane_step_leaves_unconstrained_directions_alone():
    """Every pair on one plane: only the normal translation and the two tilts are determined."""
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-1, 1, (100, 2)), np.zeros(100)]
    M = np.tile([0.0, 0.0, 1.0], (100, 1))
    dT = icp._point_to_plane_step(P, P + [0.3, 0.2, 0.01], M, np.ones(100))
    assert dT[2, 3] == pytest.approx(0.01, abs=1e-12)
    assert np.allclose(dT[:2, 3], 0.0, atol=1e-12)  # in-plane sliding is not constrained: no move
    assert np.allclose(dT[:3, :3], np.eye(3), atol=1e-12)


def test_symmetric_normals_and_normal_checks_handle_degenerate_rows():
    N = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    NQ = np.array([[-1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    m = icp._symmetric_normals(N, NQ)
    assert np.allclose(m[0], NQ[0])  # opposite normals cancel: the target normal is kept
    assert np.allclose(m[1], [0, 1, 0])
    assert np.allclose(m[2], np.array([1.0, 0, 1.0]) / np.sqrt(2))
    out = icp._check_normals(np.array([[0.0, 0, 2], [0, 0, 0], [3, 4, 0]]), 3, "normals")
    assert np.allclose(out, [[0, 0, 1], [0, 0, 0], [0.6, 0.8, 0]])
    with pytest.raises(InvalidMeshError, match="normals"):
        icp._check_normals(np.array([[0.0, 0, np.nan]]), 1, "normals")


@pytest.mark.parametrize("error", icp.ERRORS)
@pytest.mark.parametrize("dmax", [np.inf, 0.02])
def test_reported_figures_are_those_of_the_returned_pose(error, dmax):
    """error, fitness, inlier_rmse and n_correspondences recomputed by brute force at the returned pose."""
    v, n = bumpy(700)
    v = np.r_[v, v[:60] * 1.4]  # 60 points well off the surface: outside the distance limit
    w, m = bumpy(800, seed=3)
    T = rigid([6, 2, -3], [0.004, -0.002, 0.001])
    w, m = apply_transform(T, w), m @ T[:3, :3].T
    n = np.r_[n, n[:60]]
    res = register_icp(v, n, w, m, error=error, max_correspondence_distance=dmax,
                       criteria=ICPCriteria(max_iterations=8))
    P = apply_transform(res.transformation, v)
    N = n @ res.rotation.T
    D = cdist(P, w)
    j = D.argmin(axis=1)
    d = D[np.arange(len(P)), j]
    ok = d <= dmax
    assert res.n_correspondences == ok.sum()
    assert res.fitness == pytest.approx(ok.mean())
    assert res.inlier_rmse == pytest.approx(np.sqrt(np.mean(d[ok] ** 2)), rel=1e-9)
    if error == "point_to_point":
        expected = d[ok].sum()
    elif error == "normal_weighted":
        expected = (np.maximum(1 - np.einsum("ij,ij->i", N[ok], m[j[ok]]), 0) * d[ok]).sum()
    else:
        expected = np.abs(np.einsum("ij,ij->i", P[ok] - w[j[ok]], m[j[ok]])).sum()
    assert res.error == pytest.approx(expected, rel=1e-9)
    if np.isfinite(dmax):
        assert 0 < ok.sum() < len(P)  # the bounded search did exclude some pairs here


def test_known_transform_recovered_with_a_distance_limit_and_a_refinement():
    v, n = bumpy(900)
    T = rigid([10, -4, 3], [0.006, 0.003, -0.004])
    c = v.mean(axis=0)
    T = make_transform(None, c) @ T @ make_transform(None, -c)
    w, m = bumpy(1000, seed=5)
    w, m = apply_transform(T, w), m @ T[:3, :3].T
    sel = np.arange(0, len(v), 5)
    res = register_icp(v[sel], n[sel], w, m, refinement_points=v, refinement_normals=n,
                       max_correspondence_distance=0.05)
    assert res.converged
    R_err = res.rotation @ T[:3, :3].T
    assert np.degrees(np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1))) < 1.0
    assert np.abs(apply_transform(res.transformation, v) - apply_transform(T, v)).max() < 3e-3


def test_a_distance_limit_that_excludes_every_pair_leaves_init(caplog):
    v, n = bumpy(300)
    init = rigid([1, 0, 0], [1.0, 0, 0])  # 1 unit away from a 0.2-unit object
    res = register_icp(v, n, v, n, init=init, max_correspondence_distance=0.01)
    assert np.array_equal(res.transformation, init)
    assert res.n_correspondences == 0 and res.fitness == 0.0 and res.inlier_rmse == 0.0
    assert res.n_iterations == 0 and not res.converged
    assert "correspondences" in caplog.text


def test_relative_error_change_zero_runs_the_whole_budget_and_reports_not_converged():
    v, n = bumpy(500)
    w, m = bumpy(520, seed=7)
    T = rigid([8, 0, 2], [0.003, 0, 0])
    res = register_icp(v, n, apply_transform(T, w), m @ T[:3, :3].T,
                       criteria=ICPCriteria(max_iterations=4, relative_error_change=0.0))
    # noisy resampled target: the error never repeats exactly, so the budget is what stops the loop
    assert res.n_iterations == 4 and not res.converged


def test_criteria_and_result_keep_their_public_form():
    assert repr(ICPCriteria()) == ("ICPCriteria(max_iterations=50, relative_error_change=0.001, "
                                  "coarse_relative_error_change=None)")
    v, n = bumpy(300)
    res = register_icp(v, n, v, n)
    for name in ("transformation", "fitness", "inlier_rmse", "n_iterations", "converged", "error",
                 "n_correspondences", "rotation", "translation", "rotation_angle"):
        assert hasattr(res, name)
    assert repr(res).startswith("<RegistrationResult normal_weighted: rotation ")
    assert set(res.to_dict()) == {"transformation", "error", "fitness", "inlier_rmse", "n_iterations", "converged",
                                  "error_name", "n_correspondences"}
