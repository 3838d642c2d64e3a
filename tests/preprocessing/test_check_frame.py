"""Bad frames: each case refused with one clear sentence, or repaired and said so."""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.preprocessing.check_frame import FrameRefused, check_frame, check_sequence

from conftest import make_frame


def _blob(**kw):
    return make_frame(4, subdiv=3, floater=False, duplicate=False, **kw)


def _check(d, **kw):
    return check_frame(d.vertices, d.faces, vertex_colors=d.vertex_colors, name=d.name, **kw)


def test_a_clean_frame_passes_unchanged():
    d = _blob()
    c = _check(d)
    assert c.repairs == [] and c.data.n_vertices == d.n_vertices
    np.testing.assert_array_equal(c.data.faces, d.faces)


@pytest.mark.parametrize("make, message", [
    (lambda d: (np.zeros((0, 3)), np.zeros((0, 3), int)), "empty mesh"),
    (lambda d: (d.vertices, np.zeros((0, 3), int)), "point cloud without faces"),
    (lambda d: (d.vertices[:3], np.array([[0, 1, 2]])), "only 1 usable faces"),
    (lambda d: (d.vertices * 100, d.faces), r"is 100× that of the first frame \(3.5\d*\): a different unit\?"),
    (lambda d: (np.full_like(d.vertices, np.nan), d.faces), "every vertex has NaN/Inf"),
    (lambda d: (d.vertices, d.faces + len(d.vertices)), "face indices outside"),
])
def test_refused_with_a_reason(make, message):
    d = _blob()
    ref = float(np.linalg.norm(np.ptp(d.vertices, axis=0)))
    v, f = make(d)
    with pytest.raises(FrameRefused, match=message):
        check_frame(v, f, name="bad", reference_diagonal=ref)


def test_nan_vertices_degenerate_and_duplicate_faces_are_repaired():
    d = _blob()
    v = d.vertices.copy()
    v[5] = np.nan
    f = np.vstack([d.faces, d.faces[:10], [[1, 1, 2]]])
    c = check_frame(v, f, vertex_colors=d.vertex_colors)
    text = " ".join(c.repairs)
    assert "NaN/Inf" in text and "duplicate faces" in text and "degenerate" in text
    assert np.isfinite(c.data.vertices).all()
    assert len(np.unique(np.sort(c.data.faces, axis=1), axis=0)) == len(c.data.faces)


def test_inside_out_frame_is_flipped_and_missing_colours_warned():
    d = _blob()
    c = check_frame(d.vertices, d.faces[:, [0, 2, 1]])
    assert any("inside out" in r for r in c.repairs)
    tri = c.data.vertices[c.data.faces]
    assert np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() > 0
    assert any("no vertex colours" in w for w in c.warnings)


def test_non_manifold_edges_are_reported():
    d = _blob()
    fan = np.array([[d.faces[0, 0], d.faces[0, 1], d.vertices.shape[0]]])
    v = np.vstack([d.vertices, [[3.0, 3.0, 3.0]]])
    c = check_frame(v, np.vstack([d.faces, fan]))
    assert any("non-manifold" in w for w in c.warnings)


def test_huge_frame_gets_a_working_mesh():
    d = make_frame(2, subdiv=5, floater=False, duplicate=False)
    c = _check(d, max_working_vertices=2000)
    assert c.data.n_vertices <= 2000 * 1.02
    assert any("decimated" in r for r in c.repairs)


def test_sequence_warnings(tmp_path):
    names = ["f1.ply", "f2.ply", "f4.obj", "f5.ply"]
    w = check_sequence([tmp_path / n for n in names])
    assert any("gap in the frame numbering: 1 numbers missing (3)" in x for x in w)
    assert any("mixed file formats" in x for x in w)
