"""Keep the tracked skeleton inside the body: limbs that leave the surface are placed again, tips pulled in.

A joint of a body lies inside its surface. When the recursion or a wrong label
drags a limb off its segment (an arm swung out into the air during a spin, a
forearm folded outward while the hand rests on the chest), the limb's bones
leave the surface: the skeleton then explains no surface there, which
:func:`~meshlab_filters.tracking.find_limbs_from_extremities.explained_distance`
alone does not see. :func:`keep_limbs_inside` measures, per limb, how far its
bone samples are outside the closed surface and, for a limb that is out by
more than a tolerance, tries the limb as other skeletons of the frame place it
(the frame's start, the previous frame's pose carried by the limb's root, the
limb re-extracted from its extremity), keeping the one that is inside and
explains the surface near it best. :func:`pull_tips_inside` then moves each tip
joint (top of the head, hand tips, toes) that is still outside back along its
bone onto the surface: a tip is the end of a protrusion, never beyond it.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, chapter 4 (the skeleton runs
   inside the mesh; its joints are placed from the surface around them).
.. [2] A. Jacobson, L. Kavan, O. Sorkine-Hornung, "Robust inside-outside
   segmentation using generalized winding numbers", SIGGRAPH 2013.
"""
from __future__ import annotations

import logging

import numpy as np

from meshlab_filters.errors import InvalidParameterError, InvalidSkeletonError
from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.topology import MeshTopology
from meshlab_filters.model.validation import validate_mesh
from meshlab_filters.tracking.find_limbs_from_extremities import LIMB_CHAINS, explained_distance

log = logging.getLogger(__name__)

__all__ = ["TIP_JOINTS", "limb_outside_depth", "keep_limbs_inside", "pull_tips_inside", "turned_with_trunk",
           "segment_crossings"]

#: The tip joint of each chain and the joint its bone starts at.
TIP_JOINTS: dict[str, str] = {"head_top": "neck", "l_hand_tip": "l_wrist", "r_hand_tip": "r_wrist",
                              "l_toe": "l_ankle", "r_toe": "r_ankle"}
_T = np.array([0.25, 0.5, 0.75, 1.0])
_ARMS_AND_LEGS = ("l_arm", "r_arm", "l_leg", "r_leg")


def _chain_samples(points_of_chain: np.ndarray) -> np.ndarray:
    """Points along a chain's bones (the root excluded, every joint after it included): (4 (k - 1), 3)."""
    a, b = points_of_chain[:-1], points_of_chain[1:]
    return (a[:, None, :] + _T[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)


def _outside_depth(points, vertices, faces, topology: MeshTopology, *, min_depth: float = 0.0) -> np.ndarray:
    """Distance of each point to the nearest vertex when it is outside the closed surface, 0 inside.

    Points within ``min_depth`` of a vertex get 0 without the inside test (the winding number near the
    surface costs O(m) per point): callers that only compare depths above ``min_depth`` lose nothing.
    """
    from meshlab_filters.segmentation._kernels import cached_kdtree
    from meshlab_filters.tracking.confidence import inside_surface

    points = np.asarray(points, np.float64).reshape(-1, 3)
    depth = np.zeros(len(points))
    if not len(points):
        return depth
    d = cached_kdtree(vertices, cache=topology.cache).query(points)[0]
    far = np.flatnonzero(d > min_depth)
    if len(far):
        out = far[~inside_surface(points[far], vertices, faces, topology)]
        depth[out] = d[out]
    return depth


def _checked(vertices, faces, skeleton, limbs=()) -> tuple[np.ndarray, np.ndarray]:
    """The validated mesh arrays; a skeleton that is not one and unknown limbs are refused."""
    if not isinstance(skeleton, Skeleton):
        raise InvalidSkeletonError(f"expected a Skeleton, got {type(skeleton).__name__}")
    unknown = [x for x in limbs if x not in LIMB_CHAINS]
    if unknown:
        raise InvalidParameterError(f"limbs: expected names among {', '.join(LIMB_CHAINS)}, got {unknown}")
    return validate_mesh(vertices, faces)


def _check_tolerance(name: str, value: float) -> float:
    if not (np.isfinite(value) and value >= 0):
        raise InvalidParameterError(f"{name} must be a finite fraction of the body height >= 0, got {value!r}")
    return float(value)


def limb_outside_depth(vertices, faces, skeleton: Skeleton, topology: MeshTopology, *,
                       limbs=_ARMS_AND_LEGS, min_depth: float = 0.0) -> dict[str, float]:
    """How far each limb's bones leave the surface, as a fraction of the body height.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
        A closed, outward-oriented surface.
    skeleton : Skeleton
    topology : MeshTopology
        Of the same mesh.
    limbs : sequence of str
        Keys of :data:`~meshlab_filters.tracking.find_limbs_from_extremities.LIMB_CHAINS`.
    min_depth : float
        Depths up to this fraction of the body height are reported as 0 (not tested: cheaper).

    Returns
    -------
    dict of str to float
        Per limb, the largest distance from a point of its bones (the joints after the root and the points
        at 1/4, 1/2, 3/4 of each bone) to the nearest vertex, over the points outside the surface; 0 when
        the limb is inside.
    """
    v, faces = _checked(vertices, faces, skeleton, limbs)
    chunks = [_chain_samples(np.array([skeleton[j] for j in LIMB_CHAINS[name]])) for name in limbs]
    h = skeleton.height()
    depth = _outside_depth(np.concatenate(chunks), v, faces, topology, min_depth=min_depth * h) / h
    out, k = {}, 0
    for name, c in zip(limbs, chunks):
        out[name] = float(depth[k:k + len(c)].max()) if len(c) else 0.0
        k += len(c)
    return out


def keep_limbs_inside(vertices, faces, skeleton: Skeleton, candidates, topology: MeshTopology, *,
                      tolerance: float = 0.02, limbs=_ARMS_AND_LEGS, max_samples: int = 3000) -> tuple[Skeleton, dict[str, float]]:
    """Place again each limb whose bones leave the surface, as one of ``candidates`` places it.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
        A closed, outward-oriented surface.
    skeleton : Skeleton
        The frame's tracked skeleton.
    candidates : sequence of Skeleton or callable
        Other placements of the limbs (the frame's start, the previous frame's skeleton, the limbs found
        from the extremities); a limb is taken from a candidate relative to its root joint, i.e. carried
        to where ``skeleton`` has the root. A callable is called (with no argument) only when some limb is
        out, and returns more candidates (for the costly ones).
    topology : MeshTopology
        Of the same mesh.
    tolerance : float
        A limb is placed again when a point of its bones is farther outside the surface than this
        fraction of the body height (reconstruction noise and thin fingers leave a tip a little out).
    limbs : sequence of str
    max_samples : int
        Surface vertices sampled for the explained distance.

    Returns
    -------
    skeleton : Skeleton
        ``skeleton`` with the limbs placed again (the same object when none was).
    moved : dict of str to float
        Per limb placed again, how far it was outside (fraction of the height).

    Notes
    -----
    Among the placements whose bones are within ``tolerance`` of the surface, the one whose bones explain
    the surface near the limb best (capped mean vertex-to-nearest-bone distance) is kept; when none is
    inside, the least outside one is kept if it is out by less than the tracked one.
    """
    tolerance = _check_tolerance("tolerance", tolerance)
    v, faces = _checked(vertices, faces, skeleton, limbs)
    depth = limb_outside_depth(v, faces, skeleton, topology, limbs=limbs, min_depth=tolerance)
    out_limbs = [name for name in limbs if depth[name] > tolerance]
    if not out_limbs:
        return skeleton, {}
    cands = []
    for c in candidates:
        cands.extend(c() if callable(c) else [c])
    h = skeleton.height()
    sample = v[np.linspace(0, len(v) - 1, min(len(v), max_samples)).astype(np.int64)]
    result, moved = skeleton, {}
    for name in out_limbs:
        chain = LIMB_CHAINS[name]
        root = skeleton[chain[0]]
        placements = []
        for c in cands:
            if c is None:
                continue
            p = np.array([c[j] for j in chain]) - c[chain[0]] + root
            placements.append(p)
        if not placements:
            continue
        chunks = [_chain_samples(p) for p in placements]
        d = _outside_depth(np.concatenate(chunks), v, faces, topology, min_depth=tolerance * h) / h
        worst = d.reshape(len(placements), -1).max(axis=1)
        inside = np.flatnonzero(worst <= tolerance)
        if len(inside):
            own = np.array([skeleton[j] for j in chain])
            near = np.zeros(len(sample), bool)
            for p in [own] + [placements[i] for i in inside]:
                near |= _near_points(sample, p, 0.15 * h)
            region = sample[near] if near.any() else sample
            scores = []
            for i in inside:
                trial = result.copy()
                for j, q in zip(chain[1:], placements[i][1:]):
                    trial.joints[JOINT_INDEX[j]] = q
                scores.append(explained_distance(region, trial, cap=0.1 * h))
            best = int(inside[int(np.argmin(scores))])
        else:
            best = int(np.argmin(worst))
            if worst[best] >= depth[name]:
                continue
        if result is skeleton:
            result = skeleton.copy()
        for j, q in zip(chain[1:], placements[best][1:]):
            result.joints[JOINT_INDEX[j]] = q
        moved[name] = round(depth[name], 4)
    if moved:
        log.debug("keep_limbs_inside: %s placed again (outside the surface by %s of the height)",
                  ", ".join(moved), ", ".join(f"{x:.3f}" for x in moved.values()))
    return result, moved


_TRUNK_JOINTS = ("pelvis", "chest", "neck", "l_shoulder", "r_shoulder", "l_hip", "r_hip")


def turned_with_trunk(previous: Skeleton, current: Skeleton) -> Skeleton:
    """``previous``'s limbs and head turned as the trunk turned from ``previous`` to ``current``.

    The rotation is the least-squares one (Kabsch) of the trunk's joints about the pelvis; each limb is
    then carried to ``current``'s root joint. A candidate for :func:`keep_limbs_inside` when the body turns
    fast (a pirouette turns the trunk by tens of degrees between frames at 10 fps).

    Parameters
    ----------
    previous, current : Skeleton

    Returns
    -------
    Skeleton
        ``current``'s trunk with ``previous``'s limbs, turned.
    """
    from meshlab_filters.model.geometry import best_rotation

    idx = [JOINT_INDEX[j] for j in _TRUNK_JOINTS]
    R = best_rotation(previous.joints[idx] - previous["pelvis"], current.joints[idx] - current["pelvis"])
    out = current.copy()
    for chain in LIMB_CHAINS.values():
        root = chain[0]
        for j in chain[1:]:
            out.joints[JOINT_INDEX[j]] = current[root] + R @ (previous[j] - previous[root])
    return out


def _near_points(points, chain_points, radius: float) -> np.ndarray:
    """Points within ``radius`` of the bones joining ``chain_points`` (as ``_near_chain`` for a skeleton's chain)."""
    from meshlab_filters.model.geometry import point_segment_distances

    return (point_segment_distances(points, chain_points[:-1], chain_points[1:]) <= radius).any(axis=1)


def segment_crossings(start, end, vertices, faces) -> np.ndarray:
    """Where the segment ``start -> end`` crosses the mesh's triangles, as sorted fractions of its length.

    Moller-Trumbore on the triangles whose bounding boxes meet the segment's.

    Parameters
    ----------
    start, end : (3,) array_like of float
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64

    Returns
    -------
    (k,) ndarray of float64
        In (0, 1), ascending. From a point inside a closed surface, an odd count means ``end`` is outside.

    References
    ----------
    .. [1] T. Moller, B. Trumbore, "Fast, minimum storage ray-triangle intersection", Journal of
       Graphics Tools 2(1), 1997.
    """
    return _crossings(start, end, _Triangles(vertices, faces))


class _Triangles:
    """A mesh's triangles and their bounding boxes, for several :func:`segment_crossings`."""

    def __init__(self, vertices, faces):
        self.tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]       # (m, 3, 3)
        self.lo, self.hi = self.tri.min(axis=1), self.tri.max(axis=1)


def _crossings(start, end, mesh: _Triangles) -> np.ndarray:
    a, b = np.asarray(start, np.float64), np.asarray(end, np.float64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    near = ((mesh.lo[:, 0] <= hi[0]) & (mesh.hi[:, 0] >= lo[0]) & (mesh.lo[:, 1] <= hi[1]) & (mesh.hi[:, 1] >= lo[1])
            & (mesh.lo[:, 2] <= hi[2]) & (mesh.hi[:, 2] >= lo[2]))
    tri = mesh.tri[near]
    if not len(tri):
        return np.zeros(0)
    d = b - a
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.zeros_like(det)
    inv[ok] = 1.0 / det[ok]
    sv = a - v0
    u = np.einsum("ij,ij->i", sv, p) * inv
    q = np.cross(sv, e1)
    w = (q @ d) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0) & (t < 1)
    return np.sort(t[hit])


def pull_tips_inside(vertices, faces, skeleton: Skeleton) -> tuple[Skeleton, tuple[str, ...]]:
    """Move each tip joint that is outside the surface back along its bone to the surface.

    A tip whose bone starts inside the surface is outside when the bone crosses the surface an odd number
    of times (:func:`segment_crossings`); it is then put just inside the last crossing, so that it stays on
    its bone, as far out as the surface allows.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
        A closed, outward-oriented surface.
    skeleton : Skeleton

    Returns
    -------
    skeleton : Skeleton
        With the tips moved (the same object when none was); only the tips' bones get shorter.
    moved : tuple of str
        The tips moved (keys of :data:`TIP_JOINTS`), those whose bone starts inside the surface.
    """
    v, faces = _checked(vertices, faces, skeleton)
    mesh = _Triangles(v, faces)
    tips = list(TIP_JOINTS)
    starts = np.array([skeleton[TIP_JOINTS[t]] for t in tips])
    # inside: an odd number of crossings on a ray out of the bounding box (cheaper than the winding number
    # near the surface; along an axis, the ray's bounding box holds few triangles)
    far = np.array([2.0 * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))), 0.0, 0.0])
    out, moved = skeleton, []
    for k, tip in enumerate(tips):
        if len(_crossings(starts[k], starts[k] + far, mesh)) % 2 == 0:
            continue
        t = _crossings(starts[k], skeleton[tip], mesh)
        if len(t) % 2 == 0:
            continue
        if out is skeleton:
            out = skeleton.copy()
        out.joints[JOINT_INDEX[tip]] = starts[k] + (t[-1] - 1e-3) * (skeleton[tip] - starts[k])
        moved.append(tip)
    if moved:
        log.debug("pull_tips_inside: %s moved onto the surface", ", ".join(moved))
    return out, tuple(moved)
