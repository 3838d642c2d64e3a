"""``export-labelled``: each input mesh written back in its own format with its labels (colour, and quality in PLY)."""
from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from meshlab_filters.model.body_model import part_color_table
from meshlab_filters.cli.main import main

FORMATS = (".ply", ".obj", ".off", ".stl")


def _shuffled_sphere(seed):
    """A sphere whose vertices are in a scrambled order, so that keeping the order is tested."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=2)
    v, f = ms.current_mesh().vertex_matrix(), ms.current_mesh().face_matrix()
    perm = np.random.default_rng(seed).permutation(len(v))
    inv = np.argsort(perm)
    return v[perm] * (1 + 0.1 * seed), inv[f]


@pytest.fixture
def run(tmp_path):
    """Input frames in four formats and a run folder whose labels are per input vertex (a made-up labelling)."""
    import pymeshlab

    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.skeleton import Skeleton, write_skeleton
    from meshlab_filters.synthetic.procedural_body import rest_joints

    frames, out = tmp_path / "frames", tmp_path / "run"
    frames.mkdir()
    entries = {}
    for i, ext in enumerate(FORMATS, start=1):
        stem = f"frame_{i:04d}"
        v, f = _shuffled_sphere(i)
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f))
        ms.save_current_mesh(str(frames / f"{stem}{ext}"))
        n = len(adapter.load_raw_arrays(frames / f"{stem}{ext}")[0])  # STL: the vertices as MeshLab merges them
        labels = (np.arange(n) * 7 + i) % 16  # every part id and 0 (unassigned)
        (out / "labels").mkdir(parents=True, exist_ok=True)
        np.save(out / "labels" / f"{stem}.npy", labels.astype(np.int64))
        write_skeleton(out / "skeletons" / f"{stem}.json", Skeleton(rest_joints()))
        entries[stem] = {"status": "done", "file": f"{stem}{ext}", "input_vertices": n}
    report = {"format": "meshlab-filters-report", "version": 1,
              "stages": {"track": {"frames": entries, "input": str(frames), "parameters": {}}}}
    (out / "report.json").write_text(json.dumps(report))
    return frames, out


def _read(path):
    """Vertices, faces, colours and quality (None when absent) of a mesh file, read by pymeshlab."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(path))
    m = ms.current_mesh()
    return (m.vertex_matrix(), m.face_matrix(), m.vertex_color_matrix() if m.has_vertex_color() else None,
            m.vertex_scalar_array() if m.has_vertex_scalar() else None)


def test_each_frame_is_written_in_its_format_with_its_labels(run, tmp_path, caplog):
    from meshlab_filters.meshlab import adapter

    caplog.set_level(logging.INFO, logger="meshlab_filters")
    frames, out = run
    dest = tmp_path / "labelled"
    assert main(["export-labelled", str(out), "--frames", str(frames), "--out", str(dest)]) == 0
    names = sorted(p.name for p in dest.iterdir())
    assert names == ["frame_0001.ply", "frame_0002.obj", "frame_0003.off", "frame_0004.ply"]  # STL holds no colours
    assert "STL files hold no vertex colours" in caplog.text
    table = part_color_table()
    for stem, name in zip(("frame_0001", "frame_0002", "frame_0003", "frame_0004"), names):
        labels = np.load(out / "labels" / f"{stem}.npy")
        src = next(frames.glob(f"{stem}.*"))
        v_in, f_in, _ = adapter.load_raw_arrays(src)
        v, f, c, q = _read(dest / name)
        np.testing.assert_allclose(v, v_in, atol=1e-6)  # same vertices, same order
        np.testing.assert_array_equal(f, f_in)
        np.testing.assert_allclose(c[:, :3] * 255, table[labels], atol=1.01)  # 8-bit colours
        if name.endswith(".ply"):
            np.testing.assert_array_equal(q, labels)


def test_an_independent_reader_sees_the_part_colours(run, tmp_path):
    o3d = pytest.importorskip("open3d")
    frames, out = run
    dest = tmp_path / "labelled"
    assert main(["export-labelled", str(out), "--out", str(dest)]) == 0  # frames folder from report.json
    labels = np.load(out / "labels" / "frame_0001.npy")
    mesh = o3d.io.read_triangle_mesh(str(dest / "frame_0001.ply"))
    np.testing.assert_allclose(np.asarray(mesh.vertex_colors) * 255, part_color_table()[labels], atol=1.01)


def test_the_default_folder_is_inside_the_run_and_the_inputs_are_untouched(run):
    frames, out = run
    before = {p.name: p.read_bytes() for p in frames.iterdir()}
    assert main(["export-labelled", str(out)]) == 0
    assert len(list((out / "labelled").iterdir())) == len(FORMATS)
    assert {p.name: p.read_bytes() for p in frames.iterdir()} == before


def test_the_input_folder_and_the_runs_own_folders_are_refused(run, capsys):
    frames, out = run
    for dest in (frames, frames / "sub", out / "meshes", out / "labels"):
        assert main(["export-labelled", str(out), "--out", str(dest)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "expected a folder" in err
    assert not (frames / "sub").exists() and not (out / "meshes").exists()
    assert sorted(p.suffix for p in frames.iterdir()) == sorted(FORMATS)


def test_without_a_recorded_frames_folder_it_asks_for_one(run, capsys):
    frames, out = run
    (out / "report.json").unlink()
    assert main(["export-labelled", str(out)]) == 2
    assert "--frames" in capsys.readouterr().err
    assert not (out / "labelled").exists()
    assert main(["export-labelled", str(out), "--frames", str(frames)]) == 0


def test_labels_that_do_not_fit_the_input_file_are_refused(run, tmp_path, capsys):
    frames, out = run
    np.save(out / "labels" / "frame_0001.npy", np.zeros(5, np.int64))
    assert main(["export-labelled", str(out), "--out", str(tmp_path / "l")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "frame_0001.ply" in err and "5" in err
