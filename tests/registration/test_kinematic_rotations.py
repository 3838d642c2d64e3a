"""Part rotations from the kinematic chain: known transforms recovered, bad input refused."""
from __future__ import annotations

import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError, InvalidSkeletonError
from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, PART_IDS, PART_NAMES
from meshlab_filters.registration.kinematic_rotations import (TWIST_INHERITED, frame_from_axes, kinematic_rotations,
                                                              twist_inherited)


def _rest_joints():
    from meshlab_filters.synthetic.generate_sequence import get_body

    return get_body("procedural").joints


def _random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _bone(J, part):
    a, b = MAIN_BONE[part]
    return J[..., JOINT_INDEX[b], :] - J[..., JOINT_INDEX[a], :]


def test_a_rigidly_rotated_skeleton_gives_every_part_that_rotation():
    rng = np.random.default_rng(3)
    J0 = _rest_joints()
    Rs = [np.eye(3)] + [_random_rotation(rng) for _ in range(5)]
    seq = np.stack([J0 @ R.T + rng.normal(size=3) for R in Rs])
    out = kinematic_rotations(seq)
    assert out.shape == (6, 15, 3, 3)
    for k, R in enumerate(Rs):
        np.testing.assert_allclose(out[k], np.broadcast_to(R, (15, 3, 3)), atol=1e-9)


def test_any_reference_frame_is_the_identity_and_rotations_compose():
    rng = np.random.default_rng(5)
    J0 = _rest_joints()
    Rs = [_random_rotation(rng) for _ in range(3)]
    seq = np.stack([J0 @ R.T for R in Rs])
    out = kinematic_rotations(seq, reference=-1)
    np.testing.assert_allclose(out[-1], np.broadcast_to(np.eye(3), (15, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(out[0], np.broadcast_to(Rs[0] @ Rs[-1].T, (15, 3, 3)), atol=1e-9)


def test_the_twist_is_inherited_by_every_part_but_the_torso():
    flags = twist_inherited()
    assert flags.shape == (15,) and flags.dtype == bool and tuple(flags) == TWIST_INHERITED
    assert [p for p, f in zip(PART_NAMES, flags) if not f] == ["chest", "body"]


def test_frame_from_axes_is_a_proper_rotation_with_the_primary_axis_first():
    F = frame_from_axes([0, 2.0, 0], [1.0, 1.0, 0])
    np.testing.assert_allclose(F, [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-15)
    assert np.linalg.det(F) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def walk():
    from meshlab_filters.synthetic import generate_frame

    return [generate_frame(k, motion="walk", frames=10, vertices=3000) for k in range(1, 11)]


def test_the_synthetic_walk_swing_of_every_limb_and_the_torso_are_the_truth(walk):
    J = np.stack([f.skeleton.joints for f in walk])
    truth = np.stack([[f.skeleton.rotations[p] for p in PART_NAMES] for f in walk])
    est = kinematic_rotations(J)
    for part in PART_NAMES:
        i = PART_IDS[part] - 1
        d0 = _bone(J[0], part)
        # the generator moves both ends of a part's main bone with that part: R_true @ d0 is the true bone
        true_bone = np.einsum("kab,b->ka", truth[:, i], d0)
        np.testing.assert_allclose(true_bone, _bone(J, part), atol=1e-9 * np.linalg.norm(d0))
        np.testing.assert_allclose(np.einsum("kab,b->ka", est[:, i], d0), true_bone, atol=1e-6 * np.linalg.norm(d0))
    # the synthetic torso is rigid with its joints (pelvis, chest and hips move with ``body``; chest, neck and
    # shoulders with ``chest``, the chest joint being its pivot): its frames see the whole rotation, and what is
    # left is round-off of a few products of 3x3 matrices
    for part in ("body", "chest"):
        i = PART_IDS[part] - 1
        np.testing.assert_allclose(est[:, i], truth[:, i], atol=1e-9)


@pytest.mark.parametrize("joints, match", [
    (np.zeros((20, 3)), r"shape \(n_frames, 20, 3\)"),
    (np.zeros((4, 19, 3)), r"shape \(n_frames, 20, 3\)"),
    (np.zeros((0, 20, 3)), r"n_frames >= 1"),
    ("joints", r"array of numbers|shape"),
])
def test_wrong_shapes_are_refused(joints, match):
    with pytest.raises(InvalidSkeletonError, match=match):
        kinematic_rotations(joints)


def test_nan_zero_bones_and_degenerate_torsos_are_refused_in_one_sentence():
    J = np.stack([_rest_joints()] * 3)
    bad = J.copy()
    bad[2, JOINT_INDEX["l_elbow"], 1] = np.nan
    with pytest.raises(InvalidSkeletonError, match=r"^frame 2: joint 'l_elbow': expected finite") as exc:
        kinematic_rotations(bad)
    assert str(exc.value).count(". ") == 0 and "\n" not in str(exc.value)
    bad = J.copy()
    bad[1, JOINT_INDEX["l_wrist"]] = bad[1, JOINT_INDEX["l_elbow"]]
    with pytest.raises(InvalidSkeletonError, match="frame 1: bone l_elbow → l_wrist .*zero length"):
        kinematic_rotations(bad)
    bad = J.copy()   # hips on the spine's line: the body's roll is undefined
    spine = bad[0, JOINT_INDEX["chest"]] - bad[0, JOINT_INDEX["pelvis"]]
    bad[0, JOINT_INDEX["l_hip"]] = bad[0, JOINT_INDEX["pelvis"]] - 0.1 * spine
    bad[0, JOINT_INDEX["r_hip"]] = bad[0, JOINT_INDEX["pelvis"]] - 0.2 * spine
    with pytest.raises(InvalidSkeletonError, match="^body .*not parallel to its axis"):
        kinematic_rotations(bad)


@pytest.mark.parametrize("reference", [3, -4, 1.5j])
def test_a_reference_outside_the_sequence_is_refused(reference):
    with pytest.raises(InvalidParameterError, match="reference frame"):
        kinematic_rotations(np.stack([_rest_joints()] * 3), reference=reference)


def _about(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_smooth_rotations_keeps_a_constant_acceleration_turn_and_reduces_noise():
    from meshlab_filters.model.geometry import rotation_angle_degrees
    from meshlab_filters.registration.kinematic_rotations import smooth_rotations

    k = np.arange(30)
    truth = np.stack([_about([0.2, 1.0, 0.1], 0.15 * x + 0.004 * x * x) for x in k])  # accelerating turn
    np.testing.assert_allclose(smooth_rotations(truth, 2), truth, atol=1e-9)  # quadratic: unchanged
    rng = np.random.default_rng(0)
    noisy = np.stack([_about(rng.normal(size=3), np.radians(2.0)) @ R for R in truth])  # 2 degrees of noise each
    before = rotation_angle_degrees(noisy @ np.swapaxes(truth, -1, -2))[2:-2].mean()
    after = rotation_angle_degrees(smooth_rotations(noisy, 2) @ np.swapaxes(truth, -1, -2))[2:-2].mean()
    assert after < 0.8 * before  # theory 0.70 at the centre of 5 frames
    np.testing.assert_allclose(smooth_rotations(noisy, 2)[0], noisy[0], atol=1e-9)  # ends interpolated: unchanged
    np.testing.assert_allclose(smooth_rotations(noisy, 0), noisy)


@pytest.mark.parametrize("w", [-1, 1.5, True])
def test_smooth_rotations_refuses_a_bad_half_window(w):
    from meshlab_filters.registration.kinematic_rotations import smooth_rotations

    with pytest.raises(InvalidParameterError, match="half_window: expected an integer >= 0"):
        smooth_rotations(np.broadcast_to(np.eye(3), (4, 3, 3)), w)


def test_torso_smoothing_leaves_a_rigid_turn_exact_and_lowers_noisy_triads():
    rng = np.random.default_rng(5)
    J0 = _rest_joints()
    Rs = [_about([0, 0, 1], 0.16 * x) for x in range(12)]  # a turn about the vertical of the body
    seq = np.stack([J0 @ R.T for R in Rs])
    np.testing.assert_allclose(kinematic_rotations(seq, torso_smoothing=2), kinematic_rotations(seq), atol=1e-9)
    noisy = seq + rng.normal(scale=0.004 * np.ptp(J0[:, 2]), size=seq.shape)
    from meshlab_filters.model.geometry import rotation_angle_degrees

    truth = np.stack(Rs)
    torso = [PART_IDS["body"] - 1, PART_IDS["chest"] - 1]
    err = lambda R: rotation_angle_degrees(R[:, torso] @ np.swapaxes(truth, -1, -2)[:, None]).mean()  # noqa: E731
    assert err(kinematic_rotations(noisy, torso_smoothing=2)) < err(kinematic_rotations(noisy))


def test_smooth_rotations_leaves_a_coarsely_sampled_turn_alone():
    from meshlab_filters.registration.kinematic_rotations import smooth_rotations

    rng = np.random.default_rng(2)
    turn = np.stack([_about(rng.normal(size=3), np.radians(1.0)) @ _about([0, 0, 1], np.radians(90.0 * x))
                     for x in range(6)])  # 90 degrees per frame: rotation vectors near pi are ambiguous
    np.testing.assert_array_equal(smooth_rotations(turn, 2), turn)
