"""Skeletons of fused limbs from geodesic bands (thesis 4.3.1): paths, chain fitting, whole frames."""
import networkx as nx
import numpy as np
import pytest

from meshlab_filters.model.body_model import JOINT_INDEX, PART_IDS
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.skeleton.extract_fused_limb_skeletons import (LIMB_CHAINS, fit_chain_to_path, follow_band_path,
                                                          fused_limb_skeletons)
from meshlab_filters.model.skeleton import Skeleton


@pytest.fixture(scope="module")
def touch_frame():
    """``touch`` frame 24: the hands rest on the thighs, so arm and leg share mesh edges."""
    from meshlab_filters.synthetic import generate_frame

    return generate_frame(24, motion="touch", frames=40, vertices=8000)


def _graph(points, edges, areas=None):
    G = nx.Graph()
    for i, (p, band) in enumerate(points):
        G.add_node(i, position=np.asarray(p, float), band=band, area=1.0 if areas is None else areas[i],
                   dmax=float(band) + 0.5)
    G.add_edges_from(edges)
    return G


def test_the_path_takes_the_branch_that_goes_on_in_the_same_direction():
    # a trunk going +x that forks at node 2: one branch carries on along +x, the other turns to +y
    pts = [((0, 0, 0), 0), ((1, 0, 0), 1), ((2, 0, 0), 2),
           ((3, 0.1, 0), 3), ((4, 0.1, 0), 4),        # straight on
           ((2.3, 1, 0), 3), ((2.4, 2, 0), 4)]        # turning away
    G = _graph(pts, [(0, 1), (1, 2), (2, 3), (3, 4), (2, 5), (5, 6)])
    assert follow_band_path(G, 0, (1, 0, 0)) == [0, 1, 2, 3, 4]
    # started along +y, the turning branch is the one that goes on in that direction
    G2 = _graph([((0, 0, 0), 0), ((0, 1, 0), 1), ((0, 2, 0), 2), ((0.2, 3, 0), 3), ((1, 2.2, 0), 3)],
                [(0, 1), (1, 2), (2, 3), (2, 4)])
    assert follow_band_path(G2, 0, (0, 1, 0)) == [0, 1, 2, 3]


def test_a_short_side_branch_is_not_taken_when_a_deep_one_exists():
    # the straight branch stops after one band (a hand lying on the limb); the bent one goes on
    pts = [((0, 0, 0), 0), ((1, 0, 0), 1), ((2, 0, 0), 2), ((2.2, 0.7, 0), 2), ((3, 1.5, 0), 3),
           ((4, 2.5, 0), 4), ((5, 3.5, 0), 5)]
    G = _graph(pts, [(0, 1), (1, 2), (1, 3), (3, 4), (4, 5), (5, 6)])
    assert follow_band_path(G, 0, (1, 0, 0)) == [0, 1, 2]
    assert follow_band_path(G, 0, (1, 0, 0), min_depth=4.0) == [0, 1, 3, 4, 5, 6]


def test_follow_band_path_refuses_a_zero_direction():
    G = _graph([((0, 0, 0), 0)], [])
    with pytest.raises(InvalidParameterError, match="non-zero"):
        follow_band_path(G, 0, (0, 0, 0))


def test_chain_joints_lie_on_the_path_at_the_bone_lengths():
    path = np.array([[0, 0.1 * k, 0] for k in range(1, 30)], float)   # straight line along +y
    joints, complete = fit_chain_to_path([0, 0, 0], [1.0, 0.8, 0.5], path, np.eye(3))
    assert complete
    np.testing.assert_allclose(joints, [[0, 1.0, 0], [0, 1.8, 0], [0, 2.3, 0]], atol=1e-9)
    # a bent path: each joint at exactly its bone length from the previous one, on the path
    bent = np.array([[0.1 * k, 0, 0] for k in range(1, 11)] + [[1, 0.1 * k, 0] for k in range(1, 11)], float)
    joints, complete = fit_chain_to_path([0, 0, 0], [0.6, 0.9], bent, np.eye(3)[:2])
    assert complete
    assert np.isclose(np.linalg.norm(joints[0]), 0.6) and np.isclose(np.linalg.norm(joints[1] - joints[0]), 0.9)
    assert np.isclose(joints[1][0], 1.0) and 0 < joints[1][1] < 1.0


def test_a_path_too_short_for_the_chain_is_reported_and_the_bones_keep_their_lengths():
    path = np.array([[0, 0.1 * k, 0] for k in range(1, 6)], float)   # 0.5 long, along +y
    # the previous estimate had the chain along +x with a right-angle bend (+x then +z)
    joints, complete = fit_chain_to_path([0, 0, 0], [0.3, 0.4], path, [[1, 0, 0], [0, 0, 1]])
    assert not complete
    np.testing.assert_allclose(joints[0], [0, 0.3, 0], atol=1e-9)
    # the second bone keeps its right angle to the first one, turned with it (+x -> +y takes +z to +z)
    np.testing.assert_allclose(joints[1], [0, 0.3, 0.4], atol=1e-9)


def _rotate_chain(skel: Skeleton, root: str, chain, angle: float) -> Skeleton:
    axis = np.cross(skel[chain[0]] - skel[root], [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    j = skel.joints.copy()
    for name in chain:
        j[JOINT_INDEX[name]] = skel[root] + R @ (skel[name] - skel[root])
    return Skeleton(j)


def _limbs_turned(skel: Skeleton, degrees: float, limbs=("l_arm", "r_arm", "l_leg", "r_leg")) -> Skeleton:
    """``skel`` with the chain of every limb in ``limbs`` turned ``degrees`` about its root joint."""
    for g in limbs:
        root, chain = LIMB_CHAINS[g]
        skel = _rotate_chain(skel, root, chain, np.radians(degrees))
    return skel


def test_fused_limbs_are_found_again_from_a_wrong_skeleton(touch_frame):
    fr = touch_frame
    truth = fr.skeleton
    h = truth.height()
    wrong = _limbs_turned(truth, 25)
    res = fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, wrong, lengths=truth.bone_lengths())
    assert {"l_arm", "r_arm"} <= set(res.limbs), f"the arms touch the thighs: {res!r}"
    for g in res.limbs:
        root, chain = LIMB_CHAINS[g]
        for j in chain:
            before = np.linalg.norm(wrong[j] - truth[j]) / h
            after = np.linalg.norm(res.skeleton[j] - truth[j]) / h
            # hands and feet: the patches past the wrist mix hand and thigh, so the tips are rougher
            limit = 0.08 if j.endswith(("_tip", "_toe")) else 0.03
            assert after < limit, f"{j}: {100 * after:.1f}% of height off after re-extraction"
            assert after < 0.5 * before, f"{j}: {100 * before:.1f}% -> {100 * after:.1f}%"
    # the trunk, the limb roots and the head are kept
    for j in ("pelvis", "chest", "neck", "head_top", "l_shoulder", "r_shoulder", "l_hip", "r_hip"):
        np.testing.assert_array_equal(res.skeleton[j], wrong[j])
    # bone lengths imposed along the chains
    for g in res.limbs:
        root, chain = LIMB_CHAINS[g]
        names = (root,) + chain
        for a, b in zip(names[:-1], names[1:]):
            assert np.isclose(np.linalg.norm(res.skeleton[b] - res.skeleton[a]), truth.bone_lengths()[(a, b)])


def test_limbs_apart_are_left_alone():
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(1, motion="turn360", frames=40, vertices=8000)
    res = fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, fr.skeleton)
    assert res.limbs == ()
    np.testing.assert_array_equal(res.skeleton.joints, fr.skeleton.joints)


def test_fused_regions_restrict_the_limbs_considered(touch_frame):
    fr = touch_frame
    res = fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, fr.skeleton, fused_regions=[("l_arm", "l_leg")],
                               keep_better_fit=False)
    assert set(res.limbs) <= {"l_arm", "l_leg"} and "l_arm" in res.limbs
    # the true arms explain the fused surface better than their re-extraction: they are kept
    kept = fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, fr.skeleton)
    for g in ("l_arm", "r_arm"):
        assert "no better fit" in kept.skipped[g]
        assert g not in kept.limbs


def test_bad_input_is_refused(touch_frame):
    fr = touch_frame
    with pytest.raises(InvalidMeshError, match="part labels"):
        fused_limb_skeletons(fr.vertices, fr.faces, fr.labels[:-1], fr.skeleton)
    with pytest.raises(InvalidParameterError, match="part ids"):
        fused_limb_skeletons(fr.vertices, fr.faces, np.full(len(fr.vertices), 99), fr.skeleton)
    with pytest.raises(InvalidParameterError, match="band_width"):
        fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, fr.skeleton, band_width=0.0)
    with pytest.raises(InvalidParameterError, match="unknown subpart"):
        fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, fr.skeleton, fused_regions=[("l_arm", "tail")])
    assert PART_IDS["l_hand"] in fr.labels


def test_the_meshset_filter_adds_the_re_extracted_skeleton_and_paths(touch_frame, tmp_path):
    import pymeshlab

    import meshlab_filters  # noqa: F401  (installs the filters)
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import read_skeleton, write_skeleton

    fr = touch_frame
    adapter.save_mesh(tmp_path / "frame.ply", MeshData(fr.vertices, fr.faces))
    wrong = _limbs_turned(fr.skeleton, 25, limbs=("l_arm", "r_arm"))
    write_skeleton(tmp_path / "wrong.json", wrong)
    write_skeleton(tmp_path / "true.json", fr.skeleton)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(tmp_path / "frame.ply"))
    # a good segmentation (hands on the thighs found fused), then a skeleton whose arms are 25 degrees off
    ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file=str(tmp_path / "true.json"))
    res = ms.generate_skeleton_by_geodesic_bands_in_fused_regions(
        skeleton_file=str(tmp_path / "wrong.json"), add_path_layer=True, output_file=str(tmp_path / "fixed.json"))
    assert {"l_arm", "r_arm"} & set(res["limbs"]), res
    assert ms.mesh_id_exists(res["skeleton_layer"]) and ms.mesh_id_exists(res["path_layer"])
    fixed = read_skeleton(tmp_path / "fixed.json")
    h = fr.skeleton.height()
    for g in res["limbs"]:
        for j in LIMB_CHAINS[g][1]:
            assert np.linalg.norm(fixed[j] - fr.skeleton[j]) < np.linalg.norm(wrong[j] - fr.skeleton[j]) + 0.01 * h
    with pytest.raises(InvalidParameterError, match="band_width"):
        ms.set_current_mesh(0)
        ms.generate_skeleton_by_geodesic_bands_in_fused_regions(skeleton_file=str(tmp_path / "wrong.json"),
                                                               band_width=2.0)


def test_with_the_trunk_surface_a_limb_hidden_by_wrong_labels_is_found(touch_frame):
    """Labels made with a wrong skeleton give the forearm to the trunk; the trunk's surface moved from
    frame 1 tells the limb apart from the trunk without the labels."""
    from meshlab_filters.skeleton.extract_fused_limb_skeletons import trunk_surface_points
    from meshlab_filters.skeleton.realign_to_segmentation import realignment_reference
    from meshlab_filters.segmentation.segment_by_skeleton import mesh_topology, segment_by_skeleton
    from meshlab_filters.synthetic import generate_frame

    first = generate_frame(1, motion="touch", frames=40, vertices=8000)
    ref = realignment_reference(first.vertices, first.labels, first.skeleton, max_points=100000)
    fr = touch_frame
    truth = fr.skeleton
    h = truth.height()
    wrong = _limbs_turned(truth, 20, limbs=("l_arm", "r_arm"))
    topo = mesh_topology(fr.vertices, fr.faces)
    labels = segment_by_skeleton(fr.vertices, fr.faces, wrong, topology=topo).labels
    by_labels = fused_limb_skeletons(fr.vertices, fr.faces, labels, wrong, topology=topo, keep_better_fit=False)
    by_trunk = fused_limb_skeletons(fr.vertices, fr.faces, labels, wrong, topology=topo, keep_better_fit=False,
                                    trunk_surface=trunk_surface_points(ref, truth), trunk_margin=0.015)
    assert {"l_arm", "r_arm"} <= set(by_trunk.limbs), repr(by_trunk)
    for g in ("l_arm", "r_arm"):
        for j in LIMB_CHAINS[g][1][:2]:  # elbow and wrist
            err = np.linalg.norm(by_trunk.skeleton[j] - truth[j]) / h
            assert err < 0.03 and err < 0.3 * np.linalg.norm(wrong[j] - truth[j]) / h, j
            if g in by_labels.limbs:
                assert err <= np.linalg.norm(by_labels.skeleton[j] - truth[j]) / h + 0.005
    with pytest.raises(InvalidParameterError, match="trunk templates"):
        from meshlab_filters.skeleton.realign_to_segmentation import RealignmentReference

        trunk_surface_points(RealignmentReference(truth, truth.bone_lengths()), truth)


def test_the_tracker_can_re_extract_fused_limbs(touch_frame, monkeypatch):
    import meshlab_filters.skeleton.extract_fused_limb_skeletons as extract_module
    from meshlab_filters.synthetic import generate_frame
    from meshlab_filters.tracking.track_frame import SequenceTracker, track_frame

    first = generate_frame(1, motion="touch", frames=40, vertices=8000)
    tracker = SequenceTracker()
    tracker.track(first.vertices, first.faces, initial_skeleton=first.skeleton)
    fr = touch_frame
    truth = fr.skeleton
    h = truth.height()
    wrong = _limbs_turned(truth, 12, limbs=("l_arm", "r_arm"))
    calls = []
    original = extract_module.fused_limb_skeletons

    def counting(*args, **kwargs):
        calls.append(kwargs.get("trunk_surface") is not None)
        return original(*args, **kwargs)

    monkeypatch.setattr(extract_module, "fused_limb_skeletons", counting)
    res = track_frame(fr.vertices, fr.faces, wrong, reference=tracker.reference, fused_limb_skeletons=True)
    assert calls and all(calls), "the extraction runs on fused frames, with frame 1's trunk surface"
    for g in ("l_arm", "r_arm"):
        for j in LIMB_CHAINS[g][1]:
            assert np.linalg.norm(res.skeleton[j] - truth[j]) < np.linalg.norm(wrong[j] - truth[j]) + 0.005 * h, j
    calls.clear()
    track_frame(fr.vertices, fr.faces, wrong, reference=tracker.reference)
    assert not calls, "off by default"


@pytest.mark.parametrize("partner", ["head", "chest", "body"])
def test_a_limb_fused_with_the_head_or_the_trunk_is_handled(touch_frame, partner):
    """A hand on the head or the chest: the limb's partner is not a limb (it crashed with KeyError: 'head').

    The touch frame's hands rest on the thighs; relabelling the legs as ``partner`` makes the same real
    contact a limb-head or limb-torso fusion.
    """
    fr = touch_frame
    labels = fr.labels.copy()
    legs = np.isin(labels, [PART_IDS[p] for p in ("l_upper_leg", "l_lower_leg", "l_foot",
                                                   "r_upper_leg", "r_lower_leg", "r_foot")])
    labels[legs] = PART_IDS[partner]
    res = fused_limb_skeletons(fr.vertices, fr.faces, labels, fr.skeleton)
    lo, hi = fr.vertices.min(0), fr.vertices.max(0)
    margin = 0.05 * (hi - lo).max()
    assert np.all(np.isfinite(res.skeleton.joints))
    assert np.all(res.skeleton.joints >= lo - margin) and np.all(res.skeleton.joints <= hi + margin)
    if partner == "head":
        # not joined in the kinematic tree: a fusion, so the arms are considered (re-extracted or skipped
        # with a reason), never silently dropped
        for arm in ("l_arm", "r_arm"):
            assert arm in res.paths or arm in res.skipped
    else:
        # an arm and the trunk are joined at the shoulder: their contact is not a fusion of two subparts
        # (a limb lying on the trunk is taken in through bone_margin), so nothing is re-extracted
        assert not res.paths and np.array_equal(res.skeleton.joints, fr.skeleton.joints)


def test_two_arms_fused_together_are_handled(touch_frame):
    """Hands clasped (arm-arm): the touch frame's real hand-thigh contact, relabelled so that the two
    touching subparts are the two arms (the issue asks for every pair of fused subparts; limb-leg is the
    frame itself, limb-head and limb-torso the test above). Leg-leg contact is not a fusion by design:
    the legs always meet at the crotch (see ``min_contact_edges``)."""
    fr = touch_frame
    labels = fr.labels.copy()
    legs = [PART_IDS[p] for p in ("l_upper_leg", "l_lower_leg", "l_foot", "r_upper_leg", "r_lower_leg", "r_foot")]
    # the thighs the hands rest on become the other arm's forearm, the right arm joins the left
    labels[np.isin(labels, legs)] = PART_IDS["r_lower_arm"]
    labels[np.isin(fr.labels, [PART_IDS[p] for p in ("r_upper_arm", "r_lower_arm", "r_hand")])] = PART_IDS["l_lower_arm"]
    res = fused_limb_skeletons(fr.vertices, fr.faces, labels, fr.skeleton)
    lo, hi = fr.vertices.min(0), fr.vertices.max(0)
    margin = 0.05 * (hi - lo).max()
    assert np.all(np.isfinite(res.skeleton.joints))
    assert np.all(res.skeleton.joints >= lo - margin) and np.all(res.skeleton.joints <= hi + margin)
    # a fusion of two limbs: both are considered (re-extracted or skipped with a reason), never dropped
    for limb in ("l_arm", "r_arm"):
        assert limb in res.paths or limb in res.skipped, (limb, res)
