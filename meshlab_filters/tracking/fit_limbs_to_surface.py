"""Put each limb bone where a tube of its own radius around it lies on the surface.

A limb touching the body (a hand on the chest, a forearm along the belly, a
hand between the knees) has no extremity of its own
(:mod:`~meshlab_filters.tracking.find_limbs_from_extremities` finds nothing)
and its surface is fused with the body's, so the segmentation cannot be trusted
to say which surface is the limb's. The surface itself still can: a bone is
right when the tube of the limb's radius around it (measured on the reference
frame) lies on the surface all around, wrong when the tube is buried in the
trunk or hangs in the air. For each limb bone in turn, from the shoulder or hip
down, the direction is searched over the sphere, the prediction preferred, and a
better one replaces it only when the tube fits clearly better.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 4.2.3 and 4.3 (fused
   regions, skeleton realignment).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from meshlab_filters.model.body_model import JOINT_INDEX, PART_IDS
from meshlab_filters.model.geometry import point_segment_distance
from meshlab_filters.model.skeleton import Skeleton

log = logging.getLogger(__name__)

__all__ = ["LIMB_BONES", "TubeRadii", "tube_radii", "tube_score", "fit_limbs_to_surface"]

#: (part, parent joint, child joint, joints moved with the child), from the trunk outwards.
LIMB_BONES = (
    ("l_upper_arm", "l_shoulder", "l_elbow", ("l_wrist", "l_hand_tip")),
    ("l_lower_arm", "l_elbow", "l_wrist", ("l_hand_tip",)),
    ("r_upper_arm", "r_shoulder", "r_elbow", ("r_wrist", "r_hand_tip")),
    ("r_lower_arm", "r_elbow", "r_wrist", ("r_hand_tip",)),
    ("l_upper_leg", "l_hip", "l_knee", ("l_ankle", "l_toe")),
    ("l_lower_leg", "l_knee", "l_ankle", ("l_toe",)),
    ("r_upper_leg", "r_hip", "r_knee", ("r_ankle", "r_toe")),
    ("r_lower_leg", "r_knee", "r_ankle", ("r_toe",)),
)

_T = (0.3, 0.5, 0.7)
_N_AROUND = 8


@dataclass(frozen=True)
class TubeRadii:
    """Radius of each limb bone's tube (median distance of its segment to the bone), in mesh units."""

    radii: dict

    def __repr__(self) -> str:
        return "<TubeRadii " + ", ".join(f"{p} {r:.3g}" for p, r in self.radii.items()) + ">"


def tube_radii(vertices, labels, skeleton: Skeleton) -> TubeRadii:
    """Measure the tube radius of every limb bone on a frame whose skeleton and labels are right.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    labels : (n,) ndarray of int
        Part ids of the frame.
    skeleton : Skeleton

    Returns
    -------
    TubeRadii
        Parts with no vertex are absent.
    """
    v = np.asarray(vertices, np.float64)
    lab = np.asarray(labels)
    out = {}
    for part, a, b, _ in LIMB_BONES:
        sel = lab == PART_IDS[part]
        if sel.sum() < 10:
            continue
        out[part] = float(np.median(point_segment_distance(v[sel], skeleton[a], skeleton[b])))
    return TubeRadii(out)


def _frames(u):
    """Two unit vectors normal to each row of ``u`` (k, 3)."""
    ref = np.where(np.abs(u[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(u, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    return e1, e2


def tube_score(tree, origin, directions, length: float, radius: float) -> np.ndarray:
    """Mean distance from the surface of a tube around each candidate bone, over the tube's radius.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Of the frame's vertices.
    origin : (3,) ndarray
        The bone's parent joint.
    directions : (k, 3) ndarray
        Unit directions of the candidate bones.
    length, radius : float
        The bone's length and its tube's radius.

    Returns
    -------
    (k,) ndarray
        0 when the tube lies on the surface; about 1 when it is buried one radius deep or hangs one
        radius off.
    """
    u = np.asarray(directions, np.float64)
    e1, e2 = _frames(u)
    ang = np.linspace(0, 2 * np.pi, _N_AROUND, endpoint=False)
    ring = np.cos(ang)[None, :, None] * e1[:, None, :] + np.sin(ang)[None, :, None] * e2[:, None, :]   # (k, a, 3)
    pts = (origin[None, None, None, :] + np.array(_T)[None, :, None, None] * length * u[:, None, None, :]
           + radius * ring[:, None, :, :])                                                             # (k, t, a, 3)
    d, _ = tree.query(pts.reshape(-1, 3))
    return d.reshape(len(u), -1).mean(axis=1) / radius


def _sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    return np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


def _rotation_between(a, b):
    from meshlab_filters.model.geometry import rotation_between

    return rotation_between(a, b)


def fit_limbs_to_surface(vertices, skeleton: Skeleton, radii: TubeRadii, *, tree=None, parts=None,
                         n_directions: int = 96, prior_weight: float = 0.25, min_gain: float = 0.2,
                         max_score: float = 0.6) -> tuple[Skeleton, tuple[str, ...]]:
    """Turn each limb bone whose tube fits the surface clearly worse than another direction's.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    skeleton : Skeleton
        The starting skeleton (prediction); bone lengths are kept.
    radii : TubeRadii
        From :func:`tube_radii` on the reference frame.
    tree : scipy.spatial.cKDTree, optional
        Of ``vertices`` (built when omitted).
    parts : sequence of str, optional
        Limb parts to fit (default: all of :data:`LIMB_BONES`).
    n_directions : int
        Directions searched over the sphere (plus the current one).
    prior_weight : float
        Penalty per radian of turn from the current direction, in units of the score.
    min_gain : float
        A new direction must lower the score by at least this much (scores are in tube radii).
    max_score : float
        ... and reach a score at most this (a tube that fits nowhere well is left alone).

    Returns
    -------
    skeleton : Skeleton
    turned : tuple of str
        Parts whose bone was turned.
    """
    v = np.asarray(vertices, np.float64)
    if tree is None:
        from scipy.spatial import cKDTree

        tree = cKDTree(v)
    sphere = _sphere(n_directions)
    out = skeleton
    turned = []
    for part, a, b, moved in LIMB_BONES:
        if (parts is not None and part not in parts) or part not in radii.radii:
            continue
        o = out[a]
        cur = out[b] - o
        length = float(np.linalg.norm(cur))
        if length <= 0:
            continue
        u0 = cur / length
        cand = np.vstack([u0[None, :], sphere])
        score = tube_score(tree, o, cand, length, radii.radii[part])
        turn = np.arccos(np.clip(cand @ u0, -1.0, 1.0))
        total = score + prior_weight * turn
        k = int(np.argmin(total))
        if k == 0 or score[k] > max_score or score[0] - score[k] < min_gain:
            continue
        R = _rotation_between(u0, cand[k])
        if out is skeleton:
            out = skeleton.copy()
        for j in (b,) + tuple(moved):
            out.joints[JOINT_INDEX[j]] = o + R @ (out[j] - o)
        turned.append(part)
    if turned:
        log.debug("fit_limbs_to_surface: turned %s", ", ".join(turned))
    return out, tuple(turned)
