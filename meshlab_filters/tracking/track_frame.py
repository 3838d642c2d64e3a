"""Markerless tracking: segmentation ⇄ realignment per frame, prediction between frames.

Per frame (thesis Fig. 4.9): segment with the current skeleton
(:func:`~meshlab_filters.segmentation.segment_by_skeleton.segment_by_skeleton`), realign the
skeleton to the segments (:func:`~meshlab_filters.skeleton.realign_to_segmentation.realign_skeleton`),
and repeat until the skeleton moves less than a tolerance (a fraction of body
height) or the iteration budget is spent; the last segmentation is made with
the final skeleton. Between frames, a motion predictor
(:mod:`~meshlab_filters.skeleton.predict_motion`) gives the next frame's starting pose.
Frame 1 starts from a given skeleton or from automatic initialisation. The knobs
of all of it are the fields of :class:`~meshlab_filters.tracking.options.TrackingOptions`.

:func:`meshlab_filters.pipeline.track_folder.track_folder` runs this over a
folder of frames and writes the contract output folder, resumably.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, chapter 4 and Fig. 5.1.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.errors import InvalidSkeletonError
from meshlab_filters.model.body_model import JOINT_INDEX, PART_NAMES
from meshlab_filters.skeleton.predict_motion import predict_skeleton
from meshlab_filters.skeleton.realign_to_segmentation import (DISTAL_PART, RealignmentReference, realign_skeleton,
                                                              realignment_reference)
from meshlab_filters.segmentation.segment_by_skeleton import (PART_ADJACENCY, SUBPART_IDS, SUBPART_OF_PART_ID, ColorModel, MeshTopology, SegmentationResult, mesh_topology,
                                  segment_by_skeleton)
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.validation import validate_mesh
from meshlab_filters.tracking.options import TrackingOptions

log = logging.getLogger(__name__)


@dataclass(eq=False)
class FrameTrackingResult:
    """Result of the segmentation ⇄ realignment recursion on one frame.

    Attributes
    ----------
    skeleton : Skeleton
        The final skeleton.
    segmentation : SegmentationResult
        Segmentation made with the final skeleton (in :class:`SequenceTracker`: with the recursion's, before
        a limb that left the surface was placed again and tips were pulled onto it;
        see :mod:`~meshlab_filters.tracking.keep_limbs_inside`).
    start : Skeleton
        The skeleton the recursion started from (prediction or initial).
    iterations : int
        Realignments run.
    moves : list of float
        Largest joint move of each realignment, as a fraction of body height.
    converged : bool
        The last move was below the tolerance.
    confidence : PartConfidence or None
        Per-part trust in the final skeleton and labels
        (:func:`~meshlab_filters.tracking.confidence.part_confidence`; set by
        :class:`SequenceTracker`, ``None`` from :func:`track_frame` alone).
    """

    skeleton: Skeleton
    segmentation: SegmentationResult
    start: Skeleton
    iterations: int
    moves: list = field(default_factory=list)
    converged: bool = False
    confidence: object = None

    def __repr__(self) -> str:
        mv = ", ".join(f"{m:.4f}" for m in self.moves)
        return (f"<FrameTrackingResult {self.iterations} realignments (moves/height: {mv or '-'}), "
                f"converged={self.converged}, {self.segmentation!r}"
                + (f", confidence min {min(self.confidence.confidence.values()):.2f}" if self.confidence is not None else "")
                + ">")


#: Inward cone of the segmentations made during the recursion: the default of
#: :attr:`TrackingOptions.realignment_inward_cosine` (kept for the benchmarks and tests that name it).
REALIGNMENT_INWARD_COSINE = TrackingOptions.realignment_inward_cosine


def track_frame(vertices, faces, skeleton: Skeleton, *, reference: RealignmentReference | None = None,
                previous: Skeleton | None = None, topology: MeshTopology | None = None, vertex_colors=None,
                color_model: ColorModel | None = None, options: TrackingOptions | None = None,
                **overrides) -> FrameTrackingResult:
    """Segment one frame and realign its skeleton, recursively (thesis Fig. 4.9).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    skeleton : Skeleton
        Starting skeleton (prediction, or the initial skeleton of frame 1).
    reference : RealignmentReference, optional
        Frame-1 templates and bone lengths (see :func:`realignment_reference`).
    previous : Skeleton, optional
        Previous frame's final skeleton (shoulder constraint).
    topology : MeshTopology, optional
    vertex_colors, color_model
        For the optional colour refinement.
    options : TrackingOptions, optional
        The recursion's knobs (default: ``TrackingOptions()``); ``predictor``,
        ``color`` and ``hold_second_frame`` are not used here (they are the sequence's).
    **overrides
        Fields of :class:`TrackingOptions`, or by name of its ``segmentation`` and
        ``realignment``, replacing those of ``options``:
        ``track_frame(V, F, skel, max_iterations=4, inward_rays=False)``
        (:meth:`~meshlab_filters.options.Options.from_keywords`; an unknown name is a TypeError).

    Returns
    -------
    FrameTrackingResult
    """
    opts = TrackingOptions.from_keywords(options, **overrides)
    if topology is None:
        v, f = validate_mesh(vertices, faces)
        topology = mesh_topology(v, f)
    else:
        v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    height = (reference.skeleton if reference is not None else skeleton).height()
    seg_kw = dict(topology=topology, vertex_colors=vertex_colors, color_model=color_model)
    final = opts.segmentation
    # the recursion labels with a wide inward cone (realignment_inward_cosine, see TrackingOptions)
    recursion = final.replace(inward_cosine=opts.realignment_inward_cosine)
    current = skeleton
    seg = segment_by_skeleton(v, f, current, options=recursion if opts.realign else final, **seg_kw)
    moves: list[float] = []
    converged = False
    if opts.realign:
        budget = opts.max_iterations
        for _ in range(opts.max_iterations):
            if len(moves) >= budget:
                break
            res = realign_skeleton(v, seg.labels, current, reference=reference, previous=previous,
                                   vertex_areas=topology.vertex_areas,
                                   follow_parent=fused_extremities(seg.labels, topology)
                                   if opts.follow_fused_extremities else (),
                                   edges=topology.edges if opts.aim_at_rings else None,
                                   ring_parts=trusted_ring_parts(seg, topology) if opts.aim_at_rings else (),
                                   topology=topology, options=opts.realignment)
            new = res.skeleton
            if opts.fused_limb_skeletons and _limbs_fused(seg):
                from meshlab_filters.skeleton.extract_fused_limb_skeletons import fused_limb_skeletons as extract, trunk_surface_points

                trunk = trunk_surface_points(reference, new) if reference is not None else None
                new = extract(v, f, seg.labels, new, topology=topology, fused_regions=seg.fused_regions,
                              lengths=reference.lengths if reference is not None else None,
                              trunk_surface=trunk).skeleton
            if _limbs_fused(seg):
                # fused limbs: the segmentation is unreliable, trust the start more
                budget = min(budget, opts.fused_iterations)
                new = _within_reach(new, skeleton, opts.fused_max_correction * height,
                                    reference.lengths if reference is not None else skeleton.bone_lengths())
            moves.append(float(np.linalg.norm(new.joints - current.joints, axis=1).max()) / height)
            current = new
            seg = segment_by_skeleton(v, f, current, options=recursion, **seg_kw)
            if moves[-1] < opts.tolerance:
                converged = True
                break
        if recursion != final:
            # the wide-cone labelling of the recursion sees limbs pressed together (a hand sunk
            # into a thigh) that the narrow cone misses: keep its fused regions (section 4.2.3)
            seg = segment_by_skeleton(v, f, current, options=final, fused_regions=seg.fused_regions, **seg_kw)
    return FrameTrackingResult(current, seg, skeleton, len(moves), moves, converged)


def fused_extremities(labels, topology: MeshTopology, *, min_contact_edges: int = 3) -> tuple[str, ...]:
    """Hands and feet whose segment touches a part they are not joined to (a hand pressed into a thigh).

    Parameters
    ----------
    labels : (n,) ndarray of int64
        Part ids.
    topology : MeshTopology
    min_contact_edges : int
        Mesh edges between the two segments needed to call them fused.

    Returns
    -------
    tuple of str
        Part names among ``l_hand``, ``r_hand``, ``l_foot``, ``r_foot``.
    """
    lab = np.asarray(labels, np.int64)
    e = topology.edges
    la, lb = lab[e[:, 0]], lab[e[:, 1]]
    bad = (la > 0) & (lb > 0) & ~PART_ADJACENCY[la, lb]
    counts = np.bincount(np.r_[la[bad], lb[bad]], minlength=len(PART_NAMES) + 1)
    return tuple(p for p in ("l_hand", "r_hand", "l_foot", "r_foot")
                 if counts[PART_NAMES.index(p) + 1] >= min_contact_edges)


#: Limb bones aimed at the border ring with the next segment (see ``aim_at_rings`` of :func:`track_frame`).
RING_AIMED_PARTS = ("l_upper_arm", "l_lower_arm", "r_upper_arm", "r_lower_arm")


def trusted_ring_parts(seg: SegmentationResult, topology: MeshTopology, *, min_contact_edges: int = 3) -> tuple[str, ...]:
    """The parts of :data:`RING_AIMED_PARTS` whose border ring with the next segment can be trusted.

    A ring is used when the arm is in no fused region of the segmentation and the ring's two segments
    together touch the trunk (apart from the upper arm's own shoulder) or a leg along fewer mesh edges
    than the ring itself has (or than ``min_contact_edges``, whichever is more): a forearm lying
    along the belly or a hand on a thigh leaves only part of the ring. Contacts inside the arm (a hand
    segment reaching the upper arm) and with the other arm or the head (left to the fused regions) do
    not count: the former are labelling errors the ring corrects.
    """
    lab = seg.labels
    e = topology.edges
    la, lb = lab[e[:, 0]], lab[e[:, 1]]
    sub = SUBPART_OF_PART_ID
    body = np.isin(sub, [SUBPART_IDS[s] for s in ("torso", "l_leg", "r_leg")])
    bad = (la > 0) & (lb > 0) & ~PART_ADJACENCY[la, lb]
    # an arm segment against the trunk or a leg (contacts with the head or the other arm are the
    # fused regions of the segmentation)
    counts = np.bincount(np.r_[la[bad & body[lb]], lb[bad & body[la]]], minlength=len(PART_NAMES) + 1)
    fused = {s for g in seg.fused_regions if set(g) != {"l_leg", "r_leg"} for s in g}
    out = []
    for part in RING_AIMED_PARTS:
        nxt = DISTAL_PART[part]
        if SUBPART_OF_PART_ID[PART_NAMES.index(part) + 1] in {SUBPART_IDS[s] for s in fused}:
            continue
        pid, qid = PART_NAMES.index(part) + 1, PART_NAMES.index(nxt) + 1
        ring = int((((la == pid) & (lb == qid)) | ((la == qid) & (lb == pid))).sum())
        if counts[pid] + counts[qid] < max(min_contact_edges, ring):
            out.append(part)
    return tuple(out)


def _surface_sample(v, n: int = 3000) -> np.ndarray:
    """``n`` of the frame's vertices, evenly by index: where skeletons are compared
    (:func:`~meshlab_filters.tracking.find_limbs_from_extremities.explained_distance`)."""
    return v[np.linspace(0, len(v) - 1, min(len(v), n)).astype(np.int64)]


def _limbs_fused(seg: SegmentationResult) -> bool:
    return any(set(g) != {"l_leg", "r_leg"} for g in seg.fused_regions)


def _within_reach(skel: Skeleton, start: Skeleton, reach: float, lengths: dict) -> Skeleton:
    """Pull every joint of ``skel`` back to within ``reach`` of ``start``; bone lengths re-imposed."""
    d = skel.joints - start.joints
    n = np.linalg.norm(d, axis=1, keepdims=True)
    scale = np.minimum(1.0, reach / np.maximum(n, 1e-300))
    out = Skeleton(start.joints + d * scale, dict(skel.markers), dict(skel.rotations), dict(skel.extra))
    return out.with_bone_lengths(lengths)


class SequenceTracker:
    """Track a sequence frame by frame, in memory.

    Each frame after the first starts from the motion prediction checked against the frame's surface
    (issue 18; each step a switch of :class:`TrackingOptions`): the trunk put back on the body when it
    left it, swapped sides exchanged, free limbs found again from their geodesic extremities; after the
    recursion, its result is dropped for its start when it explains the surface worse, and a frame the
    tracker had to correct much or is unsure of is initialised on its own and tracked again from there
    when that explains the surface better. What was done is in :attr:`recovery`.

    Parameters
    ----------
    options : TrackingOptions, optional
        Every knob of the tracking (default: ``TrackingOptions()``): the motion
        ``predictor``, the ``color`` refinement, the recursion of each frame
        (:func:`track_frame`) and ``hold_second_frame``.
    **overrides
        Fields of :class:`TrackingOptions` (or, by name, of its ``segmentation`` and
        ``realignment``) replacing those of ``options``: ``SequenceTracker(predictor="linear",
        rigid_head=False)``.

    Attributes
    ----------
    options : TrackingOptions
    color_model : ColorModel or None
        The histograms learnt from the tracked frames (with ``options.color``).
    reference : RealignmentReference or None
        Frame 1's templates and bone lengths, once the first frame is tracked.
    history : list of Skeleton
        The final skeleton of every frame so far.
    recovery : list of dict
        Per frame tracked here, what its start was corrected by (``moved``, ``swapped``, ``limbs``,
        ``limb_jump``, ``kept_start``, ``reinitialised``; empty: nothing).
    area_history : list of (15,) ndarray
        Area ratio of each part (part order) of every frame tracked here (the
        reference of the confidence's ``area`` signal: the median of the last
        :attr:`CONFIDENCE_AREA_FRAMES`).

    Examples
    --------
    >>> tracker = SequenceTracker(predictor="bezier")              # doctest: +SKIP
    >>> for v, f in frames:                                          # doctest: +SKIP
    ...     r = tracker.track(v, f, initial_skeleton=init)           # init used on the first frame only
    """

    def __init__(self, *, options: TrackingOptions | None = None, **overrides):
        self.options = TrackingOptions.from_keywords(options, **overrides)
        self.color_model = ColorModel() if self.options.color else None
        self.reference: RealignmentReference | None = None
        self.history: list[Skeleton] = []
        self.area_history: list[np.ndarray] = []
        self.band_distances: dict | None = None
        self.centroid_offset: np.ndarray | None = None
        self.recovery: list[dict] = []
        self._motion_start = 0
        self._last_centroid = None
        self._hypotheses = None

    #: A limb found this many body heights from its prediction breaks the motion history: the frames
    #: before were tracked with a wrong limb, the predictor starts again from this frame (its first
    #: step then follows the surface's centroid).
    MOTION_BREAK = 0.15

    #: Well-definedness an initialisation of the frame needs to be tried against the tracked skeleton.
    REINITIALISE_SCORE = 0.8

    #: The recursion's result is dropped for the start when it explains the surface this much worse
    #: (mean vertex-to-bone distance, relative).
    KEEP_START_MARGIN = 0.05

    #: Frames of area history the confidence compares a part's area ratio with.
    CONFIDENCE_AREA_FRAMES = 10

    def __repr__(self) -> str:
        return f"<SequenceTracker {len(self.history)} frames tracked, {self.options!r}>"

    def predict(self) -> Skeleton:
        """The starting skeleton of the next frame."""
        lengths = self.reference.lengths if self.reference is not None else None
        recent = self.history[max(self._motion_start, len(self.history) - 4):] or self.history[-1:]
        return predict_skeleton(recent, method=self.options.predictor, lengths=lengths)

    def set_reference(self, vertices, faces, skeleton: Skeleton, topology: MeshTopology | None = None) -> None:
        """Make the sequence's reference (templates, bone lengths) from frame 1 and its skeleton.

        The frame is segmented with ``skeleton`` the way the recursion segments
        (see :func:`track_frame`), so that realigning frame 1 with it moves nothing.
        """
        topo = topology or mesh_topology(vertices, faces)
        recursion = self.options.segmentation.replace(inward_cosine=self.options.realignment_inward_cosine)
        labels = segment_by_skeleton(vertices, faces, skeleton, topology=topo, options=recursion).labels
        self.reference = realignment_reference(vertices, labels, skeleton, vertex_areas=topo.vertex_areas)
        if self.options.recover_limbs or self.options.reanchor_trunk:
            from meshlab_filters.tracking.find_limbs_from_extremities import calibrated_band_distances
            from meshlab_filters.tracking.reanchor_trunk import centroid_offset

            self.band_distances = calibrated_band_distances(np.asarray(vertices, np.float64), skeleton, topo,
                                                            lengths=self.reference.lengths)
            self.centroid_offset = centroid_offset(vertices, topo.vertex_areas, skeleton)

    def _recover(self, v, start: Skeleton, topo: MeshTopology, opts: TrackingOptions) -> tuple[Skeleton, dict]:
        """The start of a frame checked against its surface: trunk on the body, sides, free limbs (``recover_limbs``)."""
        from meshlab_filters.tracking.find_limbs_from_extremities import recover_limbs
        from meshlab_filters.tracking.reanchor_trunk import correct_sides, reanchor_trunk

        out: dict = {}
        if opts.reanchor_trunk and self.centroid_offset is not None:
            moved, gap = reanchor_trunk(v, topo.vertex_areas, start, self.centroid_offset, faces=topo.faces)
            if moved is not start:
                # the trunk was out of the body: the motion that predicted it is not to be trusted either;
                # start from the last pose, put back onto the surface
                start, _ = reanchor_trunk(v, topo.vertex_areas, self.history[-1], self.centroid_offset, max_gap=0.0)
                out["moved"] = round(gap, 4)
        if opts.correct_sides:
            start, swapped = correct_sides(start)
            if swapped:
                out["swapped"] = list(swapped)
        if opts.recover_limbs:
            from meshlab_filters.tracking.find_limbs_from_extremities import limb_hypotheses

            # kept for the frame: the inside-the-body step takes its limbs as candidates
            self._hypotheses = limb_hypotheses(v, start, topo, lengths=self.reference.lengths,
                                               band_distances=self.band_distances)
            found, limbs = recover_limbs(v, start, topo, lengths=self.reference.lengths,
                                         band_distances=self.band_distances, min_distance=opts.recover_distance,
                                         hypotheses=self._hypotheses)
            if limbs:
                out["limbs"] = list(limbs)
                jump = float(np.linalg.norm(found.joints - start.joints, axis=1).max()) / start.height()
                if jump > self.MOTION_BREAK:
                    out["limb_jump"] = round(jump, 4)
                start = found
        return start, out

    def _reinitialise(self, v, f, topo: MeshTopology, result: FrameTrackingResult, recovery: dict, vertex_colors,
                      opts: TrackingOptions) -> FrameTrackingResult:
        """Initialise this frame on its own (thesis 4.1); when it is well defined and disagrees with the
        tracked skeleton, track it again from there and keep whichever explains the surface better."""
        from meshlab_filters.errors import SkeletonInitialisationError
        from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton
        from meshlab_filters.tracking.find_limbs_from_extremities import explained_distance

        try:
            init = initialise_skeleton(v, f)
        except SkeletonInitialisationError:
            return result
        if init.score < self.REINITIALISE_SCORE:
            return result
        h = result.skeleton.height()
        gap = float(np.linalg.norm(init.skeleton.joints - result.skeleton.joints, axis=1).mean()) / h
        if gap <= opts.reinitialise_distance:
            return result
        start = init.skeleton.with_bone_lengths(self.reference.lengths)
        again = track_frame(v, f, start, reference=self.reference, topology=topo, vertex_colors=vertex_colors,
                            color_model=self.color_model, options=opts)
        sample = _surface_sample(v)
        if explained_distance(sample, again.skeleton, cap=0.1 * h) < explained_distance(sample, result.skeleton, cap=0.1 * h):
            recovery["reinitialised"] = round(gap, 4)
            # the motion before was a lost skeleton's: predict from here on
            self._motion_start = len(self.history)
            return again
        return result

    def _keep_inside(self, v, f, topo: MeshTopology, result: FrameTrackingResult, start: Skeleton, recovery: dict,
                     opts: TrackingOptions) -> FrameTrackingResult:
        """Limbs that left the surface placed again (the labels kept); tips pulled onto the surface."""
        from meshlab_filters.tracking.keep_limbs_inside import keep_limbs_inside, pull_tips_inside, turned_with_trunk

        skeleton = result.skeleton
        if opts.keep_limbs_inside:
            def found():
                from meshlab_filters.tracking.find_limbs_from_extremities import limb_hypotheses

                # the limbs found from the extremities before the recursion (the start's roots are theirs)
                hyp = self._hypotheses
                if hyp is None:
                    hyp = limb_hypotheses(v, start, topo, lengths=self.reference.lengths, band_distances=self.band_distances)
                if not hyp:
                    return []
                sk = start.copy()
                for hy in hyp.values():
                    for j, p in hy.joints.items():
                        sk.joints[JOINT_INDEX[j]] = p
                return [sk.with_bone_lengths(self.reference.lengths)]

            previous = self.history[-1]
            skeleton, moved = keep_limbs_inside(v, f, skeleton, [start, previous, lambda: [turned_with_trunk(previous, skeleton)],
                                                                 found], topo,
                                                tolerance=opts.inside_tolerance)
            if moved:
                recovery["inside"] = moved
                # the frame's labels stay the recursion's (segmenting again around a limb placed from
                # another pose labels worse: measured on the real-motion clips); the skeleton carries on
                result.skeleton = skeleton
        if opts.pull_tips_inside:
            pulled, tips = pull_tips_inside(v, f, result.skeleton)
            if tips:
                recovery["tips_inside"] = list(tips)
                result.skeleton = pulled
        return result

    def skip(self, skeleton: Skeleton) -> None:
        """Record a frame tracked elsewhere (resume) or a failed frame's prediction."""
        self.history.append(skeleton)
        self._last_centroid = None

    #: Recovery records after which the motion before the frame is not predicted from.
    MOTION_BREAK_KEYS = frozenset({"moved", "swapped", "limb_jump", "reinitialised"})

    @property
    def last_centroid(self) -> np.ndarray | None:
        """Area-weighted centroid of the last tracked frame's surface (``None`` after a skipped frame)."""
        return None if self._last_centroid is None else self._last_centroid.copy()

    def resume(self, history, *, area_history=(), recovery=(), last_centroid=None) -> None:
        """Carry on a sequence whose frames so far are known (read back from a run's outputs).

        Sets the whole state the next :meth:`track` depends on besides the reference, so that a run
        resumed after frame k tracks frame k + 1 exactly as an uninterrupted run does.

        Parameters
        ----------
        history : sequence of Skeleton
            The skeletons of the frames so far, in order.
        area_history : sequence of (15,) array_like
            Their area ratios (part order), for the confidence.
        recovery : sequence of dict
            Their ``recovery`` records (``{}`` where nothing was corrected): where the motion history
            was broken last.
        last_centroid : (3,) array_like, optional
            :attr:`last_centroid` after the last of them (``None``: unknown, as after a failed frame).
        """
        self.history = list(history)
        self.area_history = [np.asarray(a, np.float64) for a in area_history]
        self.recovery = [dict(r or {}) for r in recovery]
        breaks = [i for i, r in enumerate(self.recovery) if self.MOTION_BREAK_KEYS & set(r)]
        self._motion_start = max(breaks, default=0)
        self._last_centroid = None if last_centroid is None else np.asarray(last_centroid, np.float64).copy()

    def track(self, vertices, faces, *, initial_skeleton: Skeleton | None = None, vertex_colors=None) -> FrameTrackingResult:
        """Track the next frame; ``initial_skeleton`` is required (and only used) for the first frame."""
        v, f = validate_mesh(vertices, faces)
        topo = mesh_topology(v, f)
        if not self.history:
            if initial_skeleton is None:
                raise InvalidSkeletonError("the first frame needs an initial skeleton (skeleton JSON or automatic "
                                           "initialisation), got None")
            start = initial_skeleton
        else:
            start = self.predict()
        centroid = (v * topo.vertex_areas[:, None]).sum(0) / topo.vertex_areas.sum()
        if (self.options.reanchor_trunk and self.history and self._last_centroid is not None
                and len(self.history) - self._motion_start < 2):
            # no motion to predict from yet (frame 2, or the frame after a lost one): the body moved as
            # its surface's centroid did (a walk moves 7 % of the height per frame at 10 fps)
            start = start.copy()
            start.joints = start.joints + (centroid - self._last_centroid)
        self._last_centroid = centroid
        opts = self.options
        if self.reference is None:
            self.set_reference(v, f, start, topology=topo)
        if len(self.history) == 1 and not opts.hold_second_frame:
            # frame 2 starts from frame 1's pose: no motion prediction to trust yet
            opts = opts.replace(fused_iterations=opts.max_iterations, fused_max_correction=math.inf)
        recovery: dict = {}
        self._hypotheses = None
        if self.history and (opts.recover_limbs or opts.reanchor_trunk or opts.correct_sides):
            start, recovery = self._recover(v, start, topo, opts)
        self.recovery.append(recovery)
        if (self.MOTION_BREAK_KEYS - {"reinitialised"}) & set(recovery):
            # the motion before this frame was a wrong skeleton's: predict from here on
            self._motion_start = len(self.history)
        result = track_frame(v, f, start, reference=self.reference, previous=self.history[-1] if self.history else None,
                             topology=topo, vertex_colors=vertex_colors, color_model=self.color_model, options=opts)
        if self.history and opts.keep_better_start and opts.realign:
            from meshlab_filters.tracking.find_limbs_from_extremities import explained_distance

            h = start.height()
            sample = _surface_sample(v)
            before = explained_distance(sample, start, cap=0.1 * h)
            after = explained_distance(sample, result.skeleton, cap=0.1 * h)
            if after > before * (1 + self.KEEP_START_MARGIN):
                # the recursion pulled the skeleton off the surface it started on (a limb dragged onto
                # the head or the trunk by wrong labels): keep the start, segmented once
                kept = track_frame(v, f, start, reference=self.reference, topology=topo, vertex_colors=vertex_colors,
                                   color_model=self.color_model, options=opts.replace(realign=False))
                recovery["kept_start"] = round(after / before - 1, 4)
                result = kept
        if not self.history:
            # the reference of the sequence: frame 1's final segmentation and skeleton
            self.set_reference(v, f, result.skeleton, topology=topo)
        from meshlab_filters.tracking.confidence import part_confidence

        hist = self.area_history[-self.CONFIDENCE_AREA_FRAMES:]

        def confidence(res):
            return part_confidence(v, f, res.segmentation.labels, res.skeleton,
                                   previous=self.history[-1] if self.history else None,
                                   area_history=np.array(hist) if hist else None, topology=topo)

        result.confidence = confidence(result)
        if self.history and opts.reinitialise and ({"moved", "swapped"} & set(recovery)
                                                   or result.confidence.uncertain()):
            # only a frame the tracker had to correct much or is unsure of is initialised on its own
            again = self._reinitialise(v, f, topo, result, recovery, vertex_colors, opts)
            if again is not result:
                again.confidence = confidence(again)
                result = again
        if self.history and (opts.keep_limbs_inside or opts.pull_tips_inside):
            tracked = result.skeleton
            result = self._keep_inside(v, f, topo, result, start, recovery, opts)
            if result.skeleton is not tracked:
                result.confidence = confidence(result)
        ratios = result.segmentation.area_ratios
        self.area_history.append(np.array([ratios[p] for p in PART_NAMES]))
        self.history.append(result.skeleton)
        if self.color_model is not None and vertex_colors is not None:
            self.color_model.update(vertex_colors, result.segmentation.labels, topo.vertex_areas)
        return result



__all__ = ["TrackingOptions", "FrameTrackingResult", "track_frame", "fused_extremities", "trusted_ring_parts", "RING_AIMED_PARTS",
           "SequenceTracker", "REALIGNMENT_INWARD_COSINE"]
