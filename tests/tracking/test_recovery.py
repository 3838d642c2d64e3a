"""Tracking that finds lost limbs again: extremities, limb bands, trunk re-anchoring, sides (issue 18).

The sequence is real captured motion (the CMU walk shipped with the package) on the procedural body,
small (8,000 vertices) so that the whole module runs in well under a minute.
"""
from __future__ import annotations

from importlib.resources import files

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.model.topology import mesh_topology
from meshlab_filters.tracking.find_limbs_from_extremities import (LIMB_CHAINS, calibrated_band_distances,
                                                                  find_extremities, limb_hypotheses, recover_limbs)
from meshlab_filters.tracking.reanchor_trunk import centroid_offset, correct_sides, reanchor_trunk
from meshlab_filters.tracking.track_frame import SequenceTracker

WALK = files("meshlab_filters.synthetic") / "data" / "cmu_07_06_walk.bvh"
N_FRAMES = 9


@pytest.fixture(scope="module")
def walk():
    from meshlab_filters.synthetic import generate_frame

    return [generate_frame(k, motion="bvh", bvh=WALK, frames=N_FRAMES, vertices=8000) for k in range(1, N_FRAMES + 1)]


def _worst(skel, truth) -> float:
    return float((np.linalg.norm(skel.joints - truth.joints, axis=1)).max() / truth.height())


def _swap_arms(s):
    out = s.copy()
    for n in ("shoulder", "elbow", "wrist", "hand_tip"):
        a, b = JOINT_INDEX["l_" + n], JOINT_INDEX["r_" + n]
        out.joints[[a, b]] = s.joints[[b, a]]
    return out


def _leg_turned_90(s):
    from meshlab_filters.model.geometry import _skew

    out = s.copy()
    up = s["neck"] - s["pelvis"]
    up /= np.linalg.norm(up)
    side = s["l_hip"] - s["r_hip"]
    side -= (side @ up) * up
    K = _skew(side / np.linalg.norm(side))
    R = np.eye(3) + K + K @ K                 # 90 degrees about the hip line
    for j in ("l_knee", "l_ankle", "l_toe"):
        out.joints[JOINT_INDEX[j]] = s["l_hip"] + R @ (s[j] - s["l_hip"])
    return out


def _shifted(s, fraction=0.2):
    out = s.copy()
    d = np.array([1.0, 0.0, 0.3])
    out.joints = out.joints + fraction * s.height() * d / np.linalg.norm(d)
    return out


def test_extremities_are_the_five_tips(walk):
    """The walk's limbs are apart: the five tips (head, hands, feet) are the geodesic extremities."""
    for fr in walk[::4]:
        topo = mesh_topology(fr.vertices, fr.faces)
        ext = find_extremities(fr.vertices, fr.skeleton, topo)
        tips = fr.vertices[ext.vertices]
        for joint in ("head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe"):
            d = np.linalg.norm(tips - fr.skeleton[joint], axis=1).min() / fr.height
            assert d < 0.08, (fr.stem, joint, d, ext)


def test_limbs_found_from_the_previous_pose(walk):
    """From the previous frame's skeleton, the limbs of the next frame are found to within a few % of
    the height (measured: median 1-2 %, worst ~6 % at 30,000 vertices; this mesh is 4x coarser)."""
    f1 = walk[0]
    t1 = mesh_topology(f1.vertices, f1.faces)
    lengths = f1.skeleton.bone_lengths()
    bands = calibrated_band_distances(f1.vertices, f1.skeleton, t1, lengths=lengths)
    assert set(bands) == {j for c in LIMB_CHAINS.values() for j in c[1:]} - {"head_top"}
    errors, found = [], 0
    for prev, fr in zip(walk[:-1], walk[1:]):
        topo = mesh_topology(fr.vertices, fr.faces)
        hyp = limb_hypotheses(fr.vertices, prev.skeleton, topo, lengths=lengths, band_distances=bands)
        assert set(hyp) <= {"l_arm", "r_arm", "l_leg", "r_leg"}, (fr.stem, hyp)
        found += len(hyp)
        for h in hyp.values():
            errors += [np.linalg.norm(p - fr.skeleton[j]) / fr.height for j, p in h.joints.items()]
    # a hand swinging against the thigh is no extremity: most limbs, not all, are found
    assert found >= 0.75 * 4 * (len(walk) - 1), found
    assert np.median(errors) < 0.03 and max(errors) < 0.10, (np.median(errors), max(errors))


def test_sides_checked_against_the_feet(walk):
    for fr in walk:
        same, swapped = correct_sides(fr.skeleton)
        assert swapped == () and same is fr.skeleton         # never on a right skeleton
    bad = _swap_arms(walk[3].skeleton)
    fixed, swapped = correct_sides(bad)
    assert swapped == ("arms",)
    np.testing.assert_allclose(fixed.joints, walk[3].skeleton.joints)


def test_trunk_reanchored_after_a_shift(walk):
    f1, fr = walk[0], walk[4]
    ref = centroid_offset(f1.vertices, mesh_topology(f1.vertices, f1.faces).vertex_areas, f1.skeleton)
    areas = mesh_topology(fr.vertices, fr.faces).vertex_areas
    same, gap = reanchor_trunk(fr.vertices, areas, fr.skeleton, ref)
    assert same is fr.skeleton and gap < 0.05
    moved, gap = reanchor_trunk(fr.vertices, areas, _shifted(fr.skeleton), ref)
    assert gap > 0.15
    assert _worst(moved, fr.skeleton) < 0.05


def test_recover_limbs_keeps_a_right_start(walk):
    f1 = walk[0]
    bands = calibrated_band_distances(f1.vertices, f1.skeleton, mesh_topology(f1.vertices, f1.faces))
    fr = walk[2]
    same, limbs = recover_limbs(fr.vertices, fr.skeleton, mesh_topology(fr.vertices, fr.faces),
                                band_distances=bands, min_distance=0.08)
    assert limbs == () and same is fr.skeleton


#: The tracker before issue 18: every recovery from the surface off.
NO_RECOVERY = dict(recover_limbs=False, reanchor_trunk=False, correct_sides=False, keep_better_start=False,
                   reinitialise=False, keep_limbs_inside=False, pull_tips_inside=False)


def _track_corrupted(walk, corrupt, before: int, after: int, **options):
    """Track ``before`` frames, replace the last skeleton of the history by ``corrupt`` of it, track ``after``
    more; the worst joint error of each of those, and the tracker."""
    tr = SequenceTracker(**options)
    for k, fr in enumerate(walk[:before]):
        tr.track(fr.vertices, fr.faces, initial_skeleton=fr.skeleton if k == 0 else None)
    tr.history[-1] = corrupt(tr.history[-1])
    return [_worst(tr.track(fr.vertices, fr.faces).skeleton, fr.skeleton) for fr in walk[before:before + after]], tr


@pytest.mark.parametrize("corrupt", [_swap_arms, _leg_turned_90, _shifted], ids=["arms_swapped", "leg_90", "shift_20"])
def test_tracking_recovers_within_three_frames(walk, corrupt):
    """The issue's recovery test: one frame's skeleton in the tracker's history replaced by a wrong one
    (arms swapped, a leg turned 90 degrees, the whole skeleton shifted by 20 % of the height); within 3
    frames the worst joint is back under 10 % of the height. Without the recovery the same corruption
    stays (checked, so that this test can fail)."""
    worst, tr = _track_corrupted(walk, corrupt, 4, 3)
    assert worst[-1] < 0.10, (worst, tr.recovery[-3:])
    assert any(tr.recovery[-3:]), tr.recovery
    off, _ = _track_corrupted(walk, corrupt, 4, 3, **NO_RECOVERY)
    assert max(off) > 0.10, off


def _turned_around(s):
    """The whole skeleton turned 180 degrees about the vertical through the pelvis: the trunk is still
    in the body and the sides agree with each other, so only a fresh initialisation can tell."""
    from meshlab_filters.model.geometry import _skew

    out = s.copy()
    up = s["neck"] - s["pelvis"]
    K = _skew(up / np.linalg.norm(up))
    R = np.eye(3) + 2 * K @ K                  # 180 degrees
    out.joints = s["pelvis"] + (s.joints - s["pelvis"]) @ R.T
    return out


def test_a_skeleton_turned_around_is_initialised_again(walk):
    # frames 5-7 of this coarse hull cannot be initialised (a hand against a thigh): the skeleton is
    # turned after frame 7, and frames 8 and 9 are well defined
    worst, tr = _track_corrupted(walk, _turned_around, 7, 2)
    assert worst[-1] < 0.10, (worst, tr.recovery[-2:])
    assert any("reinitialised" in r for r in tr.recovery[-2:]), tr.recovery[-2:]
    off, _ = _track_corrupted(walk, _turned_around, 7, 2, reinitialise=False)
    assert max(off) > 0.10, off


def test_bad_options():
    with pytest.raises(InvalidParameterError, match="recover_distance"):
        SequenceTracker(recover_distance=0.0)
    with pytest.raises(InvalidParameterError, match="recover_limbs"):
        SequenceTracker(recover_limbs="yes")
    with pytest.raises(InvalidParameterError, match="reinitialise_distance"):
        SequenceTracker(reinitialise_distance=-1.0)
