"""Part rotations from the kinematic chain: what the joints alone say about each part.

For every frame, each of the 15 parts gets a rotation relative to a reference
frame computed from the 20 joints only, no mesh:

- the two torso parts from joint triads, an orthonormal frame built by
  Gram-Schmidt from a primary axis and a secondary direction: ``body`` from
  pelvis -> chest with the hips (``l_hip - r_hip``), ``chest`` from
  chest -> neck with the shoulders (``l_shoulder - r_shoulder``); the whole
  rotation of these parts is seen by the joints;
- every other part (head, limbs) as its parent's rotation followed by the
  smallest rotation (:func:`~meshlab_filters.model.geometry.rotation_between`)
  that takes its main bone, carried by the parent, onto the bone of this
  frame. The bone's *swing* is exact; the *twist* about the bone is the
  parent's (inherited down the chain), since joint positions cannot see it.

The tree is :data:`~meshlab_filters.model.body_model.PART_PARENT`. This is the
kinematic baseline of issue 17 that registration (ICP on the curvature
features) is to improve on: ICP needs only to measure what the chain cannot
see, the twist of each part about its bone and the head's turn.

Arrays in, arrays out: :mod:`meshlab_filters.model` only.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2 (kinetic model)
   and chapter 6 (registration of the parts).
.. [2] Issue 17, "Every part's rotation better than the joints alone give":
   the kinematic baseline (torso frames from the joint triads, swing from the
   bones, twist inherited down the chain).
.. [3] A. Savitzky and M. J. E. Golay, "Smoothing and differentiation of data
   by simplified least squares procedures", Analytical Chemistry 36(8), 1964
   (the local quadratic fit of :func:`smooth_rotations`).
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.errors import InvalidParameterError, InvalidSkeletonError
from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, N_JOINTS, PART_IDS, PART_NAMES, PART_ORDER, PART_PARENT
from meshlab_filters.model.geometry import rotation_between
from meshlab_filters.model.skeleton import validate_joint_array

__all__ = ["kinematic_rotations", "torso_frames", "frame_from_axes", "smooth_rotations", "TORSO_TRIADS",
           "TWIST_INHERITED", "twist_inherited"]

#: Torso part -> ``(axis_from, axis_to, side_from, side_to)``: the primary axis
#: ``axis_to - axis_from`` and the secondary direction ``side_to - side_from``.
TORSO_TRIADS: dict[str, tuple[str, str, str, str]] = {
    "body": ("pelvis", "chest", "r_hip", "l_hip"),
    "chest": ("chest", "neck", "r_shoulder", "l_shoulder"),
}

#: Per part (index ``id - 1``): True when the chain cannot see the part's twist
#: about its bone and the value is its parent's (every part but the torso).
TWIST_INHERITED: tuple[bool, ...] = tuple(p not in TORSO_TRIADS for p in PART_NAMES)

#: :func:`smooth_rotations` fits only the frames within this angle (degrees) of the frame it smooths.
MAX_SMOOTHING_ANGLE = 60.0

#: Sine of the smallest angle accepted between a torso's axis and its side
#: direction (about 0.6 degrees): below it the frame's roll is undefined.
_MIN_SINE = 1e-2


def twist_inherited() -> np.ndarray:
    """Whether each part's twist comes from its parent, ``(15,)`` bool in part-id order.

    Returns
    -------
    (15,) ndarray of bool
        False for ``chest`` and ``body`` (their full rotation is seen by the joint
        triads), True for every other part (only its bone's swing is seen).
    """
    return np.array(TWIST_INHERITED, dtype=bool)


def frame_from_axes(primary, secondary) -> np.ndarray:
    """Orthonormal frames from a primary axis and a secondary direction (Gram-Schmidt).

    Parameters
    ----------
    primary, secondary : (..., 3) array_like of float
        Non-zero, non-parallel directions.

    Returns
    -------
    (..., 3, 3) ndarray of float64
        Columns ``e1 = primary / |primary|``, ``e2`` = the part of ``secondary``
        orthogonal to ``e1``, normalised, and ``e3 = e1 × e2``: a proper rotation.

    Raises
    ------
    InvalidSkeletonError
        When a direction is zero or the two are (nearly) parallel.
    """
    a = np.asarray(primary, np.float64)
    s = np.asarray(secondary, np.float64)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(na == 0):
        raise InvalidSkeletonError("expected a non-zero primary axis for a torso frame, found a zero vector")
    e1 = a / na
    s_perp = s - np.sum(s * e1, axis=-1, keepdims=True) * e1
    ns = np.linalg.norm(s_perp, axis=-1, keepdims=True)
    if np.any(ns <= _MIN_SINE * np.linalg.norm(s, axis=-1, keepdims=True)) or np.any(ns == 0):
        raise InvalidSkeletonError("expected the side direction of a torso frame not parallel to its axis, "
                                   "found them within 0.6 degrees")
    e2 = s_perp / ns
    return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)


def smooth_rotations(rotations, half_window: int) -> np.ndarray:
    """Smooth a sequence of rotations by a local quadratic fit over ``±half_window`` frames.

    For every frame ``k`` the rotations of frames ``j`` in ``[k - w, k + w]``
    (clipped to the sequence) are expressed as rotation vectors relative to
    frame ``k``, ``r_j = log(R_j R_k^T)``; a polynomial of degree 2 in
    ``j - k`` (degree ``len - 1`` when fewer than 3 frames) is fitted to them
    by least squares and its value at ``j = k`` is the correction:
    ``R'_k = exp(r(0)) R_k``. A Savitzky-Golay filter on the rotation
    manifold: a rotation about a fixed axis at constant angular acceleration is
    left as it is, frame-to-frame noise is reduced (standard error 0.70 of the
    input's at the centre of a 5-frame window). At the first and last frame the
    fit interpolates 3 frames: they are unchanged. Only the frames joined to
    ``k`` by rotations smaller than :data:`MAX_SMOOTHING_ANGLE` enter its fit
    (the fit on rotation vectors holds for small rotations: a sequence that
    turns 90° per frame is left as it is); with 3 frames or fewer ``k`` is unchanged.

    Parameters
    ----------
    rotations : (n_frames, 3, 3) array_like of float
        Proper rotations.
    half_window : int
        ``w >= 0``; 0 returns a copy.

    Returns
    -------
    (n_frames, 3, 3) ndarray of float64

    Raises
    ------
    InvalidParameterError
        ``half_window`` not an integer >= 0, or rotations of the wrong shape.

    References
    ----------
    .. [1] Savitzky and Golay 1964 (see the module).
    """
    from scipy.spatial.transform import Rotation

    if isinstance(half_window, bool) or not isinstance(half_window, (int, np.integer)) or half_window < 0:
        raise InvalidParameterError(f"half_window: expected an integer >= 0, got {half_window!r}")
    R = np.array(rotations, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise InvalidParameterError(f"rotations: expected shape (n_frames, 3, 3), got {R.shape}")
    n, w = len(R), int(half_window)
    out = R.copy()
    if w == 0 or n < 3:
        return out
    for k in range(n):
        rel = Rotation.from_matrix(R[max(0, k - w):min(n - 1, k + w) + 1] @ R[k].T).as_rotvec()
        j = np.arange(max(0, k - w), min(n - 1, k + w) + 1)
        # only the frames joined to k by rotations below MAX_SMOOTHING_ANGLE: the fit on rotation vectors
        # holds for small rotations, and a sequence sampled that coarsely is not to be smoothed
        near = np.degrees(np.linalg.norm(rel, axis=1)) < MAX_SMOOTHING_ANGLE
        lo, hi = k - j[0], k - j[0]
        while lo > 0 and near[lo - 1]:
            lo -= 1
        while hi < len(j) - 1 and near[hi + 1]:
            hi += 1
        j, r = j[lo:hi + 1], rel[lo:hi + 1]
        if len(j) < 4:  # 3 frames or fewer: the quadratic interpolates them, nothing to smooth
            continue
        A = np.vander((j - k).astype(float), 3, increasing=True)
        c0 = np.linalg.lstsq(A, r, rcond=None)[0][0]
        out[k] = Rotation.from_rotvec(c0).as_matrix() @ R[k]
    return out


def _validate_sequence(joints_sequence) -> np.ndarray:
    try:
        J = np.array(joints_sequence, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidSkeletonError(f"expected joints as an (n_frames, 20, 3) array of numbers, "
                                   f"got {type(joints_sequence).__name__}") from None
    if J.ndim != 3 or J.shape[1:] != (N_JOINTS, 3) or len(J) == 0:
        raise InvalidSkeletonError(f"expected joints of shape (n_frames, 20, 3) with n_frames >= 1, got {J.shape}")
    for k in range(len(J)):
        validate_joint_array(J[k], source=f"frame {k}")
    return J


def torso_frames(joints_sequence) -> dict[str, np.ndarray]:
    """Orthonormal frame of each torso part in every frame, from its joint triad.

    Parameters
    ----------
    joints_sequence : (n_frames, 20, 3) array_like of float

    Returns
    -------
    dict of str to (n_frames, 3, 3) ndarray of float64
        ``{"body": F, "chest": F}``, columns as in :func:`frame_from_axes` with the
        axes of :data:`TORSO_TRIADS`.
    """
    J = _validate_sequence(joints_sequence)
    return _torso_frames(J)


def _torso_frames(J) -> dict[str, np.ndarray]:
    out = {}
    g = lambda n: J[:, JOINT_INDEX[n]]  # noqa: E731
    for part, (a0, a1, s0, s1) in TORSO_TRIADS.items():
        try:
            out[part] = frame_from_axes(g(a1) - g(a0), g(s1) - g(s0))
        except InvalidSkeletonError as exc:
            raise InvalidSkeletonError(f"{part} ({a0} -> {a1}, {s0} -> {s1}): {exc}") from None
    return out


def kinematic_rotations(joints_sequence, *, reference: int = 0, torso_smoothing: int = 0) -> np.ndarray:
    """Rotation of every part in every frame relative to a reference frame, from the joints alone.

    Parameters
    ----------
    joints_sequence : (n_frames, 20, 3) array_like of float
        The joints of every frame in :data:`~meshlab_filters.model.body_model.JOINT_NAMES` order
        (e.g. ``np.stack([s.joints for s in skeletons])``).
    reference : int
        Index of the frame whose rotations are the identity (default the first;
        negative indices count from the end).
    torso_smoothing : int
        Half-window (frames) of :func:`smooth_rotations` applied to the torso
        frames before anything else (every other part inherits its twist from
        them); 0 (default): the triads as they are.

    Returns
    -------
    (n_frames, 15, 3, 3) ndarray of float64
        ``R[k, id - 1]`` takes part ``id`` from the reference frame to frame ``k``
        (``R[reference]`` is the identity). For ``body`` and ``chest``
        ``F_k @ F_ref.T`` with ``F`` their :func:`torso_frames`; for every other
        part ``p`` with parent ``q`` and main bone ``d`` (frame ``k``) and ``d0``
        (reference), ``rotation_between(R[k, q] @ d0, d) @ R[k, q]``: the bone's
        direction is exact (``R @ d0 ∥ d``) and its twist is the parent's (see
        :data:`TWIST_INHERITED`).

    Raises
    ------
    InvalidSkeletonError
        Wrong shapes, NaN or infinite joints, a zero-length bone, or a torso
        whose side direction is parallel to its axis.
    InvalidParameterError
        ``reference`` outside the sequence.

    References
    ----------
    .. [1] Lee 2008, section 3.2 and chapter 6; issue 17 (see the module).

    Examples
    --------
    >>> import numpy as np
    >>> from meshlab_filters.registration.kinematic_rotations import kinematic_rotations
    >>> from meshlab_filters.synthetic.generate_sequence import get_body
    >>> J0 = get_body("procedural").joints
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    >>> R = kinematic_rotations(np.stack([J0, J0 @ Rz.T]))
    >>> bool(np.allclose(R[1], Rz))
    True
    """
    J = _validate_sequence(joints_sequence)
    n = len(J)
    try:
        ref = int(reference)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"expected an integer reference frame, got {reference!r}") from None
    if not -n <= ref < n:
        raise InvalidParameterError(f"expected a reference frame in [-{n}, {n - 1}], got {ref}")
    ref %= n
    R = np.zeros((n, len(PART_NAMES), 3, 3))
    for part, F in _torso_frames(J).items():
        if torso_smoothing:
            F = smooth_rotations(F, torso_smoothing)
        R[:, PART_IDS[part] - 1] = F @ F[ref].T
    for part in PART_ORDER:
        parent = PART_PARENT[part]
        if part in TORSO_TRIADS:
            continue
        i, q = PART_IDS[part] - 1, PART_IDS[parent] - 1
        a, b = JOINT_INDEX[MAIN_BONE[part][0]], JOINT_INDEX[MAIN_BONE[part][1]]
        bone = J[:, b] - J[:, a]
        carried = np.einsum("kab,b->ka", R[:, q], bone[ref])
        for k in range(n):
            R[k, i] = rotation_between(carried[k], bone[k]) @ R[k, q]
    return R
