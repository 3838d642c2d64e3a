"""Faults: SIGKILL at random moments of track and register, a full disk; resuming gives the uninterrupted result."""
from __future__ import annotations

import errno
import hashlib
import json
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from meshlab_filters.cli.main import main


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    from meshlab_filters.synthetic import generate_sequence

    seq = generate_sequence(tmp_path_factory.mktemp("faults") / "seq", motion="walk", frames=8, vertices=6000,
                            cameras=8, seed=9, progress=False)
    return seq


def _outputs(out: Path) -> dict:
    """Every output file's content; skeleton JSONs compared by value."""
    res = {}
    for p in sorted(out.rglob("*")):
        if not p.is_file() or p.name in ("report.json", ".lock") or "report" in p.parts[len(out.parts):-1]:
            continue
        rel = str(p.relative_to(out))
        res[rel] = json.loads(p.read_text()) if p.suffix == ".json" else hashlib.sha256(p.read_bytes()).hexdigest()
    return res


def _cmd(*args):
    return [sys.executable, "-m", "meshlab_filters.cli.main", *args]


def _kill_at_random(cmd, delays, rng, progress):
    """Start ``cmd`` and SIGKILL it after each delay (randomised); return ``progress()`` after each kill."""
    seen = []
    for delay in delays:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay * rng.uniform(0.5, 1.5))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
        seen.append(progress())
    return seen


def _kill_after_progress(cmd, targets, rng, progress):
    """Start ``cmd`` once per target and SIGKILL it at a random moment (0-0.3 s) after ``progress()`` reached
    the target; return ``progress()`` after each kill.

    Waiting for the run's own progress, not for a fraction of a timed run, puts the kills mid-run on a
    machine of any speed and load (the timing run and the killed runs may run at different speeds).
    """
    seen = []
    for target in targets:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 600  # a guard against a hang only
        while proc.poll() is None and progress() < target and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.3))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
        seen.append(progress())
    return seen


def _done(out: Path, stage: str, key: str = "frames"):
    def count():
        try:
            rep = json.loads((out / "report.json").read_text())
        except (OSError, ValueError):
            return 0
        return sum(e.get("status") == "done" for e in rep.get("stages", {}).get(stage, {}).get(key, {}).values())
    return count


def test_sigkill_during_track_and_register_then_resume_is_identical(sequence, tmp_path):
    init = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    frames = str(sequence / "frames")
    ref = tmp_path / "ref"
    assert main(["track", frames, "--out", str(ref), "--skeleton", init]) == 0
    shutil.copytree(ref, tmp_path / "timing", ignore=shutil.ignore_patterns(".lock"))  # to time a register run on
    assert main(["register", str(ref), "--window", "2", "--features", "20"]) == 0

    out = tmp_path / "killed"
    rng = random.Random(1234)
    seen = _kill_after_progress(_cmd("track", frames, "--out", str(out), "--skeleton", init), (1, 3, 5), rng,
                                _done(out, "track"))
    assert any(0 < n < 8 for n in seen), f"no kill landed mid-run: {seen}"
    assert main(["track", frames, "--out", str(out), "--skeleton", init]) == 0
    # register records no progress per frame: its kills are timed (randomised fractions of a full run);
    # nothing below depends on where they land
    t0 = time.perf_counter()
    subprocess.run(_cmd("register", str(tmp_path / "timing"), "--window", "2"), check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    full = time.perf_counter() - t0
    _kill_at_random(_cmd("register", str(out), "--window", "2", "--features", "20"), [full * f for f in (0.5, 0.6, 0.7)],
                    rng, lambda: None)
    assert main(["register", str(out), "--window", "2", "--features", "20"]) == 0
    assert not [p for p in out.rglob(".*.tmp*")], "a half-written temporary file was left behind"
    a, b = _outputs(ref), _outputs(out)
    assert a.keys() == b.keys()
    for k in a:
        if k.endswith(".json"):
            ja, jb = a[k], b[k]
            np.testing.assert_allclose(np.array(list(ja["joints"].values())), np.array(list(jb["joints"].values())), atol=1e-9, err_msg=k)
            for part in ja.get("rotations", {}):
                np.testing.assert_allclose(ja["rotations"][part], jb["rotations"][part], atol=1e-9, err_msg=k)
        else:
            assert a[k] == b[k], k


@pytest.mark.parametrize("first", [1, 2, 5])
def test_resume_after_any_frame_is_identical(sequence, tmp_path, first):
    """A run stopped after frame ``first`` and resumed gives the uninterrupted run's outputs, bit for bit.

    Frame 2 starts from frame 1 moved with the surface's centroid, and a frame after a motion break
    (a limb found far away, the trunk moved back) predicts only from the frames after the break: a
    resumed run reads both back from report.json (a resume after frame 1 once lost the centroid)."""
    init = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    ref = tmp_path / "ref"
    assert main(["track", str(sequence / "frames"), "--out", str(ref), "--skeleton", init]) == 0
    part = tmp_path / "arriving"
    part.mkdir()
    frames = sorted((sequence / "frames").glob("*.ply"))
    for f in frames[:first]:
        shutil.copy(f, part / f.name)
    out = tmp_path / "out"
    assert main(["track", str(part), "--out", str(out), "--skeleton", init]) == 0
    for f in frames[first:]:
        shutil.copy(f, part / f.name)
    assert main(["track", str(part), "--out", str(out), "--skeleton", init]) == 0
    a, b = _outputs(ref), _outputs(out)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], k


def test_disk_full_leaves_no_half_written_file_and_the_run_resumes(sequence, tmp_path, monkeypatch):
    import meshlab_filters.io.atomic as atomic

    init = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    frames = str(sequence / "frames")
    out = tmp_path / "out"
    real_replace = atomic.os.replace
    calls = {"n": 0}

    def full_disk(src, dst):
        calls["n"] += 1
        if "labels" in str(dst) and "frame_0004" in str(dst):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(atomic.os, "replace", full_disk)
    assert main(["track", frames, "--out", str(out), "--skeleton", init]) == 0  # the run went on
    frames_report = json.loads((out / "report.json").read_text())["stages"]["track"]["frames"]
    assert frames_report["frame_0004"]["status"] == "failed"
    assert "No space left on device" in frames_report["frame_0004"]["error"]
    assert not (out / "labels" / "frame_0004.npy").exists()
    assert not [p for p in out.rglob(".*.tmp*")]
    monkeypatch.setattr(atomic.os, "replace", real_replace)  # space freed
    assert main(["track", frames, "--out", str(out), "--skeleton", init]) == 0
    assert (out / "labels" / "frame_0004.npy").exists()


def test_track_with_workers_gives_the_same_outputs(sequence, tmp_path):
    """Per-frame loading, checks and the preset run ahead on a pool; tracking stays in order."""
    init = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    frames = str(sequence / "frames")
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["track", frames, "--out", str(one), "--skeleton", init, "--preset", "cleanup"]) == 0
    assert main(["track", frames, "--out", str(two), "--skeleton", init, "--preset", "cleanup", "--workers", "2"]) == 0
    assert _outputs(one) == _outputs(two)


def test_a_second_run_on_the_same_folder_is_refused_while_the_first_runs(sequence, tmp_path):
    init = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    frames = str(sequence / "frames")
    out = tmp_path / "out"
    first = subprocess.Popen(_cmd("track", frames, "--out", str(out), "--skeleton", init),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 600  # a guard against a hang only
        while first.poll() is None and not (out / "report.json").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        # report.json is written under the lock: pause the first run there, so that it still holds the lock
        # when the second starts on a machine of any speed (unpaused, a fast one could finish first)
        first.send_signal(signal.SIGSTOP)
        assert first.poll() is None, "the first run ended before the second could start"
        second = subprocess.run(_cmd("track", frames, "--out", str(out), "--skeleton", init),
                                capture_output=True, text=True)
    finally:
        first.send_signal(signal.SIGCONT)
        first.wait(timeout=600)
    assert first.returncode == 0
    assert second.returncode == 2 and "another run is using" in second.stderr and "Traceback" not in second.stderr
    ref = tmp_path / "ref"
    assert main(["track", frames, "--out", str(ref), "--skeleton", init]) == 0
    assert _outputs(out) == _outputs(ref)  # nothing corrupted
