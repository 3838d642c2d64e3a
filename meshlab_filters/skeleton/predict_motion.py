"""Motion predictors: the starting skeleton of the next frame (thesis section 4.1).

Three predictors, as in the thesis: no motion (the previous pose), linear
extrapolation from the last two poses, and the cubic Bézier estimator of
eq. 4.1 with the last four poses as control points ``p0..p3``, evaluated one
step past the end of the curve.

With four equally spaced poses as control points of ``f(t)`` on
``t in [0, 1]``, a step between poses is ``1/3`` in ``t``; the next pose is
``f(4/3) = (-p0 + 12 p1 - 48 p2 + 64 p3) / 27``, which is exact for poses
moving at constant velocity and keeps the end tangent ``f'(1) = 3 (p3 - p2)``.
Predicted joints are projected back onto the subject's bone lengths.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 4.1, eq. 4.1.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.skeleton import Skeleton

PREDICTORS = ("previous", "linear", "bezier")


def bezier(control_points, t) -> np.ndarray:
    """Cubic Bézier curve of eq. 4.1 at parameter ``t``.

    Parameters
    ----------
    control_points : (4, ...) array_like of float
        ``p0, p1, p2, p3`` (any trailing shape, e.g. ``(4, 20, 3)`` joints).
    t : float

    Returns
    -------
    ndarray
        ``(1 - 3t + 3t² - t³) p0 + (3t - 6t² + 3t³) p1 + (3t² - 3t³) p2 + t³ p3``.
    """
    p = np.asarray(control_points, np.float64)
    if p.shape[0] != 4:
        raise InvalidParameterError(f"expected 4 control points, got {p.shape[0]}")
    c = np.array([1 - 3 * t + 3 * t ** 2 - t ** 3, 3 * t - 6 * t ** 2 + 3 * t ** 3, 3 * t ** 2 - 3 * t ** 3, t ** 3])
    return np.tensordot(c, p, axes=1)


def predict_joints(history, *, method: str = "bezier") -> np.ndarray:
    """Predict the next ``(20, 3)`` joints from past joint arrays (oldest first).

    Falls back to ``linear`` with fewer than 4 poses and to ``previous`` with one.
    """
    if method not in PREDICTORS:
        raise InvalidParameterError(f"unknown motion predictor {method!r}; expected one of {', '.join(PREDICTORS)}")
    h = [np.asarray(j, np.float64) for j in history]
    if not h:
        raise InvalidParameterError("expected at least one past pose to predict from, got none")
    if method == "bezier" and len(h) >= 4:
        return bezier(np.stack(h[-4:]), 4.0 / 3.0)
    if method in ("bezier", "linear") and len(h) >= 2:
        return 2.0 * h[-1] - h[-2]
    return h[-1].copy()


def predict_skeleton(history, *, method: str = "bezier", lengths: dict | None = None) -> Skeleton:
    """Predict the next frame's :class:`Skeleton` from past skeletons (oldest first).

    Parameters
    ----------
    history : sequence of Skeleton
    method : {"previous", "linear", "bezier"}
    lengths : dict, optional
        Subject's bone lengths to project the prediction onto (default: the
        last skeleton's); the two flexible interior bones keep their predicted length.

    Returns
    -------
    Skeleton
        Markers, rotations and extra keys of the last skeleton are carried over.

    References
    ----------
    .. [1] Lee 2008, eq. 4.1.
    """
    history = list(history)
    if not history or not all(isinstance(s, Skeleton) for s in history):
        raise TypeError("expected a non-empty sequence of Skeleton objects")
    joints = predict_joints([s.joints for s in history], method=method)
    last = history[-1]
    pred = Skeleton(joints, dict(last.markers), dict(last.rotations), dict(last.extra))
    return pred.with_bone_lengths(lengths if lengths is not None else last.bone_lengths())


__all__ = ["PREDICTORS", "bezier", "predict_joints", "predict_skeleton"]
