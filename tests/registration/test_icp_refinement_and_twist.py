"""Follow-up of issue 6: refinement stage of the ICP, coarse stop, twist-only registration, new sequence options."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshlab_filters.registration.curvature_features import compute_curvature_features, compute_vertex_normals
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.pipeline.register_folder import register_tracked_folder
from meshlab_filters.registration.register_parts_over_time import (LIMB_PARTS, REGISTRATION_KEY,
                                                                   TemporalRegistrationOptions, register_parts_over_time)
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.registration.icp import ICPCriteria, apply_transform, make_transform, register_icp, register_twist

from conftest import precise_angle_deg, unit_sphere


def bumpy(n, seed, scale=(0.09, 0.075, 0.11)):
    """A head-sized bumpy ellipsoid, resampled per seed, with per-vertex radial jitter."""
    u, f = unit_sphere(n)
    r = 1 + np.random.default_rng(seed).normal(scale=0.003, size=n)
    for d, a, s in [((1, 0, 0.1), 0.25, 0.01), ((0, 1, 0), 0.12, 0.01), ((0, -1, 0), 0.12, 0.01), ((0.7, 0, -0.6), 0.1, 0.03)]:
        d = np.asarray(d, float) / np.linalg.norm(d)
        r += a * np.exp(-(1 - u @ d) / s)
    return u * r[:, None] * np.asarray(scale), f.astype(np.int64)


def angle_error(T_est, T_true):
    return rotation_angle_degrees(T_est[:3, :3] @ T_true[:3, :3].T)


@pytest.fixture(scope="module")
def pair():
    """Source with 5 % features; target = a differently sampled, noisy copy under a known rigid motion."""
    v, f = bumpy(1500, seed=1)
    v2, f2 = bumpy(1700, seed=2)
    n = compute_vertex_normals(v, f)
    sel = compute_curvature_features(v, f, vertex_normals=n, percentile=5).selected
    T = make_transform(Rotation.from_euler("zyx", [11, 4, -3], degrees=True).as_matrix(), [0.01, -0.004, 0.002])
    return v, n, sel, apply_transform(T, v2), compute_vertex_normals(v2, f2) @ T[:3, :3].T, T


def test_refinement_on_all_vertices_is_more_accurate_than_sparse_features(pair):
    v, n, sel, q, nq, T = pair
    coarse = register_icp(v[sel], n[sel], q, nq)
    fine = register_icp(v[sel], n[sel], q, nq, refinement_points=v, refinement_normals=n)
    assert angle_error(fine.transformation, T) < 0.5
    assert angle_error(fine.transformation, T) < angle_error(coarse.transformation, T)
    # the reported figures are those of the refinement set
    assert fine.n_correspondences == len(v) and fine.fitness == 1.0
    assert fine.n_iterations > 0 and fine.converged


def test_refinement_with_zero_updates_keeps_the_feature_stage_pose(pair):
    v, n, sel, q, nq, T = pair
    crit = ICPCriteria(coarse_relative_error_change=1e-3)  # same stop as without refinement
    alone = register_icp(v[sel], n[sel], q, nq, criteria=crit)
    zero = register_icp(v[sel], n[sel], q, nq, criteria=crit, refinement_points=v, refinement_normals=n,
                        refinement_iterations=0)
    assert np.allclose(zero.transformation, alone.transformation)
    assert zero.n_iterations == alone.n_iterations
    assert zero.n_correspondences == len(v)


def test_refinement_stage_is_bounded_by_its_budget(pair):
    v, n, sel, q, nq, T = pair
    crit = ICPCriteria(relative_error_change=0.0, coarse_relative_error_change=1e-3)
    alone = register_icp(v[sel], n[sel], q, nq, criteria=ICPCriteria(relative_error_change=1e-3))
    for k in (1, 3):
        res = register_icp(v[sel], n[sel], q, nq, criteria=crit, refinement_points=v, refinement_normals=n,
                           refinement_iterations=k)
        # (an exactly repeated error, a correspondence cycle, may stop it earlier)
        assert alone.n_iterations < res.n_iterations <= alone.n_iterations + k


def test_coarse_tolerance_default_and_validation():
    assert ICPCriteria().coarse_tolerance == pytest.approx(10 * ICPCriteria().relative_error_change)
    assert ICPCriteria(coarse_relative_error_change=0.05).coarse_tolerance == 0.05
    for bad in (-1.0, float("nan"), "x", True):
        with pytest.raises(InvalidParameterError):
            ICPCriteria(coarse_relative_error_change=bad)


def test_refinement_bad_input(pair):
    v, n, sel, q, nq, _ = pair
    with pytest.raises(InvalidParameterError):
        register_icp(v[sel], n[sel], q, nq, refinement_normals=n)
    with pytest.raises(InvalidParameterError):
        register_icp(v[sel], n[sel], q, nq, refinement_points=v, refinement_normals=n, refinement_iterations=-1)
    with pytest.raises(InvalidMeshError):
        register_icp(v[sel], n[sel], q, nq, refinement_points=v, refinement_normals=None)
    with pytest.raises(InvalidMeshError):
        register_icp(v[sel], n[sel], q, nq, refinement_points=v, refinement_normals=n[:10])


def _twisted_limb(angle_deg, seed=3):
    """An elongated bumpy 'limb' along +y and a resampled copy twisted about the y axis through ``centre``."""
    v, f = bumpy(1500, seed=seed, scale=(0.05, 0.2, 0.04))
    v2, f2 = bumpy(1600, seed=seed + 1, scale=(0.05, 0.2, 0.04))
    centre = np.array([0.3, 1.0, -0.2])
    v, v2 = v + centre, v2 + centre
    R = Rotation.from_euler("y", angle_deg, degrees=True).as_matrix()
    T = make_transform(R, centre - R @ centre)
    return v, compute_vertex_normals(v, f), apply_transform(T, v2), compute_vertex_normals(v2, f2) @ R.T, T, centre


@pytest.mark.parametrize("angle", [6.0, -12.0])
def test_twist_about_a_known_axis_is_recovered(angle):
    v, n, q, nq, T, centre = _twisted_limb(angle)
    res = register_twist(v, n, q, nq, axis_point=centre, axis_direction=[0, 2.0, 0])
    assert angle_error(res.transformation, T) < 0.5
    # only a rotation about the given axis: the axis itself does not move
    assert np.allclose(apply_transform(res.transformation, [centre, centre + [0, 1, 0]]), [centre, centre + [0, 1, 0]])


def test_twist_keeps_the_swing_of_init():
    """A motion off the axis is not followed: the result differs from init by a rotation about the axis only."""
    v, n, q, nq, T, centre = _twisted_limb(8.0)
    tilt = make_transform(Rotation.from_euler("x", 5, degrees=True).as_matrix())
    q2, nq2 = apply_transform(tilt, q), nq @ tilt[:3, :3].T
    res = register_twist(v, n, q2, nq2, axis_point=centre, axis_direction=[0, 1, 0])
    delta = Rotation.from_matrix(res.rotation).as_rotvec()
    assert np.allclose(delta[[0, 2]], 0, atol=1e-9) and abs(delta[1]) > 0
    free = register_icp(v, n, q2, nq2)
    assert angle_error(free.transformation, tilt @ T) < angle_error(res.transformation, tilt @ T)


def test_twist_bad_input():
    v, n, q, nq, _, centre = _twisted_limb(5.0)
    with pytest.raises(InvalidParameterError):
        register_twist(v, n, q, nq, axis_point=centre, axis_direction=[0, 0, 0])
    with pytest.raises(InvalidParameterError):
        register_twist(v, n, q, nq, axis_point=[0, 1], axis_direction=[0, 1, 0])
    with pytest.raises(InvalidMeshError):
        register_twist(v, None, q, nq, axis_point=centre, axis_direction=[0, 1, 0])


# --- sequence registration ------------------------------------------------------------------------------
from test_register_parts_over_time import _write_folder, errors_against, turning_head  # noqa: E402


@pytest.fixture(scope="module")
def sequence():
    return turning_head(n_frames=8)


def test_defaults_refine_and_stay_accurate(sequence):
    V, F, L, S, R = sequence
    new = register_parts_over_time(V, None, L, S, faces=F)
    thesis = register_parts_over_time(V, None, L, S, faces=F, objective_normal_smoothing=0, refinement_iterations=0)
    (acc_new, step_new), (acc_thesis, step_thesis) = errors_against(new, R), errors_against(thesis, R)
    assert acc_new.max() < 2.0 and step_new.max() < 2.0
    assert step_new.mean() < step_thesis.mean() + 0.3
    # the refinement stage ran: its figures are those of the larger set (more correspondences than features)
    assert TemporalRegistrationOptions().refinement_iterations > 0
    n_new = np.mean([r.n_correspondences for r in new.pair_results.values()])
    n_thesis = np.mean([r.n_correspondences for r in thesis.pair_results.values()])
    assert n_new > 1.5 * n_thesis


def test_twist_only_parts_keep_the_tracked_bone_direction(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V, None, L, S, faces=F, twist_only_parts=["head"], window=1)
    for k in range(1, len(V)):
        T = reg.pair_results[("head", k - 1, k)].transformation
        a, b = (apply_transform(T, np.array([S[k - 1]["neck"], S[k - 1]["head_top"]])))
        # exact by construction (the twist turns about the tracked bone): round-off only, ~1e-14 degrees
        # measured with atan2; a free ICP swings the bone by 0.03-0.2 degrees here. (arccos of the cosine
        # was used before: it cannot tell 0 from 1.2e-6 degrees, one rounding error of the cosine.)
        assert precise_angle_deg(b - a, S[k]["head_top"] - S[k]["neck"]) < 1e-5
    acc, step = errors_against(reg, R)
    assert acc.max() < 3.0 and step.max() < 2.0


def test_sequence_option_validation(sequence):
    V, F, L, S, _ = sequence
    with pytest.raises(InvalidParameterError):
        register_parts_over_time(V, None, L, S, faces=F, twist_only_parts=["tail"])
    with pytest.raises(InvalidParameterError):
        register_parts_over_time(V, None, L, S, faces=F, refinement_iterations=-1)
    with pytest.raises(InvalidParameterError):
        register_parts_over_time(V, None, L, S, faces=F, refinement_percentile=0)
    with pytest.raises(InvalidParameterError):
        register_parts_over_time(V, None, L, S, faces=F, objective_normal_smoothing=-2)
    assert "l_upper_arm" in LIMB_PARTS and "head" not in LIMB_PARTS


def test_folder_records_the_new_options(tmp_path, sequence):
    pytest.importorskip("pymeshlab")
    out = tmp_path
    _write_folder(out, sequence, n=5)
    register_tracked_folder(out, refinement_iterations=1, refinement_percentile=80.0, objective_normal_smoothing=5)
    from meshlab_filters.model.skeleton import read_skeleton
    rec = read_skeleton(next((out / "skeletons").glob("*.json"))).extra[REGISTRATION_KEY]
    assert rec["version"] == 8 and rec["method"] == "chain" and rec["criteria"]["max_iterations"] == 50
    assert (rec["refinement_iterations"], rec["refinement_percentile"], rec["objective_normal_smoothing"]) == (1, 80.0, 5)
    # other options: recomputed
    again = register_tracked_folder(out, refinement_iterations=0)
    assert again["written"] > 0

