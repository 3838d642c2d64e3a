"""register's default method (issue 17): rotations from the kinematic chain, ICP only for the twist about the bone.

A flat, box-like hand and a round lower arm twist about their bones while the joints stay put (so the chain
alone says "no rotation"): the hand's twist is recovered, the cylinder's is refused as unmeasurable and left
to the chain, every part has a rotation in every frame, and the thesis's method is still there.
About 6 s on 2 cores.
"""
import numpy as np
import pytest

from meshlab_filters.errors import InvalidMeshError, InvalidParameterError, InvalidSkeletonError
from meshlab_filters.model.body_model import JOINT_NAMES, PART_IDS, PART_NAMES
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.registration.kinematic_rotations import kinematic_rotations
from meshlab_filters.registration.register_parts_over_time import register_parts_over_time
from meshlab_filters.registration.twist_fusion import fuse_twists, signed_twist_angle, twist_conditioning

from conftest import unit_sphere
from test_register_parts_over_time import REST

N_FRAMES = 7
TWIST_STEP = 4.0  # degrees per frame


def _axis_rotation(axis, deg):
    from scipy.spatial.transform import Rotation
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return Rotation.from_rotvec(np.radians(deg) * a).as_matrix()


def _segment(a, b, half_widths, n, seed, exponent):
    """A superellipsoid along the bone a -> b: half length along the bone, ``half_widths`` across it.

    ``exponent`` < 1 squares the cross-section (a flat box with rounded edges); 1 keeps an ellipse.
    """
    u, f = unit_sphere(n)
    sgnpow = lambda x, e: np.sign(x) * np.abs(x) ** e  # noqa: E731
    local = np.c_[sgnpow(u[:, 0], exponent), sgnpow(u[:, 1], exponent), u[:, 2]]
    d = (b - a) / np.linalg.norm(b - a)
    e1 = np.cross(d, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    half = np.linalg.norm(b - a) / 2
    v = ((a + b) / 2 + local[:, [0]] * half_widths[0] * e1 + local[:, [1]] * half_widths[1] * e2
         + local[:, [2]] * half * d)
    v += np.random.default_rng(seed).normal(scale=2e-4, size=v.shape)
    return v, f.astype(np.int64)


def _twisting(part, joint_a, joint_b, half_widths, exponent, step=TWIST_STEP, n_frames=N_FRAMES):
    """Frames of one part twisting ``step`` degrees per frame about its bone; the joints never move."""
    a, b = REST[JOINT_NAMES.index(joint_a)], REST[JOINT_NAMES.index(joint_b)]
    V, F, L, S, truth = [], [], [], [], []
    for k in range(n_frames):
        v, f = _segment(a, b, half_widths, 1400 + 17 * (k % 3), seed=k, exponent=exponent)
        R = _axis_rotation(b - a, step * k)
        mid = (a + b) / 2
        V.append((v - mid) @ R.T + mid)
        F.append(f)
        L.append(np.full(len(v), PART_IDS[part]))
        S.append(Skeleton(REST.copy()))
        truth.append(R)
    return V, F, L, S, truth


@pytest.fixture(scope="module")
def hand():
    return _twisting("l_hand", "l_wrist", "l_hand_tip", (0.05, 0.015), exponent=0.3)


@pytest.fixture(scope="module")
def cylinder():
    return _twisting("l_lower_arm", "l_elbow", "l_wrist", (0.04, 0.04), exponent=1.0)


def test_a_known_twist_of_a_flat_hand_is_recovered(hand):
    V, F, L, S, truth = hand
    reg = register_parts_over_time(V, None, L, S, faces=F, parts=["l_hand"])
    assert reg.method == "chain" and "twist from the chain" in repr(reg)
    err = [rotation_angle_degrees(reg.rotations[k]["l_hand"] @ truth[k].T) for k in range(N_FRAMES)]
    # the chain alone says identity: TWIST_STEP * 6 = 24 degrees off at the last frame
    assert rotation_angle_degrees(truth[-1]) == pytest.approx(TWIST_STEP * (N_FRAMES - 1), abs=1e-6)
    # each link is trusted to 1.5 degrees at best (MIN_TWIST_SIGMA), and a correction is kept in proportion to
    # its significance (twist_significance): within 2 degrees of the truth, against 24 for the chain alone
    assert max(err) < 2.0, np.round(err, 2)
    assert not any("l_hand" in u for u in reg.twist_from_chain)
    # measured twist: high confidence; the hand's marker turns with it
    assert min(reg.confidence[k]["l_hand"] for k in range(N_FRAMES)) > 0.9
    conds = [c for (p, _, _), c in reg.twist_conditioning.items() if p == "l_hand"]
    assert len(conds) == (N_FRAMES - 1) + (N_FRAMES - 2) and min(conds) > 0.3


def test_a_featureless_cylinder_twist_is_refused_and_left_to_the_chain(cylinder):
    V, F, L, S, truth = cylinder
    reg = register_parts_over_time(V, None, L, S, faces=F, parts=["l_lower_arm"])
    conds = [c for (p, _, _), c in reg.twist_conditioning.items() if p == "l_lower_arm"]
    assert conds and max(conds) < reg.options.min_twist_conditioning / 2
    assert all("l_lower_arm" in reg.twist_from_chain[k] for k in range(1, N_FRAMES))
    chain = kinematic_rotations(np.stack([s.joints for s in S]))
    i = PART_IDS["l_lower_arm"] - 1
    for k in range(N_FRAMES):
        assert np.allclose(reg.rotations[k]["l_lower_arm"], chain[k, i], atol=1e-9)
    # lower confidence where the twist is the chain's, not a gap
    assert reg.confidence[3]["l_lower_arm"] == pytest.approx(0.7)
    assert reg.confidence[0]["l_lower_arm"] == pytest.approx(1.0)


def test_twist_conditioning_of_a_cylinder_and_a_box():
    rng = np.random.default_rng(1)
    th, z = rng.uniform(0, 2 * np.pi, 500), rng.uniform(-1, 1, 500)
    P = np.c_[np.cos(th), np.sin(th), z]
    N = np.c_[np.cos(th), np.sin(th), np.zeros(500)]
    c, sigma = twist_conditioning(P, N, axis_point=[0, 0, 0], axis_direction=[0, 0, 2], residuals=np.zeros(500))
    assert c < 1e-12 and sigma == np.inf
    # the flat faces of a 2 x 0.5 box: a twist moves them along their normals
    s = rng.uniform(-1, 1, 500)
    P = np.c_[s, np.full(500, 0.25), z]
    N = np.tile([0.0, 1.0, 0.0], (500, 1))
    c, sigma = twist_conditioning(P, N, axis_point=[0, 0, 0], axis_direction=[0, 0, 1], residuals=np.full(500, 1e-3))
    assert 0.5 < c <= 1.0 and 0 < sigma < np.radians(0.1)
    with pytest.raises(InvalidParameterError, match="axis_direction"):
        twist_conditioning(P, N, axis_point=[0, 0, 0], axis_direction=[0, 0, 0])
    with pytest.raises(InvalidParameterError, match=r"\(n, 3\)"):
        twist_conditioning(P[:, :2], N, axis_point=[0, 0, 0], axis_direction=[0, 0, 1])


def test_signed_twist_angle_and_fusion():
    a = np.array([1.0, 2.0, -0.5])
    assert signed_twist_angle(_axis_rotation(a, 25.0), a) == pytest.approx(np.radians(25.0))
    assert signed_twist_angle(_axis_rotation(a, -170.0), -a) == pytest.approx(np.radians(170.0))
    # consecutive and skip links of a twist growing 2 degrees per frame, one outlier link
    step = np.radians(2.0)
    links = {(n, n + 1): (step, 1e4) for n in range(9)}
    links.update({(n, n + 2): (2 * step, 1e4) for n in range(8)})
    links[(3, 5)] = (np.radians(40.0), 1e4)
    fused = fuse_twists(10, links, prior_sigma=np.radians(15), smoothness_sigma=np.radians(10),
                        max_disagreement=np.radians(5))
    assert fused.rejected == [(3, 5)]
    # the prior (towards the chain's 0) and the smoothness (towards no change) pull the 18 degrees by about 1 %
    assert np.allclose(fused.twist, step * np.arange(10), atol=np.radians(0.4))
    # no measurement at all: the chain's value (0), confidence 0 after the reference frame
    empty = fuse_twists(5, {}, prior_sigma=0.2, smoothness_sigma=0.1)
    assert np.allclose(empty.twist, 0) and np.allclose(empty.confidence[1:], 0)
    with pytest.raises(InvalidParameterError, match="links"):
        fuse_twists(5, {(3, 2): (0.1, 1.0)}, prior_sigma=0.2, smoothness_sigma=0.1)
    with pytest.raises(InvalidParameterError, match="prior_sigma"):
        fuse_twists(5, {}, prior_sigma=0.0, smoothness_sigma=0.1)


def test_no_gaps_every_part_has_a_rotation_even_when_missing(hand):
    V, F, L, S, truth = hand
    L = [lab.copy() for lab in L]
    L[3][:] = 0  # the hand is missing in frame 4
    reg = register_parts_over_time(V, None, L, S, faces=F)
    for k in range(N_FRAMES):
        assert set(reg.rotations[k]) == set(PART_NAMES) and not reg.unmeasured[k]
        assert all(np.isfinite(R).all() for R in reg.rotations[k].values())
        assert set(reg.markers[k]) == set(PART_NAMES)
    # frame 4's hand twist is joined to its neighbours' (smoothness), pulled towards the chain's by the prior:
    # far closer than the chain's 12 degrees, and said to be the chain's, with the chain's confidence
    assert rotation_angle_degrees(reg.rotations[3]["l_hand"] @ truth[3].T) < 0.3 * rotation_angle_degrees(truth[3])
    assert "l_hand" in reg.twist_from_chain[3] and reg.confidence[3]["l_hand"] == pytest.approx(0.7)
    # parts with no vertices at all: the chain's rotation in every frame, said so
    assert all("r_foot" in reg.twist_from_chain[k] for k in range(1, N_FRAMES))
    assert reg.uncertain(3) == []  # the tracker trusts every part (no confidence key): 0.7 at worst


def test_the_thesis_method_is_still_selectable(hand):
    V, F, L, S, truth = hand
    reg = register_parts_over_time(V, None, L, S, faces=F, method="thesis", window=1)
    assert reg.method == "thesis" and reg.parts == ["l_hand"] and not reg.twist_from_chain
    assert "twist from the chain" not in repr(reg)


def test_bad_input_errors(hand):
    V, F, L, S, truth = hand
    with pytest.raises(InvalidParameterError, match="method: expected one of chain, thesis"):
        register_parts_over_time(V, None, L, S, faces=F, method="kinematic")
    with pytest.raises(InvalidParameterError, match="min_twist_conditioning"):
        register_parts_over_time(V, None, L, S, faces=F, min_twist_conditioning=1.5)
    with pytest.raises(InvalidParameterError, match="twist_prior_degrees"):
        register_parts_over_time(V, None, L, S, faces=F, twist_prior_degrees=0)
    with pytest.raises(InvalidParameterError, match="chain_only_parts"):
        register_parts_over_time(V, None, L, S, faces=F, chain_only_parts=("l_paw",))
    bad = [Skeleton(REST.copy()) for _ in S]
    j = bad[2].joints.copy()
    pelvis = j[JOINT_NAMES.index("pelvis")]
    j[JOINT_NAMES.index("l_hip")] = pelvis + [0, -0.05, 0]  # hips along the spine: the body's frame is undefined
    j[JOINT_NAMES.index("r_hip")] = pelvis + [0, -0.1, 0]
    bad[2] = Skeleton(j)
    with pytest.raises(InvalidSkeletonError, match="body"):
        register_parts_over_time(V, None, L, bad, faces=F)
    with pytest.raises(InvalidMeshError, match="one vertex array"):
        register_parts_over_time(V[:3], None, L, S, faces=F)


def test_the_long_segments_have_their_own_conditioning_threshold():
    flat = _twisting("l_lower_arm", "l_elbow", "l_wrist", (0.05, 0.015), exponent=0.3, n_frames=4)
    V, F, L, S, truth = flat
    kw = dict(faces=F, parts=["l_lower_arm"], hinge_noise=None)
    strict = register_parts_over_time(V, None, L, S, min_twist_conditioning=0.0, min_limb_twist_conditioning=0.99, **kw)
    assert all("l_lower_arm" in strict.twist_from_chain[k] for k in range(1, 4))  # the lower arm is a long segment
    loose = register_parts_over_time(V, None, L, S, min_twist_conditioning=0.99, min_limb_twist_conditioning=0.0, **kw)
    assert not any("l_lower_arm" in u for u in loose.twist_from_chain)
    err = rotation_angle_degrees(loose.rotations[3]["l_lower_arm"] @ truth[3].T)
    assert err < 0.3 * rotation_angle_degrees(truth[3])  # the chain alone: 12 degrees off


def test_a_part_whose_whole_rotation_is_measured_by_the_multi_temporal_icp(hand):
    V, F, L, S, truth = hand
    reg = register_parts_over_time(V, None, L, S, faces=F, parts=["l_hand"], icp_rotation_parts=("l_hand",),
                                   icp_window=3)
    assert ("l_hand", 0, 3) in reg.pair_results and ("l_hand", 0, 4) not in reg.pair_results
    err = [rotation_angle_degrees(reg.rotations[k]["l_hand"] @ truth[k].T) for k in range(N_FRAMES)]
    assert max(err) < 2.0, np.round(err, 2)  # the chain alone: 24 degrees at the last frame
    assert not any("l_hand" in u for u in reg.twist_from_chain)


@pytest.mark.parametrize("kw, match", [
    (dict(icp_rotation_parts=("body",)), "icp_rotation_parts"),
    (dict(torso_twist_parts=("l_hand",)), "torso_twist_parts"),
    (dict(icp_window=0), "icp_window: expected an integer >= 1"),
    (dict(torso_smoothing=-1), "torso_smoothing: expected an integer >= 0"),
    (dict(min_limb_twist_conditioning=1.5), "min_limb_twist_conditioning")])
def test_bad_new_options_are_refused(hand, kw, match):
    V, F, L, S, truth = hand
    with pytest.raises(InvalidParameterError, match=match):
        register_parts_over_time(V, None, L, S, faces=F, **kw)


def test_a_torso_roll_by_icp_without_its_surface_is_the_triads_and_not_flagged(hand):
    V, F, L, S, truth = hand  # only the hand has vertices: no twist link for the body
    reg = register_parts_over_time(V, None, L, S, faces=F, torso_twist_parts=("body",))
    chain = kinematic_rotations(np.stack([s.joints for s in S]), torso_smoothing=2)
    for k in range(N_FRAMES):
        assert np.allclose(reg.rotations[k]["body"], chain[k, PART_IDS["body"] - 1], atol=1e-9)
        assert "body" not in reg.twist_from_chain[k] and reg.confidence[k]["body"] == pytest.approx(1.0)
