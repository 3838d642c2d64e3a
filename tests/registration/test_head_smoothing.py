"""The head's rotations measured by the multi-temporal ICP, smoothed over ±2 frames (issue 17, third round).

Each frame of a box-shaped head turning at a constant rate about its bone is *observed* with its own small
pose error (as each visual hull of a real capture is its own surface): every link to that frame carries the
error, so eq. 6.4 cannot average it away; the local quadratic fit over the frames around it does, and leaves
a noise-free constant-rate turn as it is. About 5 s on 2 cores.
"""
import numpy as np
import pytest

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.registration.register_parts_over_time import register_parts_over_time

from test_chain_twist import _axis_rotation, _twisting

N = 11
STEP = 3.0  # degrees per frame
OBSERVATION_SIGMA = 1.5  # degrees, per frame, about the bone


def _observed_head(sigma, seed=3):
    V, F, L, S, truth = _twisting("head", "neck", "head_top", (0.09, 0.06), exponent=0.3, step=STEP, n_frames=N)
    a, b = S[0]["neck"], S[0]["head_top"]
    mid = (a + b) / 2
    noise = np.random.default_rng(seed).normal(scale=sigma, size=N)
    noise[0] = 0.0  # frame 1 is the reference
    V = [(v - mid) @ _axis_rotation(b - a, e).T + mid for v, e in zip(V, noise)]
    return V, F, L, S, truth


def _head(reg):
    return np.stack([reg.rotations[k]["head"] for k in range(N)])


def _step_errors(R, truth):
    return np.array([rotation_angle_degrees((R[k] @ R[k - 1].T) @ (truth[k] @ truth[k - 1].T).T) for k in range(1, N)])


@pytest.fixture(scope="module")
def noisy():
    V, F, L, S, truth = _observed_head(OBSERVATION_SIGMA)
    raw = register_parts_over_time(V, None, L, S, faces=F, parts=["head"], head_smoothing=0)
    smoothed = register_parts_over_time(V, None, L, S, faces=F, parts=["head"])  # default: head_smoothing=2
    return raw, smoothed, truth


def test_each_frames_observation_error_is_reduced_by_the_smoothing(noisy):
    raw, smoothed, truth = noisy
    assert smoothed.options.head_smoothing == 2
    e_raw, e_smooth = _step_errors(_head(raw), truth), _step_errors(_head(smoothed), truth)
    # the ICP follows each frame's observation: its steps are off by about sqrt(2) * sigma
    assert e_raw.mean() > 0.8 * OBSERVATION_SIGMA, np.round(e_raw, 2)
    # a 5-frame quadratic fit: the noise of the steps roughly halved (white noise: about 0.45 of the raw steps)
    assert e_smooth.mean() < 0.7 * e_raw.mean(), (np.round(e_raw, 2), np.round(e_smooth, 2))
    # and the rotations themselves closer to the truth
    err = lambda R: np.mean([rotation_angle_degrees(R[k] @ truth[k].T) for k in range(N)])  # noqa: E731
    assert err(_head(smoothed)) < err(_head(raw))
    # the markers follow the smoothed rotation, frame 1's are the reference
    assert np.allclose(smoothed.virtual_markers(0)["head"], raw.virtual_markers(0)["head"], atol=1e-9)


def test_a_noise_free_constant_rate_turn_is_left_as_it_is():
    V, F, L, S, truth = _observed_head(0.0)
    raw = register_parts_over_time(V, None, L, S, faces=F, parts=["head"], head_smoothing=0)
    smoothed = register_parts_over_time(V, None, L, S, faces=F, parts=["head"])
    moved = [rotation_angle_degrees(a @ b.T) for a, b in zip(_head(raw), _head(smoothed))]
    # a quadratic keeps a constant-rate turn exact: only the ICP's own small errors are smoothed
    assert max(moved) < 0.3, np.round(moved, 3)
    assert max(rotation_angle_degrees(R @ T.T) for R, T in zip(_head(smoothed), truth)) < 1.0


def test_a_bad_head_smoothing_is_refused():
    V, F, L, S, truth = _observed_head(0.0)
    with pytest.raises(InvalidParameterError, match="head_smoothing: expected an integer >= 0"):
        register_parts_over_time(V, None, L, S, faces=F, head_smoothing=-1)
