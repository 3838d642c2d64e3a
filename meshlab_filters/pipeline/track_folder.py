"""Track a folder of frames and write the contract output folder (``meshlab-filters track``).

Every frame is loaded, checked (and repaired) by
:func:`~meshlab_filters.preprocessing.check_frame.check_frame`, optionally run
through an MLX preset, then tracked in frame order by a
:class:`~meshlab_filters.tracking.track_frame.SequenceTracker` (segmentation ⇄
realignment per frame, motion prediction between frames). The results go to
the :class:`~meshlab_filters.io.run_folder.RunFolder`: ``skeletons/<stem>.json``,
``labels/<stem>.npy`` on the *input* file's vertices, ``meshes/<stem>.ply``,
``areas.csv`` and ``report.json``, every file atomically, resumably.

The per-frame work that does not depend on other frames (loading, checking,
the preset: :func:`prepare_frame`) can run ahead on a process pool while the
tracking itself stays in frame order.
"""
from __future__ import annotations

import csv
import hashlib
import io
import logging
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from meshlab_filters.io.atomic import atomic_save_npy, atomic_write_text
from meshlab_filters.io.run_folder import RunFolder, RunLayout, list_frames
from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.model.skeleton import Skeleton, read_skeleton, write_skeleton
from meshlab_filters.pipeline.run_frames import RunSummary, run_frames
from meshlab_filters.preprocessing.check_frame import check_frame, check_sequence, check_skeleton_fits
from meshlab_filters.segmentation.segment_by_skeleton import part_colors
from meshlab_filters.tracking.track_frame import SequenceTracker, TrackingOptions

log = logging.getLogger(__name__)

__all__ = ["track_folder", "prepare_frame", "labels_on_input_vertices", "areas_csv_text"]

#: Display names of segmentation filters that ``track`` skips in a preset (it segments itself).
_SEGMENTATION_DISPLAY_NAMES = frozenset({
    "Segmentation: Hierarchical Skeleton-based (thesis 4.2)",
    "Tracking: Segmentation and Skeleton Realignment (thesis 4.2-4.3)",
})


def track_folder(frames_dir, out_dir, *, skeleton=None, preset=None, options: TrackingOptions | None = None,
                 force: bool = False, progress: bool | None = None, workers: int = 1, **overrides) -> RunSummary:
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
        (:func:`meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton`).
    preset : str or path, optional
        MLX preset run on each frame first (e.g. ``cleanup_then_segment``: its
        segmentation step, if any, is skipped: tracking segments itself).
    options : TrackingOptions, optional
        Every knob of the tracking (default: ``TrackingOptions()``): predictor,
        recursion, colour refinement (thesis 4.2.4), segmentation and realignment.
        Its :meth:`~meshlab_filters.options.Options.record` is the ``track`` stage's
        ``parameters`` in ``report.json`` (with the preset and the initial skeleton).
    force : bool
        Redo frames already done.
    progress : bool or None
        Progress over the frames (:func:`meshlab_filters.progress.progress_bar`).
    workers : int
        With more than 1, loading, checking and the preset of the next frames
        run ahead on ``workers - 1`` processes while frames are tracked in
        order (the outputs are the same).
    **overrides
        Fields of :class:`TrackingOptions` (or, by name, of its ``segmentation`` and
        ``realignment``) replacing those of ``options``: ``track_folder(F, OUT, max_iterations=4)``.

    Returns
    -------
    meshlab_filters.pipeline.run_frames.RunSummary

    Notes
    -----
    Resumable: a frame finished with the same parameters (every option, the
    preset and the initial skeleton) is skipped, its
    skeleton read back from ``skeletons/<stem>.json`` to feed the predictor;
    the frame-1 reference is rebuilt from ``meshes/<first>.ply``. A frame that
    fails is recorded in ``report.json`` and tracking continues from its
    prediction.
    """
    opts = TrackingOptions.from_keywords(options, **overrides)
    frames = list_frames(frames_dir)
    init = skeleton
    if init is not None and not isinstance(init, Skeleton):
        init = read_skeleton(init)
    parsed, preset_sha = _tracking_preset(preset)
    params = {**opts.record(),
              "preset": None if preset is None else str(preset), "preset_sha256": preset_sha,
              "skeleton": None if skeleton is None else (str(skeleton) if not isinstance(skeleton, Skeleton) else "given"),
              "init_sha256": None if init is None else hashlib.sha256(init.joints.tobytes()).hexdigest()[:16]}
    tracker = SequenceTracker(options=opts)

    with RunFolder(out_dir, input_dir=frames_dir, command="track", parameters=params) as output:
        output.make_frame_dirs()
        output.stage["warnings"] = check_sequence(frames)
        reference_diagonal = _reference_diagonal(frames)
        if init is not None:  # a skeleton in another unit or frame stops the run before any frame
            _check_initial_skeleton(init, frames, params["skeleton"] or "the given skeleton")
        run = _TrackingRun(frames, output, tracker, init=init, preset=parsed, color=opts.color, force=force,
                           workers=workers, reference_diagonal=reference_diagonal)
        try:
            summary = run_frames(frames, output, run.process, outputs=RunLayout.frame_outputs, force=force,
                                 desc="track", progress=progress)
        finally:
            run.close()
        rows = []
        for stem in run.stems:
            e = output.frame_entry(stem)
            if e and e.get("status") == "done" and "area_ratios" in e:
                rows.append((stem, float(e["total_area"]), e["area_ratios"]))
        atomic_write_text(output.areas_csv, areas_csv_text(rows))
    return summary


def _tracking_preset(preset):
    """The preset ``track`` runs on each frame (its segmentation steps left out) and its digest; ``(None, None)``."""
    if preset is None:
        return None, None
    from meshlab_filters.meshlab.mlx import Preset, check_preset, preset_to_text, read_preset

    parsed = read_preset(preset)
    steps = [s for s in parsed.steps if s.name not in _SEGMENTATION_DISPLAY_NAMES]
    parsed = Preset(steps, source=getattr(parsed, "source", None)) if len(steps) != len(parsed.steps) else parsed
    check_preset(parsed)
    return parsed, hashlib.sha256(preset_to_text(parsed).encode()).hexdigest()[:16]


def _check_initial_skeleton(init: Skeleton, frames, name: str) -> None:
    """Check the given first-frame skeleton against the first readable frame (unit, position)."""
    for f in frames:
        try:
            v0 = adapter.load_raw_arrays(f)[0]
        except Exception:
            continue
        check_skeleton_fits(init, v0[np.isfinite(v0).all(axis=1)], name=name)
        break


class _TrackingRun:
    """The state of one :func:`track_folder` run: the tracker's history, the read-ahead pool.

    :meth:`process` is the per-frame function given to
    :func:`~meshlab_filters.pipeline.run_frames.run_frames`.
    """

    def __init__(self, frames, output: RunFolder, tracker: SequenceTracker, *, init, preset, color: bool, force: bool,
                 workers: int, reference_diagonal):
        self.frames = frames
        self.output = output
        self.tracker = tracker
        self.init = init
        self.preset = preset
        self.color = color
        self.force = force
        self.workers = workers
        self.reference_diagonal = reference_diagonal
        self.stems = [f.stem for f in frames]
        self.position = {s: i for i, s in enumerate(self.stems)}
        #: frame index -> its final skeleton (or, for a failed frame, its prediction)
        self.known: dict[int, Skeleton] = {}
        # area ratios (part order, rounded as in report.json) of the tracked frames: the confidence's history
        self.known_areas: dict[int, np.ndarray] = {}
        # Loading, checking and the preset do not depend on other frames: with
        # workers > 1 they run ahead on a process pool while frames are tracked in order.
        self.pool = None
        self.pending: dict = {}
        if workers > 1:
            self.pool = ProcessPoolExecutor(max_workers=max(1, workers - 1), mp_context=mp.get_context("spawn"))

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def _is_done(self, stem: str) -> bool:
        return self.output.is_done(stem, RunLayout.frame_outputs(stem))

    def catch_up(self, i: int) -> None:
        """Give the tracker the skeletons of frames before ``i`` (read back on resume)."""
        tracker, output = self.tracker, self.output
        for k in range(i):
            if k in self.known:
                continue
            stem = self.stems[k]
            if self._is_done(stem):
                sk = read_skeleton(output.skeleton_path(stem))
                if tracker.reference is None:
                    m = adapter.load_mesh(output.mesh_path(stem))
                    tracker.set_reference(m.vertices, m.faces, sk)
                if tracker.color_model is not None:
                    frame_data = adapter.load_mesh(self.frames[k])
                    if frame_data.vertex_colors is not None:
                        tracker.color_model.update(frame_data.vertex_colors, np.load(output.labels_path(stem)))
                self.known[k] = sk
                e = output.frame_entry(stem) or {}
                if "area_ratios" in e:
                    self.known_areas[k] = np.array([float(e["area_ratios"][p]) for p in PART_NAMES])
        tracker.history = [self.known[k] for k in sorted(self.known) if k < i]
        tracker.area_history = [self.known_areas[k] for k in sorted(self.known_areas) if k < i]

    def prefetch(self, i: int) -> None:
        """Submit the preparation of frame ``i`` and the next ones still to do to the pool."""
        if self.pool is None:
            return
        for k in range(i, min(len(self.frames), i + self.workers + 1)):
            if k not in self.pending and (k == i or self.force or not self._is_done(self.stems[k])):
                self.pending[k] = self.pool.submit(prepare_frame, self.frames[k], self.preset, self.reference_diagonal)

    def process(self, frame: Path, stem: str) -> dict:
        """Track one frame, write its outputs; return its record for ``report.json``."""
        tracker, output = self.tracker, self.output
        i = self.position[stem]
        self.catch_up(i)
        t0 = time.perf_counter()
        self.prefetch(i)
        try:
            fut = self.pending.pop(i, None)
            if fut is not None:
                raw_v, check, data, (t_load, t_preset) = fut.result()
            else:
                raw_v, check, data, (t_load, t_preset) = prepare_frame(frame, self.preset, self.reference_diagonal)
        except Exception:
            if tracker.history:
                self.known[i] = tracker.predict()
            raise
        input_vertices = raw_v
        t2 = time.perf_counter()
        t1 = min(t0 + t_load, t2)
        first = not tracker.history
        start = None
        if first:
            start = self.init
            if start is None:
                from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

                start = initialise_skeleton(data.vertices, data.faces).skeleton
        try:
            result = tracker.track(data.vertices, data.faces, initial_skeleton=start,
                                   vertex_colors=data.vertex_colors if self.color else None)
        except Exception:
            if tracker.history:
                self.known[i] = tracker.predict()      # tracking continues from the prediction
            raise
        self.known[i] = result.skeleton
        self.known_areas[i] = np.array([round(float(x), 6) for x in tracker.area_history[-1]])
        t3 = time.perf_counter()
        seg = result.segmentation
        labels_in = labels_on_input_vertices(input_vertices, data.vertices, seg.labels)
        conf = result.confidence.to_dict() if result.confidence is not None else None
        written = result.skeleton
        if conf is not None:
            # the contract's optional per-part ``confidence`` key (joints and rotations unchanged)
            written = result.skeleton.copy()
            written.extra["confidence"] = conf["confidence"]
        write_skeleton(output.skeleton_path(stem), written)
        atomic_save_npy(output.labels_path(stem), labels_in.astype(np.int64))
        adapter.save_mesh(output.mesh_path(stem),
                          MeshData(data.vertices, data.faces, vertex_colors=part_colors(seg.labels),
                                   vertex_quality=seg.labels.astype(np.float64)))
        if first:
            # rebuild the reference from the files just written, exactly as a resumed run will
            m = adapter.load_mesh(output.mesh_path(stem))
            tracker.set_reference(m.vertices, m.faces, read_skeleton(output.skeleton_path(stem)))
        t4 = time.perf_counter()
        return {**check.as_dict(), "input_vertices": int(len(input_vertices)), "vertices": int(len(data.vertices)),
                "faces": int(len(data.faces)), "total_area": seg.total_area,
                "area_ratios": {k: round(x, 6) for k, x in seg.area_ratios.items()},
                "fused_regions": ["+".join(g) for g in seg.fused_regions],
                "missing_parts": list(seg.missing_parts), "realignments": result.iterations,
                "moves": [round(m, 5) for m in result.moves], "converged": result.converged,
                **({"recovery": tracker.recovery[-1]} if tracker.recovery and tracker.recovery[-1] else {}),
                **({"confidence": conf["confidence"], "confidence_weakest": {p: w for p, w in conf["weakest"].items() if w},
                    "uncertain_parts": list(result.confidence.uncertain())} if conf is not None else {}),
                "timings": {"load": round(t1 - t0, 4), "preset": round(t2 - t1, 4),
                            "track": round(t3 - t2, 4), "save": round(t4 - t3, 4)}}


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
    t0 = time.perf_counter()
    raw_v, raw_f, raw_c = adapter.load_raw_arrays(frame)
    check = check_frame(raw_v, raw_f, vertex_colors=raw_c, name=Path(frame).name, reference_diagonal=reference_diagonal)
    ms = _meshset_from_data(check.data) if check.repairs else adapter.load_meshset(frame)
    t1 = time.perf_counter()
    if preset is not None:
        from meshlab_filters.meshlab.mlx import run_preset

        run_preset(ms, preset)
    data = adapter.current_data(ms)
    return raw_v, check, data, (t1 - t0, time.perf_counter() - t1)


def _reference_diagonal(frames, k: int = 5):
    """Median bounding-box diagonal of the first ``k`` readable frames (the sequence's unit)."""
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


def _meshset_from_data(data):
    """A MeshSet holding ``data`` with vertex normals computed (for repaired frames)."""
    ms = adapter.pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(data), data.name or "frame")
    ms.compute_normal_per_vertex()
    ms.clear_filter_script()
    return ms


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
