"""report.json records every stage that ran on a run folder: parameters, versions, time, and what did not converge."""
from __future__ import annotations

import fcntl
import json
import logging
import os

import numpy as np
import pytest

from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.run_folder import RunFolder, record_stage

VERSION_KEYS = ("meshlab_filters", "pymeshlab", "numpy", "python")


@pytest.fixture(scope="module")
def staged_run(tmp_path_factory):
    """A small sequence taken through track, register, report, export-bvh and export-mlp (library calls)."""
    from meshlab_filters.io.export_bvh import export_run_bvh
    from meshlab_filters.io.export_meshlab_project import export_meshlab
    from meshlab_filters.pipeline.register_folder import register_tracked_folder
    from meshlab_filters.synthetic import generate_sequence
    from meshlab_filters.pipeline.track_folder import track_folder
    from meshlab_filters.io.write_report import write_report

    base = tmp_path_factory.mktemp("stages")
    seq = generate_sequence(base / "seq", motion="walk", frames=4, vertices=4000, cameras=8, seed=5, progress=False)
    out = base / "run"
    track_folder(seq / "frames", out, skeleton=seq / "gt" / "skeletons" / "frame_0001.json", progress=False)
    register_tracked_folder(out, window=2, feature_percentile=20.0)
    write_report(out, gt_dir=seq / "gt", pictures=1)
    export_run_bvh(out, base / "motion.bvh")
    export_meshlab(out, frame_range=(2, 3), previews=True, progress=False)
    return seq, out, base


def _report(out):
    return json.loads((out / "report.json").read_text())


def test_every_stage_is_recorded_with_its_parameters_versions_and_time(staged_run):
    seq, out, base = staged_run
    rep = _report(out)
    stages = rep["stages"]
    assert list(stages) == ["track", "register", "report", "export-bvh", "export-mlp", "previews"]
    for name in stages:
        st = stages[name]
        assert isinstance(st["parameters"], dict), name
        assert all(st["versions"].get(k) for k in VERSION_KEYS), (name, st["versions"])
        assert st["seconds"] > 0, name
    # what each stage was asked and wrote
    assert stages["track"]["parameters"]["max_iterations"] == 8 and stages["track"]["parameters"]["tolerance"] == 0.002
    assert stages["register"]["parameters"]["window"] == 2 and stages["register"]["parameters"]["feature_percentile"] == 20.0
    assert stages["report"]["parameters"]["gt"] == str((seq / "gt").absolute())
    assert stages["report"]["outputs"] == ["report/index.html"]
    assert stages["export-bvh"]["outputs"] == [str((base / "motion.bvh").resolve())]
    assert stages["export-bvh"]["summary"]["frames"] == 4
    assert stages["export-mlp"]["summary"]["projects"] == 5 and stages["export-mlp"]["parameters"]["frame_range"] == [2, 3]
    assert stages["previews"]["summary"]["pictures"] == 4 and stages["previews"]["outputs"] == ["previews"]
    # a per-frame stage's time is that of its frames
    assert stages["track"]["seconds"] == pytest.approx(sum(e["seconds"] for e in stages["track"]["frames"].values()), abs=1e-3)


def test_the_existing_report_keys_are_kept(staged_run):
    _, out, _ = staged_run
    rep = _report(out)
    assert rep["format"] == "meshlab-filters-report" and rep["version"] == 1
    assert all(rep["versions"].get(k) for k in VERSION_KEYS)
    track = rep["stages"]["track"]
    assert {"frames", "done", "failed"} <= set(track["summary"]) and track["summary"]["done"] == 4
    assert track["input"].endswith("frames")
    assert all(e["status"] == "done" and "parameters_hash" in e and "seconds" in e for e in track["frames"].values())


def test_frames_that_did_not_converge_are_named(staged_run):
    """Tracking: the recursion's convergence per frame and the list; register: each ICP's convergence."""
    _, out, _ = staged_run
    rep = _report(out)
    track = rep["stages"]["track"]
    tol = track["parameters"]["tolerance"]
    for stem, e in track["frames"].items():
        assert isinstance(e["converged"], bool) and 1 <= e["realignments"] <= track["parameters"]["max_iterations"]
        assert len(e["moves"]) == e["realignments"]
        if e["converged"]:  # it stopped because the last move fell below the tolerance (moves rounded to 1e-5)
            assert e["moves"][-1] <= tol + 5e-6, stem
    assert track["summary"]["not_converged"] == [s for s, e in track["frames"].items() if not e["converged"]]

    reg = rep["stages"]["register"]
    s = reg["summary"]
    assert s["converged"] + len(s["not_converged"]) == s["registrations"] > 0
    for stem, e in reg["frames"].items():
        sk = json.loads((out / "skeletons" / f"{stem}.json").read_text())
        assert e["unmeasured"] == sk.get("unmeasured_rotations", []), stem
        assert set(e["unmeasured"]).isdisjoint(sk["rotations"])
    assert s["frames_with_unmeasured_parts"] == [k for k, e in reg["frames"].items() if e["unmeasured"]]
    assert s["unmeasured_part_frames"] == sum(len(e["unmeasured"]) for e in reg["frames"].values())


def test_a_tracking_budget_too_small_to_converge_is_reported_frame_by_frame(staged_run, tmp_path):
    from meshlab_filters.pipeline.track_folder import track_folder

    seq, _, _ = staged_run
    out = tmp_path / "run"
    track_folder(seq / "frames", out, skeleton=seq / "gt" / "skeletons" / "frame_0001.json", max_iterations=1,
                 tolerance=1e-9, progress=False)
    track = _report(out)["stages"]["track"]
    assert track["summary"]["not_converged"] == ["frame_0001", "frame_0002", "frame_0003", "frame_0004"]
    assert all(e["realignments"] == 1 and e["converged"] is False for e in track["frames"].values())


def test_a_resumed_track_keeps_the_stages_recorded_after_it(staged_run):
    from meshlab_filters.pipeline.track_folder import track_folder

    seq, out, _ = staged_run
    before = _report(out)["stages"]
    summary = track_folder(seq / "frames", out, skeleton=seq / "gt" / "skeletons" / "frame_0001.json", progress=False)
    assert len(summary.skipped) == 4
    after = _report(out)["stages"]
    for name in ("register", "report", "export-bvh", "export-mlp", "previews"):
        assert after[name] == before[name], name


def test_record_stage_inside_an_open_output_folder_survives_its_next_save(tmp_path):
    with RunFolder(tmp_path / "o", command="track", parameters={"a": 1}) as folder:
        folder.record("f1", "done", seconds=0.5)
        entry = record_stage(tmp_path / "o", "register", parameters={"window": 2}, seconds=1.25,
                             summary={"converged": 3})
        assert entry is not None
        folder.record("f2", "done", seconds=0.5)  # saves the folder's in-memory report
    rep = _report(tmp_path / "o")
    assert rep["stages"]["register"]["parameters"] == {"window": 2}
    assert rep["stages"]["register"]["seconds"] == 1.25 and rep["stages"]["register"]["summary"] == {"converged": 3}
    assert set(rep["stages"]["track"]["frames"]) == {"f1", "f2"}


def test_record_stage_replaces_its_own_entry_and_keeps_every_other_key(tmp_path):
    (tmp_path / "report.json").write_text(json.dumps({"format": "meshlab-filters-report", "version": 1, "mine": [1, 2],
                                                      "stages": {"track": {"frames": {}, "x": 1}}}))
    record_stage(tmp_path, "export-bvh", parameters={"unit": "cm"}, seconds=0.1, outputs=[tmp_path / "a.bvh"])
    record_stage(tmp_path, "export-bvh", parameters={"unit": "m"}, seconds=0.2)
    rep = _report(tmp_path)
    assert rep["mine"] == [1, 2] and rep["stages"]["track"] == {"frames": {}, "x": 1}
    assert rep["stages"]["export-bvh"]["parameters"] == {"unit": "m"} and "outputs" not in rep["stages"]["export-bvh"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".") and p.name != ".lock"]


def test_record_stage_waits_for_another_runs_lock_then_leaves_report_json_alone(tmp_path, caplog):
    (tmp_path / "report.json").write_text(json.dumps({"stages": {}}))
    fd = os.open(tmp_path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # "another run" (a separate open file: flock conflicts)
        with caplog.at_level(logging.WARNING):
            assert record_stage(tmp_path, "report", parameters={}, wait=0.2) is None
        assert "not recorded" in caplog.text and "another run" in caplog.text
        assert _report(tmp_path) == {"stages": {}}
    finally:
        os.close(fd)
    assert record_stage(tmp_path, "report", parameters={}, wait=0.2) is not None
    assert "report" in _report(tmp_path)["stages"]


def test_record_stage_refuses_a_folder_that_does_not_exist(tmp_path):
    with pytest.raises(MeshlabFiltersError, match="no such output folder"):
        record_stage(tmp_path / "missing", "report", parameters={})
    assert not (tmp_path / "missing").exists()


def test_stage_values_that_json_cannot_hold_are_written_as_text(tmp_path):
    entry = record_stage(tmp_path, "x", parameters={"path": tmp_path, "n": np.int64(3).item()}, seconds=np.float64(2.0))
    assert entry["parameters"] == {"path": str(tmp_path), "n": 3} and entry["seconds"] == 2.0
