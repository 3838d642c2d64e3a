"""Geodesic distances (meshlab_filters.model.geodesic) against analytic values on known meshes."""
from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.model.geodesic import GeodesicSolver, edge_length_graph, geodesic_band_graph, geodesic_distance
from meshlab_filters.model.topology import unique_edges


def _grid(k: int, h: float = 0.5):
    """(k+1) x (k+1) vertices at spacing h in the z = 0 plane, each square cut along its (1, 1) diagonal."""
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    v = np.stack([i.ravel() * h, j.ravel() * h, np.zeros(i.size)], axis=1)
    idx = lambda a, b: a * (k + 1) + b  # noqa: E731
    faces = []
    for a in range(k):
        for b in range(k):
            faces += [[idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)], [idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)]]
    return v, np.array(faces), i.ravel(), j.ravel()


def _cylinder(m: int, rings: int, radius: float = 1.0, dz: float = 0.25):
    """An open cylinder: ``rings`` rings of ``m`` vertices, ``dz`` apart, joined by quads cut in two."""
    t = 2 * np.pi * np.arange(m) / m
    v = np.concatenate([np.stack([radius * np.cos(t), radius * np.sin(t), np.full(m, r * dz)], 1) for r in range(rings)])
    faces = []
    for r in range(rings - 1):
        for q in range(m):
            a, b = r * m + q, r * m + (q + 1) % m
            c, d = a + m, b + m
            faces += [[a, b, d], [a, d, c]]
    return v, np.array(faces)


def test_grid_distances_are_the_graph_distances_and_bound_the_plane_distance():
    h = 0.5
    v, f, i, j = _grid(12, h)
    d = geodesic_distance(v, f, 0)                       # from the corner (0, 0)
    # shortest paths along the edges: (1, 1) diagonals and axis steps
    expected = h * (np.sqrt(2) * np.minimum(i, j) + np.abs(i - j))
    np.testing.assert_allclose(d, expected, rtol=1e-12, atol=1e-12)
    euclid = np.linalg.norm(v - v[0], axis=1)
    assert np.all(d >= euclid - 1e-12)                   # never shorter than the true distance
    assert np.all(d <= 1.0824 * euclid + 1e-12)         # octile bound: (√2 min + |i - j|) / √(i² + j²)
    on_axis = (j == 0) | (i == j)
    np.testing.assert_allclose(d[on_axis], euclid[on_axis], rtol=1e-12)   # exact along edge directions


def test_cylinder_distances_along_the_axis_and_around_it():
    m, rings, r, dz = 48, 9, 1.0, 0.25
    v, f = _cylinder(m, rings, r, dz)
    d = geodesic_distance(v, f, [0])
    # straight up the generatrix: exact
    np.testing.assert_allclose(d[np.arange(rings) * m], np.arange(rings) * dz, rtol=1e-12, atol=1e-15)
    # around the bottom ring: the polygon's chords, within the graph error of the arc
    q = np.arange(m)
    steps = np.minimum(q, m - q)
    chord = 2 * r * np.sin(np.pi / m)
    np.testing.assert_allclose(d[:m], steps * chord, rtol=1e-12, atol=1e-15)
    arc = r * 2 * np.pi * steps / m
    assert np.all(np.abs(d[:m] - arc) <= (1 - chord / (2 * np.pi * r / m)) * arc + 1e-12)
    assert abs(d[m // 2] - np.pi * r) < 0.001 * np.pi * r


def test_solver_reuses_its_graph_and_answers_like_the_function():
    v, f = _cylinder(24, 6)
    solver = GeodesicSolver(v, f)
    graph = solver.graph
    a = solver.compute_distance(3)
    b = solver.compute_distance([3, 40])
    rows = solver.compute_distance_per_source([3, 40])
    assert solver.graph is graph and rows.shape == (2, len(v))
    assert np.array_equal(a, geodesic_distance(v, f, 3))
    assert np.array_equal(rows[0], a)
    np.testing.assert_allclose(b, rows.min(axis=0), rtol=1e-15)
    assert np.array_equal(GeodesicSolver(v, edges=unique_edges(f, len(v))).compute_distance([3, 40]), b)
    assert repr(solver).startswith("<GeodesicSolver dijkstra: 144 vertices")


def test_edge_length_graph_is_symmetric_with_the_edge_lengths():
    v, f = _cylinder(12, 3)
    e = unique_edges(f, len(v))
    g = edge_length_graph(v, e)
    assert (g != g.T).nnz == 0 and g.nnz == 2 * len(e)
    np.testing.assert_allclose(np.asarray(g[e[:, 0], e[:, 1]]).ravel(), np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1))


def test_unreachable_vertices_are_infinitely_far():
    v, f = _cylinder(12, 3)
    v2 = np.vstack([v, v + [10.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    d = geodesic_distance(v2, f2, 0)
    assert np.isfinite(d[: len(v)]).all() and np.isinf(d[len(v):]).all()


@pytest.mark.parametrize("sources, match", [(-1, "source vertices in"), ([0, 999], "source vertices in"),
                                            ([], "at least one source"), (0.5, "source vertex indices"),
                                            ([[0, 1]], "source vertex indices")])
def test_bad_sources_are_refused(sources, match):
    v, f = _cylinder(12, 3)
    with pytest.raises(InvalidMeshError, match=match):
        geodesic_distance(v, f, sources)


def test_bad_solver_arguments_are_refused():
    v, f = _cylinder(12, 3)
    with pytest.raises(InvalidParameterError, match="geodesic method"):
        geodesic_distance(v, f, 0, method="heat")
    with pytest.raises(InvalidParameterError, match="either faces or edges"):
        GeodesicSolver(v)
    with pytest.raises(InvalidParameterError, match="either faces or edges"):
        GeodesicSolver(v, f, edges=unique_edges(f, len(v)))
    with pytest.raises(InvalidMeshError, match="edges between vertices"):
        GeodesicSolver(v, edges=[[0, len(v)]])


def test_band_graph_of_a_cylinder_is_a_path():
    v, f = _cylinder(24, 17, dz=0.1)
    d = geodesic_distance(v, f, np.arange(24))          # from the whole bottom ring
    np.testing.assert_allclose(d, np.repeat(np.arange(17) * 0.1, 24), atol=1e-12)
    G, patch = geodesic_band_graph(v, unique_edges(f, len(v)), np.ones(len(v)), d, 0.23)
    assert G.number_of_nodes() == 7 and G.number_of_edges() == 6         # bands 0..6, one ring patch each
    assert sorted(dict(G.degree()).values()) == [1, 1] + [2] * 5
    assert np.array_equal(np.sort([G.nodes[u]["band"] for u in G.nodes]), np.arange(7))
    centres = np.array([G.nodes[u]["position"] for u in sorted(G.nodes, key=lambda u: G.nodes[u]["band"])])
    np.testing.assert_allclose(centres[:, :2], 0.0, atol=1e-12)          # on the axis
    assert np.all(np.diff(centres[:, 2]) > 0) and len(patch) == len(v)


def test_the_skeleton_stages_use_this_module():
    """Initialisation and fused limbs call the geodesic module, not scipy's dijkstra, nor each other."""
    import meshlab_filters.skeleton.extract_fused_limb_skeletons as fused
    import meshlab_filters.skeleton.initialise_from_geodesic_bands as init

    for module in (init, fused):
        tree = ast.parse(inspect.getsource(module))
        names = {a.name for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom)) for a in node.names}
        sources = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
        assert "dijkstra" not in names and "meshlab_filters.model.geodesic" in sources
    tree = ast.parse(inspect.getsource(fused))
    assert not any(isinstance(node, ast.ImportFrom) and node.module and "initialise_from_geodesic_bands" in node.module
                   for node in ast.walk(tree))
