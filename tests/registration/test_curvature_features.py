"""Surface-curvature feature of eq. 6.1 and the per-part percentile selection."""
import numpy as np
import pytest

from meshlab_filters.registration.curvature_features import (FeatureSelection, compute_curvature_features, compute_vertex_normals,
                                                smooth_vertex_normals,
                                                feature_thresholds, matched_feature_thresholds, select_features,
                                                surface_curvature_feature)
from meshlab_filters.errors import InvalidMeshError

from conftest import unit_sphere


def sphere(n=800, radii=(1.0, 1.0, 1.0), bumps=()):
    u, f = unit_sphere(n)
    r = np.ones(n)
    for d, a, s in bumps:
        d = np.asarray(d, float) / np.linalg.norm(d)
        r += a * np.exp(-(1 - u @ d) / s)
    return u * r[:, None] * np.asarray(radii), f.astype(np.int64)


def grid(k=12):
    x, y = np.meshgrid(np.arange(k, dtype=float), np.arange(k, dtype=float))
    v = np.c_[x.ravel(), y.ravel(), np.zeros(k * k)]
    idx = np.arange(k * k).reshape(k, k)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return v, np.r_[np.c_[a, b, d], np.c_[a, d, c]]


def naive_curvature(v, f, normals):
    nb = [set() for _ in range(len(v))]
    for a, b, c in f:
        nb[a] |= {b, c}; nb[b] |= {a, c}; nb[c] |= {a, b}
    return np.array([np.mean([normals[i] @ normals[j] for j in nb[i]]) if nb[i] else 1.0 for i in range(len(v))])


def test_flat_surface_is_one():
    v, f = grid()
    c = surface_curvature_feature(v, f)
    assert np.allclose(c, 1.0)


def test_matches_a_direct_evaluation_of_eq_6_1():
    v, f = sphere(300, bumps=[((1, 0, 0), 0.3, 0.02)])
    n = compute_vertex_normals(v, f)
    assert np.allclose(surface_curvature_feature(v, f, vertex_normals=n), naive_curvature(v, f, n))
    # user normals are normalised first
    assert np.allclose(surface_curvature_feature(v, f, vertex_normals=3 * n), naive_curvature(v, f, n))


def test_invariant_to_rotation_translation_and_scale():
    v, f = sphere(400, radii=(1, 0.8, 1.3), bumps=[((0, 1, 1), 0.2, 0.02)])
    c = surface_curvature_feature(v, f)
    q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    assert np.allclose(surface_curvature_feature(250.0 * v @ q.T + [5, -3, 2], f), c)


def test_ridges_are_lower_than_smooth_regions():
    v, f = sphere(2000, bumps=[((1, 0, 0), 0.3, 0.005)])
    c = surface_curvature_feature(v, f)
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    rim = (u @ [1, 0, 0] > 0.97) & (u @ [1, 0, 0] < 0.995)   # flank of the sharp bump
    back = u @ [1, 0, 0] < -0.5
    assert c[rim].mean() < c[back].mean() - 0.02
    assert c.min() >= -1 and c.max() <= 1


def test_percentile_selection_per_part():
    v, f = sphere(1000, bumps=[((1, 0, 0), 0.3, 0.01)])
    labels = np.where(v[:, 2] > 0, 1, 2)
    fs = compute_curvature_features(v, f, labels=labels, percentile=20)
    assert isinstance(fs, FeatureSelection) and "20" in repr(fs)
    for k in (1, 2):
        frac = fs.selected[labels == k].mean()
        assert 0.18 <= frac <= 0.22
        assert fs.curvature[(labels == k) & fs.selected].max() <= fs.thresholds[k]
        assert fs.curvature[(labels == k) & ~fs.selected].min() > fs.thresholds[k]
    # lower percentiles select subsets
    s5 = select_features(fs.curvature, labels, percentile=5)
    assert not (s5 & ~fs.selected).any() and s5.sum() < fs.selected.sum()


def test_matched_thresholds_are_shared_between_meshes():
    v1, f1 = sphere(600, bumps=[((1, 0, 0), 0.3, 0.01)])
    v2, f2 = sphere(900, radii=(1, 1, 1.2))
    c1, c2 = surface_curvature_feature(v1, f1), surface_curvature_feature(v2, f2)
    l1, l2 = np.ones(len(c1), int), np.ones(len(c2), int)
    thr = matched_feature_thresholds([c1, c2], [l1, l2], percentile=10)
    assert thr[1] == pytest.approx(np.percentile(np.r_[c1, c2], 10))
    s1 = select_features(c1, l1, percentile=10, thresholds=thr)
    s2 = select_features(c2, l2, percentile=10, thresholds=thr)
    assert np.all(c1[s1] <= thr[1]) and np.all(c2[s2] <= thr[1])
    assert s1.mean() > s2.mean()  # the bumpy mesh holds most of the shared features
    assert feature_thresholds(c1, l1, percentile=10)[1] != thr[1]


@pytest.mark.parametrize("p", [0, -5, 100.5, float("nan")])
def test_bad_percentile(p):
    v, f = sphere(100)
    with pytest.raises(InvalidMeshError, match="percentile"):
        compute_curvature_features(v, f, percentile=p)


def test_bad_inputs():
    v, f = sphere(100)
    with pytest.raises(InvalidMeshError, match="face indices"):
        surface_curvature_feature(v, f + 1000)
    with pytest.raises(InvalidMeshError, match="normals"):
        surface_curvature_feature(v, f, vertex_normals=np.zeros((3, 3)))
    with pytest.raises(InvalidMeshError, match="labels"):
        compute_curvature_features(v, f, labels=np.ones(5))
    with pytest.raises(InvalidMeshError, match="no faces"):
        surface_curvature_feature(v, np.zeros((0, 3), int))


def test_filter_writes_quality_attribute_and_selection():
    pymeshlab = pytest.importorskip("pymeshlab")
    import meshlab_filters  # noqa: F401  (installs the filters)

    v, f = sphere(800, bumps=[((1, 0, 0), 0.3, 0.01)])
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(v, f.astype(np.int32)), "head")
    out = ms.compute_scalar_by_surface_curvature_feature_per_vertex(percentile=10.0)
    m = ms.current_mesh()
    c = surface_curvature_feature(v, f)
    assert np.allclose(m.vertex_scalar_array(), c, atol=1e-6)
    assert np.allclose(m.vertex_custom_scalar_attribute_array("curvature_feature"), c, atol=1e-6)
    assert m.selected_vertex_number() == out["selected_vertex_count"]
    assert np.array_equal(m.vertex_selection_array(), select_features(c, percentile=10.0))


def test_normal_smoothing_keeps_flat_and_lowers_contrast_of_facets():
    v, f = grid()
    n = compute_vertex_normals(v, f)
    assert np.allclose(smooth_vertex_normals(v, f, n, iterations=5), n)
    s, fs = sphere(1500, bumps=[((1, 0, 0), 0.3, 0.01)])
    noisy = s * (1 + 0.01 * np.random.default_rng(0).normal(size=(len(s), 1)))
    c0 = surface_curvature_feature(noisy, fs)
    c5 = surface_curvature_feature(noisy, fs, normal_smoothing=5)
    assert c5.std() < c0.std() and c5.mean() > c0.mean()
    assert np.array_equal(surface_curvature_feature(noisy, fs, normal_smoothing=0), c0)
    with pytest.raises(InvalidMeshError, match="smoothing"):
        smooth_vertex_normals(noisy, fs, compute_vertex_normals(noisy, fs), iterations=-1)
