"""Bad input on a real sequence: every case gets its clear message, the other frames are unaffected."""
from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pymeshlab
import pytest

from meshlab_filters.cli.main import main


def _save_raw(path, v, f, colors=None):
    ms = pymeshlab.MeshSet()
    kw = {} if colors is None else {"v_color_matrix": colors}
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(v, float), face_matrix=np.asarray(f, np.int32), **kw), "m")
    ms.save_current_mesh(str(path), save_vertex_color=colors is not None)


@pytest.fixture(scope="module")
def bad_sequence(tmp_path_factory):
    from meshlab_filters.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("bad")
    seq = generate_sequence(base / "seq", motion="arm_swing", frames=7, vertices=6000, cameras=8, seed=5, progress=False)
    src = base / "frames"
    src.mkdir()
    frames = sorted((seq / "frames").glob("*.ply"))
    for p in frames:
        shutil.copy(p, src / p.name)
    load = pymeshlab.MeshSet()
    load.load_new_mesh(str(frames[2]))
    m = load.current_mesh()
    v, f, c = m.vertex_matrix(), m.face_matrix(), m.vertex_color_matrix()
    v_nan = v.copy()
    v_nan[:7] = math.nan
    _save_raw(src / "frame_0003.ply", v_nan, f, c)                                     # NaN coordinates
    _save_raw(src / "frame_0004.ply", v, np.vstack([f[:, [0, 2, 1]], f[:50, [0, 2, 1]], [[0, 0, 1]]]), c)  # inside out, duplicate, degenerate
    _save_raw(src / "frame_0005.ply", v * 100.0, f, c)                                # wrong unit
    (src / "frame_0006.ply").unlink()
    _save_raw(src / "frame_0006.obj", v, f)                                           # other format, no colours
    (src / "frame_0007.ply").rename(src / "frame_0009.ply")                           # gap in the numbering
    (src / "zz_empty.ply").write_bytes(b"")
    (src / "zz_garbage.ply").write_text("this is not a mesh\n")
    _save_raw(src / "zz_points.ply", v[:500], np.zeros((0, 3)))                        # point cloud
    _save_raw(src / "zz_triangle.ply", v[:3], [[0, 1, 2]])                             # one triangle
    return seq, src


def test_each_bad_frame_is_recorded_and_the_others_are_tracked(bad_sequence, tmp_path, capsys):
    seq, src = bad_sequence
    out = tmp_path / "out"
    code = main(["track", str(src), "--out", str(out), "--skeleton", str(seq / "gt" / "skeletons" / "frame_0001.json")])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err  # the run went on: failures are recorded, not fatal
    stage = json.loads((out / "report.json").read_text())["stages"]["track"]
    frames = stage["frames"]
    expect_failed = {"frame_0005": "a different unit", "zz_empty": "empty file", "zz_garbage": "cannot read as a mesh",
                     "zz_points": "point cloud without faces", "zz_triangle": "only 1 usable faces"}
    for stem, words in expect_failed.items():
        assert frames[stem]["status"] == "failed" and words in frames[stem]["error"], (stem, frames[stem])
    for stem in ("frame_0001", "frame_0002", "frame_0003", "frame_0004", "frame_0006", "frame_0009"):
        assert frames[stem]["status"] == "done", (stem, frames[stem])
    assert any("NaN/Inf" in r for r in frames["frame_0003"]["repairs"])
    assert any("inside out" in r for r in frames["frame_0004"]["repairs"])
    assert any("duplicate" in r for r in frames["frame_0004"]["repairs"])
    assert any("no vertex colours" in w for w in frames["frame_0006"]["warnings"])
    assert any("gap in the frame numbering" in w for w in stage["warnings"])
    assert any("mixed file formats" in w for w in stage["warnings"])
    # labels stay on the input file's vertices, NaN vertices unassigned
    lab = np.load(out / "labels" / "frame_0003.npy")
    truth = np.load(seq / "gt" / "labels" / "frame_0003.npy")
    assert lab.shape == truth.shape and (lab[:7] == 0).all()
    keep = truth > 0
    assert np.mean(lab[keep] == truth[keep]) > 0.85


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["joints"].pop("l_knee"), "joint 'l_knee' is missing"),
    (lambda d: d["joints"].__setitem__("neck", [float("nan"), 0, 0]), "joint 'neck': expected finite numbers"),
    (lambda d: d["joints"].__setitem__("pelvis", "0 0 0"), "joint 'pelvis': expected a list"),
    (lambda d: d.__setitem__("joints", {k: [x + 50.0 for x in p] for k, p in d["joints"].items()}), "lie near the mesh"),
])
def test_bad_skeleton_json_stops_the_run_with_one_message(bad_sequence, tmp_path, capsys, mutate, message):
    seq, src = bad_sequence
    data = json.loads((seq / "gt" / "skeletons" / "frame_0001.json").read_text())
    mutate(data)
    bad = tmp_path / "init.json"
    bad.write_text(json.dumps(data))
    code = main(["track", str(src), "--out", str(tmp_path / "out"), "--skeleton", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "out" / "skeletons").exists() or not list((tmp_path / "out" / "skeletons").iterdir())


def test_output_folder_that_cannot_be_created(bad_sequence, tmp_path, capsys):
    """(Permissions do not stop root, so a file stands where a folder is needed.)"""
    seq, src = bad_sequence
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    assert main(["track", str(src), "--out", str(blocker / "out")]) == 2
    err = capsys.readouterr().err
    assert "cannot create output folder" in err and "Traceback" not in err
