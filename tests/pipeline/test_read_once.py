"""``track`` reads each input frame from disk once per run (issue 15: it read each about three times)."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from meshlab_filters.meshlab import adapter
from meshlab_filters.pipeline.track_folder import track_folder
from tests.pipeline import _capture
from tests.pipeline._capture import run_outputs


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    return _capture.small_capture(tmp_path_factory)


@pytest.fixture(scope="module")
def plain_track(small_capture, tmp_path_factory):
    return _capture.plain_track(small_capture, tmp_path_factory)


@pytest.fixture
def reads(monkeypatch):
    """Count the loads of every file through the adapter's loaders (pymeshlab's and the numpy reader), and
    re-reads of PLY vertex blocks."""
    loads, blocks = Counter(), Counter()
    real_load, real_block = adapter.load_meshset, adapter._ply_vertex_positions
    real_numpy = adapter.read_mesh_arrays

    def load(path):
        loads[Path(path).resolve()] += 1
        return real_load(path)

    def numpy_load(path):
        loads[Path(path).resolve()] += 1
        return real_numpy(path)

    def block(path):
        blocks[Path(path).resolve()] += 1
        return real_block(path)

    monkeypatch.setattr(adapter, "load_meshset", load)
    monkeypatch.setattr(adapter, "read_mesh_arrays", numpy_load)
    monkeypatch.setattr(adapter, "_ply_vertex_positions", block)
    return loads, blocks


def _frames(capture):
    return sorted((capture / "frames").glob("*.ply"))


def test_a_fresh_run_reads_each_frame_once(small_capture, plain_track, tmp_path, reads):
    loads, blocks = reads
    out = tmp_path / "out"
    summary = track_folder(small_capture / "frames", out, progress=False,
                           skeleton=small_capture / "gt" / "skeletons" / "frame_0001.json")
    assert len(summary.done) == 6
    frames = [f.resolve() for f in _frames(small_capture)]
    assert {f.name: loads[f] for f in frames} == {f.name: 1 for f in frames}
    assert not blocks, "the vertex block of a PLY without NaN vertices was read a second time"
    # besides the inputs only frame 1's written mesh is read back (the reference a resumed run rebuilds)
    others = {p.relative_to(out.resolve()).as_posix(): n for p, n in loads.items() if p not in frames}
    assert others == {"meshes/frame_0001.ply": 1}
    # and reading once changes nothing
    
    assert run_outputs(out) == run_outputs(plain_track)


def test_a_resumed_run_reads_no_frame_twice(small_capture, plain_track, tmp_path, reads):
    import shutil

    loads, _ = reads
    out = tmp_path / "out"
    shutil.copytree(plain_track, out, ignore=shutil.ignore_patterns(".lock"))
    for stem in ("frame_0005", "frame_0006"):          # the last two frames to redo
        (out / "labels" / f"{stem}.npy").unlink()
    summary = track_folder(small_capture / "frames", out, progress=False,
                           skeleton=small_capture / "gt" / "skeletons" / "frame_0001.json")
    assert sorted(summary.done) == ["frame_0005", "frame_0006"] and len(summary.skipped) == 4
    frames = [f.resolve() for f in _frames(small_capture)]
    assert max(loads[f] for f in frames) == 1
    assert loads[frames[4]] == loads[frames[5]] == 1
