"""Tests of the synthetic TVM generator (meshlab_filters.synthetic).

Frames are made at low vertex counts to keep the suite fast; the properties
tested (determinism, label semantics, joints inside the mesh, limb fusion,
scale/up invariance, file layout) do not depend on the resolution.
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from meshlab_filters.model.body_model import JOINT_INDEX, PART_IDS, PART_NAMES
from meshlab_filters.synthetic import (PHANTOM_DISTANCE, Pose, forward_kinematics, generate_frame, get_body,
                                       skin_vertices, up_rotation)
from meshlab_filters.model.geometry import winding_number
from meshlab_filters.synthetic.motions import MOTIONS

LOW = 6000  # target vertices for fast frames


def _has_makehuman() -> bool:
    try:
        from meshlab_filters.synthetic.makehuman_body import makehuman_data_dir

        makehuman_data_dir()
        return True
    except ImportError:
        return False


@pytest.fixture(scope="module")
def body():
    return get_body("procedural")


# --- the rigged body -------------------------------------------------------------
def test_procedural_body_is_closed_labelled_and_proportioned(body):
    from meshlab_filters.synthetic.reconstruct_visual_hull import topology

    assert topology(body.vertices, body.faces) == (1, 0)
    assert set(np.unique(body.labels)) == set(range(1, 16))
    np.testing.assert_allclose(body.weights.sum(1), 1.0)
    J = body.joints
    H = body.height
    # Vitruvian ratios: head (neck to crown) about 1/7 of the height, arm span about the height,
    # pelvis about midway between the soles and the neck joint's level
    crown = body.vertices[:, 1].max()
    assert abs((crown - J[JOINT_INDEX["neck"], 1]) - H / 7) < 0.02 * H
    hands = body.vertices[np.isin(body.labels, [PART_IDS["l_hand"], PART_IDS["r_hand"]])]
    arm = lambda s: (np.linalg.norm(J[JOINT_INDEX[f"{s}_shoulder"]] - J[JOINT_INDEX[f"{s}_elbow"]])  # noqa: E731
                     + np.linalg.norm(J[JOINT_INDEX[f"{s}_elbow"]] - J[JOINT_INDEX[f"{s}_wrist"]]))
    reach = hands[:, 0].max() - J[JOINT_INDEX["l_wrist"], 0]  # wrist to finger tip, along the arm ~
    span = 2 * abs(J[JOINT_INDEX["l_shoulder"], 0]) + arm("l") + arm("r") + 2 * 0.17
    assert abs(span - H) < 0.05 * H and reach > 0
    assert abs(J[JOINT_INDEX["pelvis"], 1] - H / 2) < 0.05 * H
    # every joint and marker lies inside the skin
    assert (winding_number(J, body.vertices, body.faces) > 0.5).all()
    assert (winding_number(body.markers, body.vertices, body.faces) > 0.5).all()


def test_left_parts_are_on_the_subjects_left(body):
    """Canonical frame: subject faces +z, left is +x."""
    for part in PART_NAMES:
        x = body.vertices[body.labels == PART_IDS[part], 0]
        if part.startswith("l_"):
            assert np.median(x) > 0.03, part
        elif part.startswith("r_"):
            assert np.median(x) < -0.03, part
    nose = body.vertices[body.labels == PART_IDS["head"]]
    assert nose[:, 2].max() > abs(nose[:, 2].min())  # the face (nose) points to +z


def test_rest_pose_skinning_is_identity(body):
    R, t = forward_kinematics(body.joints, Pose.rest())
    np.testing.assert_allclose(skin_vertices(body.vertices, body.weights, R, t), body.vertices, atol=1e-12)


def test_forward_kinematics_recovers_a_known_elbow_rotation(body):
    from meshlab_filters.synthetic.motions import pose_from_angles

    pose = pose_from_angles({"l_elbow_flex": 90.0})
    R, t = forward_kinematics(body.joints, pose)
    from meshlab_filters.synthetic.pose_and_skin import pose_joints

    J = pose_joints(body.joints, R, t)
    e, w0, w1 = body.joints[JOINT_INDEX["l_elbow"]], body.joints[JOINT_INDEX["l_wrist"]], J[JOINT_INDEX["l_wrist"]]
    np.testing.assert_allclose(J[JOINT_INDEX["l_elbow"]], e)          # the elbow does not move
    c, s = 0.0, -1.0   # flexion by 90 deg = rotation by -90 deg about the subject's left (+x) axis
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(w1, e + Rx @ (w0 - e), atol=1e-12)
    assert w1[2] > e[2] + 0.2  # flexion brings the forearm forward (+z)
    np.testing.assert_allclose(J[JOINT_INDEX["r_wrist"]], body.joints[JOINT_INDEX["r_wrist"]])


# --- frames ------------------------------------------------------------------------
def test_frame_is_deterministic_for_a_seed():
    a = generate_frame(3, motion="dance", frames=10, vertices=LOW, noise=0.002, seed=3)
    b = generate_frame(3, motion="dance", frames=10, vertices=LOW, noise=0.002, seed=3)
    c = generate_frame(3, motion="dance", frames=10, vertices=LOW, noise=0.002, seed=4)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.vertex_colors, b.vertex_colors)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.skeleton.joints, b.skeleton.joints)
    assert not np.array_equal(a.skeleton.joints, c.skeleton.joints)  # dance depends on the seed
    assert "SyntheticFrame" in repr(a) and "dance" in repr(a)


@pytest.fixture(scope="module")
def turn_frames():
    return {i: generate_frame(i, motion="turn360", frames=40, vertices=LOW) for i in (1, 11)}


def test_labels_match_the_nearest_true_skin_and_cover_the_real_surface(turn_frames):
    fr = turn_frames[1]
    H = fr.height
    # independent brute-force nearest skin vertex on a sample of output vertices
    rng = np.random.default_rng(0)
    idx = rng.choice(len(fr.vertices), 400, replace=False)
    d = np.linalg.norm(fr.vertices[idx, None, :] - fr.skin_vertices[None, :, :], axis=2)
    near = d.argmin(1)
    dist = d.min(1)
    expect = np.where(dist <= PHANTOM_DISTANCE * H, fr.skin_labels[near], 0)
    assert np.mean(expect == fr.labels[idx]) >= 0.99
    # outside phantom volume (vertex within 1 % of the height of the true skin) >= 98 % labelled
    real = fr.distance_to_skin <= 0.01 * H
    assert real.mean() > 0.9
    assert np.mean(fr.labels[real] > 0) >= 0.98
    assert set(np.unique(fr.labels)) - {0} == set(range(1, 16))
    assert fr.phantom_fraction < 0.1


def test_labels_sit_on_their_bones(turn_frames):
    """A vertex labelled p is closer to p's bones than to most other parts' bones."""
    from meshlab_filters.model.body_model import BONES

    fr = turn_frames[11]
    S = fr.skeleton
    ok = fr.labels > 0
    P = fr.vertices[ok]
    lab = fr.labels[ok]
    dist = np.full((len(P), 15), np.inf)
    for part, a, b in BONES:
        A, B = S[a], S[b]
        t = np.clip((P - A) @ (B - A) / ((B - A) @ (B - A)), 0, 1)
        dd = np.linalg.norm(P - (A + t[:, None] * (B - A)), axis=1)
        k = PART_IDS[part] - 1
        dist[:, k] = np.minimum(dist[:, k], dd)
    rank = (dist < dist[np.arange(len(P)), lab - 1][:, None]).sum(1)
    assert np.mean(rank <= 1) > 0.95


@pytest.mark.parametrize("motion,index", [("turn360", 11), ("arm_swing", 4), ("walk", 5), ("run", 3),
                                          ("touch", 25), ("dance", 7)])
def test_every_joint_lies_inside_its_frame(motion, index):
    fr = generate_frame(index, motion=motion, frames=40, vertices=LOW)
    w = winding_number(fr.skeleton.joints, fr.vertices, fr.faces)
    assert (w > 0.5).all(), dict(zip(np.array(fr.skeleton.joint_names)[w <= 0.5], w[w <= 0.5]))
    assert (winding_number(np.array(list(fr.skeleton.markers.values())), fr.vertices, fr.faces) > 0.5).all()


def test_touch_fuses_limbs():
    first = generate_frame(1, motion="touch", frames=40, vertices=15000)
    later = [generate_frame(i, motion="touch", frames=40, vertices=15000) for i in (20, 30)]
    assert (first.genus, first.n_components) == (0, 1)
    assert any((f.genus, f.n_components) != (first.genus, first.n_components) for f in later)
    # hands on thighs: the hand's skin comes within a centimetre of the upper leg's skin
    f = later[-1]
    hand = f.skin_vertices[f.skin_labels == PART_IDS["l_hand"]]
    thigh = f.skin_vertices[f.skin_labels == PART_IDS["l_upper_leg"]]
    from scipy.spatial import cKDTree

    assert cKDTree(thigh).query(hand)[0].min() < 0.01 * f.height
    assert f.phantom_fraction > first.phantom_fraction


def test_turn360_rotations_and_markers(turn_frames):
    fr = turn_frames[11]   # a quarter turn: 360 * 10 / 40
    R = fr.skeleton.rotations["body"]
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(90.0, abs=1e-6)
    np.testing.assert_allclose(R @ np.array([0, 1.0, 0]), [0, 1.0, 0], atol=1e-9)  # about the vertical
    for part in PART_NAMES:
        np.testing.assert_allclose(turn_frames[1].skeleton.rotations[part], np.eye(3), atol=1e-12)
    # each marker moves rigidly with its part: distance to its bone's joints is preserved
    from meshlab_filters.model.body_model import MAIN_BONE

    for part in PART_NAMES:
        a, b = MAIN_BONE[part]
        for k in (a, b):
            d1 = np.linalg.norm(turn_frames[1].skeleton.markers[part] - turn_frames[1].skeleton[k])
            d2 = np.linalg.norm(fr.skeleton.markers[part] - fr.skeleton[k])
            assert d2 == pytest.approx(d1, abs=1e-9)


def test_scale_and_up_change_only_coordinates():
    a = generate_frame(2, motion="walk", frames=10, vertices=LOW, noise=0.001)
    b = generate_frame(2, motion="walk", frames=10, vertices=LOW, noise=0.001, scale=1000.0, up="z")
    Q = up_rotation("z")
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.vertex_colors, b.vertex_colors)
    np.testing.assert_allclose(b.vertices, 1000.0 * a.vertices @ Q.T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.skeleton.joints, 1000.0 * a.skeleton.joints @ Q.T, atol=1e-9)
    for part in PART_NAMES:
        np.testing.assert_allclose(b.skeleton.markers[part], 1000.0 * Q @ a.skeleton.markers[part], atol=1e-9)
        np.testing.assert_allclose(b.skeleton.rotations[part], Q @ a.skeleton.rotations[part] @ Q.T, atol=1e-12)
    assert (a.genus, a.n_components) == (b.genus, b.n_components)
    assert b.height == pytest.approx(1000.0 * a.height)
    # +z is up: the head is at the top along z
    assert b.skeleton["head_top"][2] > b.skeleton["pelvis"][2] > b.skeleton["l_ankle"][2]
    np.testing.assert_allclose(up_rotation("x") @ [0, 1, 0], [1, 0, 0])


def test_vertex_count_follows_the_target():
    fr = generate_frame(1, motion="arm_swing", vertices=12000)
    assert abs(len(fr.vertices) - 12000) < 0.05 * 12000
    assert abs(len(fr.faces) - 2 * len(fr.vertices)) < 0.01 * len(fr.faces) + 8


@pytest.mark.parametrize("kwargs", [dict(motion="jump"), dict(body="smpl"), dict(cameras=2), dict(noise=-1.0),
                                    dict(scale=0.0), dict(up="w"), dict(vertices=10), dict(index=0),
                                    dict(index=41)])
def test_bad_options_are_refused(kwargs):
    index = kwargs.pop("index", 1)
    with pytest.raises(ValueError):
        generate_frame(index, frames=40, **kwargs)


def test_all_motions_are_smooth():
    """Consecutive frames of every motion differ by small joint motions (no jumps)."""
    from meshlab_filters.synthetic.motions import motion_pose
    from meshlab_filters.synthetic.pose_and_skin import pose_joints

    J0 = get_body("procedural").joints
    for m in MOTIONS:
        prev = None
        for i in range(1, 21):
            R, t = forward_kinematics(J0, motion_pose(m, i, frames=40))
            J = pose_joints(J0, R, t)
            if prev is not None:
                step = np.linalg.norm(J - prev, axis=1).max()
                limit = 0.7 if m == "run" else 0.35   # per frame at 10 fps, 1.75 body (running feet swing fast)
                assert step < limit, (m, i, step)
            prev = J


# --- files -------------------------------------------------------------------------
def test_sequence_layout_and_resume(tmp_path):
    pytest.importorskip("pymeshlab")
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.skeleton import read_skeleton
    from meshlab_filters.synthetic import generate_sequence

    out = generate_sequence(tmp_path / "seq", motion="touch", frames=2, vertices=3000, progress=False)
    meta = json.loads((out / "gt" / "meta.json").read_text())
    assert meta["parameters"]["motion"] == "touch" and len(meta["frames"]) == 2
    for rec in meta["frames"]:
        stem = rec["stem"]
        mesh = adapter.load_mesh(out / "frames" / f"{stem}.ply")
        labels = np.load(out / "gt" / "labels" / f"{stem}.npy")
        assert labels.dtype == np.int64 and labels.shape == (mesh.n_vertices,) == (rec["vertices"],)
        assert mesh.vertex_colors is not None
        skel = read_skeleton(out / "gt" / "skeletons" / f"{stem}.json")
        assert set(skel.rotations) == set(skel.markers) == set(PART_NAMES)
        assert (winding_number(skel.joints, mesh.vertices, mesh.faces) > 0.5).all()
    # the file's vertex order is the labels' order: frame 1 regenerated in memory matches
    fr = generate_frame(1, motion="touch", frames=2, vertices=3000)
    mesh = adapter.load_mesh(out / "frames" / "frame_0001.ply")
    np.testing.assert_allclose(mesh.vertices, fr.vertices, atol=1e-5)
    # re-running fills only what is missing
    ply2 = out / "frames" / "frame_0002.ply"
    before = ply2.stat().st_mtime_ns
    (out / "gt" / "labels" / "frame_0001.npy").unlink()
    generate_sequence(tmp_path / "seq", motion="touch", frames=2, vertices=3000, progress=False)
    assert ply2.stat().st_mtime_ns == before
    assert (out / "gt" / "labels" / "frame_0001.npy").exists()
    with pytest.raises(FileExistsError):
        generate_sequence(tmp_path / "seq", motion="walk", frames=2, vertices=3000, progress=False)


def test_command_line(tmp_path):
    pytest.importorskip("pymeshlab")
    from meshlab_filters.cli import synth as command

    parser = command.add_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["--motion", "turn360", "--frames", "1", "--out", str(tmp_path / "o"),
                              "--body", "procedural", "--vertices", "2000", "--cameras", "8", "--noise", "0.002",
                              "--scale", "1000", "--up", "z", "--seed", "7", "--no-progress"])
    assert command.run(args) == 0
    meta = json.loads((tmp_path / "o" / "gt" / "meta.json").read_text())
    assert meta["parameters"]["scale"] == 1000.0 and meta["parameters"]["up"] == "z"
    assert meta["conventions"]["body_height"] == pytest.approx(1750.0)
    bad = parser.parse_args(["--out", str(tmp_path / "o"), "--frames", "0"])
    assert command.run(bad) == 2


# --- MakeHuman ---------------------------------------------------------------------
@pytest.mark.skipif(not _has_makehuman(), reason="needs the [makehuman] extra (pip install --no-deps anny)")
def test_makehuman_body_and_frame():
    mh = get_body("makehuman")
    assert set(np.unique(mh.labels)) == set(range(1, 16))
    assert 1.5 < mh.height < 1.9                      # metres
    assert (winding_number(mh.joints, mh.vertices, mh.faces) > 0.5).all()
    assert np.median(mh.vertices[mh.labels == PART_IDS["l_hand"], 0]) > 0.2     # left is +x
    assert mh.joints[JOINT_INDEX["head_top"], 1] > mh.joints[JOINT_INDEX["neck"], 1] > mh.joints[JOINT_INDEX["pelvis"], 1]
    fr = generate_frame(1, motion="turn360", body="makehuman", vertices=LOW)
    assert (winding_number(fr.skeleton.joints, fr.vertices, fr.faces) > 0.5).all()
    real = fr.distance_to_skin <= 0.01 * fr.height
    assert np.mean(fr.labels[real] > 0) >= 0.98


def test_octree_carving_equals_naive_carving(body):
    """The fast coarse-to-fine carving keeps the voxels of testing every voxel in every camera (safe margins)."""
    import meshlab_filters.synthetic.reconstruct_visual_hull as rv
    from meshlab_filters.synthetic.motions import motion_pose

    R, t = forward_kinematics(body.joints, motion_pose("dance", 7, frames=40))
    V = skin_vertices(body.vertices, body.weights, R, t)
    lo, hi = V.min(0), V.max(0)
    rad = float(np.linalg.norm(hi - lo) / 2) * 1.02
    cams = rv.ring_cameras((lo + hi) / 2, rad, n_cameras=8, distance=2.2 * rad, resolution=200)
    sils = [rv.render_silhouette(V, body.faces, c) for c in cams]
    h = 0.015
    origin, shape = lo - 3 * h, np.ceil((hi - lo) / h).astype(int) + 7
    fast = rv.carve_visual_hull(sils, cams, origin, h, shape)
    naive = rv.carve_visual_hull(sils, cams, origin, h, shape, coarse_to_fine=False)
    assert naive.sum() > 1000
    # Both project the same float32 voxel centres, but through BLAS (P @ R.T) in batches of different sizes,
    # which a BLAS build may round differently row by row: a centre within ~1e-5 pixel of a pixel edge may
    # then flip. Here 0 of ~24,000 voxels flip with a deliberately different rounding (no BLAS, no FMA),
    # while octree margins 2 pixels too small change ~1,400: a few flips are allowed, a margin error is not.
    assert int((fast != naive).sum()) <= 5, int((fast != naive).sum())
