"""Put a lost skeleton's trunk back on the body, and its left and right back on their sides.

Two failures no limb-level recovery repairs, because every limb is found
relative to the trunk (:mod:`~meshlab_filters.tracking.find_limbs_from_extremities`):

* the whole skeleton is off the body (a wrong frame shifted it, or a jump at 10
  frames per second moved the body farther than the prediction): the trunk is
  moved back by the shift of the surface's centroid from where the trunk puts it;
* left and right are exchanged (arms swapped, or the legs): the side of each
  pair of limbs is checked against the body's facing direction, which the feet
  give independently of which leg is called left (toes point forward).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 4.1 (the left/right
   convention of the initialisation, from the facing direction).
"""
from __future__ import annotations

import logging

import numpy as np

from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.model.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["centroid_offset", "reanchor_trunk", "correct_sides", "ARM_JOINTS", "LEG_JOINTS"]

ARM_JOINTS = ("shoulder", "elbow", "wrist", "hand_tip")
LEG_JOINTS = ("hip", "knee", "ankle", "toe")


def _centroid(vertices, vertex_areas) -> np.ndarray:
    w = np.asarray(vertex_areas, np.float64)
    return (np.asarray(vertices, np.float64) * w[:, None]).sum(0) / w.sum()


def centroid_offset(vertices, vertex_areas, skeleton: Skeleton) -> np.ndarray:
    """The surface's area centroid relative to the midpoint of pelvis and chest (the reference of :func:`reanchor_trunk`)."""
    return _centroid(vertices, vertex_areas) - 0.5 * (skeleton["pelvis"] + skeleton["chest"])


def reanchor_trunk(vertices, vertex_areas, skeleton: Skeleton, reference_offset, *,
                   max_gap: float = 0.08) -> tuple[Skeleton, float]:
    """Translate ``skeleton`` when its trunk is farther from the surface's centroid than on the reference frame.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    vertex_areas : (n,) ndarray of float64
    skeleton : Skeleton
        The frame's starting skeleton.
    reference_offset : (3,) ndarray
        :func:`centroid_offset` of the reference frame (its pose moves the centroid by a few per cent
        of the height: arms raised, a bend).
    max_gap : float
        Fraction of the body height the centroid may be off its reference place before the skeleton
        is moved.

    Returns
    -------
    skeleton : Skeleton
        Moved by the gap (all joints), or ``skeleton`` itself.
    gap : float
        The gap found, as a fraction of the body height.
    """
    h = skeleton.height()
    gap_vec = centroid_offset(vertices, vertex_areas, skeleton) - np.asarray(reference_offset, np.float64)
    gap = float(np.linalg.norm(gap_vec)) / h
    if gap <= max_gap:
        return skeleton, gap
    out = skeleton.copy()
    out.joints = out.joints + gap_vec
    log.debug("reanchor_trunk: skeleton moved by %.1f %% of the height onto the surface", 100 * gap)
    return out, gap


def _swap(skeleton: Skeleton, names) -> Skeleton:
    out = skeleton.copy()
    for n in names:
        a, b = JOINT_INDEX["l_" + n], JOINT_INDEX["r_" + n]
        out.joints[[a, b]] = skeleton.joints[[b, a]]
    return out


def correct_sides(skeleton: Skeleton, *, min_twist: float = 120.0, min_foot: float = 0.03,
                  min_cosine: float = 0.3) -> tuple[Skeleton, tuple[str, ...]]:
    """Exchange the left and right arms, or legs, that sit on the wrong side of the body.

    Only a skeleton whose shoulder line is turned from its hip line by more than ``min_twist``
    degrees about the spine (a spine twists by some 45 degrees; past 90 one pair is swapped: the
    ``twist`` signal of the confidence) is checked. The facing direction is the mean of the two feet's ankle -> toe directions across the spine
    (pelvis -> neck); left is ``up x facing`` (the convention of the initialisation). The arms are on
    the wrong side when the shoulder line points right, the legs when the hip line does.

    Parameters
    ----------
    skeleton : Skeleton
    min_twist : float
        Degrees between the shoulder and hip lines below which nothing is checked.
    min_foot : float
        Feet whose mean horizontal direction is shorter than this fraction of the body height (toes
        pointing down or turned apart) give no facing direction: nothing is changed.
    min_cosine : float
        A pair is exchanged only when its line points right by at least this cosine (a line nearly
        along the facing direction is left alone).

    Returns
    -------
    skeleton : Skeleton
    swapped : tuple of str
        ``"arms"`` and/or ``"legs"``.
    """
    h = skeleton.height()
    up = skeleton["neck"] - skeleton["pelvis"]
    up = up / np.linalg.norm(up)
    from meshlab_filters.tracking.confidence import torso_twist_degrees

    twist = torso_twist_degrees(skeleton)
    if twist is None or twist < min_twist:
        # shoulders and hips agree: either both are right or both are swapped (a body seen from behind
        # is turned, not mirrored); nothing to decide
        return skeleton, ()
    foot = 0.5 * ((skeleton["l_toe"] - skeleton["l_ankle"]) + (skeleton["r_toe"] - skeleton["r_ankle"]))
    foot = foot - (foot @ up) * up
    if np.linalg.norm(foot) < min_foot * h:
        return skeleton, ()
    left = np.cross(up, foot / np.linalg.norm(foot))
    out, swapped = skeleton, []
    for names, (a, b), what in ((ARM_JOINTS, ("l_shoulder", "r_shoulder"), "arms"),
                                (LEG_JOINTS, ("l_hip", "r_hip"), "legs")):
        line = skeleton[a] - skeleton[b]
        if line @ left < -min_cosine * np.linalg.norm(line):
            out = _swap(out, names)
            swapped.append(what)
    if swapped:
        log.debug("correct_sides: exchanged left and right %s", " and ".join(swapped))
    return out, tuple(swapped)
