"""``track --follow``: frames dropped into the folder at 10 fps (each copied slowly, in chunks) are each
tracked once completely written, the outputs are those of a plain ``track``, and Ctrl-C stops cleanly
with a folder that a later ``track`` resumes."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from meshlab_filters.meshlab import adapter
from meshlab_filters.pipeline.track_folder import track_folder
from tests.pipeline import _capture
from tests.pipeline._capture import run_outputs

FPS = 10


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    return _capture.small_capture(tmp_path_factory)


@pytest.fixture(scope="module")
def plain_track(small_capture, tmp_path_factory):
    return _capture.plain_track(small_capture, tmp_path_factory)


def _write_frames(frames, dst: Path, *, chunks: int = 4, long_pause: dict | None = None, via_part=(),
                  before=lambda i: None):
    """Copy ``frames`` into ``dst`` at FPS frames per second, each in ``chunks`` writes.

    ``long_pause[name]`` seconds are slept in the middle of that frame's copy (a copy stalled long enough
    for its size to look stable); names in ``via_part`` are written as ``NAME.part`` and renamed when
    complete; a hidden mesh and a ``*.tmp`` file are dropped too (neither may be read).
    """
    period = 1.0 / FPS
    long_pause = long_pause or {}
    (dst / ".hidden_0001.ply").write_bytes(b"not a mesh")
    (dst / "notes.tmp").write_bytes(b"not a mesh either")
    for i, f in enumerate(frames):
        before(i)
        t0 = time.monotonic()
        data = f.read_bytes()
        target = dst / (f.name + ".part" if f.name in via_part else f.name)
        with open(target, "wb") as fh:
            for k in range(chunks):
                fh.write(data[k * len(data) // chunks:(k + 1) * len(data) // chunks])
                fh.flush()
                time.sleep(long_pause.get(f.name, 0.0) if k == chunks // 2 - 1 else period / (2 * chunks))
        if target.name != f.name:
            os.replace(target, dst / f.name)
        time.sleep(max(0.0, period - (time.monotonic() - t0)))


def test_follow_tracks_every_frame_once_complete_and_matches_a_plain_track(small_capture, plain_track, tmp_path,
                                                                       monkeypatch):
    frames = sorted((small_capture / "frames").glob("*.ply"))
    final_size = {f.name: f.stat().st_size for f in frames}
    watched, out = tmp_path / "watched", tmp_path / "out"
    watched.mkdir()
    attempts = []                     # (file name, its size when read, whether it parsed)
    def spying(real):
        def spy(path):
            if Path(path).parent != watched:          # frame 1's written mesh, read back as the reference
                return real(path)
            name, size = Path(path).name, Path(path).stat().st_size
            try:
                ms = real(path)
            except Exception:
                attempts.append((name, size, False))
                raise
            attempts.append((name, size, True))
            return ms
        return spy

    # both ways the adapter reads a file: pymeshlab's loader and the numpy reader
    monkeypatch.setattr(adapter, "load_meshset", spying(adapter.load_meshset))
    monkeypatch.setattr(adapter, "read_mesh_arrays", spying(adapter.read_mesh_arrays))
    # frame 1 stalls half-copied for 0.6 s (> settle): its size looks stable, it must not parse, it is retried
    writer = threading.Thread(target=_write_frames, args=(frames, watched),
                              kwargs={"long_pause": {"frame_0001.ply": 0.6}, "via_part": {"frame_0003.ply"}})
    writer.start()
    try:
        summary = track_folder(watched, out, skeleton=small_capture / "gt" / "skeletons" / "frame_0001.json",
                               follow=True, idle=1.5, settle=0.1, poll=0.02)
    finally:
        writer.join()
    assert sorted(summary.done) == [f.stem for f in frames] and not summary.failed
    # never a half-written file tracked: every read that parsed saw the file's final size
    read_ok = [(n, s) for n, s, ok in attempts if ok and n in final_size]
    assert all(s == final_size[n] for n, s in read_ok), read_ok
    assert sorted(n for n, _ in read_ok) == sorted(final_size), "each frame read (and parsed) once"
    assert any(n == "frame_0001.ply" and not ok and s < final_size[n] for n, s, ok in attempts), \
        "the stalled half-written copy was never tried: the test did not exercise it"
    assert {n for n, _, _ in attempts} == set(final_size), "a temporary or hidden file was read"
    # the outputs of one plain track of the same frames (labels, skeletons, meshes, areas.csv)
    assert run_outputs(out) == run_outputs(plain_track)
    report = json.loads((out / "report.json").read_text())["stages"]["track"]
    assert report["summary"]["done"] == 6


def _done_stems(out: Path) -> list:
    try:
        rep = json.loads((out / "report.json").read_text())
    except (OSError, ValueError):
        return []
    return sorted(s for s, e in rep.get("stages", {}).get("track", {}).get("frames", {}).items()
                  if e.get("status") == "done")


def test_ctrl_c_stops_cleanly_with_130_and_a_later_track_resumes(small_capture, plain_track, tmp_path):
    frames = sorted((small_capture / "frames").glob("*.ply"))
    init = small_capture / "gt" / "skeletons" / "frame_0001.json"
    watched, out = tmp_path / "watched", tmp_path / "out"
    watched.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "meshlab_filters.cli.main", "--no-progress", "track", str(watched),
                             "--out", str(out), "--skeleton", str(init), "--follow", "--settle", "0.05"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        def hold_back(i):             # the last two frames arrive only after Ctrl-C
            if i == 4:
                deadline = time.monotonic() + 120
                while len(_done_stems(out)) < 2 and proc.poll() is None and time.monotonic() < deadline:
                    time.sleep(0.02)
                proc.send_signal(signal.SIGINT)
                proc.wait(timeout=120)
        _write_frames(frames, watched, before=hold_back)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    done = _done_stems(out)
    assert 2 <= len(done) <= 4, (done, err)
    assert not [p for p in out.rglob(".*.tmp*")], "a half-written temporary file was left behind"
    for stem in done:                 # every frame recorded as done has all its files, and areas.csv is current
        assert all((out / d / f"{stem}{ext}").is_file() for d, ext in (("skeletons", ".json"), ("labels", ".npy"),
                                                                        ("meshes", ".ply")))
    rows = (out / "areas.csv").read_text().splitlines()[1:]
    assert [r.split(",")[0] for r in rows] == done
    # a plain track of the folder (now holding all six frames) resumes: only the missing frames are tracked
    summary = track_folder(watched, out, skeleton=init, progress=False)
    assert sorted(summary.skipped) == done and sorted(summary.done + summary.skipped) == [f.stem for f in frames]
    assert run_outputs(out) == run_outputs(plain_track)


def test_follow_refuses_a_missing_folder(tmp_path):
    from meshlab_filters.io.run_folder import SequenceError

    with pytest.raises(SequenceError, match="not a folder of frames"):
        track_folder(tmp_path / "nowhere", tmp_path / "out", follow=True, idle=0.1)
