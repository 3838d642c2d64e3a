"""fast-simplification decimation: target face count within 1 %, colours kept."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest

from meshlab_filters.meshlab import adapter
from meshlab_filters.preprocessing.decimate_with_fast_simplification import decimate_mesh
from meshlab_filters.errors import InvalidMeshError

from conftest import make_frame


@pytest.mark.parametrize("target", [5000, 2000, 777, 100])
def test_target_face_count_within_one_percent_and_colours_kept(target):
    d = make_frame(5, subdiv=5, floater=False, duplicate=False)
    # colour = a smooth function of position, so carried colours must still match it
    d.vertex_colors[:, :3] = (d.vertices - d.vertices.min(0)) / np.ptp(d.vertices, axis=0)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(d), "frame")
    res = ms.meshing_decimation_fast_simplification(target_face_count=target)
    m = ms.current_mesh()
    assert abs(m.face_number() - target) <= 0.01 * target
    assert res["face_count"] == m.face_number()
    assert m.has_vertex_color()
    want = (m.vertex_matrix() - d.vertices.min(0)) / np.ptp(d.vertices, axis=0)
    err = np.abs(m.vertex_color_matrix()[:, :3] - want)
    assert np.median(err) < 0.02 and err.max() < 0.15


def test_ratio_and_attributes_carried():
    d = make_frame(6, subdiv=4, floater=False, duplicate=False)
    d.vertex_attributes["part"] = (d.vertices[:, 0] > 0).astype(float) + 1
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(d), "frame")
    ms.meshing_decimation_fast_simplification(target_ratio=0.25, carry_attributes="part")
    m = ms.current_mesh()
    assert abs(m.face_number() - round(0.25 * len(d.faces))) <= 0.01 * 0.25 * len(d.faces)
    part = m.vertex_custom_scalar_attribute_array("part")
    x = m.vertex_matrix()[:, 0]
    far = np.abs(x) > 0.05
    np.testing.assert_array_equal(part[far], (x[far] > 0) + 1)


def test_bad_targets_are_refused():
    d = make_frame(1, subdiv=2)
    with pytest.raises(InvalidMeshError, match="exactly one"):
        decimate_mesh(d.vertices, d.faces)
    with pytest.raises(InvalidMeshError, match=r"target_ratio in \(0, 1\]"):
        decimate_mesh(d.vertices, d.faces, target_ratio=1.5)
    with pytest.raises(InvalidMeshError, match="no faces"):
        decimate_mesh(d.vertices, np.zeros((0, 3), int), target_face_count=10)
