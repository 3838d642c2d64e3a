"""Sequence runs: natural order, contract layout, resume after SIGKILL, failures recorded, input untouched."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from meshlab_filters.cli.main import main
from meshlab_filters.io.run_folder import RunFolder, RunLockedError, SequenceError, list_frames, natural_key


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted((folder / "meshes").glob("*.ply"))}


def _snapshot(folder: Path) -> dict:
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in folder.iterdir()}


def test_frames_in_natural_order(frames_dir):
    names = [p.name for p in list_frames(frames_dir)]
    assert names[:3] == ["f1.ply", "f2.ply", "f3.ply"] and names[-1] == "f20.ply"
    assert sorted(["f10", "f2", "f1"], key=natural_key) == ["f1", "f2", "f10"]


def test_run_preset_writes_the_contract_layout_and_resumes(frames_dir, tmp_path):
    before = _snapshot(frames_dir)
    out = tmp_path / "out"
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "meshes").iterdir()) == sorted(f"f{i}.ply" for i in range(1, 21))
    report = json.loads((out / "report.json").read_text())
    stage = report["stages"]["run-preset"]
    assert stage["summary"] == {"frames": 20, "done": 20, "failed": 0}
    assert "pymeshlab" in report["versions"]
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "meshes").iterdir()}
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(out)]) == 0  # nothing to redo
    assert mtimes == {p.name: p.stat().st_mtime_ns for p in (out / "meshes").iterdir()}
    assert _snapshot(frames_dir) == before  # the input folder is never written to


def test_sigkill_mid_run_then_resume_equals_uninterrupted(frames_dir, tmp_path):
    ref = tmp_path / "ref"
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(ref)]) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "meshlab_filters.cli.main", "run-preset", "cleanup", str(frames_dir), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:  # kill once a few frames are done, mid-run
        done = len(list((out / "meshes").glob("*.ply"))) if (out / "meshes").exists() else 0
        if done >= 5:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished_before = json.loads((out / "report.json").read_text())["stages"]["run-preset"]["frames"]
    assert 0 < len(finished_before) < 20, "the kill should land mid-run"
    first = {stem: e["finished"] for stem, e in finished_before.items()}
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(out)]) == 0
    after = json.loads((out / "report.json").read_text())["stages"]["run-preset"]["frames"]
    assert all(after[s]["finished"] == t for s, t in first.items()), "finished frames were redone"
    assert _digest(out) == _digest(ref)
    assert not [p for p in out.rglob(".*.tmp*")], "a temporary file was left behind"


def test_a_bad_frame_is_recorded_and_the_others_go_on(frames_dir, tmp_path):
    src = tmp_path / "mixed"
    src.mkdir()
    for p in list(frames_dir.iterdir())[:3]:
        (src / p.name).write_bytes(p.read_bytes())
    (src / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    (src / "empty.obj").write_bytes(b"")
    out = tmp_path / "out"
    assert main(["run-preset", "cleanup", str(src), "--out", str(out)]) == 0  # the run went on
    frames = json.loads((out / "report.json").read_text())["stages"]["run-preset"]["frames"]
    assert frames["empty"]["status"] == "failed" and "empty file" in frames["empty"]["error"]
    assert frames["broken"]["status"] == "failed"
    assert sum(e["status"] == "done" for e in frames.values()) == 3


def test_output_inside_input_is_refused(frames_dir, capsys):
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(frames_dir / "out")]) == 2
    assert "inside the input folder" in capsys.readouterr().err


def test_bad_preset_stops_before_any_frame(frames_dir, tmp_path, capsys):
    bad = tmp_path / "bad.mlx"
    bad.write_text("<FilterScript><filter name='Nope'/></FilterScript>")
    out = tmp_path / "out"
    assert main(["run-preset", str(bad), str(frames_dir), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown filter 'Nope'" in err and "Traceback" not in err
    assert not (out / "meshes").exists()


def test_second_run_on_the_same_folder_is_refused(tmp_path):
    with RunFolder(tmp_path / "o", command="t"):
        with pytest.raises(RunLockedError, match="another run is using"):
            with RunFolder(tmp_path / "o", command="t"):
                pass


def test_missing_or_empty_frames_folder(tmp_path):
    with pytest.raises(SequenceError, match="not a folder"):
        list_frames(tmp_path / "nope")
    with pytest.raises(SequenceError, match="no mesh files"):
        list_frames(tmp_path)


def test_run_preset_on_two_workers_gives_the_same_outputs(frames_dir, tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(one)]) == 0
    assert main(["run-preset", "cleanup", str(frames_dir), "--out", str(two), "--workers", "2"]) == 0
    assert _digest(one) == _digest(two) and len(_digest(one)) == 20
    stage = json.loads((two / "report.json").read_text())["stages"]["run-preset"]
    assert stage["summary"] == {"frames": 20, "done": 20, "failed": 0}
