"""The Python side of the MeshLab bridge plugin: ArrayDocument runs the same wrappers as a MeshSet."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from meshlab_filters.meshlab.array_document import ArrayDocument, ArrayMesh, vertex_normals
from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.meshlab import plugin_bridge


@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(3, motion="arm_swing", frames=10, vertices=6000)


@pytest.fixture()
def skeleton_file(frame, tmp_path):
    from meshlab_filters.model.skeleton import write_skeleton

    path = tmp_path / "skeleton.json"
    write_skeleton(path, frame.skeleton)
    return path


def _layer_buffers(mesh_id, v, f, **extra):
    d = {"id": mesh_id, "label": f"layer{mesh_id}", "n_vertices": len(v), "n_faces": len(f),
         "vertices": np.ascontiguousarray(v, "<f8").tobytes(), "faces": np.ascontiguousarray(f, "<i4").tobytes(),
         "transform": np.eye(4).tobytes()}
    d.update(extra)
    return d


def test_describe_filters_lists_every_registry_filter_with_typed_params():
    from meshlab_filters.meshlab.registry import filter_specs

    doc = json.loads(plugin_bridge.describe_filters_json())
    assert doc["protocol"] == plugin_bridge.BRIDGE_PROTOCOL
    by_name = {f["name"]: f for f in doc["filters"]}
    assert set(by_name) == {s.name for s in filter_specs()}
    for f in doc["filters"]:
        assert f["filter_class"] != "Generic" and f["class_bits"] == plugin_bridge.FILTER_CLASS_BITS[f["filter_class"]]
        for p in f["params"]:
            if p["type"] == "enum":
                assert 0 <= p["default"] < len(p["choices"])
            if p["type"] == "distance":
                assert p["default"]["kind"] in ("percentage", "absolute")
    for f in doc["filters"]:  # filters with mesh parameters (ICP) need MeshLab's layer choice
        assert (f["arity"] == "variable") == any(p["type"] == "mesh" for p in f["params"])


def test_segmentation_on_array_document_equals_meshset(frame, skeleton_file):
    pymeshlab = pytest.importorskip("pymeshlab")
    import meshlab_filters  # noqa: F401  (installs the MeshSet methods)

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(frame.vertices, frame.faces.astype(np.int32)), "frame")
    ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file=str(skeleton_file))
    want = np.rint(ms.current_mesh().vertex_custom_scalar_attribute_array("part")).astype(int)

    doc = ArrayDocument({0: ArrayMesh(frame.vertices, frame.faces, label="frame")})
    res = plugin_bridge.apply("Segmentation: Hierarchical Skeleton-based (thesis 4.2)", doc,
                              {"skeleton_file": str(skeleton_file)})
    m = doc.current_mesh()
    got = np.rint(m.vertex_custom_scalar_attribute_array("part")).astype(int)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.rint(m.vertex_scalar_array()).astype(int), want)
    assert m.changed >= {"quality", "colors", "attributes"} and "geometry" not in m.changed
    assert set(res["area_ratios"]) and not res["missing_parts"]
    # and the labels are right, not merely equal: most vertices carry their ground-truth part
    assert np.mean(got == frame.labels) > 0.9


def test_decimation_replaces_geometry_in_place_and_carries_attributes(frame):
    n = len(frame.vertices)
    doc = ArrayDocument({5: ArrayMesh(frame.vertices, frame.faces, label="frame",
                                      attributes={"part": frame.labels.astype(float)}, transform=np.diag([2, 2, 2, 1.0]))})
    res = plugin_bridge.apply("meshing_decimation_fast_simplification", doc,
                              {"target_face_count": len(frame.faces) // 4, "carry_attributes": "part"})
    m = doc.mesh(5)
    assert doc.current_mesh_id() == 5 and res["mesh_id"] == 5
    assert m.face_number() < len(frame.faces) // 2 and m.vertex_number() < n
    assert "geometry" in m.changed and m.has_vertex_normal()
    assert set(np.unique(m.vertex_custom_scalar_attribute_array("part"))) <= set(np.unique(frame.labels))
    np.testing.assert_allclose(m.transform_matrix(), np.diag([2, 2, 2, 1.0]))


def test_buffers_round_trip_and_changes_name_only_what_changed(frame, skeleton_file):
    v, f = frame.vertices, frame.faces
    layers = [_layer_buffers(0, v, f), _layer_buffers(3, v[:10], np.zeros((0, 3), int))]
    out = plugin_bridge.apply_from_meshlab("Skeleton: Load from JSON File", layers, 0,
                                           json.dumps({"file_name": str(skeleton_file)}))
    assert out["ok"], out.get("error")
    assert out["deleted"] == [] and len(out["layers"]) == 1
    new = out["layers"][0]
    assert new["new"] and new["id"] not in (0, 3) and new["n_vertices"] == 20
    joints = np.frombuffer(new["vertices"], "<f8").reshape(20, 3)
    np.testing.assert_allclose(joints, frame.skeleton.joints)
    edges = np.frombuffer(new["edges"], "<i4").reshape(-1, 2)
    assert len(edges) == 19
    assert out["current"] == 0 and json.loads(out["result_json"])["joints"]


def test_python_errors_become_the_filter_error_message(frame, tmp_path):
    layers = [_layer_buffers(0, frame.vertices, frame.faces)]
    missing = tmp_path / "nope.json"
    out = plugin_bridge.apply_from_meshlab("Skeleton: Load from JSON File", layers, 0,
                                           json.dumps({"file_name": str(missing)}))
    assert not out["ok"] and "nope.json" in out["error"]
    out = plugin_bridge.apply_from_meshlab("no such filter", layers, 0, "{}")
    assert not out["ok"] and "no such filter" in out["error"]
    out = plugin_bridge.apply_from_meshlab("Skeleton: Load from JSON File", layers, 0, json.dumps({"file_name": 3}))
    assert not out["ok"] and "file_name" in out["error"]
    bad = [dict(layers[0], n_vertices=len(frame.vertices) + 1)]
    out = plugin_bridge.apply_from_meshlab("Skeleton: Load from JSON File", bad, 0, "{}")
    assert not out["ok"]


def test_distance_percentage_is_relative_to_the_current_layer_diagonal():
    from meshlab_filters.meshlab.registry import Param, check_value, FilterSpec

    v = np.array([[0, 0, 0], [3, 4, 0], [0, 0, 0.0]])
    doc = ArrayDocument({0: ArrayMesh(v, np.array([[0, 1, 2]]))})
    spec = FilterSpec("compute_x", "X", "Quality Measure and Computations", "", "", (), lambda ms: None)
    p = Param("d", "distance", ("percentage", 10.0))
    assert check_value(spec, p, plugin_bridge._plugin_value(p, {"kind": "percentage", "value": 10.0}), doc)[0] == pytest.approx(0.5)
    assert check_value(spec, p, plugin_bridge._plugin_value(p, 0.25), doc)[0] == 0.25


def test_array_mesh_validates_input():
    v = np.zeros((3, 3))
    with pytest.raises(InvalidMeshError):
        ArrayMesh(v, np.array([[0, 1, 5]]))
    with pytest.raises(InvalidMeshError):
        ArrayMesh(v, np.array([[0, 1, 2]]), edges=[[0, 9]])
    with pytest.raises(InvalidMeshError):
        ArrayMesh(v, np.array([[0, 1, 2]]), transform=np.eye(3))
    m = ArrayMesh(v, np.array([[0, 1, 2]]))
    with pytest.raises(InvalidMeshError):
        m.set_quality(np.zeros(4))
    with pytest.raises(InvalidMeshError):
        ArrayDocument({0: m}, current=4)


def test_vertex_normals_of_a_flat_patch_point_along_its_normal():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [5, 5, 5.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    n = vertex_normals(v, f)
    np.testing.assert_allclose(n[:4], np.tile([0, 0, 1.0], (4, 1)))
    np.testing.assert_array_equal(n[4], 0)


def test_bridge_never_imports_pymeshlab(tmp_path):
    """Inside MeshLab pymeshlab must not be loaded: run a filter on an ArrayDocument in a clean process."""
    code = ("import sys, numpy as np\n"
            "from meshlab_filters.meshlab.array_document import ArrayDocument, ArrayMesh\n"
            "from meshlab_filters.meshlab import plugin_bridge\n"
            "from meshlab_filters.synthetic import generate_frame\n"
            "fr = generate_frame(1, motion='arm_swing', frames=4, vertices=3000)\n"
            "doc = ArrayDocument({0: ArrayMesh(fr.vertices, fr.faces)})\n"
            "plugin_bridge.apply('meshing_decimation_fast_simplification', doc, {'target_face_count': 2000})\n"
            "plugin_bridge.describe_filters()\n"
            "assert 'pymeshlab' not in sys.modules, 'pymeshlab was imported'\n"
            "print('ok', doc.current_mesh().face_number())\n")
    env = dict(os.environ, MESHLAB_FILTERS_NO_PYMESHLAB="1")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("ok")
