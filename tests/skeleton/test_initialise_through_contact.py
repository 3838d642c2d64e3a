"""Initialisation through contact and the well-definedness score (issue 18, item 4).

A frame whose forearm lies across the chest has a loop in its band graph: the
plain method refuses it; ``through_contact=True`` cuts the loop at its thinnest
place and fits the skeleton. Measured on this frame (15,000 vertices): mean
joint error 1.8 % of the height, worst joint 7.7 % (the chest joint scored on
the spine, as one torso with the body); the tolerances below are the issue-4
acceptance (mean 4 %, worst 10 %), which the real-motion benchmark's answered
contact frames also meet (docs/benchmarks/skeleton_init.md).
"""
from __future__ import annotations

import functools

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError, SkeletonInitialisationError
from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES
from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton
from meshlab_filters.skeleton.options import InitialisationOptions

synthetic = pytest.importorskip("meshlab_filters.synthetic")
HEIGHT = 1.75  # the procedural body's standing height

#: right arm folded up across the chest (shoulder extended 15°, adducted 20°, elbow flexed 145°)
FOREARM_ON_CHEST = {"r_shoulder_flex": -15.0, "r_shoulder_abd": -20.0, "r_elbow_flex": 145.0, "l_shoulder_abd": 10.0}


@functools.lru_cache(maxsize=None)
def posed_frame(items=tuple(sorted(FOREARM_ON_CHEST.items())), vertices=15000):
    """A visual-hull frame of the procedural body in a pose given by anatomical angles, with its true joints."""
    from meshlab_filters.synthetic.pose_and_skin import forward_kinematics, pose_joints, skin_vertices
    from meshlab_filters.synthetic.reconstruct_visual_hull import reconstruct_visual_hull

    rig = synthetic.get_body("procedural")
    R, t = forward_kinematics(rig.joints, synthetic.pose_from_angles(dict(items)))
    skin = skin_vertices(rig.vertices, rig.weights, R, t)
    tri = rig.vertices[rig.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    voxel = float(np.sqrt(1.15 * area / (1.6 * vertices)))  # as generate_frame sizes its voxels
    hull = reconstruct_visual_hull(skin, rig.faces, n_cameras=12, voxel_size=voxel, target_vertices=vertices)
    return hull.vertices, hull.faces, pose_joints(rig.joints, R, t)


def torso_as_one_errors(est, gt):
    """Joint errors / height; the chest joint by its distance to the true spine (pelvis-chest-neck)."""
    err = np.linalg.norm(est - gt, axis=1)
    c = JOINT_INDEX["chest"]
    best = np.inf
    for a, b in (("pelvis", "chest"), ("chest", "neck")):
        pa, ab = gt[JOINT_INDEX[a]], gt[JOINT_INDEX[b]] - gt[JOINT_INDEX[a]]
        s = np.clip((est[c] - pa) @ ab / (ab @ ab), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(est[c] - (pa + s * ab))))
    err[c] = best
    return err / HEIGHT


def _check_left_right(est, gt):
    for j in ("shoulder", "elbow", "wrist", "hand_tip", "hip", "knee", "ankle"):
        for side, other in (("l", "r"), ("r", "l")):
            e = est[JOINT_INDEX[f"{side}_{j}"]]
            assert np.linalg.norm(e - gt[JOINT_INDEX[f"{side}_{j}"]]) < np.linalg.norm(e - gt[JOINT_INDEX[f"{other}_{j}"]]), \
                f"{side}_{j} is nearer the other side's"


def test_forearm_on_the_chest_is_refused_plainly_and_initialised_through_contact():
    v, f, gt = posed_frame()
    with pytest.raises(SkeletonInitialisationError) as info:
        initialise_skeleton(v, f)
    assert info.value.reason == "loop"
    res = initialise_skeleton(v, f, through_contact=True)
    err = torso_as_one_errors(res.skeleton.joints, gt)
    assert err.mean() <= 0.04, f"mean joint error {err.mean():.3f} H"
    assert err.max() <= 0.10, f"{JOINT_NAMES[err.argmax()]} off by {err.max():.3f} H"
    _check_left_right(res.skeleton.joints, gt)
    # what was done is said, and the score is lowered for it
    assert res.cuts and len(res.actions) >= len(res.cuts) and all("cut" in a for a in res.actions[:len(res.cuts)])
    assert all(c.ndim == 2 and c.shape[1] == 2 and c.max() < len(v) for c in res.cuts)
    assert res.score <= 0.5 and set(res.score_terms) == {"head", "facing", "limbs_apart", "symmetry", "genus"}
    assert "well-definedness" in repr(res) and "cut" in repr(res)


def test_left_and_right_follow_the_subject_through_contact_on_a_mirrored_body():
    v, f, gt = posed_frame()
    mirror = np.diag([-1.0, 1.0, 1.0])  # the subject's left is +x: mirrored, the folded arm is the left one
    res = initialise_skeleton(v @ mirror, f[:, ::-1], through_contact=True)
    swap = [JOINT_INDEX[("r_" + n[2:]) if n.startswith("l_") else ("l_" + n[2:]) if n.startswith("r_") else n]
            for n in JOINT_NAMES]
    gt_m = (gt @ mirror)[swap]
    err = torso_as_one_errors(res.skeleton.joints, gt_m)
    assert err.mean() <= 0.04 and err.max() <= 0.10
    _check_left_right(res.skeleton.joints, gt_m)
    assert np.linalg.norm(res.skeleton.joints[JOINT_INDEX["l_wrist"]] - gt_m[JOINT_INDEX["l_wrist"]]) < 0.10 * HEIGHT


def test_a_well_defined_frame_scores_high_with_nothing_done():
    fr = synthetic.generate_frame(1, motion="turn360", frames=40, vertices=15000)
    res = initialise_skeleton(fr.vertices, fr.faces, through_contact=True)  # nothing to cut: the plain fit
    plain = initialise_skeleton(fr.vertices, fr.faces)
    np.testing.assert_array_equal(res.skeleton.joints, plain.skeleton.joints)
    assert res.actions == [] and res.cuts == []
    assert res.score >= 0.8, res.score_terms
    assert all(0.0 <= t <= 1.0 for t in res.score_terms.values())
    v, f, _ = posed_frame()
    assert initialise_skeleton(v, f, through_contact=True).score < res.score


def test_a_blob_is_still_refused_through_contact():
    th, ph = np.meshgrid(np.linspace(0, np.pi, 20)[1:-1], np.linspace(0, 2 * np.pi, 40, endpoint=False), indexing="ij")
    v = np.stack([np.sin(th) * np.cos(ph), 3 * np.sin(th) * np.sin(ph), 0.5 * np.cos(th)], -1).reshape(-1, 3)
    v = np.vstack([v, [[0, 0, 0.5], [0, 0, -0.5]]])
    n_r, n_p = th.shape
    idx = lambda i, j: i * n_p + (j % n_p)  # noqa: E731
    faces = [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)) for i in range(n_r - 1) for j in range(n_p)]
    faces += [(idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)) for i in range(n_r - 1) for j in range(n_p)]
    faces += [(len(v) - 2, idx(0, j + 1), idx(0, j)) for j in range(n_p)]
    faces += [(len(v) - 1, idx(n_r - 1, j), idx(n_r - 1, j + 1)) for j in range(n_p)]
    with pytest.raises(SkeletonInitialisationError) as info:
        initialise_skeleton(v, np.array(faces), through_contact=True)
    assert info.value.reason == "extremity_count" and "through contact" in str(info.value)


def test_options_are_checked_with_expected_and_found():
    assert InitialisationOptions(through_contact=True).replace(max_cuts=2).max_cuts == 2
    for bad in ({"max_cuts": 0}, {"max_attempts": 0}, {"through_contact": "yes"}, {"n_bands": 4},
                {"seed_fraction": 1.0}, {"max_limb_radius": 0.0}, {"proportions": [1, 2]}):
        with pytest.raises(InvalidParameterError, match="expected"):
            InitialisationOptions(**bad)
    with pytest.raises(TypeError, match="no_such_knob"):
        initialise_skeleton(np.zeros((3, 3)), np.array([[0, 1, 2]]), no_such_knob=1)
    with pytest.raises(TypeError, match="expected a InitialisationOptions"):
        initialise_skeleton(np.zeros((3, 3)), np.array([[0, 1, 2]]), options=object())
    o = InitialisationOptions(through_contact=True)
    assert eval(repr(o), {"InitialisationOptions": InitialisationOptions}) == o  # noqa: S307 - our own repr
    assert InitialisationOptions.from_record(o.record()) == o


#: both knees bent 90°, feet pointed: the legs' farthest vertices are the heels, so the feet alone point backwards
KNEES_BENT_FEET_POINTED = {"l_hip_flex": 10.0, "l_knee_flex": 90.0, "l_ankle_flex": -30.0, "r_hip_flex": 10.0,
                           "r_knee_flex": 90.0, "r_ankle_flex": -30.0, "l_shoulder_abd": 40.0, "r_shoulder_abd": 40.0}


@pytest.mark.parametrize("mirrored", [False, True])
def test_left_and_right_from_the_knees_when_the_feet_point_backwards(mirrored):
    v, f, gt = posed_frame(tuple(sorted(KNEES_BENT_FEET_POINTED.items())))
    if mirrored:
        mirror = np.diag([1.0, 1.0, -1.0])  # front and back exchanged: left and right too
        swap = [JOINT_INDEX[("r_" + n[2:]) if n.startswith("l_") else ("l_" + n[2:]) if n.startswith("r_") else n]
                for n in JOINT_NAMES]
        v, f, gt = v @ mirror, f[:, ::-1], (gt @ mirror)[swap]
    # the feet alone (knees never consulted) name every paired joint on the wrong side: measured 27 % mean error
    feet_only = initialise_skeleton(v, f, proportions={"knee_bend_min": 10.0})
    assert torso_as_one_errors(feet_only.skeleton.joints, gt).mean() > 0.15
    res = initialise_skeleton(v, f)
    err = torso_as_one_errors(res.skeleton.joints, gt)
    assert err.mean() <= 0.04 and err.max() <= 0.10, (err.mean(), err.max())   # measured 2.1 % / 4.8 %
    _check_left_right(res.skeleton.joints, gt)
    assert any("knees" in a for a in res.actions) and res.score < feet_only.score
