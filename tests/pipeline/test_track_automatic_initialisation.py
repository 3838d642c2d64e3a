"""track without a skeleton: the best-defined frame starts the sequence, tracked back to frame 1 (issue 18)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from meshlab_filters.model.skeleton import read_skeleton


@pytest.fixture(scope="module")
def fused_first(tmp_path_factory):
    """Five frames of ``touch`` in reverse: the hands rest on the thighs in the first three (their
    initialisation is refused), the last two are well defined."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.synthetic import generate_frame

    d = tmp_path_factory.mktemp("fused_first")
    (d / "frames").mkdir()
    truth = {}
    for n, k in enumerate((13, 11, 9, 7, 5), start=1):
        fr = generate_frame(k, motion="touch", frames=40, vertices=6000)
        adapter.save_mesh(d / "frames" / f"f{n}.ply", MeshData(fr.vertices, fr.faces))
        truth[f"f{n}"] = fr.skeleton
    return d, truth


def test_a_sequence_whose_first_frames_are_fused_is_initialised_on_a_later_frame(fused_first, tmp_path):
    from meshlab_filters.pipeline.track_folder import track_folder

    d, truth = fused_first
    out = tmp_path / "run"
    summary = track_folder(d / "frames", out, progress=False)
    assert sorted(summary.done) == [f"f{n}" for n in range(1, 6)] and not summary.failed
    report = json.loads((out / "report.json").read_text())
    init = report["stages"]["track"]["frames"]["f1"]["initialisation"]
    assert init["frame"] in ("f4", "f5") and not init["through_contact"], init
    assert init["tracked_back"] == int(init["frame"][1:]) - 1
    assert init["scores"]["f1"] is None and "f1" in init["reasons"]          # frame 1 was refused
    # the skeletons, frame 1's included, are where the true ones are (tracking back through the
    # contact costs accuracy: measured 1-3 % of the height mean)
    for stem, t in truth.items():
        s = read_skeleton(out / "skeletons" / f"{stem}.json")
        e = np.linalg.norm(s.joints - t.joints, axis=1) / t.height()
        assert e.mean() < 0.05, (stem, e.mean(), e.max())
