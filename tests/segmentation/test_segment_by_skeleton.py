"""Segmentation (thesis 4.2), realignment (4.3), motion prediction (4.1) and scoring."""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.model.body_model import PART_IDS, SUBPART_OF
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.segmentation.evaluate_segmentation import joint_error, score_segmentation
from meshlab_filters.skeleton.predict_motion import bezier, predict_joints, predict_skeleton
from meshlab_filters.skeleton.realign_to_segmentation import realign_skeleton, realignment_reference, trimmed_icp
from meshlab_filters.segmentation.segment_by_skeleton import (ColorModel, keep_largest_patches, label_patches, mesh_topology,
                                                 nearest_bone_labels, refine_by_color, relabel_from_neighbours,
                                                 segment_by_skeleton, vertex_bone_distances)
from meshlab_filters.model.skeleton import Skeleton


@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(1, motion="turn360", frames=40, vertices=8000)


@pytest.fixture(scope="module")
def fused_frame():
    """A ``touch`` frame whose ground truth has limbs fused (hands on thighs, arms on the torso)."""
    from meshlab_filters.segmentation.evaluate_segmentation import has_fused_limbs
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(24, motion="touch", frames=40, vertices=8000)
    assert has_fused_limbs(fr.faces, fr.labels, vertices=fr.vertices)
    return fr


def _grid(nx=6, ny=6):
    """A flat triangulated grid (nx*ny vertices) with outward normal +z."""
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(nx * ny)], 1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


# -- 4.2.1 distances ----------------------------------------------------------
def test_bone_distances_match_brute_force_point_to_segment(frame):
    rng = np.random.default_rng(1)
    v = frame.vertices[rng.choice(len(frame.vertices), 200, replace=False)]
    d = vertex_bone_distances(v, frame.skeleton, inward_rays=False)
    a, b, _ = frame.skeleton.bone_segments()
    for k in range(0, 200, 37):
        for j in range(len(a)):
            ts = np.linspace(0, 1, 20001)
            brute = np.min(np.linalg.norm(a[j] + ts[:, None] * (b[j] - a[j]) - v[k], axis=1))
            assert d[k, j] == pytest.approx(brute, abs=1e-4 * np.linalg.norm(b[j] - a[j]))


def test_inward_rays_ignore_bones_on_the_outer_side():
    from meshlab_filters.model.body_model import BONES

    rng = np.random.default_rng(0)
    joints = rng.normal(size=(20, 3)) + np.array([0, 0, -20.0])     # every bone far below the vertex ...
    joints[0] = [0.0, 0.2, 2.0]                                      # ... except neck -> head_top, above it
    joints[1] = [0.0, -0.2, 1.0]
    v = np.array([[0.0, 0.0, 0.0]])
    n = np.array([[0.0, 0.0, 1.0]])                                  # outward normal points up
    plain = vertex_bone_distances(v, joints, inward_rays=False)
    inward = vertex_bone_distances(v, joints, vertex_normals=n)
    below = [k for k, (_, a, b) in enumerate(BONES) if "neck" not in (a, b) and "head_top" not in (a, b)]
    assert plain[0, 0] < plain[0, below].min()                       # nearer than any bone below ...
    assert np.isinf(inward[0, 0])                                    # ... but on the outer side: ignored
    assert np.allclose(inward[0, below], plain[0, below])
    # with bad normals (every ray outward) the plain distances are kept
    allout = vertex_bone_distances(v, np.abs(joints) + 1.0, vertex_normals=n)
    assert np.allclose(allout, vertex_bone_distances(v, np.abs(joints) + 1.0, inward_rays=False))


# -- 4.2.2 filtering ----------------------------------------------------------
def test_keep_largest_patch_removes_the_smaller_patch_of_a_label():
    v, f = _grid(8, 8)
    topo = mesh_topology(v, f)
    lab = np.full(len(v), 2)
    lab[v[:, 0] < 2] = 1
    stray = (v[:, 0] == 6) & (v[:, 1] == 6)
    lab[stray] = 1
    out = keep_largest_patches(lab, topo)
    assert (out[stray] == 0).all()
    assert (out[v[:, 0] < 2] == 1).all()
    assert (out[~stray & (v[:, 0] >= 2)] == 2).all()


def test_relabel_case1_takes_the_majority_of_labelled_faces():
    v, f = _grid(5, 5)
    topo = mesh_topology(v, f)
    lab = np.where(v[:, 0] < 2, 1, 3)
    centre = int(np.flatnonzero((v[:, 0] == 2) & (v[:, 1] == 2))[0])
    lab[centre] = 0
    out = relabel_from_neighbours(lab, topo)
    # the faces around the centre labelled 3 outnumber those labelled 1 (x >= 2 side)
    fl = [np.bincount(np.array([l for l in lab[tri] if l > 0]), minlength=4).argmax()
          for tri in f[(f == centre).any(1)] if np.sum(lab[tri] == np.bincount(lab[tri][lab[tri] > 0]).argmax()) >= 2]
    assert out[centre] == np.bincount(fl).argmax()
    assert (out > 0).all()


def test_relabel_case2_uses_neighbour_vertices_when_no_face_is_labelled():
    v, f = _grid(3, 3)
    topo = mesh_topology(v, f)
    lab = np.zeros(len(v), np.int64)
    corner = int(np.flatnonzero((v[:, 0] == 0) & (v[:, 1] == 0))[0])
    lab[corner] = 5          # one labelled vertex: no face has two labelled vertices
    out = relabel_from_neighbours(lab, topo)
    assert (out == 5).all()


def test_filtering_leaves_one_connected_patch_per_part(frame):
    res = segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, intersections=False)
    topo = mesh_topology(frame.vertices, frame.faces)
    _, comp = label_patches(res.labels, topo)
    for p in range(1, 16):
        assert len(np.unique(comp[res.labels == p])) == 1, p


# -- whole segmentation ---------------------------------------------------------
def test_segmentation_with_true_skeleton_beats_nearest_bone(frame):
    res = segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton)
    assert res.labels.dtype == np.int64 and res.labels.shape == (len(frame.vertices),)
    assert set(np.unique(res.labels)) == set(range(1, 16))
    assert res.missing_parts == ()
    ours = score_segmentation(frame.vertices, frame.faces, res.labels, frame.labels, frame.skeleton)
    base = score_segmentation(frame.vertices, frame.faces, nearest_bone_labels(frame.vertices, frame.skeleton),
                              frame.labels, frame.skeleton)
    assert ours.core_accuracy >= 0.95 and ours.strict_accuracy >= 0.88
    assert ours.strict_accuracy > base.strict_accuracy
    assert res.total_area == pytest.approx(res.part_areas.sum())
    assert "SegmentationResult" in repr(res) and "fused" in repr(res)


def test_segmentation_is_invariant_to_unit_and_up_axis(frame):
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])        # y-up -> z-up
    s = 1000.0
    v2 = frame.vertices @ R.T * s
    sk2 = Skeleton(frame.skeleton.joints @ R.T * s)
    a = segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton).labels
    b = segment_by_skeleton(v2, frame.faces, sk2).labels
    assert np.mean(a == b) > 0.999


def test_fused_limbs_are_detected_and_no_part_is_lost(fused_frame):
    fr = fused_frame
    res = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton)
    assert res.fused_regions, "touching limbs must be reported as a fused region"
    assert res.missing_parts == ()
    sc = score_segmentation(fr.vertices, fr.faces, res.labels, fr.labels, fr.skeleton)
    assert sc.core_accuracy >= 0.90
    # decomposing fused subparts together: a subpart label may move across the fused region
    for group in res.fused_regions:
        assert all(g in ("head", "l_arm", "r_arm", "l_leg", "r_leg", "torso") for g in group)


def test_colour_refinement_reverts_mislabelled_boundary_vertices(fused_frame):
    fr = fused_frame
    topo = mesh_topology(fr.vertices, fr.faces)
    truth = fr.labels.copy()
    truth[truth == 0] = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton).labels[truth == 0]
    model = ColorModel().update(fr.vertex_colors, truth, topo.vertex_areas)
    # push the left hand's label one ring onto its neighbours of another subpart
    hand = truth == PART_IDS["l_hand"]
    ring = (topo.adjacency @ hand.astype(np.float32) > 0) & ~hand
    other = ring & ~np.isin(truth, [PART_IDS["l_hand"], PART_IDS["l_lower_arm"]])
    if other.sum() < 5:
        pytest.skip("left hand touches nothing illegitimate in this frame")
    wrong = truth.copy()
    wrong[other] = PART_IDS["l_hand"]
    fixed, changed = refine_by_color(wrong, fr.vertex_colors, model, topo)
    assert changed > 0
    before = np.mean(wrong[other] == truth[other])
    after = np.mean(fixed[other] == truth[other])
    assert after > before + 0.2


def test_segmentation_rejects_bad_input(frame):
    with pytest.raises(TypeError, match="Skeleton"):
        segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton.joints)
    with pytest.raises(InvalidMeshError, match="face indices"):
        segment_by_skeleton(frame.vertices, frame.faces + len(frame.vertices), frame.skeleton)
    with pytest.raises(InvalidMeshError, match="vertex normals"):
        segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, vertex_normals=np.ones((3, 3)))
    with pytest.raises(InvalidMeshError, match="NaN"):
        v = frame.vertices.copy()
        v[3, 1] = np.nan
        segment_by_skeleton(v, frame.faces, frame.skeleton)


# -- 4.3 realignment -------------------------------------------------------------
def _rotate_limb(skel: Skeleton, joints, pivot, angle) -> Skeleton:
    c, s = np.cos(angle), np.sin(angle)
    axis = np.cross(skel[joints[0]] - skel[pivot], [0.3, 0.2, 0.9])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + s * K + (1 - c) * K @ K
    j = skel.joints.copy()
    from meshlab_filters.model.body_model import JOINT_INDEX

    for name in joints:
        j[JOINT_INDEX[name]] = skel[pivot] + R @ (skel[name] - skel[pivot])
    return Skeleton(j)


def test_realignment_pulls_a_misplaced_arm_back(frame):
    topo = mesh_topology(frame.vertices, frame.faces)
    truth = frame.skeleton
    seg = segment_by_skeleton(frame.vertices, frame.faces, truth, topology=topo)
    ref = realignment_reference(frame.vertices, seg.labels, truth, vertex_areas=topo.vertex_areas)
    wrong = _rotate_limb(truth, ("l_elbow", "l_wrist", "l_hand_tip"), "l_shoulder", np.radians(12))
    start = joint_error(wrong, truth).max
    current = wrong
    for _ in range(3):
        labels = segment_by_skeleton(frame.vertices, frame.faces, current, topology=topo).labels
        current = realign_skeleton(frame.vertices, labels, current, reference=ref, vertex_areas=topo.vertex_areas).skeleton
    end = joint_error(current, truth).max
    assert end < 0.5 * start
    # bone lengths are those of the reference
    for k, length in ref.lengths.items():
        if k not in (("neck", "head_top"), ("pelvis", "chest"), ("chest", "neck")):
            assert current.bone_lengths()[k] == pytest.approx(length, rel=1e-6)


def test_realignment_of_the_true_skeleton_stays_put(frame):
    topo = mesh_topology(frame.vertices, frame.faces)
    seg = segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, topology=topo)
    ref = realignment_reference(frame.vertices, seg.labels, frame.skeleton, vertex_areas=topo.vertex_areas)
    res = realign_skeleton(frame.vertices, seg.labels, frame.skeleton, reference=ref, vertex_areas=topo.vertex_areas)
    assert res.max_displacement < 1e-6 * frame.skeleton.height()
    assert "RealignmentResult" in repr(res)


def test_trimmed_icp_recovers_a_known_transform(frame):
    pts = frame.vertices[frame.labels == PART_IDS["chest"]]
    ang = np.radians(8)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    t = np.array([0.01, -0.02, 0.015])
    src = pts[::3]
    R2, t2, rms = trimmed_icp(src, pts @ R.T + t, iterations=40, trim=1.0)
    assert np.abs(R2 - R).max() < 2e-3 and np.abs(t2 - t).max() < 2e-3 * frame.height


def test_realignment_rejects_wrong_label_shape(frame):
    with pytest.raises(InvalidMeshError, match="part labels"):
        realign_skeleton(frame.vertices, np.ones(5, int), frame.skeleton)


# -- 4.1 motion prediction -------------------------------------------------------
def test_bezier_matches_equation_4_1_end_points():
    p = np.random.default_rng(3).normal(size=(4, 5, 3))
    assert np.allclose(bezier(p, 0.0), p[0]) and np.allclose(bezier(p, 1.0), p[3])
    eps = 1e-6
    assert np.allclose((bezier(p, 1.0) - bezier(p, 1.0 - eps)) / eps, 3 * (p[3] - p[2]), atol=1e-4)


def test_predictors_are_exact_for_their_motion():
    base = np.random.default_rng(4).normal(size=(20, 3))
    vel = np.random.default_rng(5).normal(size=(20, 3)) * 0.01
    hist = [base + k * vel for k in range(4)]
    assert np.allclose(predict_joints(hist, method="previous"), hist[-1])
    assert np.allclose(predict_joints(hist, method="linear"), base + 4 * vel)
    assert np.allclose(predict_joints(hist, method="bezier"), base + 4 * vel)
    assert np.allclose(predict_joints(hist[:2], method="bezier"), base + 2 * vel)   # falls back to linear
    with pytest.raises(InvalidParameterError, match="bezier"):
        predict_joints(hist, method="spline")


def test_predicted_skeleton_keeps_the_bone_lengths(frame):
    sk = frame.skeleton
    moved = [Skeleton(sk.joints + k * 0.01 * np.sin(np.arange(60).reshape(20, 3) + k)) for k in range(4)]
    pred = predict_skeleton(moved, method="bezier", lengths=sk.bone_lengths())
    for k, length in sk.bone_lengths().items():
        if k not in (("neck", "head_top"), ("pelvis", "chest")):
            assert pred.bone_lengths()[k] == pytest.approx(length, rel=1e-9)


# -- scoring ------------------------------------------------------------------
def test_scores_of_ground_truth_and_of_wrong_labels(frame):
    perfect = score_segmentation(frame.vertices, frame.faces, frame.labels, frame.labels, frame.skeleton)
    assert perfect.core_accuracy == 1.0 and perfect.strict_accuracy == 1.0
    shifted = np.where(frame.labels > 0, frame.labels % 15 + 1, 0)
    bad = score_segmentation(frame.vertices, frame.faces, shifted, frame.labels, frame.skeleton)
    assert bad.strict_accuracy == 0.0
    assert 0.3 < perfect.core_fraction < 1.0
    assert joint_error(frame.skeleton, frame.skeleton).max == 0.0


def test_subpart_table_matches_the_contract():
    assert SUBPART_OF["l_hand"] == "l_arm" and SUBPART_OF["body"] == "torso"


# -- no segment lost (4.2.3) --------------------------------------------------
def test_a_part_with_no_vertex_gets_the_surface_nearest_its_bone(fused_frame):
    from meshlab_filters.segmentation.segment_by_skeleton import restore_lost_parts

    fr = fused_frame
    topo = mesh_topology(fr.vertices, fr.faces)
    hand = PART_IDS["l_hand"]
    good = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, topology=topo, keep_every_part=False).labels
    lost = good.copy()
    lost[lost == hand] = PART_IDS["l_upper_leg"]            # the hand sunk into the thigh
    restored, names = restore_lost_parts(lost, fr.vertices, fr.skeleton, topo)
    assert names == ("l_hand",)
    assert (restored == hand).sum() >= 3
    # one connected patch covering most of the true hand, not much larger than it, no other part emptied
    count, comp = label_patches(np.where(restored == hand, 1, 0), topo)
    assert len(np.unique(comp[restored == hand])) == 1
    w = topo.vertex_areas
    true_hand = w[fr.labels == hand].sum()
    assert w[(restored == hand) & (fr.labels == hand)].sum() >= 0.6 * true_hand
    assert w[restored == hand].sum() <= 3.0 * true_hand
    assert set(np.unique(restored)) >= set(np.unique(good))
    # nothing to do when every part is present
    same, none = restore_lost_parts(good, fr.vertices, fr.skeleton, topo)
    assert none == () and np.array_equal(same, good)


def test_segmentation_never_loses_a_part_even_with_a_misplaced_hand(fused_frame):
    from meshlab_filters.model.body_model import JOINT_INDEX

    fr = fused_frame
    j = fr.skeleton.joints.copy()
    # the hand bone far off the body (a wild prediction): no vertex has it as its nearest bone,
    # plain or inward, so the labelling gives the hand nothing
    far = j.max(axis=0) + 3.0 * fr.skeleton.height()
    j[JOINT_INDEX["l_wrist"]] = far
    j[JOINT_INDEX["l_hand_tip"]] = far + 0.1
    skel = Skeleton(j)
    off = segment_by_skeleton(fr.vertices, fr.faces, skel, keep_every_part=False)
    assert "l_hand" in off.missing_parts
    res = segment_by_skeleton(fr.vertices, fr.faces, skel)
    assert res.missing_parts == ()
    assert set(res.restored_parts) == set(off.missing_parts)


def test_given_fused_regions_are_decomposed_together(frame):
    res = segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, fused_regions=[("l_arm", "l_leg")])
    assert any({"l_arm", "l_leg"} <= set(g) for g in res.fused_regions)
    assert res.missing_parts == ()
    with pytest.raises(InvalidParameterError, match="unknown subpart"):
        segment_by_skeleton(frame.vertices, frame.faces, frame.skeleton, fused_regions=[("l_arm", "tail")])
