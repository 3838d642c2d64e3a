"""Markerless tracking: segmentation ⇄ realignment per frame, prediction between frames.

Per frame (thesis Fig. 4.9): segment with the current skeleton
(:func:`~meshlab_filters.segment_by_skeleton.segment_by_skeleton`), realign the
skeleton to the segments (:func:`~meshlab_filters.realign_skeleton.realign_skeleton`),
and repeat until the skeleton moves less than a tolerance (a fraction of body
height) or the iteration budget is spent; the last segmentation is made with
the final skeleton. Between frames, a motion predictor
(:mod:`~meshlab_filters.predict_motion`) gives the next frame's starting pose.
Frame 1 starts from a given skeleton or from automatic initialisation.

:func:`track_folder` runs this over a folder of frames and writes the contract
output folder (``skeletons/``, ``labels/`` on the *input* file's vertices,
``meshes/``, ``areas.csv``, ``report.json``), resumably.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, chapter 4 and Fig. 5.1.
"""
from __future__ import annotations

import csv
import hashlib
import io
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .check_frame import check_frame, check_sequence, check_skeleton_fits
from .body_model import PART_NAMES
from .predict_motion import PREDICTORS, predict_skeleton
from .realign_skeleton import DISTAL_PART, EXTREMITY_LIMITS, RealignmentReference, realign_skeleton, realignment_reference
from .segment_by_skeleton import (PART_ADJACENCY, SUBPART_IDS, SUBPART_OF_PART_ID, ColorModel, MeshTopology, SegmentationResult, mesh_topology,
                                  part_colors, segment_by_skeleton)
from .skeleton import Skeleton
from .validation import validate_mesh

log = logging.getLogger(__name__)


@dataclass(eq=False)
class FrameTrackingResult:
    """Result of the segmentation ⇄ realignment recursion on one frame.

    Attributes
    ----------
    skeleton : Skeleton
        The final skeleton.
    segmentation : SegmentationResult
        Segmentation made with the final skeleton.
    start : Skeleton
        The skeleton the recursion started from (prediction or initial).
    iterations : int
        Realignments run.
    moves : list of float
        Largest joint move of each realignment, as a fraction of body height.
    converged : bool
        The last move was below the tolerance.
    """

    skeleton: Skeleton
    segmentation: SegmentationResult
    start: Skeleton
    iterations: int
    moves: list = field(default_factory=list)
    converged: bool = False

    def __repr__(self) -> str:
        mv = ", ".join(f"{m:.4f}" for m in self.moves)
        return (f"<FrameTrackingResult {self.iterations} realignments (moves/height: {mv or '-'}), "
                f"converged={self.converged}, {self.segmentation!r}>")


#: Inward cone of the segmentations made during the recursion (see :func:`track_frame`).
REALIGNMENT_INWARD_COSINE = 0.35


def track_frame(vertices, faces, skeleton: Skeleton, *, reference: RealignmentReference | None = None,
                previous: Skeleton | None = None, topology: MeshTopology | None = None, max_iterations: int = 8,
                tolerance: float = 0.002, vertex_colors=None, color_model: ColorModel | None = None,
                realign: bool = True, fused_iterations: int = 2, fused_max_correction: float = 0.04,
                realignment_inward_cosine: float = REALIGNMENT_INWARD_COSINE,
                follow_fused_extremities: bool = False, aim_at_rings: bool = True, rigid_head: bool = True,
                anatomical_limits: bool = True, fused_limb_skeletons: bool = False,
                **segmentation_options) -> FrameTrackingResult:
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
    max_iterations : int
        Largest number of realignments.
    tolerance : float
        Stop when no joint moves more than this fraction of body height.
    vertex_colors, color_model
        For the optional colour refinement.
    realign : bool
        False: segment once with ``skeleton`` (no realignment).
    fused_iterations, fused_max_correction
        When limbs are fused (a fused region other than the two legs at the
        crotch), at most ``fused_iterations`` realignments run and no joint
        moves farther than ``fused_max_correction`` (fraction of body height)
        from the starting skeleton: the segments of fused limbs are
        unreliable, the motion prediction less so. :class:`SequenceTracker`
        does not apply them on the second frame, whose start is only the first
        frame's pose (no motion to predict from yet): a fast limb is then far
        from its start, and a false "fused" call from that start would hold it there.
    realignment_inward_cosine : float
        Inward cone of the segmentations made during the recursion (0: the
        thesis's half-space; default :data:`REALIGNMENT_INWARD_COSINE` = 0.35,
        a cone of half-angle ≈ 70°); the final segmentation uses
        ``segmentation_options`` (default cone 0.65) and keeps the fused
        regions the recursion found.
    follow_fused_extremities : bool
        Hands and feet whose segment touches a part they are not joined to
        (:func:`fused_extremities`) keep their reference angle to the forearm
        or lower leg during realignment instead of aiming at their segment.
        Off by default: on MakeHuman ``touch`` it lowers the worst joint error
        from 11.5% to 6.8% of height but costs 0.1-0.2 point of accuracy
        (docs/benchmarks/segmentation.md).
    fused_limb_skeletons : bool
        When limbs are fused, re-extract the skeletons of the touching limbs
        from geodesic bands (thesis 4.3.1,
        :func:`~meshlab_filters.extract_fused_limb_skeletons.fused_limb_skeletons`,
        with frame 1's trunk surface) after each realignment. Off by default:
        on ``touch`` it does not beat the realignment (docs/benchmarks/fused_limb_skeletons.md).
    aim_at_rings : bool
        Upper arms and forearms aim at their border ring with the next segment
        (``edges`` of :func:`~meshlab_filters.realign_skeleton.realign_skeleton`) when
        the ring can be trusted (:func:`_ring_parts`: the arm fused with nothing and
        not lying against the trunk or a leg).
    rigid_head : bool
        The neck is put at its frame-1 distance from the skull fitted by ICP (see
        ``rigid_head`` of :func:`~meshlab_filters.realign_skeleton.realign_skeleton`).
    anatomical_limits : bool
        Hands and feet stay within the wrist's and ankle's ranges
        (:data:`~meshlab_filters.realign_skeleton.EXTREMITY_LIMITS`).
    **segmentation_options
        Passed to :func:`~meshlab_filters.segment_by_skeleton.segment_by_skeleton`
        (``inward_rays``, ``hierarchy``, ``filtering``, ``intersections``, ``inward_cosine``).

    Returns
    -------
    FrameTrackingResult
    """
    if topology is None:
        v, f = validate_mesh(vertices, faces)
        topology = mesh_topology(v, f)
    else:
        v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    height = (reference.skeleton if reference is not None else skeleton).height()
    seg_kw = dict(topology=topology, vertex_colors=vertex_colors, color_model=color_model, **segmentation_options)
    # the recursion labels with a wide inward cone (0.35): the half-space test (0) lets the trunk
    # and thigh surface next to a hand or forearm pressed against them pull the limb's bones off
    # (MakeHuman `touch`: wrists 5-7% of height off), while a narrow cone (>= 0.45; the final
    # segmentation's 0.65) lets a limb lying against the trunk sink into it over the realignments
    iter_kw = dict(seg_kw, inward_cosine=realignment_inward_cosine)
    current = skeleton
    seg = segment_by_skeleton(v, f, current, **(iter_kw if realign else seg_kw))
    moves: list[float] = []
    converged = False
    if realign:
        budget = max_iterations
        for _ in range(max_iterations):
            if len(moves) >= budget:
                break
            res = realign_skeleton(v, seg.labels, current, reference=reference, previous=previous,
                                   vertex_areas=topology.vertex_areas,
                                   follow_parent=fused_extremities(seg.labels, topology)
                                   if follow_fused_extremities else (),
                                   edges=topology.edges if aim_at_rings else None,
                                   ring_parts=_ring_parts(seg, topology) if aim_at_rings else (), rigid_head=rigid_head,
                                   extremity_limits=EXTREMITY_LIMITS if anatomical_limits else None)
            new = res.skeleton
            if fused_limb_skeletons and _limbs_fused(seg):
                from .extract_fused_limb_skeletons import fused_limb_skeletons as extract, trunk_surface_points

                trunk = trunk_surface_points(reference, new) if reference is not None else None
                new = extract(v, f, seg.labels, new, topology=topology, fused_regions=seg.fused_regions,
                              lengths=reference.lengths if reference is not None else None,
                              trunk_surface=trunk).skeleton
            if _limbs_fused(seg):
                # fused limbs: the segmentation is unreliable, trust the start more
                budget = min(budget, fused_iterations)
                new = _within_reach(new, skeleton, fused_max_correction * height,
                                    reference.lengths if reference is not None else skeleton.bone_lengths())
            moves.append(float(np.linalg.norm(new.joints - current.joints, axis=1).max()) / height)
            current = new
            seg = segment_by_skeleton(v, f, current, **iter_kw)
            if moves[-1] < tolerance:
                converged = True
                break
        if iter_kw != seg_kw:
            # the wide-cone labelling of the recursion sees limbs pressed together (a hand sunk
            # into a thigh) that the narrow cone misses: keep its fused regions (section 4.2.3)
            seg = segment_by_skeleton(v, f, current, **dict(seg_kw, fused_regions=seg.fused_regions))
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


def _ring_parts(seg: SegmentationResult, topology: MeshTopology, *, min_contact_edges: int = 3) -> tuple[str, ...]:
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

    Parameters
    ----------
    predictor : {"previous", "linear", "bezier"}
        Motion predictor for the next frame's starting skeleton.
    max_iterations : int
        Realignments per frame.
    tolerance : float
        Convergence tolerance, fraction of body height.
    color : bool
        Use colour refinement (needs vertex colours), histograms learnt from the tracked frames.
    frame_options : dict, optional
        Options of :func:`track_frame` (e.g. ``fused_iterations``, ``fused_max_correction``).
    **segmentation_options
        Passed to the segmentation (ablation switches).

    Examples
    --------
    >>> tracker = SequenceTracker(predictor="bezier")              # doctest: +SKIP
    >>> for v, f in frames:                                          # doctest: +SKIP
    ...     r = tracker.track(v, f, initial_skeleton=init)           # init used on the first frame only
    """

    def __init__(self, *, predictor: str = "bezier", max_iterations: int = 8, tolerance: float = 0.002,
                 color: bool = False, realign: bool = True, frame_options: dict | None = None,
                 **segmentation_options):
        if predictor not in PREDICTORS:
            from .errors import FilterParameterError

            raise FilterParameterError(f"unknown predictor {predictor!r}; expected one of {', '.join(PREDICTORS)}")
        self.predictor = predictor
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.realign = realign
        self.segmentation_options = segmentation_options
        self.frame_options = dict(frame_options or {})
        self.color_model = ColorModel() if color else None
        self.reference: RealignmentReference | None = None
        self.history: list[Skeleton] = []

    def predict(self) -> Skeleton:
        """The starting skeleton of the next frame."""
        lengths = self.reference.lengths if self.reference is not None else None
        return predict_skeleton(self.history[-4:], method=self.predictor, lengths=lengths)

    def set_reference(self, vertices, faces, skeleton: Skeleton, topology: MeshTopology | None = None) -> None:
        """Make the sequence's reference (templates, bone lengths) from frame 1 and its skeleton.

        The frame is segmented with ``skeleton`` the way the recursion segments
        (see :func:`track_frame`), so that realigning frame 1 with it moves nothing.
        """
        topo = topology or mesh_topology(vertices, faces)
        opts = dict(self.segmentation_options,
                    inward_cosine=self.frame_options.get("realignment_inward_cosine", REALIGNMENT_INWARD_COSINE))
        labels = segment_by_skeleton(vertices, faces, skeleton, topology=topo, **opts).labels
        self.reference = realignment_reference(vertices, labels, skeleton, vertex_areas=topo.vertex_areas)

    def skip(self, skeleton: Skeleton) -> None:
        """Record a frame tracked elsewhere (resume) or a failed frame's prediction."""
        self.history.append(skeleton)

    def track(self, vertices, faces, *, initial_skeleton: Skeleton | None = None, vertex_colors=None) -> FrameTrackingResult:
        """Track the next frame; ``initial_skeleton`` is required (and only used) for the first frame."""
        v, f = validate_mesh(vertices, faces)
        topo = mesh_topology(v, f)
        if not self.history:
            if initial_skeleton is None:
                raise ValueError("the first frame needs an initial skeleton (skeleton JSON or automatic initialisation)")
            start = initial_skeleton
        else:
            start = self.predict()
        kw = dict(topology=topo, max_iterations=self.max_iterations, tolerance=self.tolerance,
                  vertex_colors=vertex_colors, color_model=self.color_model, realign=self.realign,
                  **self.frame_options, **self.segmentation_options)
        if self.reference is None:
            self.set_reference(v, f, start, topology=topo)
        if len(self.history) == 1 and "fused_max_correction" not in self.frame_options:
            # frame 2 starts from frame 1's pose: no motion prediction to trust yet
            kw.update(fused_iterations=self.max_iterations, fused_max_correction=np.inf)
        result = track_frame(v, f, start, reference=self.reference,
                             previous=self.history[-1] if self.history else None, **kw)
        if not self.history:
            # the reference of the sequence: frame 1's final segmentation and skeleton
            self.set_reference(v, f, result.skeleton, topology=topo)
        self.history.append(result.skeleton)
        if self.color_model is not None and vertex_colors is not None:
            self.color_model.update(vertex_colors, result.segmentation.labels, topo.vertex_areas)
        return result


# ---------------------------------------------------------------------------
# mapping labels back to the input file's vertices
def labels_on_input_vertices(input_vertices, working_vertices, working_labels) -> np.ndarray:
    """Carry per-vertex labels from the working mesh back to the input mesh's vertices.

    When the working mesh is the input mesh (same vertices, same order) the
    labels are returned as they are; otherwise (cleanup, decimation) every input
    vertex takes the label of the nearest working vertex.

    Returns
    -------
    (n_input,) ndarray of int64
    """
    iv = np.asarray(input_vertices, np.float64)
    wv = np.asarray(working_vertices, np.float64)
    wl = np.asarray(working_labels, np.int64)
    if iv.shape == wv.shape and np.array_equal(iv, wv):
        return wl.copy()
    from scipy.spatial import cKDTree

    out = np.zeros(len(iv), np.int64)  # input vertices with NaN/Inf coordinates stay unassigned (0)
    ok = np.isfinite(iv).all(axis=1)
    _, idx = cKDTree(wv).query(iv[ok])
    out[ok] = wl[idx]
    return out


def areas_csv_text(rows) -> str:
    """``areas.csv``: frame, total area, then the area ratio of each part (thesis Fig. 5.1)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "total_area", *PART_NAMES])
    for stem, total, ratios in rows:
        w.writerow([stem, f"{total:.9g}", *(f"{ratios.get(p, 0.0):.6f}" for p in PART_NAMES)])
    return buf.getvalue()


def _frame_outputs(stem: str) -> tuple[str, ...]:
    return (f"skeletons/{stem}.json", f"labels/{stem}.npy", f"meshes/{stem}.ply")


def track_folder(frames_dir, out_dir, *, skeleton=None, preset=None, predictor: str = "bezier",
                 max_iterations: int = 8, tolerance: float = 0.002, color: bool = False, force: bool = False,
                 progress: bool | None = None, workers: int = 1):
    """Track every frame of ``frames_dir`` and write the contract output folder ``out_dir``.

    Parameters
    ----------
    frames_dir : path
        Folder of frames (never written to).
    out_dir : path
        Output folder: ``skeletons/<stem>.json``, ``labels/<stem>.npy`` (one part id
        per vertex of the input file), ``meshes/<stem>.ply`` (working mesh,
        colour = part colour, quality = part id), ``areas.csv``, ``report.json``.
    skeleton : path or Skeleton, optional
        Frame 1's skeleton; default: automatic initialisation
        (:func:`meshlab_filters.skeleton_from_geodesic_bands.initialise_skeleton`).
    preset : str or path, optional
        MLX preset run on each frame first (e.g. ``cleanup_then_segment``: its
        segmentation step, if any, is skipped: tracking segments itself).
    predictor : {"previous", "linear", "bezier"}
    max_iterations, tolerance
        Segmentation ⇄ realignment recursion.
    color : bool
        Colour refinement (thesis 4.2.4).
    force : bool
        Redo frames already done.
    workers : int
        With more than 1, loading, checking and the preset of the next frames
        run ahead on ``workers - 1`` processes while frames are tracked in
        order (the outputs are the same).

    Returns
    -------
    meshlab_filters.sequence.RunSummary

    Notes
    -----
    Resumable: a frame finished with the same parameters is skipped, its
    skeleton read back from ``skeletons/<stem>.json`` to feed the predictor;
    the frame-1 reference is rebuilt from ``meshes/<first>.ply``. A frame that
    fails is recorded in ``report.json`` and tracking continues from its
    prediction.
    """
    from . import adapter
    from ._atomic import atomic_save_npy, atomic_write_text
    from .mesh_data import MeshData
    from .sequence import OutputFolder, list_frames, run_frames
    from .skeleton import read_skeleton, write_skeleton

    frames = list_frames(frames_dir)
    init = skeleton
    if init is not None and not isinstance(init, Skeleton):
        init = read_skeleton(init)
    parsed = None
    preset_sha = None
    if preset is not None:
        from .mlx import Preset, check_preset, preset_to_text, read_preset

        parsed = read_preset(preset)
        steps = [s for s in parsed.steps if s.name not in _SEGMENTATION_DISPLAY_NAMES]
        parsed = Preset(steps, source=getattr(parsed, "source", None)) if len(steps) != len(parsed.steps) else parsed
        check_preset(parsed)
        preset_sha = hashlib.sha256(preset_to_text(parsed).encode()).hexdigest()[:16]
    params = {"predictor": predictor, "max_iterations": max_iterations, "tolerance": tolerance, "color": color,
              "preset": None if preset is None else str(preset), "preset_sha256": preset_sha,
              "skeleton": None if skeleton is None else (str(skeleton) if not isinstance(skeleton, Skeleton) else "given"),
              "init_sha256": None if init is None else hashlib.sha256(init.joints.tobytes()).hexdigest()[:16]}
    tracker = SequenceTracker(predictor=predictor, max_iterations=max_iterations, tolerance=tolerance, color=color)
    stems = [f.stem for f in frames]
    position = {s: i for i, s in enumerate(stems)}

    with OutputFolder(out_dir, input_dir=frames_dir, command="track", parameters=params) as output:
        for d in ("skeletons", "labels", "meshes"):
            output.subdir(d)
        output.stage["warnings"] = check_sequence(frames)
        reference_diagonal = _reference_diagonal(frames)
        if init is not None:  # a skeleton in another unit or frame stops the run before any frame
            for f in frames:
                try:
                    v0 = adapter.load_raw_arrays(f)[0]
                except Exception:
                    continue
                check_skeleton_fits(init, v0[np.isfinite(v0).all(axis=1)], name=params["skeleton"] or "the given skeleton")
                break

        known: dict[int, Skeleton] = {}

        def catch_up(i: int) -> None:
            """Give the tracker the skeletons of frames before ``i`` (read back on resume)."""
            for k in range(i):
                if k in known:
                    continue
                stem = stems[k]
                sk_path = output.path / "skeletons" / f"{stem}.json"
                if output.is_done(stem, _frame_outputs(stem)):
                    sk = read_skeleton(sk_path)
                    if tracker.reference is None:
                        m = adapter.load_mesh(output.path / "meshes" / f"{stem}.ply")
                        tracker.set_reference(m.vertices, m.faces, sk)
                    if tracker.color_model is not None:
                        frame_data = adapter.load_mesh(frames[k])
                        if frame_data.vertex_colors is not None:
                            tracker.color_model.update(frame_data.vertex_colors,
                                                       np.load(output.path / "labels" / f"{stem}.npy"))
                    known[k] = sk
            tracker.history = [known[k] for k in sorted(known) if k < i]

        # Loading, checking and the preset do not depend on other frames: with
        # workers > 1 they run ahead on a process pool while frames are tracked in order.
        pool, pending = None, {}
        if workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            pool = ProcessPoolExecutor(max_workers=max(1, workers - 1), mp_context=mp.get_context("spawn"))

        def prefetch(i: int) -> None:
            if pool is None:
                return
            for k in range(i, min(len(frames), i + workers + 1)):
                if k not in pending and (k == i or force or not output.is_done(stems[k], _frame_outputs(stems[k]))):
                    pending[k] = pool.submit(prepare_frame, frames[k], parsed, reference_diagonal)

        def process(frame: Path, stem: str) -> dict:
            i = position[stem]
            catch_up(i)
            t0 = time.perf_counter()
            prefetch(i)
            try:
                fut = pending.pop(i, None)
                if fut is not None:
                    raw_v, check, data, (t_load, t_preset) = fut.result()
                else:
                    raw_v, check, data, (t_load, t_preset) = prepare_frame(frame, parsed, reference_diagonal)
            except Exception:
                if tracker.history:
                    known[i] = tracker.predict()
                raise
            input_vertices = raw_v
            t2 = time.perf_counter()
            t1 = min(t0 + t_load, t2)
            first = not tracker.history
            start = None
            if first:
                start = init
                if start is None:
                    from .skeleton_from_geodesic_bands import initialise_skeleton

                    start = initialise_skeleton(data.vertices, data.faces).skeleton
            try:
                result = tracker.track(data.vertices, data.faces, initial_skeleton=start,
                                       vertex_colors=data.vertex_colors if color else None)
            except Exception:
                if tracker.history:
                    known[i] = tracker.predict()      # tracking continues from the prediction
                raise
            known[i] = result.skeleton
            t3 = time.perf_counter()
            seg = result.segmentation
            labels_in = labels_on_input_vertices(input_vertices, data.vertices, seg.labels)
            write_skeleton(output.path / "skeletons" / f"{stem}.json", result.skeleton)
            atomic_save_npy(output.path / "labels" / f"{stem}.npy", labels_in.astype(np.int64))
            adapter.save_mesh(output.path / "meshes" / f"{stem}.ply",
                              MeshData(data.vertices, data.faces, vertex_colors=part_colors(seg.labels),
                                       vertex_quality=seg.labels.astype(np.float64)))
            if first:
                # rebuild the reference from the files just written, exactly as a resumed run will
                m = adapter.load_mesh(output.path / "meshes" / f"{stem}.ply")
                tracker.set_reference(m.vertices, m.faces, read_skeleton(output.path / "skeletons" / f"{stem}.json"))
            t4 = time.perf_counter()
            return {**check.as_dict(), "input_vertices": int(len(input_vertices)), "vertices": int(len(data.vertices)),
                    "faces": int(len(data.faces)), "total_area": seg.total_area,
                    "area_ratios": {k: round(x, 6) for k, x in seg.area_ratios.items()},
                    "fused_regions": ["+".join(g) for g in seg.fused_regions],
                    "missing_parts": list(seg.missing_parts), "realignments": result.iterations,
                    "moves": [round(m, 5) for m in result.moves], "converged": result.converged,
                    "timings": {"load": round(t1 - t0, 4), "preset": round(t2 - t1, 4),
                                "track": round(t3 - t2, 4), "save": round(t4 - t3, 4)}}

        try:
            summary = run_frames(frames, output, process, outputs=_frame_outputs, force=force, desc="track",
                                 progress=progress)
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        rows = []
        for stem in stems:
            e = output.frame_entry(stem)
            if e and e.get("status") == "done" and "area_ratios" in e:
                rows.append((stem, float(e["total_area"]), e["area_ratios"]))
        atomic_write_text(output.path / "areas.csv", areas_csv_text(rows))
    return summary


def prepare_frame(frame, preset, reference_diagonal):
    """Load, check (and repair) one frame and run the preset on it: the per-frame work
    that does not depend on any other frame.

    Returns
    -------
    input_vertices : (n, 3) ndarray
        The input file's vertices (file order; NaN kept).
    check : FrameCheck
    data : MeshData
        The working mesh the tracker gets.
    timings : (float, float)
        Seconds for loading + checking, and for the preset.
    """
    from . import adapter

    t0 = time.perf_counter()
    raw_v, raw_f, raw_c = adapter.load_raw_arrays(frame)
    check = check_frame(raw_v, raw_f, vertex_colors=raw_c, name=Path(frame).name, reference_diagonal=reference_diagonal)
    ms = meshset_from_data(check.data) if check.repairs else adapter.load_meshset(frame)
    t1 = time.perf_counter()
    if preset is not None:
        from .mlx import run_preset

        run_preset(ms, preset)
    data = adapter.current_data(ms)
    return raw_v, check, data, (t1 - t0, time.perf_counter() - t1)


def _reference_diagonal(frames, k: int = 5):
    """Median bounding-box diagonal of the first ``k`` readable frames (the sequence's unit)."""
    from . import adapter

    diags = []
    for f in frames:
        if len(diags) >= k:
            break
        try:
            v = adapter.load_raw_arrays(f)[0]
        except Exception:
            continue
        v = v[np.isfinite(v).all(axis=1)]
        if len(v) > 2:
            diags.append(float(np.linalg.norm(np.ptp(v, axis=0))))
    return float(np.median(diags)) if diags else None


def meshset_from_data(data):
    """A MeshSet holding ``data`` with vertex normals computed (for repaired frames)."""
    import pymeshlab

    from . import adapter

    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(data), data.name or "frame")
    ms.compute_normal_per_vertex()
    ms.clear_filter_script()
    return ms


#: Display names of segmentation filters that ``track`` skips in a preset (it segments itself).
_SEGMENTATION_DISPLAY_NAMES = frozenset({
    "Segmentation: Hierarchical Skeleton-based (thesis 4.2)",
    "Tracking: Segmentation and Skeleton Realignment (thesis 4.2-4.3)",
})

__all__ = ["FrameTrackingResult", "track_frame", "fused_extremities", "RING_AIMED_PARTS", "SequenceTracker", "labels_on_input_vertices",
           "areas_csv_text", "track_folder", "REALIGNMENT_INWARD_COSINE"]
