"""Realignment follow-up (issue 5): limb bones aimed at the border rings, the neck put by the head's
fit, the anatomical range of hands and feet, and when the tracker trusts the rings."""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.skeleton.realign_to_segmentation import (DISTAL_PART, EXTREMITY_LIMITS, realign_skeleton,
                                              realignment_reference)
from meshlab_filters.segmentation.segment_by_skeleton import mesh_topology, segment_by_skeleton
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.tracking.track_frame import REALIGNMENT_INWARD_COSINE, RING_AIMED_PARTS, trusted_ring_parts


def _angle(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def _rotate_about(points, centre, axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(degrees)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K
    return (np.asarray(points) - centre) @ R.T + centre


@pytest.fixture(scope="module")
def arm_frame():
    """A frame with the arms away from the body, its true segmentation and a reference made from it."""
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(11, motion="arm_swing", frames=40, vertices=8000)
    topo = mesh_topology(fr.vertices, fr.faces)
    seg = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, topology=topo, inward_cosine=REALIGNMENT_INWARD_COSINE)
    ref = realignment_reference(fr.vertices, seg.labels, fr.skeleton, vertex_areas=topo.vertex_areas)
    return fr, topo, seg, ref


def _swing_upper_arm(skel: Skeleton, side: str, degrees: float) -> Skeleton:
    """The skeleton with the upper arm (and everything below it) turned about the shoulder."""
    j = skel.joints.copy()
    sh = j[JOINT_INDEX[f"{side}_shoulder"]]
    arm = [JOINT_INDEX[f"{side}_{n}"] for n in ("elbow", "wrist", "hand_tip")]
    bone = j[arm[0]] - sh
    axis = np.cross(bone, [0.0, 0.0, 1.0]) if abs(bone[2]) < 0.9 * np.linalg.norm(bone) else np.cross(bone, [1.0, 0, 0])
    j[arm] = _rotate_about(j[arm], sh, axis, degrees)
    return Skeleton(j, dict(skel.markers), dict(skel.rotations), dict(skel.extra))


def test_ring_aims_put_a_displaced_elbow_and_its_forearm_back(arm_frame):
    fr, topo, seg, ref = arm_frame
    start = _swing_upper_arm(fr.skeleton, "r", 12.0)      # the elbow ~6 cm off the arm's axis
    kw = dict(reference=ref, vertex_areas=topo.vertex_areas, previous=fr.skeleton)
    plain = realign_skeleton(fr.vertices, seg.labels, start, **kw).skeleton
    ring = realign_skeleton(fr.vertices, seg.labels, start, edges=topo.edges, **kw).skeleton
    h = fr.skeleton.height()
    err = lambda s, j: float(np.linalg.norm(s[j] - fr.skeleton[j])) / h
    assert err(start, "r_wrist") > 0.04
    # the border rings of the true segments lie on the arm's axis at the elbow and the wrist
    assert err(ring, "r_elbow") < 0.015 and err(ring, "r_wrist") < 0.02, (err(ring, "r_elbow"), err(ring, "r_wrist"))
    assert err(ring, "r_wrist") < err(plain, "r_wrist")
    for a, b in (("r_shoulder", "r_elbow"), ("r_elbow", "r_wrist"), ("r_wrist", "r_hand_tip")):
        assert np.isclose(np.linalg.norm(ring[b] - ring[a]), ref.lengths[(a, b)])
    # without the mesh edges there is no ring: the plain aim, exactly
    again = realign_skeleton(fr.vertices, seg.labels, start, edges=None, **kw).skeleton
    assert np.array_equal(again.joints, plain.joints)


def test_ring_aims_are_limited_to_the_parts_asked_for(arm_frame):
    fr, topo, seg, ref = arm_frame
    start = _swing_upper_arm(_swing_upper_arm(fr.skeleton, "r", 12.0), "l", 12.0)
    kw = dict(reference=ref, vertex_areas=topo.vertex_areas, edges=topo.edges)
    only_right = realign_skeleton(fr.vertices, seg.labels, start, ring_parts=("r_upper_arm", "r_lower_arm"), **kw).skeleton
    none = realign_skeleton(fr.vertices, seg.labels, start, ring_parts=(), **kw).skeleton
    plain = realign_skeleton(fr.vertices, seg.labels, start, reference=ref, vertex_areas=topo.vertex_areas).skeleton
    assert np.array_equal(none.joints, plain.joints)
    left = [JOINT_INDEX[f"l_{n}"] for n in ("elbow", "wrist", "hand_tip")]
    assert np.allclose(only_right.joints[left], plain.joints[left])
    assert not np.allclose(only_right["r_elbow"], plain["r_elbow"])


def test_a_hand_aimed_back_along_its_forearm_stays_in_the_wrists_range(arm_frame):
    fr, topo, seg, ref = arm_frame
    from meshlab_filters.model.body_model import PART_IDS

    # a garbage hand segment: the distal half of the forearm labelled as hand, the real hand as forearm,
    # so that the hand's centre of mass lies back along the forearm
    lab = seg.labels.copy()
    v = fr.vertices
    e, w = fr.skeleton["r_elbow"], fr.skeleton["r_wrist"]
    fore = np.flatnonzero(lab == PART_IDS["r_lower_arm"])
    t = (v[fore] - e) @ (w - e) / ((w - e) @ (w - e))
    hand = lab == PART_IDS["r_hand"]
    lab[fore[(t > 0.4) & (t < 0.9)]] = PART_IDS["r_hand"]
    lab[hand] = PART_IDS["r_lower_arm"]
    kw = dict(reference=ref, vertex_areas=topo.vertex_areas, max_bone_turn=np.pi)
    free = realign_skeleton(v, lab, fr.skeleton, **kw).skeleton
    limited = realign_skeleton(v, lab, fr.skeleton, anatomical_limits=True, **kw).skeleton
    bend = lambda s: _angle(s["r_wrist"] - s["r_elbow"], s["r_hand_tip"] - s["r_wrist"])
    ref_bend = bend(fr.skeleton)
    assert bend(free) - ref_bend > 90.0                           # folded back: anatomically impossible
    assert bend(limited) <= ref_bend + np.degrees(EXTREMITY_LIMITS["r_hand"]) + 1.0
    assert np.isclose(np.linalg.norm(limited["r_hand_tip"] - limited["r_wrist"]), ref.lengths[("r_wrist", "r_hand_tip")])


def test_the_head_fit_places_the_neck():
    import dataclasses

    from meshlab_filters.synthetic import generate_frame

    f1, f2 = [generate_frame(i, motion="turn360", frames=40, vertices=8000) for i in (1, 4)]
    topo1 = mesh_topology(f1.vertices, f1.faces)
    seg1 = segment_by_skeleton(f1.vertices, f1.faces, f1.skeleton, topology=topo1, inward_cosine=REALIGNMENT_INWARD_COSINE)
    ref = realignment_reference(f1.vertices, seg1.labels, f1.skeleton, vertex_areas=topo1.vertex_areas)
    assert "head" in ref.templates
    topo = mesh_topology(f2.vertices, f2.faces)
    seg = segment_by_skeleton(f2.vertices, f2.faces, f2.skeleton, topology=topo, inward_cosine=REALIGNMENT_INWARD_COSINE)
    h = f2.skeleton.height()
    # a neck 1% of height too low, and no chest template to fit (the chest follows the input's joints):
    # the head's own fit puts the neck back at its frame-1 distance from the skull (a start farther off
    # lets the trimmed ICP of a round head settle off its true turn: the recursion starts it close)
    low = f2.skeleton.joints.copy()
    for j in ("neck", "head_top"):
        low[JOINT_INDEX[j]] -= np.array([0.0, 0.01 * h, 0.0])
    start = Skeleton(low)
    no_chest = dataclasses.replace(ref, templates={k: t for k, t in ref.templates.items() if k != "chest"})
    kw = dict(reference=no_chest, vertex_areas=topo.vertex_areas)
    plain = realign_skeleton(f2.vertices, seg.labels, start, **kw)
    fitted = realign_skeleton(f2.vertices, seg.labels, start, rigid_head=True, max_neck_correction=0.05, **kw)
    err = lambda r: float(np.linalg.norm(r.skeleton["neck"] - f2.skeleton["neck"])) / h
    assert "head" in fitted.fit_rms and err(fitted) < 0.005, err(fitted)
    assert not np.allclose(fitted.skeleton["neck"], plain.skeleton["neck"])
    assert np.isclose(np.linalg.norm(fitted.skeleton["head_top"] - fitted.skeleton["neck"]),
                      ref.lengths[("neck", "head_top")])
    for s in ("l_shoulder", "r_shoulder"):         # neck -> shoulder lengths kept when the neck moves
        assert np.isclose(np.linalg.norm(fitted.skeleton[s] - fitted.skeleton["neck"]), ref.lengths[("neck", s)])
    # the correction is bounded by max_neck_correction (fraction of the reference height)
    bounded = realign_skeleton(f2.vertices, seg.labels, start, rigid_head=True, max_neck_correction=0.01, **kw)
    assert np.linalg.norm(bounded.skeleton["neck"] - plain.skeleton["neck"]) <= 0.01 * ref.skeleton.height() + 1e-9


def test_rings_are_not_trusted_on_an_arm_against_the_body(arm_frame):
    from meshlab_filters.synthetic import generate_frame

    fr, topo, seg, _ = arm_frame
    assert set(trusted_ring_parts(seg, topo)) == set(RING_AIMED_PARTS)          # arms swinging free
    assert set(RING_AIMED_PARTS) <= set(DISTAL_PART)
    touch = generate_frame(30, motion="touch", frames=40, vertices=8000)  # hands on the thighs
    ttopo = mesh_topology(touch.vertices, touch.faces)
    tseg = segment_by_skeleton(touch.vertices, touch.faces, touch.skeleton, topology=ttopo)
    assert not {"l_lower_arm", "r_lower_arm"} & set(trusted_ring_parts(tseg, ttopo))


def test_the_second_frame_is_not_held_to_its_start():
    """Frame 2 starts from frame 1's pose (no motion to predict from yet): on `run` a leg is a quarter
    of the height away from it, and a false fused-limb call held it there with the 4 % trust region."""
    from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton
    from meshlab_filters.synthetic import generate_frame
    from meshlab_filters.tracking.track_frame import SequenceTracker

    frames = [generate_frame(i, motion="run", frames=40, vertices=8000) for i in (1, 2, 3)]
    init = initialise_skeleton(frames[0].vertices, frames[0].faces).skeleton
    worst = {}
    # without the recovery from the surface (issue 18), which finds the leg again even when held
    plain = {"recover_limbs": False, "reanchor_trunk": False, "reinitialise": False}
    for name, options in (("default", plain), ("held", {"hold_second_frame": True, **plain}),
                          ("held, recovery on", {"hold_second_frame": True})):
        tracker = SequenceTracker(**options)
        worst[name] = []
        for k, fr in enumerate(frames):
            r = tracker.track(fr.vertices, fr.faces, initial_skeleton=init if k == 0 else None)
            worst[name].append(np.linalg.norm(r.skeleton.joints - fr.skeleton.joints, axis=1).max() / fr.skeleton.height())
    assert max(worst["default"]) < 0.08, worst
    assert worst["held"][1] > 2 * worst["default"][1], "the trust region on frame 2 is what held the leg back"
    assert max(worst["held, recovery on"]) < 0.08, worst
