"""Outputs honour the umask like any other new file (issue 13, item 3).

The atomic writes used :func:`tempfile.mkstemp`, whose files are mode 0600
whatever the umask, and the rename kept it: 133 of the demo's 134 files were
private to their owner. Now a file is ``0o666 & ~umask`` and a folder
``0o777 & ~umask``, as :func:`open` and :func:`os.mkdir` give.
"""
from __future__ import annotations

import os
import shutil
import stat
import threading
from pathlib import Path

import numpy as np
import pytest

from meshlab_filters.io.atomic import atomic_path, atomic_save_npy, atomic_write_bytes, atomic_write_text
from meshlab_filters.cli.main import main


@pytest.fixture
def umask():
    """Set the process's umask for one test (restored afterwards)."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.lstat().st_mode)


def _modes(root: Path) -> dict:
    return {str(p.relative_to(root)): _mode(p) for p in sorted(root.rglob("*"))}


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from meshlab_filters.synthetic import generate_sequence

    return generate_sequence(tmp_path_factory.mktemp("seq") / "s", motion="arm_swing", frames=3, vertices=3000,
                             cameras=8, seed=4, progress=False)


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_every_file_of_a_run_has_the_umask_mode(sequence, tmp_path, umask, mask):
    umask(mask)
    synth, out = tmp_path / "synth", tmp_path / "out"
    assert main(["synth", "--motion", "arm_swing", "--frames", "2", "--vertices", "3000", "--cameras", "8",
                 "--no-progress", "--out", str(synth)]) == 0
    assert main(["track", str(sequence / "frames"), "--out", str(out), "--workers", "2",
                 "--skeleton", str(sequence / "gt" / "skeletons" / "frame_0001.json")]) == 0
    assert main(["register", str(out)]) == 0
    assert main(["report", str(out)]) == 0
    for root in (synth, out):
        modes = _modes(root)
        files = {k: m for k, m in modes.items() if (root / k).is_file()}
        dirs = {k: m for k, m in modes.items() if (root / k).is_dir()}
        assert len(files) >= (6 if root == synth else 12), files
        want_file, want_dir = 0o666 & ~mask, 0o777 & ~mask
        wrong = {k: oct(m) for k, m in files.items() if m != want_file}
        assert not wrong, f"files not {oct(want_file)} under umask {oct(mask)}: {wrong}"
        wrong = {k: oct(m) for k, m in dirs.items() if m != want_dir}
        assert not wrong, f"folders not {oct(want_dir)} under umask {oct(mask)}: {wrong}"
    for name in ("meshes/frame_0001.ply", "labels/frame_0001.npy", "skeletons/frame_0001.json", "report.json",
                 "areas.csv", "report/index.html"):
        assert (out / name).is_file(), name


@pytest.mark.parametrize("mask", [0o002, 0o022, 0o027, 0o077])
def test_each_atomic_writer_gives_the_umask_mode(tmp_path, umask, mask):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData

    umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_write_bytes(tmp_path / "b.bin", b"x")
    atomic_save_npy(tmp_path / "c.npy", np.arange(3))
    with atomic_path(tmp_path / "d.dat") as tmp:
        assert Path(tmp).is_absolute() and Path(tmp).parent == tmp_path
        Path(tmp).write_text("x")
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    adapter.save_mesh(tmp_path / "e.ply", MeshData(v, np.array([[0, 1, 2]])))   # pymeshlab writes the temporary
    adapter.save_mesh(tmp_path / "f.obj", MeshData(v, np.array([[0, 1, 2]])))
    assert {p.name: oct(_mode(p)) for p in tmp_path.iterdir()} == {n: oct(0o666 & ~mask) for n in
                                                                   ("a.txt", "b.bin", "c.npy", "d.dat", "e.ply", "f.obj")}


def test_a_private_file_is_replaced_by_one_with_the_umask_mode(tmp_path, umask):
    umask(0o022)
    p = tmp_path / "old.json"
    p.write_text("{}")
    p.chmod(0o600)  # as written by an earlier version
    atomic_write_text(p, "{}\n")
    assert _mode(p) == 0o644


def test_atomic_writes_from_threads_keep_the_umask(tmp_path, umask):
    """The umask is never changed, not even for a moment (it is shared by every thread)."""
    umask(0o027)
    errors = []

    def write(i):
        try:
            for k in range(20):
                atomic_write_text(tmp_path / f"t{i}_{k}.txt", "x" * k)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert os.umask(0o027) == 0o027
    assert {_mode(p) for p in tmp_path.iterdir()} == {0o640}
    assert len(list(tmp_path.iterdir())) == 80
    shutil.rmtree(tmp_path)
