"""No library call depends on or changes the working directory (issue 13, item 2).

pymeshlab changes the process's working directory to the folder of a file it
fails to load and leaves it there. With a relative frames folder, one garbage
frame then made every later frame "no such file". Every sequence command runs
here from the parent folder with relative paths and one unreadable frame.
"""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from meshlab_filters.meshlab import adapter
from meshlab_filters.cli.main import main
from meshlab_filters.errors import InvalidMeshError

GOOD = ("frame_0001", "frame_0002", "frame_0004", "frame_0005")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """A 5-frame synthetic sequence (3000 vertices) with its ground truth."""
    from meshlab_filters.synthetic import generate_sequence

    return generate_sequence(tmp_path_factory.mktemp("seq") / "s", motion="turn360", frames=5, vertices=3000,
                             cameras=8, seed=3, progress=False)


@pytest.fixture
def workdir(sequence, tmp_path, monkeypatch):
    """``tmp_path`` as working directory, holding ``mixed/`` (frame 3 is garbage) and ``init.json``."""
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for p in sorted((sequence / "frames").iterdir()):
        shutil.copy(p, mixed / p.name)
    (mixed / "frame_0003.ply").write_text("garbage\n")
    shutil.copy(sequence / "gt" / "skeletons" / "frame_0001.json", tmp_path / "init.json")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _frames(out: Path, stage: str) -> dict:
    return json.loads((out / "report.json").read_text())["stages"][stage]["frames"]


def _one_bad_frame(frames: dict) -> None:
    assert sorted(s for s, e in frames.items() if e["status"] == "done") == list(GOOD), frames
    bad = frames["frame_0003"]
    assert bad["status"] == "failed"
    assert "frame_0003.ply" in bad["error"] and "header not found" in bad["error"], bad["error"]


@pytest.mark.parametrize("workers", [1, 2])
def test_track_with_a_relative_folder_and_a_bad_frame(workdir, workers):
    code = main(["track", "mixed", "--out", "o", "--skeleton", "init.json", "--workers", str(workers)])
    assert code == 0
    assert Path.cwd() == workdir
    _one_bad_frame(_frames(workdir / "o", "track"))
    for stem in GOOD:
        for sub, ext in (("skeletons", "json"), ("labels", "npy"), ("meshes", "ply")):
            assert (workdir / "o" / sub / f"{stem}.{ext}").is_file()
    assert not (workdir / "mixed" / "o").exists()  # nothing went to where pymeshlab had moved


@pytest.mark.parametrize("workers", [1, 2])
def test_run_preset_with_a_relative_folder_and_a_bad_frame(workdir, workers):
    assert main(["run-preset", "cleanup", "mixed", "--out", "p", "--workers", str(workers)]) == 0
    assert Path.cwd() == workdir
    _one_bad_frame(_frames(workdir / "p", "run-preset"))
    assert sorted(p.stem for p in (workdir / "p" / "meshes").glob("*.ply")) == list(GOOD)


@pytest.mark.parametrize("workers", [1, 2])
def test_batch_with_a_relative_folder_and_a_bad_frame(workdir, sequence, workers):
    seqs = workdir / "seqs"
    for name in ("a", "b"):
        (seqs / name).mkdir(parents=True)
        shutil.copy(workdir / "init.json", seqs / name / "init_skeleton.json")
    for p in sorted((workdir / "mixed").iterdir()):
        shutil.copy(p, seqs / "a" / p.name)                     # a: frame 3 is garbage
    for p in sorted((sequence / "frames").iterdir()):
        shutil.copy(p, seqs / "b" / p.name)                     # b: all good, runs after a
    code = main(["batch", "seqs", "--out", "bo", "--workers", str(workers), "--no-register"])
    assert Path.cwd() == workdir
    assert code == 1  # a is partial
    rep = json.loads((workdir / "bo" / "batch_report.json").read_text())["sequences"]
    assert rep["a"]["status"] == "partial" and rep["b"]["status"] == "done", rep
    _one_bad_frame(_frames(workdir / "bo" / "a", "track"))
    assert all(e["status"] == "done" for e in _frames(workdir / "bo" / "b", "track").values())


def test_register_and_report_over_a_relative_out_after_a_bad_frame(workdir, sequence):
    assert main(["track", "mixed", "--out", "o", "--skeleton", "init.json"]) == 0
    assert main(["register", "o"]) == 0
    for stem in GOOD:
        assert "rotations" in json.loads((workdir / "o" / "skeletons" / f"{stem}.json").read_text())
    assert main(["report", "o"]) == 0
    assert (workdir / "o" / "report" / "index.html").is_file()
    assert Path.cwd() == workdir


def test_synth_writes_into_the_relative_out_after_a_failed_load(workdir):
    with pytest.raises(InvalidMeshError, match="frame_0003.ply"):
        adapter.load_mesh("mixed/frame_0003.ply")
    assert Path.cwd() == workdir
    assert main(["synth", "--frames", "2", "--vertices", "3000", "--cameras", "8", "--out", "synth"]) == 0
    assert sorted(p.name for p in (workdir / "synth" / "frames").iterdir()) == ["frame_0001.ply", "frame_0002.ply"]
    assert not (workdir / "mixed" / "synth").exists()


@pytest.mark.parametrize("name, content", [("frame_0003.ply", "garbage\n"), ("t.obj", "garbage\n"),
                                           ("t.off", "garbage\n"), ("t.stl", "garbage\n")])
def test_a_failed_load_keeps_the_working_directory(workdir, name, content):
    (workdir / "mixed" / name).write_text(content)
    with pytest.raises(InvalidMeshError):
        adapter.load_mesh(Path("mixed") / name)
    assert Path.cwd() == workdir
    assert adapter.load_mesh("mixed/frame_0001.ply").n_vertices > 1000  # relative paths still mean the same


def test_kept_working_directory_restores_whatever_the_body_did(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    with pytest.raises(RuntimeError):
        with adapter.kept_working_directory():
            os.chdir(tmp_path / "elsewhere")
            raise RuntimeError("boom")
    assert Path.cwd() == tmp_path


def test_list_frames_and_find_sequences_give_absolute_paths(workdir):
    from meshlab_filters.pipeline.run_batch import find_sequences
    from meshlab_filters.io.run_folder import list_frames

    frames = list_frames("mixed")
    assert all(p.is_absolute() for p in frames) and frames[0] == workdir / "mixed" / "frame_0001.ply"
    (workdir / "seqs" / "a").mkdir(parents=True)
    shutil.copy(frames[0], workdir / "seqs" / "a" / frames[0].name)
    assert find_sequences("seqs") == {"a": workdir / "seqs" / "a"}
