"""Choosing the initial frame of a sequence (issue 18, item 4): the best-defined frame, through contact if need be."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError, SkeletonInitialisationError
from meshlab_filters.tracking.choose_initial_frame import InitialFrameChoice, candidate_frames, choose_initial_frame

synthetic = pytest.importorskip("meshlab_filters.synthetic")


@functools.lru_cache(maxsize=None)
def frame(motion, index, vertices=15000):
    return synthetic.generate_frame(index, motion=motion, frames=40, vertices=vertices)


@functools.lru_cache(maxsize=None)
def forearm_on_chest(vertices=15000):
    """The procedural body with the right forearm folded across the chest (a loop of the band graph)."""
    from meshlab_filters.synthetic.pose_and_skin import forward_kinematics, pose_joints, skin_vertices
    from meshlab_filters.synthetic.reconstruct_visual_hull import reconstruct_visual_hull

    rig = synthetic.get_body("procedural")
    pose = synthetic.pose_from_angles({"r_shoulder_flex": -15.0, "r_shoulder_abd": -20.0, "r_elbow_flex": 145.0,
                                       "l_shoulder_abd": 10.0})
    R, t = forward_kinematics(rig.joints, pose)
    tri = rig.vertices[rig.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    hull = reconstruct_visual_hull(skin_vertices(rig.vertices, rig.weights, R, t), rig.faces, n_cameras=12,
                                   voxel_size=float(np.sqrt(1.15 * area / (1.6 * vertices))), target_vertices=vertices)
    return hull.vertices, hull.faces, pose_joints(rig.joints, R, t)


def test_candidates_subsample_the_sequence():
    assert candidate_frames(1) == [0]
    assert candidate_frames(40, step=5, max_candidates=10) == [0, 5, 10, 15, 20, 25, 30, 35]
    long = candidate_frames(500, step=5, max_candidates=10)
    assert len(long) == 10 and long[0] == 0 and long[-1] == 499 and long == sorted(long)
    for bad in ({"n_frames": 0}, {"n_frames": 3, "step": 0}, {"n_frames": 3, "max_candidates": 0},
                {"n_frames": 2.5}, {"n_frames": True}):
        with pytest.raises(InvalidParameterError, match="expected an integer"):
            candidate_frames(**bad)


def test_a_well_defined_frame_is_chosen_over_fused_ones():
    fused = frame("touch", 30)        # hands on the thighs, arms against the torso: refused
    apart = frame("turn360", 1)       # limbs apart
    seq = [fused, fused, apart, fused]
    loaded = []

    def load(k):
        loaded.append(k)
        return seq[k]  # a mesh object with vertices and faces

    choice = choose_initial_frame(load, len(seq), step=1)
    assert isinstance(choice, InitialFrameChoice) and choice.index == 2 and not choice.through_contact
    assert sorted(loaded) == [0, 1, 2, 3]
    assert choice.scores[2] >= 0.8 and choice.scores[0] is None and choice.reasons[0]
    err = np.linalg.norm(choice.skeleton.joints - apart.skeleton.joints, axis=1) / apart.height
    assert err.mean() <= 0.04 and err.max() <= 0.10      # the issue-4 accuracy of a well-defined frame
    rec = choice.record()
    assert rec["index"] == 2 and rec["scores"]["0"] is None and rec["actions"] == [] and "frame 2" in repr(choice)


def test_through_contact_only_when_no_frame_is_well_defined():
    v, f, gt = forearm_on_chest()
    choice = choose_initial_frame(lambda k: (v, f), 3, step=1)
    assert choice.through_contact and choice.result.cuts and choice.score <= 0.5
    err = np.linalg.norm(choice.skeleton.joints - gt, axis=1) / 1.75
    assert err.mean() <= 0.05  # the chest joint included here (on the spine it is within 4 %, see tests/skeleton)
    apart = frame("turn360", 1)
    mixed = choose_initial_frame(lambda k: (v, f) if k == 0 else (apart.vertices, apart.faces), 2, step=1)
    assert mixed.index == 1 and not mixed.through_contact
    with pytest.raises(SkeletonInitialisationError) as info:
        choose_initial_frame(lambda k: (v, f), 2, step=1, through_contact=False)
    assert info.value.reason == "no_initial_frame" and "frame 0: loop" in str(info.value)


def test_bad_input_and_unreadable_frames():
    with pytest.raises(InvalidParameterError, match="callable"):
        choose_initial_frame("frames/", 3)
    with pytest.raises(InvalidParameterError, match="n_frames"):
        choose_initial_frame(lambda k: None, 0)
    with pytest.raises(InvalidParameterError, match="candidates"):
        choose_initial_frame(lambda k: None, 3, candidates=[0, 3])
    with pytest.raises(TypeError, match="no_such_knob"):
        choose_initial_frame(lambda k: None, 3, no_such_knob=1)

    def unreadable(k):
        raise OSError(f"frame {k}: no such file")

    with pytest.raises(SkeletonInitialisationError, match="not loaded: frame 0: no such file") as info:
        choose_initial_frame(unreadable, 2, step=1)
    assert info.value.reason == "no_initial_frame"
    apart = frame("turn360", 1)
    choice = choose_initial_frame(lambda k: unreadable(k) if k == 0 else (apart.vertices, apart.faces), 2, step=1)
    assert choice.index == 1 and "not loaded" in choice.reasons[0]


def _blob():
    """An ellipsoid: no limbs, refused plainly and through contact."""
    th, ph = np.meshgrid(np.linspace(0, np.pi, 16)[1:-1], np.linspace(0, 2 * np.pi, 32, endpoint=False), indexing="ij")
    v = np.stack([np.sin(th) * np.cos(ph), 3 * np.sin(th) * np.sin(ph), 0.5 * np.cos(th)], -1).reshape(-1, 3)
    v = np.vstack([v, [[0, 0, 0.5], [0, 0, -0.5]]])
    n_r, n_p = th.shape
    idx = lambda i, j: i * n_p + (j % n_p)  # noqa: E731
    f = [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)) for i in range(n_r - 1) for j in range(n_p)]
    f += [(idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)) for i in range(n_r - 1) for j in range(n_p)]
    f += [(len(v) - 2, idx(0, j + 1), idx(0, j)) for j in range(n_p)] + [(len(v) - 1, idx(n_r - 1, j), idx(n_r - 1, j + 1))
                                                                        for j in range(n_p)]
    return v, np.array(f)


def test_the_first_frame_that_can_be_initialised_when_no_candidate_can():
    blob, apart = _blob(), frame("turn360", 1)
    seq = [blob, blob, blob, (apart.vertices, apart.faces), blob, blob, blob]
    choice = choose_initial_frame(lambda k: seq[k], len(seq), step=5)   # candidates 0 and 5, then halfway 2
    assert choice.index == 3 and choice.candidates[:3] == [0, 5, 2] and 4 not in choice.scores
    with pytest.raises(SkeletonInitialisationError, match="no_initial_frame"):
        choose_initial_frame(lambda k: seq[k], len(seq), step=5, exhaustive=False)
