"""``meshlab_filters.load_run(OUT)``: a run's output folder as arrays, in one line."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from meshlab_filters.model.body_model import JOINT_NAMES, PART_NAMES, part_color_table

STEMS = ["f1", "f2", "f10"]  # natural order: f2 before f10
FAILED = "f3"


@pytest.fixture
def run(tmp_path):
    """A run folder as 'track' + 'register' write it: three frames done, one failed (no outputs)."""
    import pymeshlab

    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import Skeleton, write_skeleton
    from meshlab_filters.synthetic.procedural_body import rest_joints

    out = tmp_path / "run"
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=2)
    v, f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    frames, rows = {}, []
    for k, stem in enumerate(STEMS):
        wl = (np.arange(len(v)) + k) % 16
        adapter.save_mesh(out / "meshes" / f"{stem}.ply",
                          MeshData(v * (1 + k), f, vertex_colors=part_color_table()[wl] / 255.0, vertex_quality=wl.astype(float)))
        (out / "labels").mkdir(parents=True, exist_ok=True)
        np.save(out / "labels" / f"{stem}.npy", np.full(len(v) + 10, k + 1, np.int64))  # the INPUT had 10 more vertices
        c, s = np.cos(0.1 * k), np.sin(0.1 * k)
        rot = {p: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) for p in PART_NAMES if not (k == 2 and p == "l_hand")}
        write_skeleton(out / "skeletons" / f"{stem}.json", Skeleton(rest_joints() + 0.01 * k, rotations=rot))
        frames[stem] = {"status": "done", "file": f"{stem}.obj", "seconds": 0.5 + k, "converged": k != 1}
        rows.append([stem, 2.0 + k] + [1.0 / 15] * 15)
    frames[FAILED] = {"status": "failed", "file": f"{FAILED}.obj", "error": f"{FAILED}.obj: empty file, expected a mesh"}
    with open(out / "areas.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "total_area", *PART_NAMES])
        w.writerows(rows)
    report = {"format": "meshlab-filters-report", "version": 1,
              "stages": {"track": {"frames": frames, "input": str(tmp_path / "frames"), "parameters": {"fps": 25}}}}
    (out / "report.json").write_text(json.dumps(report))
    return out


def test_one_line_from_the_package(run):
    import meshlab_filters

    r = meshlab_filters.load_run(run)
    assert isinstance(r, meshlab_filters.Run) and isinstance(r[0], meshlab_filters.Frame)
    assert r.stems == ["f1", "f2", FAILED, "f10"] and len(r) == 4
    assert [f.stem for f in r] == r.stems


def test_whole_run_arrays(run):
    from meshlab_filters import load_run
    from meshlab_filters.model.skeleton import read_skeleton

    r = load_run(run)
    J = r.joints
    assert J.shape == (4, len(JOINT_NAMES), 3)
    np.testing.assert_array_equal(J[3], read_skeleton(run / "skeletons" / "f10.json").joints)
    assert np.isnan(J[2]).all()  # the failed frame has no skeleton
    R = r.rotations
    assert R.shape == (4, 15, 3, 3)
    assert np.isnan(R[2]).all() and np.isnan(R[3, PART_NAMES.index("l_hand")]).all()  # unmeasured: NaN, not identity
    np.testing.assert_allclose(R[1, 0] @ R[1, 0].T, np.eye(3), atol=1e-12)
    assert r.area_ratios.shape == (4, 15) and np.isnan(r.area_ratios[2]).all()
    np.testing.assert_allclose(r.total_area[[0, 1, 3]], [2.0, 3.0, 4.0])


def test_per_frame_status_from_report_json(run):
    from meshlab_filters import load_run

    r = load_run(run)
    assert r.status == {"f1": "done", "f2": "done", FAILED: "failed", "f10": "done"}
    bad = r[FAILED]
    assert bad.skeleton is None and "empty file" in bad.error
    assert [f.converged for f in r] == [True, False, None, True]
    assert r[0].input_path == run.parent / "frames" / "f1.obj"
    assert r.failed["track"] == {FAILED: f"{FAILED}.obj: empty file, expected a mesh"}
    assert r.parameters["track"]["fps"] == 25
    text = repr(r)
    assert "4 frames" in text and "1 failed" in text and "3 done" in text
    with pytest.raises(KeyError, match="no frame 'nope'"):
        r["nope"]


def test_meshes_and_labels_are_read_on_first_access(run):
    from meshlab_filters import load_run
    from meshlab_filters.io.run_data import RunFolderError

    r = load_run(run)
    f = r["f2"]
    assert "mesh on disk" in repr(f) and f._mesh is None
    assert f.vertices.shape == (162, 3) and f.faces.shape == (320, 3) and f.faces.dtype.kind == "i"
    assert "mesh loaded" in repr(f)
    np.testing.assert_array_equal(f.mesh_labels, (np.arange(162) + 1) % 16)
    np.testing.assert_array_equal(f.colors, part_color_table()[f.mesh_labels])
    # labels follow the contract: one per INPUT vertex, which need not be the working mesh's
    assert f.labels.shape == (172,) and (f.labels == 2).all()
    with pytest.raises(RunFolderError, match="did the frame fail"):
        r[FAILED].vertices
    with pytest.raises(RunFolderError, match="did the frame fail"):
        r[FAILED].labels


def test_into_open3d(run):
    o3d = pytest.importorskip("open3d")
    from meshlab_filters import load_run

    f = load_run(run)[0]
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(f.vertices), o3d.utility.Vector3iVector(f.faces))
    m.vertex_colors = o3d.utility.Vector3dVector(f.colors / 255.0)
    assert len(m.vertices) == 162 and len(m.triangles) == 320 and m.has_vertex_colors()


def test_not_a_run(tmp_path):
    from meshlab_filters import load_run
    from meshlab_filters.errors import MeshlabFiltersError

    with pytest.raises(MeshlabFiltersError, match="no such folder"):
        load_run(tmp_path / "nowhere")
    with pytest.raises(MeshlabFiltersError, match="is this the output folder of a 'track' run"):
        load_run(tmp_path)


def test_write_report_keeps_its_names(run):
    from meshlab_filters.io import run_data, write_report

    assert write_report.load_run is run_data.load_run and write_report.RunData is run_data.Run


def test_import_stays_light_and_reading_a_run_needs_no_pymeshlab(run):
    code = ("import sys, meshlab_filters; assert 'meshlab_filters.io.run_data' not in sys.modules; "
            f"r = meshlab_filters.load_run({str(run)!r}); r.joints; r.rotations; r[0].labels; repr(r); "
            "print('pymeshlab' in sys.modules)")
    env = dict(os.environ, MESHLAB_FILTERS_NO_PYMESHLAB="1")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"
