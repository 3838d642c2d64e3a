"""The report's rotation section after ``register --method chain``: twists from the chain, confidence, uncertain frames.

A ground-truth 'run' whose skeletons carry the keys ``register --method chain`` writes, with known values
(about 3 s on 2 cores).
"""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.model.body_model import PART_NAMES

from conftest import ground_truth_run

STEMS = [f"frame_{k:04d}" for k in range(1, 5)]
LOW = {"frame_0003": 0.35, "frame_0004": 0.42}  # l_lower_arm's confidence, below UNCERTAIN_BELOW


@pytest.fixture(scope="module")
def chain_run(tmp_path_factory):
    from meshlab_filters.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("chainrep")
    seq = generate_sequence(base / "seq", motion="arm_swing", frames=4, vertices=3000, cameras=6, seed=2,
                            progress=False)
    run = base / "run"

    def edit(s, sk):
        sk["twist_from_chain"] = [] if s == STEMS[0] else ["l_lower_arm", "r_lower_arm"]
        sk["rotation_confidence"] = {p: 1.0 for p in PART_NAMES}
        sk["rotation_confidence"]["l_lower_arm"] = LOW.get(s, 0.7 if s != STEMS[0] else 1.0)
        return sk

    ground_truth_run(seq, run, edit_skeleton=edit)
    return seq, run


def test_confidence_and_uncertain_frames_without_ground_truth(chain_run):
    from meshlab_filters.io.write_report import _rotation_table, load_run, summarise_rotations

    _, run_dir = chain_run
    run = load_run(run_dir)
    rot = summarise_rotations(run)
    assert rot["twist_from_chain"] == {"l_lower_arm": STEMS[1:], "r_lower_arm": STEMS[1:]}
    c = rot["confidence"]["l_lower_arm"]
    assert c["min"] == pytest.approx(0.35) and c["frame"] == "frame_0003"
    assert c["median"] == pytest.approx(np.median([1.0, 0.7, 0.35, 0.42]))
    assert rot["uncertain"] == {"l_lower_arm": ["frame_0003", "frame_0004"]}
    assert rot["frames_uncertain"] == ["frame_0003", "frame_0004"]
    head = rot["headline"]
    assert head.startswith("part rotations: 60 of 60 part-frames with a rotation; no gaps")
    assert "twist from the chain in 6 part-frames" in head
    assert "uncertain (confidence < 0.5) in 2 frames (frame_0003–frame_0004: l_lower_arm in 2)" in head
    table = _rotation_table(run, rot)
    assert "confidence: median" in table and "twist from the chain" in table and "0.35 (frame_0003)" in table


def test_with_ground_truth_the_errors_replace_the_confidence_columns(chain_run):
    from meshlab_filters.io.write_report import _rotation_table, compare_with_ground_truth, load_run, summarise_rotations

    seq, run_dir = chain_run
    run = load_run(run_dir)
    rot = summarise_rotations(run, compare_with_ground_truth(run, seq / "gt"))
    assert rot["per_part"]["l_lower_arm"]["max"] < 1e-6  # the true rotations: no error
    table = _rotation_table(run, rot)
    assert "median error" in table and "worst error" in table and "confidence: median" not in table
    assert "frames uncertain" in table and "frame_0003–frame_0004" in table
