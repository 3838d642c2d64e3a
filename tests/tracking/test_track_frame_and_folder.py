"""Markerless tracking of sequences: the recursion, the ``track`` folder run and its filters."""
from __future__ import annotations

import argparse
import csv
import json
import shutil

import numpy as np
import pytest

from meshlab_filters.model.body_model import PART_IDS
from meshlab_filters.segmentation.evaluate_segmentation import joint_error, score_segmentation
from meshlab_filters.pipeline.track_folder import labels_on_input_vertices, track_folder
from meshlab_filters.tracking.track_frame import SequenceTracker, TrackingOptions


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """Four frames of synthetic ``walk`` (6,000 vertices) with ground truth, written as files."""
    from meshlab_filters.synthetic import generate_sequence

    d = tmp_path_factory.mktemp("walk")
    generate_sequence(d, motion="walk", frames=40, vertices=6000, progress=False)
    # keep the first four frames only (a 40-frame sequence timing, short test)
    for p in sorted((d / "frames").glob("*.ply"))[4:]:
        p.unlink()
    return d


@pytest.fixture(scope="module")
def in_memory_frames():
    from meshlab_filters.synthetic import generate_frame

    return [generate_frame(i, motion="arm_swing", frames=40, vertices=8000) for i in range(1, 7)]


def test_tracking_follows_the_true_skeleton(in_memory_frames):
    tracker = SequenceTracker(predictor="bezier")
    for k, fr in enumerate(in_memory_frames):
        r = tracker.track(fr.vertices, fr.faces, initial_skeleton=fr.skeleton if k == 0 else None)
        err = joint_error(r.skeleton, fr.skeleton)
        assert err.mean <= 0.03 and err.max <= 0.08, (k, err)
        # no part lost that the frame has (the generator can drop a hand out of its reconstruction volume)
        assert r.segmentation.missing_parts == () or not np.isin(
            [PART_IDS[p] for p in r.segmentation.missing_parts], fr.labels).any()
        sc = score_segmentation(fr.vertices, fr.faces, r.segmentation.labels, fr.labels, fr.skeleton)
        assert sc.core_accuracy >= 0.95, (k, sc)
        assert r.iterations <= 8 and len(r.moves) == r.iterations
    assert len(tracker.history) == len(in_memory_frames)
    assert "FrameTrackingResult" in repr(r)


def test_first_frame_needs_a_skeleton(in_memory_frames):
    fr = in_memory_frames[0]
    with pytest.raises(ValueError, match="initial skeleton"):
        SequenceTracker().track(fr.vertices, fr.faces)


def test_labels_follow_the_input_vertices():
    rng = np.random.default_rng(0)
    work = rng.normal(size=(50, 3))
    lab = rng.integers(1, 16, 50)
    assert np.array_equal(labels_on_input_vertices(work, work, lab), lab)
    inp = np.vstack([work[::-1], work[:5] + 1e-6])          # reordered and duplicated vertices
    out = labels_on_input_vertices(inp, work, lab)
    assert np.array_equal(out[:50], lab[::-1]) and np.array_equal(out[50:], lab[:5])


def test_track_folder_writes_the_contract_output_and_resumes(sequence, tmp_path):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.body_model import PART_NAMES
    from meshlab_filters.model.skeleton import read_skeleton

    frames = sequence / "frames"
    init = sequence / "gt" / "skeletons" / "frame_0001.json"
    out = tmp_path / "out"
    s = track_folder(frames, out, skeleton=init, preset="cleanup_then_segment", progress=False)
    assert s.ok and len(s.done) == 4
    stems = [p.stem for p in sorted(frames.glob("*.ply"))]
    for stem in stems:
        inp = adapter.load_mesh(frames / f"{stem}.ply")
        lab = np.load(out / "labels" / f"{stem}.npy")
        assert lab.ndim == 1 and lab.shape[0] == inp.n_vertices and np.issubdtype(lab.dtype, np.integer)
        assert set(np.unique(lab)) <= set(range(1, 16))
        gt = np.load(sequence / "gt" / "labels" / f"{stem}.npy")
        sk = read_skeleton(out / "skeletons" / f"{stem}.json")
        gsk = read_skeleton(sequence / "gt" / "skeletons" / f"{stem}.json")
        assert score_segmentation(inp.vertices, inp.faces, lab, gt, gsk).core_accuracy >= 0.93
        assert joint_error(sk, gsk).mean <= 0.03
        m = adapter.load_mesh(out / "meshes" / f"{stem}.ply")
        assert m.vertex_quality is not None and m.vertex_colors is not None
        assert set(np.unique(np.rint(m.vertex_quality))) == set(range(1, 16))
    rows = list(csv.reader((out / "areas.csv").open()))
    assert rows[0] == ["frame", "total_area", *PART_NAMES]
    assert [r[0] for r in rows[1:]] == stems
    for r in rows[1:]:
        assert float(r[1]) > 0 and sum(float(x) for x in r[2:]) == pytest.approx(1.0, abs=1e-4)
    report = json.loads((out / "report.json").read_text())
    assert all(report["stages"]["track"]["frames"][s]["status"] == "done" for s in stems)
    # the optional per-part confidence: in each skeleton JSON and per frame in report.json
    for stem in stems:
        conf = json.loads((out / "skeletons" / f"{stem}.json").read_text())["confidence"]
        rec = report["stages"]["track"]["frames"][stem]
        assert set(conf) == set(PART_NAMES) and conf == rec["confidence"]
        assert all(0.0 <= c <= 1.0 for c in conf.values())
        assert min(conf.values()) >= 0.8, (stem, conf)          # tracked well: trusted everywhere
        assert rec["uncertain_parts"] == []
        assert read_skeleton(out / "skeletons" / f"{stem}.json").extra["confidence"] == conf
    # resume: nothing to do; then one frame lost is redone identically
    assert len(track_folder(frames, out, skeleton=init, preset="cleanup_then_segment", progress=False).skipped) == 4
    before = (out / "skeletons" / f"{stems[2]}.json").read_text()
    (out / "labels" / f"{stems[2]}.npy").unlink()
    s2 = track_folder(frames, out, skeleton=init, preset="cleanup_then_segment", progress=False)
    assert s2.done == [stems[2]]
    after = read_skeleton(out / "skeletons" / f"{stems[2]}.json")
    assert np.allclose(after.joints, read_skeleton_text(before).joints, atol=1e-7)
    # its confidence is computed as in the first run (previous skeleton and area history read back)
    assert after.extra["confidence"] == pytest.approx(json.loads(before)["confidence"], abs=1e-6)


def read_skeleton_text(text):
    from meshlab_filters.model.skeleton import parse_skeleton_dict

    return parse_skeleton_dict(json.loads(text))


def test_a_failing_frame_is_recorded_and_tracking_goes_on(sequence, tmp_path):
    from meshlab_filters.cli import track as track_command

    frames = tmp_path / "frames"
    shutil.copytree(sequence / "frames", frames)
    (frames / "frame_0002.ply").write_bytes(b"ply\nformat nonsense\n")
    parser = argparse.ArgumentParser()
    track_command.add_arguments(parser)
    args = parser.parse_args([str(frames), "--out", str(tmp_path / "out"),
                              "--skeleton", str(sequence / "gt" / "skeletons" / "frame_0001.json"),
                              "--predictor", "linear"])
    assert track_command.run(args) == 0  # the run went on; the bad frame is recorded
    report = json.loads((tmp_path / "out" / "report.json").read_text())["stages"]["track"]["frames"]
    assert report["frame_0002"]["status"] == "failed" and report["frame_0002"]["error"]
    assert report["frame_0003"]["status"] == "done" and report["frame_0004"]["status"] == "done"
    assert (tmp_path / "out" / "labels" / "frame_0004.npy").exists()


def test_track_refuses_an_output_inside_the_input(sequence):
    from meshlab_filters.io.run_folder import SequenceError

    with pytest.raises(SequenceError, match="inside the input folder"):
        track_folder(sequence / "frames", sequence / "frames" / "out", skeleton=sequence / "gt" / "skeletons" / "frame_0001.json")


def test_track_command_rejects_unknown_predictor():
    from meshlab_filters.cli import track as track_command

    parser = argparse.ArgumentParser()
    track_command.add_arguments(parser)
    with pytest.raises(SystemExit):
        parser.parse_args(["frames", "--out", "o", "--predictor", "spline"])
    a = parser.parse_args(["frames", "--out", "o"])
    assert a.predictor == "bezier" and a.skeleton is None and a.max_iterations == 8
    assert track_command.track_options(a)["options"] == TrackingOptions()
    b = parser.parse_args(["frames", "--out", "o", "--iterations", "3", "--no-inward-rays", "--no-rigid-head"])
    assert track_command.track_options(b)["options"] == TrackingOptions(max_iterations=3).replace(inward_rays=False,
                                                                                                  rigid_head=False)
    with pytest.raises(SystemExit):
        parser.parse_args(["frames", "--out", "o", "--inward-cosine", "2"])   # TrackingOptions checks the value


def test_segmentation_filters_write_quality_colour_and_part_attribute(sequence, tmp_path):
    import pymeshlab

    import meshlab_filters  # noqa: F401  (installs the filters)

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(sequence / "frames" / "frame_0001.ply"))
    sk = str(sequence / "gt" / "skeletons" / "frame_0001.json")
    res = ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file=sk)
    q = ms.current_mesh().vertex_scalar_array()
    part = ms.current_mesh().vertex_custom_scalar_attribute_array("part")
    assert np.array_equal(q, part) and set(np.unique(q)) == set(range(1, 16))
    assert sum(res["area_ratios"].values()) == pytest.approx(1.0)
    r = ms.generate_skeleton_by_segmentation_realignment(skeleton_file=sk, output_file=str(tmp_path / "re.json"))
    assert (tmp_path / "re.json").exists() and ms.mesh_id_exists(r["skeleton_layer"])
    ms.set_current_mesh(0)
    r2 = ms.compute_segmentation_by_skeleton_recursion_per_vertex(skeleton_layer=r["skeleton_layer"], max_iterations=2)
    assert r2["realignments"] <= 2 and len(r2["joints"]) == 20
    from meshlab_filters.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="skeleton_layer"):
        ms.compute_segmentation_by_skeleton_per_vertex(skeleton_layer=999)


def test_cleanup_then_segment_preset_runs_the_cleanup_then_decimation_then_segmentation():
    from meshlab_filters.meshlab.mlx import check_preset, read_preset

    p = read_preset("cleanup_then_segment")
    check_preset(p)
    names = [s.name for s in p.steps]
    cleanup = [s.name for s in read_preset("cleanup").steps]
    assert names[:len(cleanup)] == cleanup
    assert names[len(cleanup)] == "Simplification: Fast Quadric Edge Collapse (fast-simplification)"
    assert names[-1] == "Segmentation: Hierarchical Skeleton-based (thesis 4.2)"


def test_labels_are_written_on_the_input_vertices_when_decimation_changed_the_mesh(sequence, tmp_path):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.skeleton import read_skeleton

    preset = tmp_path / "decimate_hard.mlx"
    preset.write_text(
        '<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name="Remove Duplicate Vertices"/>\n'
        ' <filter name="Simplification: Fast Quadric Edge Collapse (fast-simplification)">\n'
        '  <Param type="RichInt" name="target_face_count" value="5000" description="Target face count"/>\n'
        '  <Param type="RichFloat" name="target_ratio" value="0.0" description="Target ratio"/>\n'
        '  <Param type="RichFloat" name="aggressiveness" value="7.0" description="Aggressiveness"/>\n'
        '  <Param type="RichString" name="carry_attributes" value="" description="Carry attributes"/>\n'
        ' </filter>\n</FilterScript>\n')
    frames = tmp_path / "frames"
    frames.mkdir()
    for p in sorted((sequence / "frames").glob("*.ply"))[:2]:
        shutil.copy(p, frames / p.name)
    out = tmp_path / "out"
    s = track_folder(frames, out, skeleton=sequence / "gt" / "skeletons" / "frame_0001.json", preset=str(preset),
                     progress=False)
    assert s.ok
    for p in sorted(frames.glob("*.ply")):
        inp = adapter.load_mesh(p)
        work = adapter.load_mesh(out / "meshes" / f"{p.stem}.ply")
        lab = np.load(out / "labels" / f"{p.stem}.npy")
        assert work.n_vertices < 0.6 * inp.n_vertices
        assert lab.shape == (inp.n_vertices,)
        gt = np.load(sequence / "gt" / "labels" / f"{p.stem}.npy")
        gsk = read_skeleton(sequence / "gt" / "skeletons" / f"{p.stem}.json")
        assert score_segmentation(inp.vertices, inp.faces, lab, gt, gsk).core_accuracy >= 0.93


def test_a_hand_pressed_into_a_thigh_follows_its_forearm():
    from meshlab_filters.skeleton.realign_to_segmentation import realign_skeleton, realignment_reference
    from meshlab_filters.segmentation.segment_by_skeleton import mesh_topology, segment_by_skeleton
    from meshlab_filters.synthetic import generate_frame
    from meshlab_filters.tracking.track_frame import fused_extremities

    fr = generate_frame(24, motion="touch", frames=40, vertices=8000)
    topo = mesh_topology(fr.vertices, fr.faces)
    seg = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, topology=topo)
    fused = fused_extremities(seg.labels, topo)
    assert set(fused) & {"l_hand", "r_hand"}, "the hands on the thighs touch parts they are not joined to"
    ref = realignment_reference(fr.vertices, seg.labels, fr.skeleton, vertex_areas=topo.vertex_areas)
    # a garbage hand segment: every hand vertex relabelled as thigh, a thigh patch labelled as hand
    bad = seg.labels.copy()
    for s in "lr":
        hand = bad == PART_IDS[f"{s}_hand"]
        bad[hand] = PART_IDS[f"{s}_upper_leg"]
        thigh = np.flatnonzero(bad == PART_IDS[f"{s}_upper_leg"])[:40]
        bad[thigh] = PART_IDS[f"{s}_hand"]
    res = realign_skeleton(fr.vertices, bad, fr.skeleton, reference=ref, vertex_areas=topo.vertex_areas,
                           follow_parent=("l_hand", "r_hand"))
    for s in "lr":
        fore = res.skeleton[f"{s}_wrist"] - res.skeleton[f"{s}_elbow"]
        hand = res.skeleton[f"{s}_hand_tip"] - res.skeleton[f"{s}_wrist"]
        rfore = fr.skeleton[f"{s}_wrist"] - fr.skeleton[f"{s}_elbow"]
        rhand = fr.skeleton[f"{s}_hand_tip"] - fr.skeleton[f"{s}_wrist"]
        ang = lambda a, b: np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
        assert abs(ang(fore, hand) - ang(rfore, rhand)) < 1.0      # the reference wrist angle is kept
        assert np.isclose(np.linalg.norm(hand), np.linalg.norm(rhand))
