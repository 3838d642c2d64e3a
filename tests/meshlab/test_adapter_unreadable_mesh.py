"""An unreadable mesh file gives one sentence: which file, what is wrong with it (issue 13, item 4).

pymeshlab's own message spans five lines (``Unable to open file: …\\nError
encountered while loading file:\\n"f.ply"\\n\\nError details: Header not
found``); it reached the log and ``report.json`` as it was.
"""
from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest

from meshlab_filters.meshlab import adapter
from meshlab_filters.cli.main import main
from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.mesh_data import MeshData

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])

PYMESHLAB_WORDING = ("Unable to open file", "Error encountered", "Error details", "File does not exists")


def _write(tmp_path, name):
    """Make the bad file ``name`` in ``tmp_path``; return its path."""
    p = tmp_path / name
    if name == "folder.ply":
        p.mkdir()
    elif name == "empty.ply":
        p.write_bytes(b"")
    elif name == "truncated.ply":
        adapter.save_mesh(tmp_path / "whole.ply", MeshData(V, F), binary=False)
        text = (tmp_path / "whole.ply").read_text()
        p.write_text(text[: text.index("end_header") + len("end_header\n") + 10])
    elif name == "no_vertex_line.ply":
        p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n0\n1\n2\n")
    elif name != "missing.ply":
        p.write_text("this is not a mesh\n")
    return p


# file name -> the words the sentence must hold after "<path>: "
CASES = {
    "garbage.ply": r"cannot read as a mesh: not a valid PLY file \(pymeshlab: header not found\)",
    "garbage.obj": r"cannot read as a mesh: not a valid OBJ file \(pymeshlab: no vertex found\)",
    "garbage.off": r"cannot read as a mesh: not a valid OFF file \(pymeshlab: invalid file\)",
    "garbage.stl": r"cannot read as a mesh: not a valid STL file \(pymeshlab: malformed file\)",
    "garbage.glb": r"cannot read as a mesh: not a valid GLB file \(pymeshlab: failed opening gltf file: .+\)",
    "truncated.ply": r"cannot read as a mesh: not a valid PLY file \(pymeshlab: unexpected EOF\)",
    "no_vertex_line.ply": r"cannot read as a mesh: not a valid PLY file \(pymeshlab: no vertex field found\)",
    "empty.ply": r"empty file, expected a mesh",
    "missing.ply": r"no such file \(expected a mesh file\)",
    "folder.ply": r"a folder, expected a mesh file",
    "mesh.qqq": r"unknown mesh format '\.qqq' \(expected one of \.ply, \.obj, .+\)",
    "mesh": r"no file extension, so the mesh format is unknown \(expected one of \.ply, \.obj, .+\)",
}


@pytest.mark.parametrize("name", list(CASES))
def test_one_sentence_names_the_file_and_the_problem(tmp_path, name):
    path = _write(tmp_path, name)
    with pytest.raises(InvalidMeshError) as err:
        adapter.load_mesh(path)
    msg = str(err.value)
    assert "\n" not in msg and not any(w in msg for w in PYMESHLAB_WORDING), msg
    assert re.fullmatch(re.escape(str(path)) + ": " + CASES[name], msg), msg
    with pytest.raises(InvalidMeshError, match=re.escape(str(path))):
        adapter.load_raw_arrays(path)   # what the sequence commands call first


def test_the_pymeshlab_text_is_turned_into_one_sentence():
    text = ('Unable to open file: /data/mixed/frame_0003.ply\nError encountered while loading file:\n'
            '"frame_0003.ply"\n\nError details: Header not found')
    assert (adapter.unreadable_mesh_message("mixed/frame_0003.ply", text)
            == "mixed/frame_0003.ply: cannot read as a mesh: not a valid PLY file (pymeshlab: header not found)")
    assert (adapter.unreadable_mesh_message("a.ply", "")
            == "a.ply: cannot read as a mesh: not a valid PLY file (pymeshlab: no reason given)")


def test_a_garbage_frame_is_one_line_in_the_log_and_in_report_json(tmp_path, capsys, caplog):
    from meshlab_filters.synthetic import generate_sequence

    seq = generate_sequence(tmp_path / "s", motion="arm_swing", frames=3, vertices=3000, cameras=8, seed=5,
                            progress=False)
    src = tmp_path / "frames"
    shutil.copytree(seq / "frames", src)
    (src / "frame_0002.ply").write_text("garbage\n")
    out = tmp_path / "out"
    assert main(["run-preset", "cleanup", str(src), "--out", str(out)]) == 0
    err = capsys.readouterr().err + caplog.text
    error = json.loads((out / "report.json").read_text())["stages"]["run-preset"]["frames"]["frame_0002"]["error"]
    assert error == f"{src / 'frame_0002.ply'}: cannot read as a mesh: not a valid PLY file (pymeshlab: header not found)"
    assert not any(w in err for w in PYMESHLAB_WORDING), err
    lines = [ln for ln in err.splitlines() if "frame_0002" in ln]
    assert lines and all("header not found" in ln for ln in lines), err


def test_the_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    bad = _write(tmp_path, "garbage.ply")
    assert main(["init-skeleton", str(bad), "--out", str(tmp_path / "out" / "skeleton.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err and "header not found" in err, err
