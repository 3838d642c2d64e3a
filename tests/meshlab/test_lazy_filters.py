"""Installing the custom filters imports no algorithm (issue 15): names, docs and parameters are declared
eagerly, the implementation is imported when a filter is first applied. About 3 s.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

#: modules the filters wrap: none may be loaded by ``import meshlab_filters, pymeshlab``
ALGORITHMS = ("scipy.spatial", "scipy.sparse", "meshlab_filters.segmentation.segment_by_skeleton",
              "meshlab_filters.registration.icp", "meshlab_filters.registration.curvature_features",
              "meshlab_filters.preprocessing.decimate_with_fast_simplification",
              "meshlab_filters.skeleton.initialise_from_geodesic_bands",
              "meshlab_filters.skeleton.realign_to_segmentation", "meshlab_filters.tracking.track_frame")

PROBE = """
import json, sys
import meshlab_filters, pymeshlab
from meshlab_filters.meshlab import registry
names = registry.filter_list() + list(registry.deprecated_names())
docs = {n: getattr(pymeshlab.MeshSet, n).__doc__ for n in names}
print(json.dumps({"loaded": [m for m in %r if m in sys.modules], "names": names, "docs": docs}))
"""


def _run(code: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_installing_the_filters_imports_no_algorithm_and_keeps_names_and_docs():
    pytest.importorskip("pymeshlab")
    got = _run(PROBE % (ALGORITHMS,))
    assert got["loaded"] == [], f"expected no algorithm module after install, found {got['loaded']}"
    assert len(got["names"]) >= 10
    seg = got["docs"]["compute_segmentation_by_skeleton_per_vertex"]
    assert "inward_rays" in seg and "References" in seg and "thesis section 4.2" in seg
    icp = got["docs"]["compute_matrix_by_normal_weighted_icp"]
    assert "refinement_iterations" in icp and "max_correspondence_distance" in icp


def test_choices_spelled_out_in_the_filter_module_are_the_icps():
    from meshlab_filters.meshlab.filters import registration as wrapper
    from meshlab_filters.meshlab.registry import get_filter
    from meshlab_filters.registration import icp

    assert wrapper.ERRORS == icp.ERRORS and wrapper.UPDATES == icp.UPDATES
    spec = get_filter("compute_matrix_by_normal_weighted_icp")
    assert spec.param("error").choices == icp.ERRORS
    assert spec.param("update").choices == ("default",) + icp.UPDATES


def test_defaults_are_the_options_of_the_algorithms():
    from meshlab_filters.meshlab.registry import get_filter
    from meshlab_filters.segmentation.segment_by_skeleton import SegmentationOptions
    from meshlab_filters.tracking.track_frame import TrackingOptions

    seg = get_filter("compute_segmentation_by_skeleton_per_vertex")
    for name in ("inward_rays", "hierarchy", "filtering", "intersections"):
        assert seg.param(name).default == getattr(SegmentationOptions(), name)
    rec = get_filter("compute_segmentation_by_skeleton_recursion_per_vertex")
    assert rec.param("max_iterations").default == TrackingOptions().max_iterations
    assert rec.param("tolerance").default == TrackingOptions().tolerance


def test_a_filter_imports_its_algorithm_on_first_call_and_works():
    """The curvature filter and the ICP in a fresh interpreter: the first call loads the module, the
    ICP recovers a known rotation."""
    pytest.importorskip("pymeshlab")
    code = """
import json, sys
import numpy as np
import meshlab_filters, pymeshlab
ms = pymeshlab.MeshSet()
ms.create_sphere(subdiv=3)
before = "meshlab_filters.registration.icp" in sys.modules
ms.compute_scalar_by_surface_curvature_feature_per_vertex(percentile=100.0)
v = ms.current_mesh().vertex_matrix() * np.array([1.0, 0.7, 0.4])
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.meshlab import adapter
f = ms.current_mesh().face_matrix()
ref = adapter.add_layer(ms, MeshData(v, f), "ref")
a = np.radians(5.0)
R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
src = adapter.add_layer(ms, MeshData(v @ R.T, f), "src")
out = ms.compute_matrix_by_normal_weighted_icp(reference_mesh=ref, source_mesh=src, feature_percentile=100.0,
                                                max_iterations=100, relative_error_change=1e-9)
print(json.dumps({"before": before, "after": "meshlab_filters.registration.icp" in sys.modules,
                  "angle": out["rotation_angle_degrees"]}))
"""
    got = _run(code)
    assert not got["before"] and got["after"]
    assert abs(got["angle"] - 5.0) < 0.05, got


def test_shipped_presets_still_check():
    pytest.importorskip("pymeshlab")
    from meshlab_filters.meshlab.mlx import check_preset, read_preset, shipped_presets

    names = shipped_presets()
    assert names
    for name in names:  # every step's filter (built-in or custom) and parameters are known
        check_preset(read_preset(name))
