"""The C++ bridge plugin inside Debian 12's MeshLab 2020.09: meshlabserver runs our presets.

Skipped (with the reason) when meshlabserver, xvfb-run or the installed plugin
is absent; set them up with ``apt-get install meshlab xvfb`` and
``meshlab-filters meshlab-plugin install`` (see docs/MESHLAB_PLUGIN.md).
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from meshlab_filters.meshlab import plugin_build as mpc

pytestmark = [
    pytest.mark.skipif(shutil.which("meshlabserver") is None, reason="meshlabserver (Debian's meshlab 2020.09) not installed"),
    pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run not installed (apt-get install xvfb)"),
]


def _installed_command(*args, cwd):
    """``meshlab-filters ARGS`` of the package installed in this Python, as a user runs it.

    A subprocess started outside the checkout with no PYTHONPATH: it imports the
    installed ``meshlab_filters`` (pytest's own imports come from the checkout),
    so the build compiles the C++ sources the installation ships.
    """
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = "import sys; from meshlab_filters.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module", autouse=True)
def installed_plugin(tmp_path_factory):
    """The bridge plugin in MeshLab's plugin folder: built and installed here when MeshLab's sources are at hand."""
    target = mpc.DEBIAN_PLUGIN_DIR / mpc.PLUGIN_FILE
    if not target.is_file():
        try:
            mpc.check_prerequisites("meshlab")
        except mpc.PrerequisiteError as exc:  # no sources, no compiler, ...: say so
            pytest.skip(f"bridge plugin not installed and not buildable here ({exc}); "
                        "see docs/MESHLAB_PLUGIN.md: meshlab-filters meshlab-plugin install")
        proc = _installed_command("meshlab-plugin", "install", cwd=tmp_path_factory.mktemp("install"))
        if proc.returncode == 2 and "cannot write to" in proc.stderr:
            pytest.skip(f"bridge plugin not installed and not installable here: {proc.stderr.strip()}")
        assert proc.returncode == 0 and target.is_file(), proc.stderr[-3000:]
    return target

SEGMENT = "Segmentation: Hierarchical Skeleton-based (thesis 4.2)"


@pytest.fixture(scope="module")
def frame_file(tmp_path_factory):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(2, motion="arm_swing", frames=4, vertices=8000)
    path = tmp_path_factory.mktemp("frame") / "frame.ply"
    adapter.save_mesh(path, MeshData(fr.vertices, fr.faces))
    return path


def _pure_python(frame_file, preset_path):
    import pymeshlab

    import meshlab_filters
    from meshlab_filters.meshlab import adapter

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(frame_file))
    with adapter.quiet_stdout():
        meshlab_filters.run_preset(ms, str(preset_path))
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_number(), np.rint(m.vertex_scalar_array()).astype(int)


def _meshlabserver(frame_file, preset_path, tmp_path):
    import pymeshlab

    script = tmp_path / "script_2020.mlx"
    script.write_text(mpc.preset_for_meshlab_2020(preset_path.read_text(encoding="utf-8")), encoding="utf-8")
    out = tmp_path / "out.ply"
    proc = mpc.run_meshlabserver(["-i", str(frame_file), "-o", str(out), "-m", "vc", "vq", "-s", str(script)])
    assert out.is_file(), proc.stdout[-2000:]
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(out))
    m = ms.current_mesh()
    return m.vertex_matrix(), m.face_number(), np.rint(m.vertex_scalar_array()).astype(int), proc.stdout


def test_meshlabserver_runs_cleanup_then_segment_with_the_same_labels_as_python(frame_file, tmp_path):
    from scipy.spatial import cKDTree

    from meshlab_filters.meshlab.mlx import shipped_preset_path

    preset = shipped_preset_path("cleanup_then_segment")
    v_py, nf_py, labels_py = _pure_python(frame_file, preset)
    v_ml, nf_ml, labels_ml, log = _meshlabserver(frame_file, preset, tmp_path)
    assert SEGMENT in log
    assert nf_ml == nf_py and len(v_ml) == len(v_py)
    # MeshLab 2020.09 is single precision: match vertices by position (float rounding only)
    dist, idx = cKDTree(v_py).query(v_ml)
    assert dist.max() < 1e-5 * np.ptp(v_py, axis=0).max()
    assert set(np.unique(labels_ml)) == set(range(1, 16))
    np.testing.assert_array_equal(labels_ml, labels_py[idx])


def test_meshlabserver_decimation_replaces_the_geometry_then_segments_like_python(frame_file, tmp_path):
    """Decimation (new topology written back into MeshLab's layer) followed by segmentation with a skeleton file."""
    from scipy.spatial import cKDTree

    from meshlab_filters.meshlab.mlx import shipped_preset_path
    from meshlab_filters.model.skeleton import write_skeleton
    from meshlab_filters.synthetic import generate_frame

    skeleton_file = tmp_path / "skeleton.json"
    write_skeleton(skeleton_file, generate_frame(2, motion="arm_swing", frames=4, vertices=8000).skeleton)
    text = shipped_preset_path("cleanup_then_segment").read_text(encoding="utf-8")
    text = text.replace('name="target_face_count" value="40000"', 'name="target_face_count" value="4000"')
    text = text.replace('name="skeleton_file" value=""', f'name="skeleton_file" value="{skeleton_file}"')
    assert 'value="4000"' in text and str(skeleton_file) in text
    preset = tmp_path / "decimate_then_segment.mlx"
    preset.write_text(text, encoding="utf-8")
    v_py, nf_py, labels_py = _pure_python(frame_file, preset)
    v_ml, nf_ml, labels_ml, _ = _meshlabserver(frame_file, preset, tmp_path)
    assert nf_ml == nf_py <= 4000 and len(v_ml) == len(v_py)
    # MeshLab 2020.09 keeps single-precision coordinates, so the collapses see rounded input: positions agree
    # to ~1e-4 of the body size (measured 2e-4 of 1.75), labels to the vertex (>= 99 % asserted)
    dist, idx = cKDTree(v_py).query(v_ml)
    assert dist.max() < 1e-3 * np.ptp(v_py, axis=0).max()
    assert np.mean(labels_ml == labels_py[idx]) >= 0.99


def test_a_python_error_fails_the_meshlabserver_script_with_its_message(frame_file, tmp_path):
    from meshlab_filters.meshlab.mlx import shipped_preset_path

    # meshlabserver 2020.09 asserts that a script step lists every parameter, in order: reuse the preset's step
    text = shipped_preset_path("cleanup_then_segment").read_text(encoding="utf-8")
    step = text[text.index(f'<filter name="{SEGMENT}">'):text.index("</filter>", text.index(SEGMENT)) + len("</filter>")]
    missing = tmp_path / "missing_skeleton.json"
    step = step.replace('name="skeleton_file" value=""', f'name="skeleton_file" value="{missing}"')
    assert str(missing) in step
    script = tmp_path / "bad.mlx"
    script.write_text(mpc.preset_for_meshlab_2020(f"<!DOCTYPE FilterScript>\n<FilterScript>\n {step}\n</FilterScript>\n"),
                      encoding="utf-8")
    proc = mpc.run_meshlabserver(["-i", str(frame_file), "-o", str(tmp_path / "o.ply"), "-s", str(script)], check=False)
    text = proc.stdout + proc.stderr
    assert "missing_skeleton.json" in text
    assert not (tmp_path / "o.ply").exists()


def test_preset_for_meshlab_2020_renames_only_changed_builtins():
    text = ('<filter name="Repair non Manifold Edges">\n  <Param type="RichEnum" name="method" value="1" '
            'enum_cardinality="2"/>\n </filter>\n <filter name="Re-Orient all faces coherently"/>\n'
            f' <filter name="{SEGMENT}"/>')
    out = mpc.preset_for_meshlab_2020(text)
    assert '<filter name="Repair non Manifold Edges by splitting vertices"/>' in out
    assert "coherentely" in out and f'<filter name="{SEGMENT}"/>' in out
    opened = mpc.preset_for_meshlab_2020('<Param type="RichOpenFile" name="skeleton_file" value="a.json"/>')
    assert 'exts_cardinality="0"' in opened and 'value="a.json"' in opened


# --------------------------------------------------------------------------
# target (b): pymeshlab 2025.7 loads the same bridge (built against MeshLab 2025.07 headers)
_PYMESHLAB_SCRIPT = r"""
import json, sys
import numpy as np
import pymeshlab
from meshlab_filters.meshlab import plugin_build as mpc
mpc.load_pymeshlab_plugin(sys.argv[1])
from meshlab_filters.meshlab import adapter
names = set(pymeshlab.filter_list())
ms = pymeshlab.MeshSet()
ms.load_new_mesh(sys.argv[2])
with adapter.quiet_stdout():
    ms.load_filter_script(sys.argv[3])
    ms.apply_filter_script()
    ms.save_filter_script(sys.argv[4])
m = ms.current_mesh()
np.save(sys.argv[5], np.rint(m.vertex_scalar_array()).astype(int))
part = np.rint(m.vertex_custom_scalar_attribute_array("part")).astype(int)
try:
    ms.apply_filter("generate_skeleton_from_json_file", file_name="/nonexistent/skeleton.json")
    error = ""
except pymeshlab.PyMeshLabException as exc:
    error = str(exc)
# new layers with edges, replaced geometry, mesh parameters and layer transforms
from meshlab_filters.model.skeleton import read_skeleton
ms2 = pymeshlab.MeshSet()
ms2.load_new_mesh(sys.argv[2])
ms2.apply_filter("generate_skeleton_from_json_file", file_name=sys.argv[6])
ms2.set_current_mesh(1)
skel = ms2.current_mesh()
skeleton = [skel.vertex_number(), skel.edge_number(),
            float(np.abs(skel.vertex_matrix() - read_skeleton(sys.argv[6]).joints).max())]
ms2.set_current_mesh(0)
dec = ms2.apply_filter("meshing_decimation_fast_simplification", target_face_count=3000)
v = ms2.current_mesh().vertex_matrix()
f = ms2.current_mesh().face_matrix()
th = np.deg2rad(3.0)
R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
ms2.add_mesh(pymeshlab.Mesh(v @ R.T, f), "rotated")
ms2.compute_normal_per_vertex()
src = ms2.current_mesh_id()
ms2.apply_filter("compute_matrix_by_normal_weighted_icp", reference_mesh=0, source_mesh=src, feature_percentile=100.0)
T = ms2.mesh(src).transform_matrix()
print(json.dumps({"ours": sorted(n for n in names if n in {"compute_segmentation_by_skeleton_per_vertex",
                                                            "meshing_decimation_fast_simplification"}),
                  "part_equals_quality": bool((part == np.load(sys.argv[5])).all()), "error": error,
                  "skeleton": skeleton, "decimated_faces": ms2.mesh(0).face_number(), "decimation": dec,
                  "icp_rotation_error": float(np.abs(T[:3, :3] - R.T).max())}))
"""


def _pymeshlab_plugin(tmp_path):
    try:
        return mpc.built_pymeshlab_plugin()
    except mpc.PrerequisiteError:
        pass
    try:  # build it here (from the installed package's sources) when MeshLab 2025.07's sources are at hand
        mpc.check_prerequisites("pymeshlab")
    except mpc.PrerequisiteError as exc:
        pytest.skip(f"pymeshlab build of the bridge plugin not available ({exc})")
    proc = _installed_command("meshlab-plugin", "build", "--target", "pymeshlab", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return mpc.built_pymeshlab_plugin()


def test_pymeshlab_load_plugin_runs_a_mixed_preset_like_run_preset(frame_file, tmp_path):
    import json
    import subprocess
    import sys

    from meshlab_filters.meshlab.mlx import shipped_preset_path

    plugin = _pymeshlab_plugin(tmp_path)
    preset = shipped_preset_path("cleanup_then_segment")
    _, nf_py, labels_py = _pure_python(frame_file, preset)
    saved, labels_file = tmp_path / "saved.mlx", tmp_path / "labels.npy"
    from meshlab_filters.synthetic import generate_frame
    from meshlab_filters.model.skeleton import write_skeleton

    skeleton_file = tmp_path / "skeleton.json"
    write_skeleton(skeleton_file, generate_frame(2, motion="arm_swing", frames=4, vertices=8000).skeleton)
    proc = subprocess.run([sys.executable, "-c", _PYMESHLAB_SCRIPT, str(plugin), str(frame_file), str(preset),
                           str(saved), str(labels_file), str(skeleton_file)], capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["ours"] == ["compute_segmentation_by_skeleton_per_vertex", "meshing_decimation_fast_simplification"]
    np.testing.assert_array_equal(np.load(labels_file), labels_py)
    assert out["part_equals_quality"]
    # pymeshlab's own save_filter_script records our filters by their MeshLab names
    text = saved.read_text(encoding="utf-8")
    assert f'<filter name="{SEGMENT}">' in text and "Remove Duplicate Vertices" in text
    # a Python error becomes pymeshlab's exception, with the message
    assert "skeleton.json" in out["error"]
    # a new edge-mesh layer (20 joints, 19 bones), geometry replaced in place, results returned as numbers
    assert out["skeleton"][:2] == [20, 19] and out["skeleton"][2] < 1e-9
    assert out["decimated_faces"] <= 3000 and out["decimation"]["face_count"] == out["decimated_faces"]
    # the ICP filter (two mesh parameters) wrote the source layer's transform: the inverse rotation
    assert out["icp_rotation_error"] < 1e-3


def test_a_python_that_cannot_start_does_not_abort_meshlab(frame_file, tmp_path, monkeypatch):
    """Py_InitializeFromConfig's failure becomes a message; MeshLab runs on without our filters."""
    monkeypatch.setenv("PYTHONHOME", str(tmp_path / "no_python_here"))
    out = tmp_path / "copy.ply"
    proc = mpc.run_meshlabserver(["-i", str(frame_file), "-o", str(out)], check=False)
    assert "Python did not start" in proc.stderr
    assert proc.returncode == 0 and out.is_file()  # plain load/save still works
