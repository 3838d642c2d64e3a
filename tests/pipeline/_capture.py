"""A small synthetic capture and its plain ``track`` run, shared by the follow and read-once tests.

Made once per test session (kept here, not in a ``conftest.py``: the tests import the root one as
``conftest``); each test module wraps these in its own fixtures.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

_MADE: dict = {}


def small_capture(tmp_path_factory):
    """6 frames of a walk (about 3,000 vertices each) with their ground truth."""
    from meshlab_filters.synthetic import generate_sequence

    if "capture" not in _MADE:
        _MADE["capture"] = generate_sequence(tmp_path_factory.mktemp("capture") / "seq", motion="walk", frames=6, vertices=3000,
                                             cameras=8, seed=9, progress=False)
    return _MADE["capture"]


def plain_track(capture, tmp_path_factory):
    """The output folder of one plain (not followed) ``track`` of ``capture``."""
    from meshlab_filters.pipeline.track_folder import track_folder

    if "plain" not in _MADE:
        out = tmp_path_factory.mktemp("plain") / "out"
        summary = track_folder(capture / "frames", out, skeleton=capture / "gt" / "skeletons" / "frame_0001.json",
                               progress=False)
        assert len(summary.done) == 6 and not summary.failed
        _MADE["plain"] = out
    return _MADE["plain"]


def run_outputs(out: Path) -> dict:
    """Every output file of a track run (report.json and the lock left out): JSON by value, others by digest."""
    res = {}
    for p in sorted(Path(out).rglob("*")):
        if not p.is_file() or p.name in ("report.json", ".lock"):
            continue
        rel = p.relative_to(out).as_posix()
        res[rel] = json.loads(p.read_text()) if p.suffix == ".json" else hashlib.sha256(p.read_bytes()).hexdigest()
    return res
