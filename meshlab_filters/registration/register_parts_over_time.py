"""Part-wise, multi-temporal registration of a tracked sequence (thesis section 6.3).

Segmentation gives each body part's bone but not its rotation about that
bone. Here every part of frame ``n`` is registered (normal-weighted ICP on its
curvature features, :mod:`meshlab_filters.registration`) to the same part in
frames ``n+1 ... n+t``; each registration also serves, inverted, as the
registration of frame ``n+k`` to frame ``n``. Three markers are tracked per
part: the two joints of its main bone and a *virtual marker* fixed at frame 1.
The position of each marker in frame ``n`` is the weighted average of eq. 6.4
of its positions carried over from frames ``n-t ... n+t``::

    J_n = sum_{k=-t+1}^{t-1} J_{n+k} / 2^(|k|+1)  +  (J_{n-t} + J_{n+t}) / (2t)    (eq. 6.4)

with ``J_{n+k}`` mapped into frame ``n`` by the registration between the two
frames and the weights normalised over the frames that exist. The markers of
frame 1 are fixed; the positions of all other frames are the fixed point of
eq. 6.4 (the ``k = 0`` term being the current estimate), which is the solution
of a sparse linear system, solved directly rather than by sweeping. With
``t = 1`` this is the chain of consecutive registrations; larger windows add
the longer links that make a bad registration with the immediate neighbour
matter less. Each part's rotation relative to frame 1 is then the rotation of
the best rigid fit of its three frame-1 markers onto its three frame-``n``
markers.

That is ``method="thesis"``. The default, ``method="chain"`` (issue 17), starts
from the kinematic chain of the tracked joints
(:func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations`:
torso frames from the joint triads, each bone's swing, twist inherited down the
chain) and uses ICP only for what the chain cannot see: each limb part's twist
about its own bone (:func:`~meshlab_filters.registration.icp.register_twist`
on every pair of the window, accepted where
:func:`~meshlab_filters.registration.twist_fusion.twist_conditioning`, the fit and
the axis check allow; the elbow's hinge plane where the arm is bent), fused
with the chain's value over the window
(:func:`~meshlab_filters.registration.twist_fusion.fuse_twists`), and the head's
whole rotation (the method above on the head alone). Every part gets a rotation
in every frame; ``twist_from_chain`` and ``confidence`` say where the twist is
the chain's.

This module works on arrays only and does not import pymeshlab;
:func:`meshlab_filters.pipeline.register_folder.register_tracked_folder` reads
and writes a tracked output folder.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 6.1-6.3 (eq. 6.4) and
   chapter 7.
.. [2] P. J. Besl and N. D. McKay, "A method for registration of 3-D shapes",
   IEEE TPAMI 14(2), 1992.
.. [3] Issue 17 (the chain first, ICP for the twists and the head);
   :mod:`meshlab_filters.registration.twist_fusion` for the conditioning and the fusion.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, PART_IDS, PART_NAMES, PART_ORDER, PART_PARENT
from meshlab_filters.registration.curvature_features import (compute_vertex_normals, matched_feature_thresholds, smooth_vertex_normals,
                                 surface_curvature_feature)
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError, InvalidSkeletonError
from meshlab_filters.progress import progress_bar
from meshlab_filters.model.geometry import best_rigid_transform, rotation_angle_degrees, rotation_between
from meshlab_filters.registration.icp import register_icp, register_twist
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.validation import validate_per_vertex, validate_vertices
from meshlab_filters.registration.kinematic_rotations import TORSO_TRIADS, kinematic_rotations, smooth_rotations
from meshlab_filters.registration.options import LIMB_PARTS, TemporalRegistrationOptions
from meshlab_filters.registration.twist_fusion import fuse_twists, signed_twist_angle, twist_conditioning

log = logging.getLogger(__name__)

__all__ = ["TemporalRegistrationOptions", "temporal_weights", "TemporalRegistration", "register_parts_over_time",
           "default_virtual_marker", "REGISTRATION_KEY", "UNMEASURED_KEY", "TWIST_FROM_CHAIN_KEY",
           "ROTATION_CONFIDENCE_KEY", "UNCERTAIN_BELOW"]

#: Key of the skeleton JSON where the parameters of the registration are recorded.
REGISTRATION_KEY = "registration"
#: Key of the skeleton JSON listing the parts whose rotation could not be measured in that frame.
UNMEASURED_KEY = "unmeasured_rotations"
#: Parts with fewer vertices in a frame are not registered in that frame.
MIN_PART_VERTICES = 10
#: Kinematic parent of each part: its measured rotation step is the first start of the child's ICP.
PARENT_PART = {"head": "chest", "chest": "body", "body": None,
               "l_upper_arm": "chest", "l_lower_arm": "l_upper_arm", "l_hand": "l_lower_arm",
               "r_upper_arm": "chest", "r_lower_arm": "r_upper_arm", "r_hand": "r_lower_arm",
               "l_upper_leg": "body", "l_lower_leg": "l_upper_leg", "l_foot": "l_lower_leg",
               "r_upper_leg": "body", "r_lower_leg": "r_upper_leg", "r_foot": "r_lower_leg"}
#: Key of the skeleton JSON listing the parts whose twist about the bone is the kinematic chain's (method "chain").
TWIST_FROM_CHAIN_KEY = "twist_from_chain"
#: Key of the skeleton JSON with each part's rotation confidence in [0, 1] (method "chain"; the contract's
#: ``confidence`` key is the tracker's and stays as it is).
ROTATION_CONFIDENCE_KEY = "rotation_confidence"
#: A part whose rotation confidence is below this is *uncertain* in that frame (flagged in the outputs).
UNCERTAIN_BELOW = 0.5
#: Share of the confidence a limb part loses when its twist is entirely the chain's (its swing is still exact).
CHAIN_TWIST_DISCOUNT = 0.3
#: Features within this share of the bone length of the target part count towards a twist's fitness.
TWIST_FIT_DISTANCE = 0.05
#: ... or within this many vertex spacings of the target part (short bones: hands, feet).
TWIST_FIT_SPACINGS = 1.5
#: A hinge joint's parent part -> its child bone's far joint: the elbow and the knee bend about an axis fixed in
#: the upper arm (upper leg), so the plane of (upper bone, lower bone) shows the upper part's twist when bent.
#: Only the elbows: the knees are hinges too, but their tracked ankles are off sideways (legs segmented
#: together) and the knee plane made the legs' twist worse than the chain's on every benchmark sequence
#: (docs/benchmarks/kinematic_rotations.md).
HINGE_CHILD = {"l_upper_arm": "l_wrist", "r_upper_arm": "r_wrist"}
#: Hinge measurements need the joint bent by at least this much (degrees) in both frames.
MIN_HINGE_BEND = 25.0
#: Smallest standard error (degrees) given to one pairwise twist (the ICP's own estimate is optimistic).
MIN_TWIST_SIGMA = 1.5
#: Rounds of outlier-link rejection after eq. 6.4 is first solved.
MAX_REJECTION_ROUNDS = 10
#: A start other than the parent's step replaces it only when its eq. 6.3 disparity is this much lower.
START_TIE_TOLERANCE = 0.05
#: A registration whose part centroid lands farther than this (in part diameters) from the target's is failed.
MAX_CENTROID_MISS = 0.5


def temporal_weights(window: int) -> dict[int, float]:
    """Weights of eq. 6.4 for offsets ``k = -t ... t`` (not normalised).

    ``1 / 2^(|k|+1)`` for ``|k| < t`` and ``1 / (2t)`` at ``|k| = t``.
    """
    t = _check_window(window)
    w = {k: 1.0 / 2 ** (abs(k) + 1) for k in range(-t + 1, t)}
    w[-t] = w[t] = 1.0 / (2 * t)
    return w


def _check_window(window) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise InvalidParameterError(f"window: expected an integer >= 1 (frames on each side), got {window!r}")
    return int(window)


def default_virtual_marker(skeleton: Skeleton, part: str) -> np.ndarray:
    """The virtual marker of ``part`` at frame 1 when none is given.

    The thesis defines it "arbitrarily at frame 1". Here: the midpoint of the
    part's main bone, offset perpendicular to the bone by half the bone length,
    towards the coordinate axis least aligned with the bone (deterministic).
    """
    a, b = (skeleton[j] for j in MAIN_BONE[part])
    d = b - a
    length = float(np.linalg.norm(d))
    d = d / length
    e = np.eye(3)[int(np.argmin(np.abs(d)))]
    u = e - (e @ d) * d
    u /= np.linalg.norm(u)
    return (a + b) / 2.0 + 0.5 * length * u


@dataclass(eq=False)
class TemporalRegistration:
    """Per-frame markers and rotations of the registered parts.

    Attributes
    ----------
    markers : list of dict of str to (3, 3) ndarray
        Per frame, ``part -> rows (joint 1, joint 2, virtual marker)``.
    rotations : list of dict of str to (3, 3) ndarray
        Per frame, ``part -> rotation relative to frame 1``.
    window : int
        ``t`` of eq. 6.4.
    feature_percentile : float
        Curvature features used as ICP source (percent).
    pair_results : dict
        ``(part, n, m) -> RegistrationResult`` of the registration of frame
        ``n`` onto frame ``m`` (``m > n``).
    rejected_links : list of (part, n, m)
        Registrations left out of eq. 6.4 (see ``max_link_disagreement``;
        also registrations that failed: non-finite, or the part's centroid
        landing more than :data:`MAX_CENTROID_MISS` part diameters from the
        target part's).
    unmeasured : list of set of str
        Per frame, the parts whose rotation could not be measured (the part
        is missing or too small in that frame, or no chain of accepted
        registrations connects the frame to frame 1). They have no entry in
        ``markers`` or ``rotations`` for that frame: nothing is reported as
        if it were a measurement (``method="thesis"``; with ``"chain"`` every
        part gets a rotation and this stays empty, see ``twist_from_chain``).
    options : TemporalRegistrationOptions or None
        The options the registration ran with.
    method : str
        ``"chain"`` or ``"thesis"`` (:data:`~meshlab_filters.registration.options.METHODS`).
    twist_from_chain : list of set of str
        ``method="chain"``: per frame, the parts whose twist about their bone
        (for the head: whose rotation) is the kinematic chain's, not measured by
        ICP in that frame (no accepted twist link touches it, or the part is not
        registered by ICP at all). Their rotation is written all the same.
    confidence : list of dict of str to float
        ``method="chain"``: per frame, ``part -> [0, 1]``, how much the rotation
        is to be trusted: the tracker's confidence of the part (the skeleton's
        ``confidence``, 1 when absent) times 1 for the torso (the joint triads
        see its whole rotation) and, for every other part, ``1 - CHAIN_TWIST_DISCOUNT
        * (1 - c)`` with ``c`` the share of its twist that was measured
        (:class:`~meshlab_filters.registration.twist_fusion.TwistFusion`;
        head: 1 where the ICP measured it, else 0).
    twist_conditioning : dict of (str, int, int) to float
        ``method="chain"``: :func:`~meshlab_filters.registration.twist_fusion.twist_conditioning`
        of every pairwise twist registration ``(part, n, m)``.
    """

    markers: list
    rotations: list
    window: int
    feature_percentile: float
    pair_results: dict = field(default_factory=dict)
    rejected_links: list = field(default_factory=list)
    unmeasured: list = field(default_factory=list)
    options: TemporalRegistrationOptions | None = None
    method: str = "thesis"
    twist_from_chain: list = field(default_factory=list)
    confidence: list = field(default_factory=list)
    twist_conditioning: dict = field(default_factory=dict)

    def uncertain(self, frame: int, threshold: float | None = None) -> list[str]:
        """Parts whose rotation confidence in ``frame`` is below ``threshold`` (default :data:`UNCERTAIN_BELOW`)."""
        th = UNCERTAIN_BELOW if threshold is None else threshold
        conf = self.confidence[frame] if frame < len(self.confidence) else {}
        return [p for p in PART_NAMES if p in conf and conf[p] < th]

    @property
    def n_frames(self) -> int:
        return len(self.rotations)

    @property
    def parts(self) -> list[str]:
        return sorted({p for r in self.rotations for p in r}, key=PART_NAMES.index)

    def virtual_markers(self, frame: int) -> dict[str, np.ndarray]:
        """``part -> virtual marker (3,)`` of a frame (the contract's ``markers``)."""
        return {p: self.markers[frame][p][2].copy() for p in PART_NAMES if p in self.markers[frame]}

    def __repr__(self) -> str:
        res = list(self.pair_results.values())
        conv = sum(r.converged for r in res)
        it = np.mean([r.n_iterations for r in res]) if res else 0.0
        return (f"<TemporalRegistration {self.n_frames} frames, {len(self.parts)} parts, window t={self.window}, "
                f"features {self.feature_percentile:g}%, {len(res)} registrations ({conv} converged, "
                f"{it:.1f} iterations on average, {len(self.rejected_links)} rejected, "
                f"{sum(len(u) for u in self.unmeasured)} part-frames unmeasured"
                + (f", twist from the chain in {sum(len(u) for u in self.twist_from_chain)} part-frames"
                   if self.method == "chain" else "") + ")>")


def _predicted_transform(bone_n, bone_m, rotation_guess) -> np.ndarray:
    """Initial transform of a part from frame n to m: twist guess + bone swing + bone midpoint."""
    (a0, b0), (a1, b1) = bone_n, bone_m
    R = rotation_between(rotation_guess @ (b0 - a0), b1 - a1) @ rotation_guess
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (a1 + b1) / 2.0 - R @ ((a0 + b0) / 2.0)
    return T


def _inverse(T) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _solve_markers(n_frames: int, links: dict, weights: dict, first: np.ndarray, fallback: list) -> np.ndarray:
    """Fixed point of eq. 6.4 for one part: markers (n_frames, 3, 3) with frame 0 fixed.

    ``links[(n, m)] = T`` maps frame-n positions into frame m (both directions
    present). Only frames connected to frame 0 through the links are solved
    (a component without a fixed frame would make the system singular);
    the others get ``fallback[n]`` (a 4×4 pose from frame 0), which the
    caller reports as unmeasured.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    out = np.empty((n_frames, 3, 3))
    out[0] = first
    linked = _connected_to_first(n_frames, links)
    unknown = [n for n in range(1, n_frames) if n in linked]
    index = {n: i for i, n in enumerate(unknown)}
    for n in range(1, n_frames):
        if n not in index:
            T = fallback[n]
            out[n] = first @ T[:3, :3].T + T[:3, 3]
    if not unknown:
        return out
    rows, cols, vals = [], [], []
    rhs = np.zeros((3 * len(unknown), 3))  # columns: the three markers
    W = np.zeros(len(unknown))
    a_idx, b_idx = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    for (src, dst), T in links.items():
        if dst not in index or (src != 0 and src not in index):
            continue
        i = index[dst]
        w = weights[abs(src - dst)]
        W[i] += w
        R, t = T[:3, :3], T[:3, 3]
        rhs[3 * i:3 * i + 3] += w * t[:, None]
        if src in index:
            j = index[src]
            rows.append((3 * i + a_idx).ravel())
            cols.append((3 * j + b_idx).ravel())
            vals.append((-w * R).ravel())
        else:  # frame 0 (fixed)
            rhs[3 * i:3 * i + 3] += w * (R @ first.T)
    diag = np.arange(3 * len(unknown))
    rows.append(diag)
    cols.append(diag)
    vals.append(np.repeat(W, 3))
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    A = coo_matrix((vals, (rows, cols)), shape=(3 * len(unknown),) * 2).tocsc()
    X = spsolve(A, rhs)
    X = np.asarray(X).reshape(len(unknown), 3, 3)  # (frame, coordinate, marker)
    for n, i in index.items():
        out[n] = X[i].T
    return out


def _connected_to_first(n_frames: int, links: dict) -> set:
    """Frames reachable from frame 0 through the links (frame 0 included)."""
    seen, stack = {0}, [0]
    nbrs: dict = {}
    for (a, b) in links:
        nbrs.setdefault(a, []).append(b)
    while stack:
        for b in nbrs.get(stack.pop(), ()):
            if b not in seen:
                seen.add(b)
                stack.append(b)
    return seen


def _link_failed(res, src_points, dst_points) -> bool:
    """A registration that diverged or carried the part away from its target."""
    T = res.transformation
    if not np.isfinite(T).all():
        return True
    c_src = src_points.mean(axis=0) @ T[:3, :3].T + T[:3, 3]
    c_dst = dst_points.mean(axis=0)
    diameter = float(np.linalg.norm(dst_points.max(axis=0) - dst_points.min(axis=0)))
    return bool(np.linalg.norm(c_src - c_dst) > MAX_CENTROID_MISS * diameter)


def _link_disagreements(links: dict, M: np.ndarray) -> dict:
    """``(n, m) -> degrees`` between each link's rotation and the rotation of the markers' solution."""
    out = {}
    for (a, b), T in links.items():
        if a >= b:
            continue
        if not (np.isfinite(M[a]).all() and np.isfinite(M[b]).all()):
            out[(a, b)] = np.inf
            continue
        out[(a, b)] = rotation_angle_degrees(T[:3, :3] @ best_rigid_transform(M[a], M[b])[0].T)
    return out


def _worst_links(links: dict, M: np.ndarray, threshold: float) -> list:
    """Links ``(n, m)``, ``n < m``, whose rotation is farther than ``threshold`` degrees from the markers' solution.

    Largest disagreement first, at most one link per frame per round, so that
    one bad frame does not take its good neighbours' links with it.
    """
    bad = sorted(((d, ab) for ab, d in _link_disagreements(links, M).items() if d > threshold), reverse=True)
    out, used = [], set()
    for d, (a, b) in bad:
        if a in used or b in used:
            continue
        out.append((a, b))
        used.update((a, b))
    return out


def _curvatures(V, faces, normals, normal_smoothing, progress=False) -> list:
    return [surface_curvature_feature(v, f, vertex_normals=nm, normal_smoothing=normal_smoothing)
            for v, f, nm in progress_bar(list(zip(V, faces, normals)), desc="register: features", enabled=progress)]


def _lowest_per_part(C, L, percentile) -> list:
    """Per frame, the vertices whose eq. 6.1 value is in the lowest ``percentile`` % of their part (one threshold per part)."""
    thr = matched_feature_thresholds(C, L, percentile=percentile)
    keys = np.array(sorted(thr))
    vals = np.array([thr[k] for k in keys])
    return [c <= vals[np.searchsorted(keys, lab)] for c, lab in zip(C, L)]


def _part_order(parts) -> list:
    """Parents before children (so that a child can start from its parent's measured step)."""
    def depth(q):
        d = 0
        while PARENT_PART.get(q) is not None:
            q = PARENT_PART[q]
            d += 1
        return d
    return sorted(parts, key=lambda q: (depth(q), PART_NAMES.index(q)))


def _prepare(vertices, normals, labels, skeletons, faces, feature_masks, opts, progress):
    """Validated arrays of every frame: vertices, ICP normals, labels, feature and refinement masks, parts."""
    p = opts.feature_percentile
    normal_smoothing, objective_normal_smoothing = opts.normal_smoothing, opts.objective_normal_smoothing
    refinement_iterations, rp = opts.refinement_iterations, opts.refinement_percentile
    n_frames = len(skeletons)
    if n_frames < 1:
        raise InvalidMeshError("expected at least one frame, got none")
    if not (len(vertices) == len(labels) == n_frames and (normals is None or len(normals) == n_frames)):
        raise InvalidMeshError(f"expected one vertex array, label array, normal array and skeleton per frame, got "
                               f"{len(vertices)}, {len(labels)}, {None if normals is None else len(normals)} and {n_frames}")
    for i, s in enumerate(skeletons):
        if not isinstance(s, Skeleton):
            raise InvalidSkeletonError(f"frame {i}: expected a Skeleton, got {type(s).__name__}")
    V = [validate_vertices(v, name=f"frame {i}") for i, v in enumerate(vertices)]
    L = [np.asarray(validate_per_vertex(lab, len(v), what="part labels", name=f"frame {i}")).astype(np.int64)
         for i, (v, lab) in enumerate(zip(V, labels))]
    if normals is None or any(nm is None for nm in normals):
        if faces is None:
            raise InvalidMeshError("normals not given: expected faces to compute vertex normals from")
        N = [compute_vertex_normals(v, f) if (normals is None or normals[i] is None) else
             np.asarray(validate_per_vertex(normals[i], len(v), what="vertex normals", columns=3, name=f"frame {i}"), float)
             for i, (v, f) in enumerate(zip(V, faces))]
    else:
        N = [np.asarray(validate_per_vertex(nm, len(v), what="vertex normals", columns=3, name=f"frame {i}"), float)
             for i, (v, nm) in enumerate(zip(V, normals))]
    NF = N  # normals of eq. 6.1
    if objective_normal_smoothing:
        if faces is None:
            raise InvalidMeshError(f"objective_normal_smoothing={objective_normal_smoothing} needs faces, got None "
                                   f"(set objective_normal_smoothing=0 without faces)")
        N = [smooth_vertex_normals(v, f, nm, iterations=int(objective_normal_smoothing))
             for v, f, nm in progress_bar(list(zip(V, faces, NF)), desc="register: normals", enabled=progress)]
    C = None  # eq. 6.1 per frame, computed when needed
    if feature_masks is not None:
        F = [np.asarray(validate_per_vertex(m, len(v), what="feature mask", name=f"frame {i}")).astype(bool)
             for i, (v, m) in enumerate(zip(V, feature_masks))]
    elif p >= 100:
        F = [np.ones(len(v), bool) for v in V]
    else:
        if faces is None:
            raise InvalidMeshError(f"feature_percentile={p:g} needs faces to compute the curvature features (eq. 6.1), "
                                   f"got None")
        C = _curvatures(V, faces, NF, normal_smoothing, progress)
        F = _lowest_per_part(C, L, p)
    # the source of the refinement updates: the lowest refinement_percentile % of eq. 6.1, or all vertices
    if not refinement_iterations or rp >= 100:
        FR = None  # all vertices of the part
    else:
        if faces is None:
            raise InvalidMeshError(f"refinement_percentile={rp:g} needs faces to compute eq. 6.1, got None "
                                   f"(set refinement_percentile=100 or refinement_iterations=0 without faces)")
        if C is None:
            C = _curvatures(V, faces, NF, normal_smoothing, progress)
        FR = _lowest_per_part(C, L, rp)
    if opts.parts is None:
        present = set(np.unique(L[0]).tolist())
        parts = [q for q in PART_NAMES if PART_IDS[q] in present]
    else:
        parts = list(opts.parts)
    return V, N, L, F, FR, parts


def _register_parts_icp(V, N, L, F, FR, skeletons, opts, parts, pairs, parent_rotations=None):
    """The multi-temporal ICP of thesis 6.3 on ``parts``: markers, rotations, pair results, rejected links, unmeasured.

    ``parent_rotations`` (per frame, part -> rotation relative to frame 1), when given, are the parents'
    rotations the first ICP start of a part is taken from (default: those measured here).
    """
    t, criteria = opts.window, opts.criteria
    error, update, normal_scale = opts.error, opts.update, opts.normal_scale
    refinement_iterations = opts.refinement_iterations
    max_link_disagreement, keep_skeleton_joints = opts.max_link_disagreement, opts.keep_skeleton_joints
    twist_parts = set(opts.twist_only_parts)
    n_frames = len(skeletons)
    weights = {abs(k): w for k, w in temporal_weights(t).items()}
    markers = [dict() for _ in range(n_frames)]
    rotations = [dict() for _ in range(n_frames)]
    pair_results: dict = {}
    rejected: list = []
    unmeasured = [set() for _ in range(n_frames)]
    for part in _part_order(parts):
        pid = PART_IDS[part]
        ja, jb = MAIN_BONE[part]
        bones = [(s[ja].copy(), s[jb].copy()) for s in skeletons]
        idx = [np.flatnonzero(lab == pid) for lab in L]
        ok = [len(i) >= MIN_PART_VERTICES for i in idx]
        src = [i[F[f][i]] if len(i[F[f][i]]) >= 3 else i for f, i in enumerate(idx)]
        fine = idx if FR is None else [i[FR[f][i]] if len(i[FR[f][i]]) >= len(s) else i
                                       for f, (i, s) in enumerate(zip(idx, src))]
        parent = PARENT_PART.get(part)
        parent_R = parent_rotations if parent_rotations is not None else (rotations if parent in parts else None)
        links: dict = {}

        def icp(n, m, init):
            s_i, d_i = src[n], idx[m]
            refine = {} if not refinement_iterations or len(s_i) >= len(fine[n]) else dict(
                refinement_points=V[n][fine[n]], refinement_normals=N[n][fine[n]],
                refinement_iterations=int(refinement_iterations))
            if part in twist_parts:
                # the bone from the skeleton (swing and position), the twist guess from init; solve the twist only
                a1, b1 = bones[m]
                res = register_twist(V[n][s_i], N[n][s_i], V[m][d_i], N[m][d_i], axis_point=(a1 + b1) / 2.0,
                                     axis_direction=b1 - a1, init=_predicted_transform(bones[n], bones[m], init[:3, :3]),
                                     criteria=criteria, **refine)
            else:
                res = register_icp(V[n][s_i], N[n][s_i], V[m][d_i], N[m][d_i], init=init, error=error,
                                   criteria=criteria, normal_scale=normal_scale, update=update, **refine)
            return res, _link_failed(res, V[n][idx[n]], V[m][d_i])

        # consecutive links first, then longer links chained from them
        step_R = np.eye(3)
        for k in range(1, t + 1):
            for n in range(n_frames - k):
                pairs.update(1)
                m = n + k
                if m >= n_frames or not (ok[n] and ok[m]):
                    continue
                parent_step = None
                if parent_R is not None and parent in parent_R[n] and parent in parent_R[m]:
                    parent_step = parent_R[m][parent] @ parent_R[n][parent].T
                if k == 1:
                    # starts: the parent's measured step (first choice), constant twist velocity, bone swing only
                    starts = []
                    for R0 in (parent_step, step_R, np.eye(3)):
                        if R0 is None:
                            continue
                        T0 = _predicted_transform(bones[n], bones[m], R0)
                        if all(rotation_angle_degrees(T0[:3, :3] @ S0[:3, :3].T) > 1e-6 for S0 in starts):
                            starts.append(T0)
                    best = None
                    for T0 in starts:
                        res, failed = icp(n, m, T0)
                        if failed:
                            continue
                        if best is None or res.error < (1.0 - START_TIE_TOLERANCE) * best.error:
                            best = res
                    if best is None:
                        rejected.append((part, n, m))
                        pair_results[(part, n, m)] = res
                        log.debug("%s: link %d -> %d failed from every start", part, n, m)
                        continue
                    res = best
                    step_R = res.transformation[:3, :3]
                else:
                    chain = [links.get((x, x + 1)) for x in range(n, m)]
                    init_from_chain = not any(c is None for c in chain)
                    if init_from_chain:
                        init = np.eye(4)
                        for c in chain:
                            init = c @ init
                    else:
                        init = _predicted_transform(bones[n], bones[m], np.eye(3) if parent_step is None else parent_step)
                    res, failed = icp(n, m, init)
                    disagreement = rotation_angle_degrees(res.rotation @ init[:3, :3].T) if not failed else np.inf
                    if init_from_chain and (failed or (max_link_disagreement is not None and
                                                       disagreement > max_link_disagreement)):
                        # the chain may run through one failed consecutive link: try the prediction too
                        pred = _predicted_transform(bones[n], bones[m], np.eye(3) if parent_step is None else parent_step)
                        alt, alt_failed = icp(n, m, pred)
                        if not alt_failed and (failed or alt.error < (1.0 - START_TIE_TOLERANCE) * res.error):
                            res, failed, disagreement = alt, False, 0.0
                    if failed:
                        rejected.append((part, n, m))
                        log.debug("%s: link %d -> %d failed", part, n, m)
                        pair_results[(part, n, m)] = res
                        continue
                pair_results[(part, n, m)] = res
                links[(n, m)] = res.transformation
                links[(m, n)] = _inverse(res.transformation)
        s0 = skeletons[0]
        virtual = np.asarray(s0.markers[part], float) if part in s0.markers else default_virtual_marker(s0, part)
        first = np.stack([bones[0][0], bones[0][1], virtual])
        measured = _connected_to_first(n_frames, links) if ok[0] else set()
        # frames not connected to frame 1 are not measured: no markers, no rotation
        fallback = [np.eye(4)] * n_frames
        M = _solve_markers(n_frames, links, weights, first, fallback) if ok[0] else None
        if M is not None and max_link_disagreement is not None:
            # outlier links: the link that disagrees most with the solution of all the others is dropped
            # (at most one per frame and round), and eq. 6.4 solved again
            for _ in range(MAX_REJECTION_ROUNDS):
                worst = _worst_links(links, M, max_link_disagreement)
                if not worst:
                    break
                for (a, b) in worst:
                    links.pop((a, b), None)
                    links.pop((b, a), None)
                    rejected.append((part, a, b))
                M = _solve_markers(n_frames, links, weights, first, fallback)
            measured = _connected_to_first(n_frames, links)
        for f in range(n_frames):
            if f not in measured or not np.isfinite(M[f]).all():
                unmeasured[f].add(part)
                continue
            if keep_skeleton_joints:
                M[f][0], M[f][1] = bones[f]
            markers[f][part] = M[f]
            rotations[f][part] = best_rigid_transform(first, M[f])[0]
        if any(part in u for u in unmeasured):
            log.info("%s: rotation not measured in %d of %d frames", part, sum(part in u for u in unmeasured), n_frames)
    return markers, rotations, pair_results, rejected, unmeasured


def register_parts_over_time(vertices, normals, labels, skeletons, *, faces=None, feature_masks=None,
                             options: TemporalRegistrationOptions | None = None, progress: bool | None = False,
                             **overrides) -> TemporalRegistration:
    """Register every part of every frame to the same part in frames ``n±1 ... n±t``.

    Parameters
    ----------
    vertices : sequence of (n_f, 3) array_like of float
        Vertices of each frame (any unit; each frame in the frame of its skeleton).
    normals : sequence of (n_f, 3) array_like of float or None
        Vertex normals of each frame; ``None`` computes them from ``faces``.
    labels : sequence of (n_f,) array_like of int
        Part id per vertex (1..15, 0 = unassigned, ignored).
    skeletons : sequence of Skeleton
        The tracked skeleton of each frame; frame 1's ``markers`` (if any) fix
        the virtual markers, otherwise :func:`default_virtual_marker`.
    faces : sequence of (m_f, 3) array_like of int, optional
        Needed to compute the curvature features (eq. 6.1) unless
        ``feature_percentile == 100`` or ``feature_masks`` is given, and for
        ``objective_normal_smoothing > 0`` and ``refinement_percentile < 100``
        (without faces, set them to 0 and 100, or ``refinement_iterations=0``).
    feature_masks : sequence of (n_f,) array_like of bool, optional
        Use these source vertices instead of the curvature features (e.g. a
        random selection, for comparison).
    options : TemporalRegistrationOptions, optional
        Every knob of the registration (default: ``TemporalRegistrationOptions()``).
    progress : bool or None
        Show progress (:func:`meshlab_filters.progress.progress_bar`) over the
        frames while the normals and the features are computed, then over the
        registered pairs. Default ``False``; ``None`` = a bar on a terminal,
        log lines otherwise.
    **overrides
        Fields of :class:`TemporalRegistrationOptions` (or, by name, of its
        ``criteria``) replacing those of ``options``, for convenience:
        ``register_parts_over_time(V, None, L, S, faces=F, window=1)``
        (:meth:`~meshlab_filters.options.Options.from_keywords`; an unknown name is
        a TypeError; ``percentile`` is read as ``feature_percentile``, deprecated).

    Returns
    -------
    TemporalRegistration
        With ``method="chain"`` (default) a rotation for all 15 parts in every
        frame (``parts`` / ``options.parts`` then only limit which parts ICP
        measures), ``twist_from_chain`` and ``confidence``; with
        ``method="thesis"`` the registered parts only, ``unmeasured`` where not.

    Raises
    ------
    InvalidMeshError, InvalidSkeletonError, InvalidParameterError
        Mismatched or malformed inputs; with ``method="chain"`` also joints the
        chain cannot use (a torso whose side direction is parallel to its axis).

    References
    ----------
    .. [1] N. S. Lee, 2008, thesis section 6.3, eq. 6.4.
    .. [2] Issue 17 (``method="chain"``).
    """
    opts = TemporalRegistrationOptions.from_keywords(options, **overrides)
    V, N, L, F, FR, parts = _prepare(vertices, normals, labels, skeletons, faces, feature_masks, opts, progress)
    n_frames, t, p = len(skeletons), opts.window, opts.feature_percentile
    t0 = time.perf_counter()
    if opts.method == "thesis":
        pairs = progress_bar(total=len(parts) * sum(max(0, n_frames - k) for k in range(1, t + 1)), desc="register",
                             unit="pair", enabled=progress)
        markers, rotations, pair_results, rejected, unmeasured = _register_parts_icp(V, N, L, F, FR, skeletons, opts,
                                                                                    parts, pairs)
        pairs.close()
        log.info("registered %d parts over %d frames (t=%d, %g%% features) in %.2f s", len(parts), n_frames, t, p,
                 time.perf_counter() - t0)
        return TemporalRegistration(markers, rotations, t, p, pair_results, rejected, unmeasured, opts, method="thesis")
    reg = _register_chain(V, N, L, F, FR, skeletons, opts, parts, progress)
    log.info("registered %d parts over %d frames from the kinematic chain (ICP: twists and the head; t=%d, %g%% "
             "features) in %.2f s; twist from the chain in %d part-frames", len(parts), n_frames, t, p,
             time.perf_counter() - t0, sum(len(u) for u in reg.twist_from_chain))
    return reg


def _tracker_confidence(skeleton: Skeleton) -> dict:
    """The contract's optional per-part ``confidence`` of a tracked skeleton (the tracker's), values in [0, 1]."""
    raw = skeleton.extra.get("confidence")
    out = {}
    if isinstance(raw, dict):
        for p, v in raw.items():
            if p in PART_IDS and isinstance(v, (int, float)) and np.isfinite(v):
                out[p] = float(min(max(v, 0.0), 1.0))
    return out


def _axis_rotation(axis, angle) -> np.ndarray:
    """Rotation by ``angle`` (radians) about the unit vector ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def _register_chain(V, N, L, F, FR, skeletons, opts, parts, progress) -> TemporalRegistration:
    """``method="chain"``: rotations from the kinematic chain, ICP for the twist of each limb part and for the head."""
    n_frames, t, criteria = len(skeletons), opts.window, opts.criteria
    J = np.stack([s.joints for s in skeletons])
    K = kinematic_rotations(J, torso_smoothing=opts.torso_smoothing)  # validates the joints; the torso parts' rotations, and the chain of the head
    tw = {abs(k): w for k, w in temporal_weights(t).items()}
    icp_parts = [q for q in parts if q == "head" or q in opts.icp_rotation_parts]
    twist_parts = [q for q in parts if q not in icp_parts and q not in opts.chain_only_parts
                   and (q not in TORSO_TRIADS or q in opts.torso_twist_parts)]
    n_pairs = lambda w: sum(max(0, n_frames - k) for k in range(1, w + 1))  # noqa: E731
    pairs = progress_bar(total=len(twist_parts) * n_pairs(t) + len(icp_parts) * n_pairs(
                             t if opts.icp_window is None else opts.icp_window),
                         desc="register", unit="pair", enabled=progress)
    R = np.zeros((n_frames, len(PART_NAMES), 3, 3))
    markers = [dict() for _ in range(n_frames)]
    from_chain = [set() for _ in range(n_frames)]
    twist_conf = np.ones((n_frames, len(PART_NAMES)))  # share of the twist measured (1 for the torso)
    pair_results: dict = {}
    rejected: list = []
    conditioning: dict = {}
    # parts whose whole rotation is measured by the multi-temporal ICP (the head: joints cannot see its turn),
    # started from their parent's rotation in the chain; part -> per frame {part: markers} / {part: rotation}
    icp_window = t if opts.icp_window is None else opts.icp_window
    icp_opts = opts if icp_window == t else dataclasses.replace(opts, window=icp_window)
    icp_markers: dict = {}
    icp_rotations: dict = {}
    refinement_iterations = opts.refinement_iterations
    prior, smooth = np.radians(opts.twist_prior_degrees), np.radians(opts.twist_smoothness_degrees)
    max_dis = None if opts.max_twist_disagreement is None else np.radians(opts.max_twist_disagreement)
    s0 = skeletons[0]
    for part in PART_ORDER:
        i = PART_IDS[part] - 1
        ja, jb = MAIN_BONE[part]
        a_idx, b_idx = JOINT_INDEX[ja], JOINT_INDEX[jb]
        bone = J[:, b_idx] - J[:, a_idx]
        axis = bone / np.linalg.norm(bone, axis=1, keepdims=True)
        if part in TORSO_TRIADS and part not in twist_parts:
            R[:, i] = K[:, i]
        else:
            if part in TORSO_TRIADS:  # the triad's frame; its roll about the torso's axis measured by ICP below
                Rc = K[:, i]
            else:
                q = PART_IDS[PART_PARENT[part]] - 1
                carried = np.einsum("kab,b->ka", R[:, q], bone[0])
                Rc = np.stack([rotation_between(carried[k], bone[k]) @ R[k, q] for k in range(n_frames)])
            if part in icp_parts:
                q = PART_IDS[PART_PARENT[part]] - 1
                parent = [{PART_PARENT[part]: R[k, q]} for k in range(n_frames)]
                pm, prot, pr, rj, _ = _register_parts_icp(V, N, L, F, FR, skeletons, icp_opts, [part], pairs,
                                                          parent_rotations=parent)
                pair_results.update(pr)
                rejected += rj
                R[:, i] = Rc
                icp_markers[part], icp_rotations[part] = pm, prot
                for k in range(n_frames):
                    if part in prot[k]:
                        R[k, i] = prot[k][part]
                    elif k:
                        from_chain[k].add(part)
                        twist_conf[k, i] = 0.0
                if opts.head_smoothing:
                    # each frame's ICP rotation carries that frame's own observation noise (in every link to it,
                    # so eq. 6.4 cannot average it away): a local quadratic fit over the frames around it; the
                    # markers then follow the smoothed rotation (as for the chain's parts) below
                    R[:, i] = smooth_rotations(R[:, i], opts.head_smoothing)
                    del icp_markers[part]
            elif part not in twist_parts:
                R[:, i] = Rc
                from_chain_frames = range(1, n_frames)
                for k in from_chain_frames:
                    from_chain[k].add(part)
                twist_conf[1:, i] = 0.0
            else:
                links = _twist_links(part, V, N, L, F, FR, J, Rc, axis, criteria, refinement_iterations, opts, tw,
                                     pairs, pair_results, rejected, conditioning)
                if part in HINGE_CHILD and opts.hinge_noise is not None:
                    for key, (d, w) in _hinge_links(part, J, Rc, opts.hinge_noise).items():
                        if key in links:  # two independent measurements of the same link: inverse-variance mean
                            d0, w0 = links[key]
                            links[key] = ((d0 * w0 + d * w) / (w0 + w), w0 + w)
                        else:
                            links[key] = (d, w)
                fused = fuse_twists(n_frames, links, prior_sigma=prior, smoothness_sigma=smooth,
                                    max_disagreement=max_dis, significance=opts.twist_significance)
                rejected += [(part, n, m) for n, m in fused.rejected]
                torso = part in TORSO_TRIADS  # its roll is the triad's where not measured: not "from the chain"
                for k in range(n_frames):
                    R[k, i] = _axis_rotation(axis[k], fused.twist[k]) @ Rc[k]
                    if k and fused.information[k] == 0 and not torso:
                        from_chain[k].add(part)
                twist_conf[:, i] = 1.0 if torso else fused.confidence
                if any(part in u for u in from_chain):
                    log.debug("%s: twist from the chain in %d of %d frames", part,
                             sum(part in u for u in from_chain), n_frames)
        virtual = np.asarray(s0.markers[part], float) if part in s0.markers else default_virtual_marker(s0, part)
        mid0 = (J[0, a_idx] + J[0, b_idx]) / 2.0
        for k in range(n_frames):
            if part in icp_markers and part in icp_markers[part][k]:
                markers[k][part] = icp_markers[part][k][part]
                continue
            mid = (J[k, a_idx] + J[k, b_idx]) / 2.0
            markers[k][part] = np.stack([J[k, a_idx], J[k, b_idx], R[k, i] @ (virtual - mid0) + mid])
    pairs.close()
    rotations = [{p: R[k, PART_IDS[p] - 1] for p in PART_NAMES} for k in range(n_frames)]
    confidence = []
    for k, s in enumerate(skeletons):
        tc = _tracker_confidence(s)
        confidence.append({p: float(tc.get(p, 1.0) * (1.0 - CHAIN_TWIST_DISCOUNT * (1.0 - twist_conf[k, PART_IDS[p] - 1])))
                           for p in PART_NAMES})
    return TemporalRegistration(markers, rotations, t, opts.feature_percentile, pair_results, rejected,
                                [set() for _ in range(n_frames)], opts, method="chain", twist_from_chain=from_chain,
                                confidence=confidence, twist_conditioning=conditioning)


def _twist_links(part, V, N, L, F, FR, J, Rc, axis, criteria, refinement_iterations, opts, tw, pairs, pair_results,
                 rejected, conditioning) -> dict:
    """The accepted pairwise twists of one part: ``(n, m) -> (twist relative to the chain's step, weight)``."""
    from scipy.spatial import cKDTree

    n_frames, t = len(V), opts.window
    pid = PART_IDS[part]
    ja, jb = (JOINT_INDEX[j] for j in MAIN_BONE[part])
    idx = [np.flatnonzero(lab == pid) for lab in L]
    ok = [len(ix) >= MIN_PART_VERTICES for ix in idx]
    src = [ix[F[f][ix]] if len(ix[F[f][ix]]) >= 3 else ix for f, ix in enumerate(idx)]
    fine = idx if FR is None else [ix[FR[f][ix]] if len(ix[FR[f][ix]]) >= len(s) else ix
                                   for f, (ix, s) in enumerate(zip(idx, src))]
    min_cond = opts.min_twist_conditioning if part not in LIMB_PARTS or opts.min_limb_twist_conditioning is None \
        else opts.min_limb_twist_conditioning
    trees: dict = {}
    links: dict = {}
    for k in range(1, t + 1):
        for n in range(n_frames - k):
            pairs.update(1)
            m = n + k
            if not (ok[n] and ok[m]):
                continue
            bn, bm = (J[n, ja], J[n, jb]), (J[m, ja], J[m, jb])
            init = _predicted_transform(bn, bm, Rc[m] @ Rc[n].T)
            mid = (bm[0] + bm[1]) / 2.0
            s_i, d_i = src[n], idx[m]
            refine = {} if not refinement_iterations or len(s_i) >= len(fine[n]) else dict(
                refinement_points=V[n][fine[n]], refinement_normals=N[n][fine[n]],
                refinement_iterations=int(refinement_iterations))
            res = register_twist(V[n][s_i], N[n][s_i], V[m][d_i], N[m][d_i], axis_point=mid, axis_direction=axis[m],
                                 init=init, criteria=criteria, **refine)
            pair_results[(part, n, m)] = res
            if _link_failed(res, V[n][idx[n]], V[m][d_i]):
                rejected.append((part, n, m))
                continue
            T = res.transformation
            P = V[n][s_i] @ T[:3, :3].T + T[:3, 3]
            NP = N[n][s_i] @ T[:3, :3].T
            if m not in trees:
                tree = cKDTree(V[m][d_i])
                spacing = float(np.median(tree.query(V[m][d_i], k=2)[0][:, 1])) if len(d_i) > 1 else 0.0
                trees[m] = (tree, spacing)
            tree, spacing = trees[m]
            dist, j = tree.query(P)
            inl = dist <= max(TWIST_FIT_DISTANCE * float(np.linalg.norm(bm[1] - bm[0])), TWIST_FIT_SPACINGS * spacing)
            fitness = float(inl.mean())
            if inl.sum() < 3:
                conditioning[(part, n, m)] = 0.0
                rejected.append((part, n, m))
                continue
            Q, NQ = V[m][d_i][j[inl]], N[m][d_i][j[inl]]
            resid = np.einsum("ij,ij->i", P[inl] - Q, NQ)
            cond, sigma = twist_conditioning(P[inl], NP[inl], axis_point=mid, axis_direction=axis[m], residuals=resid)
            conditioning[(part, n, m)] = cond
            if cond < min_cond or fitness < opts.min_twist_fitness or not np.isfinite(sigma):
                log.debug("%s: twist %d -> %d not accepted (conditioning %.3f, fitness %.2f)", part, n, m, cond,
                          fitness)
                rejected.append((part, n, m))
                continue
            if opts.max_axis_disparity_ratio is not None:
                # the axis check (last: a second, free ICP, needed only for a twist that would be accepted): the
                # free ICP from the same start; when it fits much better, the tracked bone is not the part's axis
                # and the twist about it would absorb the swing error
                free = register_icp(V[n][s_i], N[n][s_i], V[m][d_i], N[m][d_i], init=init, error=opts.error,
                                    criteria=criteria, normal_scale=opts.normal_scale, update=opts.update, **refine)
                if res.error > opts.max_axis_disparity_ratio * free.error:
                    log.debug("%s: twist %d -> %d not accepted (eq. 6.3 disparity %.3g about the bone, %.3g free)",
                              part, n, m, res.error, free.error)
                    rejected.append((part, n, m))
                    continue
            sigma = max(sigma, np.radians(MIN_TWIST_SIGMA))
            delta = signed_twist_angle(T[:3, :3] @ init[:3, :3].T, axis[m])
            links[(n, m)] = (delta, tw[k] / tw[1] / sigma ** 2)
    return links


def _hinge_links(part, J, Rc, noise) -> dict:
    """Twists of a hinge's parent part from the plane of its two bones: ``(n, m) -> (twist, weight)``.

    The elbow and the knee bend about an axis fixed in the upper arm (upper
    leg): the axis ``h = u × l`` (``u`` the part's bone, ``l`` the next bone)
    turns with the part's twist about ``u``. The twist from frame ``n`` to
    ``m`` on top of the chain's step ``S = Rc[m] Rc[n]^T`` is the signed angle
    about ``u_m`` from ``S h_n`` to ``h_m``. Its standard error is
    ``noise / sin(bend)`` per frame (``noise``: the joints' error
    perpendicular to the lower bone, as a share of its length), the two frames
    added in quadrature. Links: frame 0 and the most bent frame to every other
    frame bent more than :data:`MIN_HINGE_BEND`.
    """
    a, b = (JOINT_INDEX[j] for j in MAIN_BONE[part])
    c = JOINT_INDEX[HINGE_CHILD[part]]
    u = J[:, b] - J[:, a]
    lo = J[:, c] - J[:, b]
    h = np.cross(u, lo)
    s = np.linalg.norm(h, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(lo, axis=1))
    bent = s >= np.sin(np.radians(MIN_HINGE_BEND))
    h = np.where(bent[:, None], h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-300), 0.0)
    var = np.where(bent, (noise / np.maximum(s, 1e-12)) ** 2, np.inf)
    n_frames = len(J)
    out = {}
    anchors = [0] + ([int(np.argmax(s))] if bent.any() and int(np.argmax(s)) != 0 else [])
    for r in anchors:
        if not bent[r]:
            continue
        for m in range(n_frames):
            if m == r or not bent[m]:
                continue
            n_, m_ = min(r, m), max(r, m)
            if (n_, m_) in out:
                continue
            Sh = Rc[m_] @ Rc[n_].T @ h[n_]
            ax = u[m_] / np.linalg.norm(u[m_])
            ang = float(np.arctan2(np.cross(Sh, h[m_]) @ ax, Sh @ h[m_]))
            out[(n_, m_)] = (ang, 1.0 / (var[n_] + var[m_]))
    return out
