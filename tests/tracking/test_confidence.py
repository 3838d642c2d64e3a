"""Per-part tracking confidence from signals that need no ground truth."""
from __future__ import annotations

import json

import numpy as np
import pytest

from meshlab_filters.errors import InvalidMeshError, InvalidParameterError
from meshlab_filters.model.body_model import JOINT_INDEX, PART_IDS, PART_NAMES
from meshlab_filters.tracking.confidence import ConfidenceOptions, PartConfidence, part_confidence


@pytest.fixture(scope="module")
def frames():
    from meshlab_filters.synthetic import generate_frame

    return [generate_frame(i, motion="arm_swing", frames=40, vertices=6000) for i in (1, 2)]


def _rotated_about(skel, pivot: str, moved: tuple[str, ...], axis, degrees: float):
    out = skel.copy()
    c = skel[pivot]
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.radians(degrees)
    R = np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K
    for j in moved:
        out.joints[JOINT_INDEX[j]] = c + R @ (skel[j] - c)
    return out


def test_true_skeleton_is_confident_everywhere(frames):
    f1, f2 = frames
    pc = part_confidence(f1.vertices, f1.faces, f1.labels, f1.skeleton)
    assert isinstance(pc, PartConfidence)
    assert min(pc.confidence.values()) >= 0.8, pc
    assert pc.uncertain() == ()
    # with the previous skeleton and an area history (the segmentation of frame 1)
    from meshlab_filters.segmentation.segment_by_skeleton import segment_by_skeleton

    s1 = segment_by_skeleton(f1.vertices, f1.faces, f1.skeleton)
    s2 = segment_by_skeleton(f2.vertices, f2.faces, f2.skeleton)
    hist = np.array([[s1.area_ratios[p] for p in PART_NAMES]])
    pc2 = part_confidence(f2.vertices, f2.faces, s2.labels, f2.skeleton, previous=f1.skeleton, area_history=hist)
    assert min(pc2.confidence.values()) >= 0.8, pc2
    assert all(pc2.scores[p]["speed"] is not None and pc2.scores[p]["area"] is not None for p in PART_NAMES)


@pytest.mark.parametrize("degrees", [90.0, -90.0])
def test_forearm_turned_90_degrees_is_not_trusted(frames, degrees):
    f1 = frames[0]
    sk = f1.skeleton
    fore = sk["l_wrist"] - sk["l_elbow"]
    axis = np.cross(fore, sk["l_shoulder"] - sk["r_shoulder"])
    bad = _rotated_about(sk, "l_elbow", ("l_wrist", "l_hand_tip"), axis, degrees)
    assert np.linalg.norm(bad["l_wrist"] - sk["l_wrist"]) >= 0.19 * f1.height      # ~20 % of the height
    pc = part_confidence(f1.vertices, f1.faces, f1.labels, bad)
    affected = {"l_lower_arm", "l_hand"}
    assert all(pc[p] <= 0.5 for p in affected), pc
    assert all(pc[p] >= 0.8 for p in PART_NAMES if p not in affected), pc


def test_whole_arm_shifted_is_not_trusted(frames):
    f1 = frames[0]
    sk = f1.skeleton
    down = sk["pelvis"] - sk["neck"]
    fwd = np.cross(sk["l_shoulder"] - sk["r_shoulder"], down)
    bad = sk.copy()
    for j in ("l_elbow", "l_wrist", "l_hand_tip"):
        bad.joints[JOINT_INDEX[j]] = sk[j] + 0.2 * f1.height * fwd / np.linalg.norm(fwd)
    pc = part_confidence(f1.vertices, f1.faces, f1.labels, bad)
    affected = {"l_upper_arm", "l_lower_arm", "l_hand"}
    assert all(pc[p] <= 0.5 for p in affected), pc
    assert all(pc[p] >= 0.8 for p in PART_NAMES if p not in affected), pc


def test_speed_and_area_signals(frames):
    f1, f2 = frames
    jumped = f2.skeleton.copy()
    jumped.joints = jumped.joints + 0.0                           # same pose, compared with a far previous one
    prev = f1.skeleton.copy()
    prev.joints = prev.joints + np.array([0.8 * f1.height, 0, 0])
    pc = part_confidence(f2.vertices, f2.faces, f2.labels, jumped, previous=prev)
    assert all(pc[p] == 0.0 and pc.weakest[p] == "speed" for p in PART_NAMES)
    hist = {"head": [0.5 * (f2.labels == PART_IDS["head"]).mean()] * 3}     # head used to be half as big
    pc = part_confidence(f2.vertices, f2.faces, f2.labels, f2.skeleton, area_history=hist)
    assert pc["head"] <= 0.5 and pc.weakest["head"] == "area"
    assert pc.scores["chest"]["area"] is None


def test_arms_swapped_left_for_right_are_caught_by_the_torso_twist(frames):
    """Swapped arms lie in arm surfaces: only the shoulder line turned against the hips shows it."""
    f1 = frames[0]
    bad = f1.skeleton.copy()
    for j in ("shoulder", "elbow", "wrist", "hand_tip"):
        i, k = JOINT_INDEX["l_" + j], JOINT_INDEX["r_" + j]
        bad.joints[[i, k]] = bad.joints[[k, i]]
    lab = f1.labels.copy()
    for p in ("upper_arm", "lower_arm", "hand"):          # the labels follow the swapped skeleton
        lab[f1.labels == PART_IDS["l_" + p]] = PART_IDS["r_" + p]
        lab[f1.labels == PART_IDS["r_" + p]] = PART_IDS["l_" + p]
    pc = part_confidence(f1.vertices, f1.faces, lab, bad)
    assert pc.measures["chest"]["twist"] > 150 and pc["chest"] <= 0.5 and pc.weakest["chest"] == "twist"
    good = part_confidence(f1.vertices, f1.faces, f1.labels, f1.skeleton)
    assert good.measures["chest"]["twist"] < 30 and good.scores["head"]["twist"] is None


def test_part_without_vertices_gets_zero(frames):
    f1 = frames[0]
    lab = f1.labels.copy()
    lab[lab == PART_IDS["r_lower_arm"]] = 0
    pc = part_confidence(f1.vertices, f1.faces, lab, f1.skeleton)
    assert pc["r_lower_arm"] == 0.0 and pc.weakest["r_lower_arm"] == "no vertices"
    assert all(pc[p] >= 0.8 for p in PART_NAMES if p != "r_lower_arm"), pc
    assert "r_lower_arm" in pc.uncertain() and "0.00" in repr(pc)
    d = pc.to_dict()
    json.dumps(d)
    assert d["confidence"]["r_lower_arm"] == 0.0 and set(d["signals"]["head"]) == {
        "inside", "explained", "distance", "area", "speed", "twist"}
    assert pc.as_array().shape == (15,)


def test_bad_input_raises(frames):
    f1 = frames[0]
    v, f, lab, sk = f1.vertices, f1.faces, f1.labels, f1.skeleton
    with pytest.raises(InvalidParameterError, match="labels"):
        part_confidence(v, f, lab[:-1], sk)
    with pytest.raises(InvalidParameterError, match="part ids in 0..15"):
        part_confidence(v, f, np.full(len(v), 16), sk)
    with pytest.raises(InvalidParameterError, match="Skeleton"):
        part_confidence(v, f, lab, sk.joints)
    with pytest.raises(InvalidParameterError, match="previous"):
        part_confidence(v, f, lab, sk, previous="frame 0")
    with pytest.raises(InvalidParameterError, match="area_history"):
        part_confidence(v, f, lab, sk, area_history=np.ones((2, 7)))
    with pytest.raises(InvalidParameterError, match="unknown parts"):
        part_confidence(v, f, lab, sk, area_history={"tail": [0.1]})
    with pytest.raises(InvalidMeshError):
        part_confidence(v[:, :2], f, lab, sk)
    with pytest.raises(InvalidParameterError, match="speed_good"):
        ConfidenceOptions(speed_good=0.6)
    with pytest.raises(InvalidParameterError, match="ConfidenceOptions"):
        part_confidence(v, f, lab, sk, options={"speed_good": 0.1})
