"""A small synthetic capture and its plain ``track`` run, shared by the follow and read-once tests."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def small_capture(tmp_path_factory):
    """6 frames of a walk (about 3,000 vertices each) with their ground truth."""
    from meshlab_filters.synthetic import generate_sequence

    return generate_sequence(tmp_path_factory.mktemp("capture") / "seq", motion="walk", frames=6, vertices=3000,
                             cameras=8, seed=9, progress=False)


@pytest.fixture(scope="session")
def plain_track(small_capture, tmp_path_factory):
    """The output folder of one plain (not followed) ``track`` of ``small_capture``."""
    from meshlab_filters.pipeline.track_folder import track_folder

    out = tmp_path_factory.mktemp("plain") / "out"
    summary = track_folder(small_capture / "frames", out, skeleton=small_capture / "gt" / "skeletons" / "frame_0001.json",
                           progress=False)
    assert len(summary.done) == 6 and not summary.failed
    return out


def run_outputs(out: Path) -> dict:
    """Every output file of a track run (report.json and the lock left out): JSON by value, others by digest."""
    res = {}
    for p in sorted(Path(out).rglob("*")):
        if not p.is_file() or p.name in ("report.json", ".lock"):
            continue
        rel = p.relative_to(out).as_posix()
        res[rel] = json.loads(p.read_text()) if p.suffix == ".json" else hashlib.sha256(p.read_bytes()).hexdigest()
    return res
