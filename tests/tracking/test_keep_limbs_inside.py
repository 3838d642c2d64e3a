"""Limbs that leave the surface placed again, tips pulled onto it (issue 18: no joint outside the body).

Real captured motion (the CMU walk shipped with the package) on the procedural body, 8,000 vertices.
"""
from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.model.geometry import _skew
from meshlab_filters.model.topology import mesh_topology
from meshlab_filters.tracking.confidence import inside_surface
from meshlab_filters.tracking.keep_limbs_inside import (TIP_JOINTS, keep_limbs_inside, limb_outside_depth, pull_tips_inside,
                                                         segment_crossings)

WALK = files("meshlab_filters.synthetic") / "data" / "cmu_07_06_walk.bvh"


@pytest.fixture(scope="module")
def frame():
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(3, motion="bvh", bvh=WALK, frames=5, vertices=8000)
    return fr, mesh_topology(fr.vertices, fr.faces)


def _arm_out(s):
    """The left arm swung 90 degrees away from the body about the shoulder (out into the air)."""
    out = s.copy()
    down = s["l_elbow"] - s["l_shoulder"]
    side = s["l_shoulder"] - s["r_shoulder"]
    axis = np.cross(down, side)
    K = _skew(axis / np.linalg.norm(axis))
    R = np.eye(3) + K + K @ K                 # 90 degrees
    for j in ("l_elbow", "l_wrist", "l_hand_tip"):
        out.joints[JOINT_INDEX[j]] = s["l_shoulder"] + R @ (s[j] - s["l_shoulder"])
    # whichever way it turned, it must be out of the body
    return out


def test_true_skeleton_is_inside(frame):
    """The true skeleton's limbs are inside their surface (within the noise tolerance)."""
    fr, topo = frame
    depth = limb_outside_depth(fr.vertices, fr.faces, fr.skeleton, topo)
    assert max(depth.values()) <= 0.02, depth
    moved_skel, moved = keep_limbs_inside(fr.vertices, fr.faces, fr.skeleton, [], topo)
    assert moved == {} and moved_skel is fr.skeleton


def test_limb_out_in_the_air_is_placed_back(frame):
    """An arm swung out of the body is found outside and is put back where a candidate (the previous pose,
    here the truth) has it; the other limbs are left alone."""
    fr, topo = frame
    wrong = _arm_out(fr.skeleton)
    depth = limb_outside_depth(fr.vertices, fr.faces, wrong, topo)
    assert depth["l_arm"] > 0.05 and depth["r_arm"] <= 0.02, depth
    also_wrong = _arm_out(_arm_out(fr.skeleton))       # another placement out of the body
    fixed, moved = keep_limbs_inside(fr.vertices, fr.faces, wrong, [also_wrong, fr.skeleton], topo)
    assert set(moved) == {"l_arm"}
    err = np.linalg.norm(fixed.joints - fr.skeleton.joints, axis=1).max() / fr.height
    assert err < 1e-9, err
    # without a candidate inside, the least outside one is kept only if it is less out: here none is
    fixed2, moved2 = keep_limbs_inside(fr.vertices, fr.faces, wrong, [wrong], topo)
    assert moved2 == {} and np.array_equal(fixed2.joints, wrong.joints)


def test_candidates_computed_only_when_needed(frame):
    fr, topo = frame
    calls = []
    keep_limbs_inside(fr.vertices, fr.faces, fr.skeleton, [lambda: calls.append(1) or []], topo)
    assert calls == []
    keep_limbs_inside(fr.vertices, fr.faces, _arm_out(fr.skeleton), [lambda: calls.append(1) or [fr.skeleton]], topo)
    assert calls == [1]


def test_tips_beyond_the_surface_are_pulled_onto_it(frame):
    """A hand tip and a toe pushed 15 % of the height beyond the surface along their bones come back inside,
    on their bones, within a few % of the height of the true tips; tips inside are not touched."""
    fr, topo = frame
    s = fr.skeleton.copy()
    h = fr.height
    for tip in ("l_hand_tip", "r_toe"):
        a, b = s[TIP_JOINTS[tip]], s[tip]
        s.joints[JOINT_INDEX[tip]] = b + 0.15 * h * (b - a) / np.linalg.norm(b - a)
    lo, hi = fr.vertices.min(0), fr.vertices.max(0)
    pulled, moved = pull_tips_inside(fr.vertices, fr.faces, s)
    assert set(moved) == {"l_hand_tip", "r_toe"}
    tips = np.array([pulled[t] for t in TIP_JOINTS])
    assert inside_surface(tips, fr.vertices, fr.faces, topo).all()
    assert ((tips >= lo) & (tips <= hi)).all()
    for tip in moved:
        a, b = s[TIP_JOINTS[tip]], pulled[tip]
        d = b - a
        # on the bone: the direction kept
        cos = d @ (s[tip] - a) / (np.linalg.norm(d) * np.linalg.norm(s[tip] - a))
        assert cos > 0.999
        assert np.linalg.norm(pulled[tip] - fr.skeleton[tip]) / h < 0.05
    for tip in set(TIP_JOINTS) - set(moved):
        assert np.array_equal(pulled[tip], s[tip])
    same, none = pull_tips_inside(fr.vertices, fr.faces, fr.skeleton)
    assert none == () and same is fr.skeleton


def test_bad_input(frame):
    from meshlab_filters.errors import InvalidMeshError, InvalidSkeletonError

    fr, topo = frame
    with pytest.raises(InvalidParameterError, match="tolerance"):
        keep_limbs_inside(fr.vertices, fr.faces, fr.skeleton, [], topo, tolerance=-0.1)
    with pytest.raises(InvalidParameterError, match="limbs"):
        limb_outside_depth(fr.vertices, fr.faces, fr.skeleton, topo, limbs=("l_wing",))
    with pytest.raises(InvalidMeshError):
        pull_tips_inside(fr.vertices, fr.faces[:, :2], fr.skeleton)
    with pytest.raises(InvalidSkeletonError, match="Skeleton"):
        keep_limbs_inside(fr.vertices, fr.faces, fr.skeleton.joints, [], topo)


def test_limbs_turned_with_the_trunk(frame):
    """The previous pose's limbs turn with the trunk: a whole skeleton turned by a known rotation about its
    pelvis (and moved) is given back exactly from the unturned one; with the limbs of another pose, only the
    limbs change."""
    from meshlab_filters.tracking.keep_limbs_inside import turned_with_trunk

    fr, _ = frame
    s = fr.skeleton
    a = np.radians(50.0)
    up = s["neck"] - s["pelvis"]
    K = _skew(up / np.linalg.norm(up))
    R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
    turned = s.copy()
    turned.joints = s["pelvis"] + (s.joints - s["pelvis"]) @ R.T + 0.1 * fr.height
    got = turned_with_trunk(s, turned)
    assert np.abs(got.joints - turned.joints).max() < 1e-9 * fr.height
    other = _arm_out(turned)
    got = turned_with_trunk(s, other)
    assert np.abs(got.joints - turned.joints).max() < 1e-9 * fr.height


def test_segment_crossings_of_a_cube():
    """A segment from the centre of a closed cube crosses it once, at the face; one through it twice."""
    v = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    t = segment_crossings([0.1, 0.2, 0.3], [3.1, 0.2, 0.3], v, f)
    np.testing.assert_allclose(t, [0.3], atol=1e-12)
    t = segment_crossings([-3.0, 0.2, 0.3], [3.0, 0.2, 0.3], v, f)
    np.testing.assert_allclose(t, [1 / 3, 2 / 3], atol=1e-12)
    assert len(segment_crossings([0.0, 0.0, 0.0], [0.5, 0.5, 0.5], v, f)) == 0
