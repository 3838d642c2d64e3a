"""Skeleton realignment to a segmented frame (thesis section 4.3).

Given a frame segmented into the 15 parts, the skeleton is moved so that each
bone sits in its segment, with the bone lengths of the subject fixed:

* trunk (chest and body): the part's segment of the reference frame (frame 1)
  is rigidly fitted to the current mesh (trimmed ICP, Besl-McKay); the fitted
  motions carry the neck, shoulders, chest, pelvis and hips. Fitting to the
  whole mesh, not only to the trunk's own segment, keeps a trunk cut up by
  limbs lying against it (fused regions) anchored, and anchoring to frame 1
  keeps the skeleton from drifting over a sequence;
* every other bone (head, arms, hands, legs, feet): it starts at its already
  realigned parent joint and points at the centre of mass of its segment (the
  thesis's "centre of mass of the segment and of its boundary ring give the
  bone's direction", with the proximal ring replaced by the realigned joint so
  that the chain stays connected). The offset of that centre of mass from the
  bone in frame 1 is removed (rotated with the bone), only segment vertices
  near the bone count (a piece of another, fused limb is ignored), and a bone
  turns by a bounded angle per iteration. With the bone lengths fixed, this
  places the tips of the hands, feet and head;
* with the mesh edges (``edges``), an upper arm or forearm aims instead at the centre
  of its border ring with the next segment (the elbow's or the wrist's cross-section
  of the limb, :data:`DISTAL_PART`): the ring lies on the limb's axis wherever the
  parent joint is, so an elbow off the arm's axis no longer turns the forearm (aiming
  from an off-axis joint at a centre of mass half a bone away doubles the error at
  every bone of the chain, and a misaimed bone's near-bone window then holds it there);
* with ``rigid_head``, the head's reference segment is fitted to the mesh as well
  (trimmed ICP) and the neck is put at its reference distance from the fitted skull's
  centre, in the direction the chest's fit gives: the head/chest border, and so the
  head's area, hangs on the neck's position along the neck, which the chest's fit holds
  loosely (its shoulders deform as the arms rise);
* with ``anatomical_limits``, a hand or a foot turns at most a given angle away from its
  reference angle to the forearm or lower leg (:data:`EXTREMITY_LIMITS`, the wrist's and
  ankle's anatomical ranges);
* constraints: lengths of every bone fixed to the reference (so
  shoulder-to-chest and hip-to-belly keep their frame-1 proportion), the two
  interior lengths (pelvis -> chest, chest -> neck) flexible because chest and
  body are fitted separately, and the shoulders limited in how far they may
  move from the previous frame relative to the neck.

A hand or foot whose segment touches a part it is not joined to (a hand pressed
into a thigh) can be made to follow its parent bone (``follow_parent``): it
keeps its reference angle to the realigned forearm or lower leg instead of
aiming at a segment that is unreliable.

Fused regions are handled here by the near-bone window above and by
``follow_parent``, and in tracking by the trust region of
:func:`meshlab_filters.tracking.track_frame.track_frame`; the geodesic-band
skeleton extraction of fused regions (section 4.3.1) is
:mod:`meshlab_filters.skeleton.extract_fused_limb_skeletons` (``fused_limb_skeletons``
of :class:`~meshlab_filters.tracking.track_frame.TrackingOptions`, off by default).

The knobs are the fields of :class:`RealignmentOptions`.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 4.3 and 4.3.1.
.. [2] P. J. Besl and N. D. McKay, "A method for registration of 3-D shapes",
   IEEE TPAMI 14(2), 1992.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from meshlab_filters.segmentation import _kernels as _kernels
from meshlab_filters.model.body_model import JOINT_INDEX, N_PARTS, PART_IDS
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.geometry import best_rigid_transform, point_segment_distance, rotation_between
from meshlab_filters.model.topology import MeshTopology, stable_argsort
from meshlab_filters.model.validation import validate_per_vertex, validate_vertices
from meshlab_filters.skeleton.options import RealignmentOptions

log = logging.getLogger(__name__)

#: Parts fitted rigidly to frame 1 (their reference segment onto the mesh), with the joints they carry.
RIGID_PARTS: dict[str, tuple[str, ...]] = {
    "body": ("pelvis", "chest", "l_hip", "r_hip"),
    "chest": ("chest", "neck", "l_shoulder", "r_shoulder"),
}
#: Parts that may be fitted rigidly too (their reference segment onto the mesh) instead of aimed: ``part -> (parent, child)``.
RIGID_EXTREMITIES: dict[str, tuple[str, str]] = {"head": ("neck", "head_top")}
#: Bones aimed at their segment's centre of mass: ``part -> (parent, child)``.
CHAIN_BONES: dict[str, tuple[str, str]] = {
    "head": ("neck", "head_top"),
    "l_hand": ("l_wrist", "l_hand_tip"), "r_hand": ("r_wrist", "r_hand_tip"),
    "l_foot": ("l_ankle", "l_toe"), "r_foot": ("r_ankle", "r_toe"),
    "l_upper_arm": ("l_shoulder", "l_elbow"), "l_lower_arm": ("l_elbow", "l_wrist"),
    "r_upper_arm": ("r_shoulder", "r_elbow"), "r_lower_arm": ("r_elbow", "r_wrist"),
    "l_upper_leg": ("l_hip", "l_knee"), "l_lower_leg": ("l_knee", "l_ankle"),
    "r_upper_leg": ("r_hip", "r_knee"), "r_lower_leg": ("r_knee", "r_ankle"),
}


#: ``part -> child part`` of the limb bones whose child joint is a border ring with the next segment.
DISTAL_PART: dict[str, str] = {
    "l_upper_arm": "l_lower_arm", "l_lower_arm": "l_hand", "r_upper_arm": "r_lower_arm", "r_lower_arm": "r_hand",
    "l_upper_leg": "l_lower_leg", "l_lower_leg": "l_foot", "r_upper_leg": "r_lower_leg", "r_lower_leg": "r_foot",
}

#: Anatomical range of the hands and feet (radians): the largest turn from their frame-1 angle to the
#: forearm or lower leg (wrist flexion ≈ 80°, ankle plantar flexion ≈ 50°; AAOS joint-motion ranges).
EXTREMITY_LIMITS: dict[str, float] = {"l_hand": np.radians(80.0), "r_hand": np.radians(80.0),
                                      "l_foot": np.radians(50.0), "r_foot": np.radians(50.0)}

#: ``part -> (grandparent joint, parent joint)``: the parent bone of a hand or a foot.
_PARENT_BONE: dict[str, tuple[str, str]] = {
    "l_hand": ("l_elbow", "l_wrist"), "r_hand": ("r_elbow", "r_wrist"),
    "l_foot": ("l_knee", "l_ankle"), "r_foot": ("r_knee", "r_ankle"),
}


def _limit_turn(old: np.ndarray, new: np.ndarray, max_angle: float) -> np.ndarray:
    """Unit direction ``new``, or ``old`` turned towards it by at most ``max_angle`` radians."""
    a = old / np.linalg.norm(old)
    b = new / np.linalg.norm(new)
    ang = float(np.arccos(np.clip(a @ b, -1.0, 1.0)))
    if ang <= max_angle:
        return b
    perp = b - (a @ b) * a
    n = np.linalg.norm(perp)
    if n < 1e-12:                                  # opposite directions: keep the old one
        return a
    return np.cos(max_angle) * a + np.sin(max_angle) * perp / n


def trimmed_icp(source: np.ndarray, target: np.ndarray, *, rotation=None, translation=None, iterations: int = 12,
                trim: float = 0.8, tolerance: float = 1e-6, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Trimmed point-to-point ICP of ``source`` onto ``target`` (a template onto its segment).

    Each iteration pairs every source point with its nearest target point,
    keeps the closest ``trim`` fraction of the pairs and applies their
    least-squares rigid transform
    (:func:`~meshlab_filters.model.geometry.best_rigid_transform`).

    Parameters
    ----------
    source : (k, 3) ndarray of float64
    target : (p, 3) ndarray of float64
    rotation, translation : (3, 3), (3,) ndarray, optional
        Initial transform (identity by default).
    iterations : int
    trim : float
        Fraction of the closest correspondences kept each iteration.
    tolerance : float
        Stop when the translation update is below ``tolerance`` times the source extent.
    tree : scipy.spatial.cKDTree, optional
        A prebuilt tree of ``target``.

    Returns
    -------
    rotation : (3, 3) ndarray
    translation : (3,) ndarray
    rms : float
        RMS distance of the kept correspondences.

    References
    ----------
    .. [1] Besl and McKay 1992.
    """
    R = np.eye(3) if rotation is None else np.asarray(rotation, float)
    t = np.zeros(3) if translation is None else np.asarray(translation, float)
    tree = cKDTree(target) if tree is None else tree
    extent = float(np.ptp(source, axis=0).max()) or 1.0
    rms = np.inf
    k = max(3, int(trim * len(source)))
    for _ in range(iterations):
        moved = source @ R.T + t
        d, idx = tree.query(moved)
        keep = np.argpartition(d, k - 1)[:k] if k < len(d) else np.arange(len(d))
        R2, t2 = best_rigid_transform(moved[keep], target[idx[keep]])
        R, t = R2 @ R, R2 @ t + t2
        rms = float(np.sqrt(np.mean(d[keep] ** 2)))
        if np.linalg.norm(t2) < tolerance * extent and np.abs(R2 - np.eye(3)).max() < tolerance:
            break
    return R, t, rms


@dataclass(eq=False)
class RealignmentReference:
    """What realignment keeps from the reference frame (frame 1) of a subject.

    Attributes
    ----------
    skeleton : Skeleton
        The reference pose.
    lengths : dict of (str, str) to float
        Bone lengths of the subject (fixed during tracking).
    templates : dict of str to (k, 3) ndarray
        For each rigid part (:data:`RIGID_PARTS`), points of its reference
        segment, in the reference frame.
    offsets : dict of str to (3,) ndarray
        For each long bone (:data:`CHAIN_BONES`), the offset of its segment's
        centre of mass from the bone line in the reference frame; realignment
        removes it (rotated with the bone) before aiming the bone.
    radii : dict of str to float
        For each aimed part, the 90th percentile of its reference segment's
        distance to its bone: realignment ignores segment vertices farther than
        ``radius_factor`` times that from the bone (pieces of another limb fused to it).
    """

    skeleton: Skeleton
    lengths: dict
    templates: dict = field(default_factory=dict)
    offsets: dict = field(default_factory=dict)
    radii: dict = field(default_factory=dict)
    radius_factor: float = 1.5

    def __repr__(self) -> str:
        sizes = ", ".join(f"{p}:{len(t)}" for p, t in self.templates.items())
        return f"<RealignmentReference height≈{self.skeleton.height():.4g}, templates {sizes or 'none'}>"


def realignment_reference(vertices, labels, skeleton: Skeleton, *, vertex_areas=None, max_points: int = 400,
                          seed: int = 0, offsets: bool = True, radius_factor: float = 1.5) -> RealignmentReference:
    """Build the :class:`RealignmentReference` from a segmented reference frame.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    labels : (n,) array_like of int
        Part ids of the reference frame's segmentation.
    skeleton : Skeleton
        The reference frame's skeleton (its bone lengths become the subject's).
    vertex_areas : (n,) array_like of float, optional
        Weights of the centres of mass (use the same as in :func:`realign_skeleton`).
    max_points : int
        Points kept per template (random subsample, seeded).
    offsets : bool
        Record the centre-of-mass offsets of the long bones (see
        :class:`RealignmentReference`); without them, long bones aim straight at
        their segment's centre of mass.
    radius_factor : float
        Realignment uses the vertices of a segment within ``radius_factor``
        times the part's reference radius of the bone; the offsets are measured
        on the same vertices.
    """
    v = validate_vertices(vertices)
    lab = np.asarray(validate_per_vertex(labels, len(v), what="part labels"), np.int64)
    rng = np.random.default_rng(seed)
    templates = {}
    for part in (*RIGID_PARTS, *RIGID_EXTREMITIES):
        pts = v[lab == PART_IDS[part]]
        if len(pts) > max_points:
            pts = pts[np.sort(rng.choice(len(pts), max_points, replace=False))]
        if len(pts) >= 10:
            templates[part] = pts.copy()
    w = np.ones(len(v)) if vertex_areas is None else np.asarray(vertex_areas, np.float64)
    offs, radii = {}, {}
    for part, (a, b) in CHAIN_BONES.items():
        m = np.flatnonzero(lab == PART_IDS[part])
        if len(m) < 10:
            continue
        dist = point_segment_distance(v[m], skeleton[a], skeleton[b])
        radii[part] = float(np.percentile(dist, 90))
        if offsets:
            m = m[dist <= radius_factor * radii[part]]
            c = (w[m, None] * v[m]).sum(0) / w[m].sum()
            d = skeleton[b] - skeleton[a]
            d /= np.linalg.norm(d)
            rel = c - skeleton[a]
            offs[part] = rel - (rel @ d) * d
    return RealignmentReference(skeleton.copy(), skeleton.bone_lengths(), templates, offs, radii, radius_factor)


@dataclass(eq=False)
class RealignmentResult:
    """A realigned skeleton and how it was obtained.

    Attributes
    ----------
    skeleton : Skeleton
    displacement : (20,) ndarray of float64
        How far each joint moved from the input skeleton (mesh units).
    fit_rms : dict of str to float
        RMS of each rigid part's fit (mesh units).
    fallbacks : tuple of str
        Parts whose segment was missing or too small: their bone kept the input direction.
    """

    skeleton: Skeleton
    displacement: np.ndarray
    fit_rms: dict
    fallbacks: tuple = ()

    @property
    def max_displacement(self) -> float:
        return float(self.displacement.max())

    def __repr__(self) -> str:
        fb = f", fallbacks: {', '.join(self.fallbacks)}" if self.fallbacks else ""
        return f"<RealignmentResult max joint move {self.max_displacement:.4g}, {len(self.fit_rms)} rigid fits{fb}>"


def realign_skeleton(vertices, labels, skeleton: Skeleton, *, reference: RealignmentReference | None = None,
                     previous: Skeleton | None = None, vertex_areas=None, window: Skeleton | None = None,
                     follow_parent=(), edges=None, ring_parts=None, topology: MeshTopology | None = None,
                     options: RealignmentOptions | None = None, **overrides) -> RealignmentResult:
    """Realign ``skeleton`` to the segmentation ``labels`` of a frame.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    labels : (n,) array_like of int
        Part id of every vertex.
    skeleton : Skeleton
        The skeleton the segmentation was made with (prediction or previous iterate).
    reference : RealignmentReference, optional
        Frame-1 templates and bone lengths. Without one, the input skeleton's
        bone lengths are kept and the rigid parts are fitted to a template made
        from this very segmentation (so trunk, head, hands and feet stay put).
    previous : Skeleton, optional
        The previous frame's skeleton, for the shoulder constraint.
    vertex_areas : (n,) array_like of float, optional
        Weights of the centres of mass (default: uniform).
    window : Skeleton, optional
        Skeleton whose bones anchor the radius window of each aimed segment
        (default: ``skeleton``). The recursion passes the frame's starting
        skeleton so that a window cannot slide along a fused limb over the
        iterations.
    follow_parent : iterable of str
        Hands or feet whose segment is unreliable (fused with a limb or the
        trunk they are not joined to, e.g. a hand pressed into a thigh): their
        bone is not aimed at the segment but keeps its reference angle to the
        realigned parent bone (the forearm or the lower leg).
    edges : (e, 2) array_like of int, optional
        The mesh's edges (:attr:`MeshTopology.edges`): upper arms, forearms, thighs and
        lower legs (:data:`DISTAL_PART`) then aim at the centre of their border ring with
        the next segment when it has at least ``min_vertices`` edges and lies within half a
        bone length of the current child joint (else at their centre of mass).
    ring_parts : iterable of str, optional
        The parts allowed to aim at a ring (default: all of :data:`DISTAL_PART`).
    topology : MeshTopology, optional
        The frame's topology: the k-d tree of ``vertices`` is kept in its cache, so the
        realignments of a frame build it once (without it, once per call).
    options : RealignmentOptions, optional
        The knobs of the realignment (default: ``RealignmentOptions()``).
    **overrides
        Fields of :class:`RealignmentOptions` replacing those of ``options``, for
        convenience: ``realign_skeleton(V, labels, skel, rigid_head=True)``
        (:meth:`~meshlab_filters.options.Options.from_keywords`; an unknown name is a TypeError).

    Returns
    -------
    RealignmentResult

    References
    ----------
    .. [1] Lee 2008, section 4.3 (Fig. 4.9).
    """
    opts = RealignmentOptions.from_keywords(options, **overrides)
    min_vertices, max_bone_turn = opts.min_vertices, opts.max_bone_turn
    extremity_limits = EXTREMITY_LIMITS if opts.anatomical_limits else None
    v = validate_vertices(vertices)
    lab = np.asarray(validate_per_vertex(labels, len(v), what="part labels"), np.int64)
    if not isinstance(skeleton, Skeleton):
        raise TypeError(f"expected a Skeleton, got {type(skeleton).__name__}")
    w = np.ones(len(v)) if vertex_areas is None else np.asarray(validate_per_vertex(vertex_areas, len(v), what="vertex areas"), float)
    if reference is None:
        reference = realignment_reference(v, lab, skeleton, vertex_areas=w, offsets=False)
    ref = reference.skeleton
    L = reference.lengths
    cur = skeleton.joints
    out = cur.copy()
    J = JOINT_INDEX
    order = stable_argsort(lab)                       # = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(N_PARTS + 2))
    segment = {p: order[bounds[i]:bounds[i + 1]] for p, i in PART_IDS.items()}
    fits, fallbacks = {}, []
    _tree = []

    def whole_tree():
        if not _tree:
            # the frame's tree, shared by its iterations through the topology's cache
            _tree.append(_kernels.cached_kdtree(v, cache=None if topology is None else topology.cache))
        return _tree[0]

    def part_fit(part):
        joints = RIGID_PARTS[part]
        idx = [J[j] for j in joints]
        P_ref, P_cur = ref.joints[idx], cur[idx]
        R0, t0 = best_rigid_transform(P_ref, P_cur)
        pts = v if opts.whole_mesh_trunk else v[segment[part]]
        tmpl = reference.templates.get(part)
        if tmpl is None or len(v[segment[part]]) < min_vertices:
            fallbacks.append(part)
            return R0, t0
        R, t, rms = trimmed_icp(tmpl, pts, rotation=R0, translation=t0, iterations=opts.fit_iterations,
                                tree=whole_tree() if opts.whole_mesh_trunk else None)
        fits[part] = (R, t, rms)
        return R, t

    def apply(R, t, joint):
        return R @ ref.joints[J[joint]] + t

    follow = {p for p in follow_parent if p in _PARENT_BONE}
    ring_parts = set(DISTAL_PART) if ring_parts is None else set(ring_parts)
    if edges is not None:
        e = np.asarray(edges, np.int64)
        ea, eb = lab[e[:, 0]], lab[e[:, 1]]
        cross = ea != eb
        e_cross, ea, eb = e[cross], ea[cross], eb[cross]

    def ring_centre(part_a, part_b):
        """Centre of the border ring between two segments (None when there is no usable ring)."""
        if edges is None:
            return None
        pid, qid = PART_IDS[part_a], PART_IDS[part_b]
        m = ((ea == pid) & (eb == qid)) | ((ea == qid) & (eb == pid))
        if m.sum() < min_vertices:
            return None
        ends = e_cross[m]
        return 0.5 * (v[ends[:, 0]] + v[ends[:, 1]]).mean(axis=0)

    def aim(part, parent, child, Rp):
        seg = segment[part]
        base = out[J[parent]]
        length = L[(parent, child)]
        if part in follow:
            gp = _PARENT_BONE[part][0]
            # the reference angle between the parent bone and this bone, carried by the realigned parent
            # (the trunk's rotation gives the twist, then the smallest rotation onto the realigned parent bone)
            R = rotation_between(Rp @ (ref[parent] - ref[gp]), out[J[parent]] - out[J[gp]]) @ Rp
            d = R @ (ref[child] - ref[parent])
            out[J[child]] = base + length * d / np.linalg.norm(d)
            return
        r = reference.radii.get(part)
        if r is not None and len(seg) >= min_vertices:
            wj = cur if window is None else window.joints
            near = point_segment_distance(v[seg], wj[J[parent]], wj[J[child]]) <= reference.radius_factor * r
            if near.sum() >= min_vertices:
                seg = seg[near]
        child_part = DISTAL_PART.get(part)
        ring = ring_centre(part, child_part) if child_part is not None and part in ring_parts else None
        if ring is not None and np.linalg.norm(ring - cur[J[child]]) <= 0.5 * length:
            # the border ring with the next segment is a cross-section of the limb at the child joint: aim at it
            d = ring - base
            if np.linalg.norm(d) > 1e-12:
                d = _limit_turn(cur[J[child]] - cur[J[parent]], d, max_bone_turn)
                out[J[child]] = base + length * d
                return
        if len(seg) >= min_vertices:
            c = (w[seg, None] * v[seg]).sum(0) / w[seg].sum()
            d = c - base
            off = reference.offsets.get(part)
            if off is not None:
                # the centre of mass sits off the bone line by the reference offset, rotated with the bone
                # (the trunk's rotation gives the twist, then the smallest rotation onto the current bone)
                Rb = rotation_between(Rp @ (ref[child] - ref[parent]), cur[J[child]] - cur[J[parent]]) @ Rp
                d = d - Rb @ off
            if np.linalg.norm(d) > 1e-12:
                d = _limit_turn(cur[J[child]] - cur[J[parent]], d, max_bone_turn)
                limit = (extremity_limits or {}).get(part)
                if limit is not None and part in _PARENT_BONE:
                    # anatomical range: a hand or foot turns at most ``limit`` from its reference pose
                    # relative to the (realigned) forearm or lower leg
                    gp = _PARENT_BONE[part][0]
                    R = rotation_between(Rp @ (ref[parent] - ref[gp]), out[J[parent]] - out[J[gp]]) @ Rp
                    d = _limit_turn(R @ (ref[child] - ref[parent]), d, limit)
                out[J[child]] = base + length * d
                return
        fallbacks.append(part)
        d = cur[J[child]] - cur[J[parent]]
        out[J[child]] = base + length * d / np.linalg.norm(d)

    # trunk: body then chest (rigid), chest joint shared
    Rb, tb = part_fit("body")
    for j in ("pelvis", "l_hip", "r_hip"):
        out[J[j]] = apply(Rb, tb, j)
    Rc, tc = part_fit("chest")
    for j in ("neck", "l_shoulder", "r_shoulder"):
        out[J[j]] = apply(Rc, tc, j)
    out[J["chest"]] = 0.5 * (apply(Rb, tb, "chest") + apply(Rc, tc, "chest"))
    head_tmpl = reference.templates.get("head")
    if opts.rigid_head and head_tmpl is not None and len(segment["head"]) >= min_vertices:
        # The head is rigid and the border between head and chest (hence the head's area) hangs on the
        # neck joint. The chest's fit places the neck along the neck's axis only loosely (its shoulders
        # deform when the arms rise); the head's own fit places the skull well but not its turn (a round
        # skull turns about its centre at little cost). So the neck keeps its direction from the skull's
        # centre but is put at its reference distance from it.
        ref_dir = ref["head_top"] - ref["neck"]
        R0 = rotation_between(Rc @ ref_dir, cur[J["head_top"]] - cur[J["neck"]]) @ Rc
        t0 = cur[J["neck"]] - R0 @ ref["neck"]
        Rh, th, rms = trimmed_icp(head_tmpl, v, rotation=R0, translation=t0, iterations=opts.fit_iterations,
                                  tree=whole_tree())
        fits["head"] = (Rh, th, rms)
        c_ref = head_tmpl.mean(axis=0)
        rho = float(np.linalg.norm(c_ref - ref["neck"]))
        c = Rh @ c_ref + th
        neck = out[J["neck"]]
        u = neck - c
        if np.linalg.norm(u) > 1e-12:
            new_neck = c + rho * u / np.linalg.norm(u)
            step = new_neck - neck
            reach = opts.max_neck_correction * ref.height()
            if np.linalg.norm(step) > reach:
                step *= reach / np.linalg.norm(step)
            out[J["neck"]] = neck + step
    # shoulders must not jump between frames: their move relative to the neck's is limited
    if previous is not None:
        h = ref.height()
        carried = out[J["neck"]] - previous["neck"]
        for s in ("l_shoulder", "r_shoulder"):
            step = out[J[s]] - previous[s] - carried
            n = np.linalg.norm(step)
            if n > opts.max_shoulder_step * h:
                out[J[s]] = previous[s] + carried + step * (opts.max_shoulder_step * h / n)
                log.debug("shoulder %s limited to a %.3g step", s, opts.max_shoulder_step * h)
    for s in ("l_shoulder", "r_shoulder"):   # keep the fixed neck->shoulder length
        d = out[J[s]] - out[J["neck"]]
        out[J[s]] = out[J["neck"]] + L[("neck", s)] * d / np.linalg.norm(d)
    # head, limbs: every bone aims at its segment's centre of mass (offset of the reference removed)
    aim("head", "neck", "head_top", Rc)
    for s in "lr":
        aim(f"{s}_upper_arm", f"{s}_shoulder", f"{s}_elbow", Rc)
        aim(f"{s}_lower_arm", f"{s}_elbow", f"{s}_wrist", Rc)
        aim(f"{s}_hand", f"{s}_wrist", f"{s}_hand_tip", Rc)
        aim(f"{s}_upper_leg", f"{s}_hip", f"{s}_knee", Rb)
        aim(f"{s}_lower_leg", f"{s}_knee", f"{s}_ankle", Rb)
        aim(f"{s}_foot", f"{s}_ankle", f"{s}_toe", Rb)
    new = Skeleton(out, dict(skeleton.markers), dict(skeleton.rotations), dict(skeleton.extra))
    return RealignmentResult(new, np.linalg.norm(out - cur, axis=1),
                             {p: f[2] for p, f in fits.items()}, tuple(dict.fromkeys(fallbacks)))


__all__ = ["RIGID_PARTS", "RIGID_EXTREMITIES", "CHAIN_BONES", "DISTAL_PART", "EXTREMITY_LIMITS", "trimmed_icp", "RealignmentReference", "realignment_reference",
           "RealignmentOptions", "RealignmentResult", "realign_skeleton"]
