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
import os
import threading
import time
from pathlib import Path

import numpy as np

from meshlab_filters.io.atomic import atomic_save_npy, atomic_write_text
from meshlab_filters.io.run_folder import FRAME_EXTENSIONS, RunFolder, RunLayout, SequenceError, list_frames, natural_key
from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.model.skeleton import Skeleton, read_skeleton, write_skeleton
from meshlab_filters.pipeline.run_frames import RunSummary, run_frames, unique_stems
from meshlab_filters.preprocessing.check_frame import check_frame, check_sequence, check_skeleton_fits
from meshlab_filters.tracking.options import TrackingOptions

log = logging.getLogger(__name__)

__all__ = ["track_folder", "prepare_frame", "labels_on_input_vertices", "areas_csv_text"]

#: Display names of segmentation filters that ``track`` skips in a preset (it segments itself).
_SEGMENTATION_DISPLAY_NAMES = frozenset({
    "Segmentation: Hierarchical Skeleton-based (thesis 4.2)",
    "Tracking: Segmentation and Skeleton Realignment (thesis 4.2-4.3)",
})


def track_folder(frames_dir, out_dir, *, skeleton=None, preset=None, options: TrackingOptions | None = None,
                 force: bool = False, progress: bool | None = None, workers: int = 1, follow: bool = False,
                 idle: float | None = None, settle: float = 0.2, poll: float = 0.05,
                 stop: threading.Event | None = None, **overrides) -> RunSummary:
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
        Progress over the frames (:func:`meshlab_filters.progress.progress_bar`; not with ``follow``).
    workers : int
        With more than 1, loading, checking and the preset of the next frames
        run ahead on ``workers - 1`` processes while frames are tracked in
        order (the outputs are the same).
    follow : bool
        Live capture: watch ``frames_dir`` and track each new frame as soon as
        it is completely written (see Notes), keeping ``report.json`` and
        ``areas.csv`` current after every frame, until ``stop`` is set or
        ``idle`` seconds pass without a new frame. The folder may be empty at
        the start (it must exist).
    idle : float, optional
        With ``follow``: stop after this many seconds in which no file of the
        folder appeared or changed (default: only ``stop`` ends the run).
    settle : float
        With ``follow``: seconds a frame's size and modification time must stay
        unchanged before it is read.
    poll : float
        With ``follow``: seconds between two looks at the folder.
    stop : threading.Event, optional
        With ``follow``: set it (e.g. from a SIGINT handler) to end the run after
        the frame being tracked; every file is complete and the folder resumes.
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
    prediction. Each input frame is read from disk once per run (the frames
    read to find the sequence's unit are kept until they are tracked).

    With ``follow`` a file is read only once its size and modification time
    have not changed for ``settle`` seconds, and it is tracked only if it then
    parses as a mesh; otherwise it is tried again later (a truncated PLY does
    not parse; the stability check is what guards formats without counts,
    such as OBJ). A frame that stays unreadable (for ``max(1 s, 5 × settle)``)
    is tracked, and so recorded as failed, once a later frame is ready, or when
    the run ends. The next frames settle while one is tracked, so a backlog
    does not wait ``settle`` per frame. Hidden files
    (``.*``) and files whose extension is not a mesh format (``*.part``,
    ``*.tmp``) are never read. Frames are expected in natural order of name; a
    frame that appears after a later one was tracked is left for a later
    ``track`` run (a warning says so). Following does not change the
    parameters: a later ``track`` of the same folder resumes, and the outputs
    are those of one ``track`` run over the same frames.
    """
    opts = TrackingOptions.from_keywords(options, **overrides)
    if follow:
        given = Path(frames_dir)
        if not given.is_dir():
            raise SequenceError(f"{given}: not a folder of frames (--follow watches an existing folder)")
        frames = []
    else:
        frames = list_frames(frames_dir)
    init = skeleton
    if init is not None and not isinstance(init, Skeleton):
        init = read_skeleton(init)
    parsed, preset_sha = _tracking_preset(preset)
    params = {**opts.record(),
              "preset": None if preset is None else str(preset), "preset_sha256": preset_sha,
              "skeleton": None if skeleton is None else (str(skeleton) if not isinstance(skeleton, Skeleton) else "given"),
              "init_sha256": None if init is None else hashlib.sha256(init.joints.tobytes()).hexdigest()[:16]}
    from meshlab_filters.tracking.track_frame import SequenceTracker

    tracker = SequenceTracker(options=opts)
    # without a preset no frame needs a MeshSet: frames are read with numpy where they can be
    reader = _FrameReader(meshset=parsed is not None)

    with RunFolder(out_dir, input_dir=frames_dir, command="track", parameters=params) as output:
        output.make_frame_dirs()
        run = _TrackingRun([], output, tracker, init=init, preset=parsed, color=opts.color, force=force,
                           workers=workers, reader=reader, skeleton_name=params["skeleton"] or "the given skeleton")
        try:
            if follow:
                summary = _follow(Path(frames_dir).absolute(), output, run, idle=idle, settle=settle,
                                  poll=poll, stop=stop)
            else:
                output.stage["warnings"] = check_sequence(frames)
                run.add_frames(frames)
                run.start()
                summary = run_frames(frames, output, run.process, outputs=RunLayout.frame_outputs, force=force,
                                     desc="track", progress=progress)
        finally:
            run.close()
            _write_areas(output, run.stems)
    return summary


def _write_areas(output: RunFolder, stems) -> None:
    """``areas.csv`` of the frames done so far (atomically)."""
    rows = []
    for stem in stems:
        e = output.frame_entry(stem)
        if e and e.get("status") == "done" and "area_ratios" in e:
            rows.append((stem, float(e["total_area"]), e["area_ratios"]))
    atomic_write_text(output.areas_csv, areas_csv_text(rows))


def _frame_files(folder: Path) -> list[Path]:
    """The mesh files of ``folder`` now (hidden files and other extensions left out), in natural order."""
    out = []
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return out
    for e in entries:
        if e.name.startswith(".") or os.path.splitext(e.name)[1].lower() not in FRAME_EXTENSIONS:
            continue
        try:
            if e.is_file():
                out.append(folder / e.name)
        except OSError:
            continue
    return sorted(out, key=lambda p: natural_key(p.name))


def _follow(folder: Path, output: RunFolder, run: "_TrackingRun", *, idle, settle, poll,
            stop) -> RunSummary:
    """The ``follow`` loop of :func:`track_folder`: track frames as they are completely written."""
    summary = RunSummary()
    t_start = time.perf_counter()
    stop = stop or threading.Event()
    seen: dict[Path, tuple] = {}           # file -> ((size, mtime_ns), monotonic time that signature was first seen)
    broken: dict[Path, float] = {}         # stable files that did not parse -> when that was first found
    handled: set[Path] = set()             # files given to the tracker (or refused) in this run
    stems: dict[str, Path] = {}
    last_key = None                        # natural key of the last frame handled
    warned: set[Path] = set()
    last_activity = time.monotonic()
    _warm_up(automatic_start=run.init is None, meshset=run.preset is not None)
    if run.pool is not None:
        log.info("track --follow: frames are read here as they arrive, so --workers reads none ahead")
    log.info("track --follow: watching %s (stop with Ctrl-C%s)", folder,
             f" or after {idle:g} s without a new frame" if idle else "")

    def handle(frame: Path) -> None:
        nonlocal last_key
        handled.add(frame)
        broken.pop(frame, None)
        last_key = natural_key(frame.name)
        if frame.stem in stems:
            _, dup = unique_stems([stems[frame.stem], frame])
            why = dup[frame.name]
            log.error("%s: %s", frame.name, why)
            summary.failed[frame.name] = why
            output.record(frame.name, "failed", file=frame.name, error=why)
            return
        stems[frame.stem] = frame
        run.add_frames([frame])
        s = run_frames([frame], output, run.process, outputs=RunLayout.frame_outputs, force=run.force,
                       desc="track", progress=False)
        summary.done += s.done
        summary.skipped += s.skipped
        summary.failed.update(s.failed)
        _write_areas(output, run.stems)
        if s.done:
            log.info("track --follow: %s tracked (%d so far)", frame.name, len(summary.done))

    def settled(f: Path) -> bool:
        """Whether ``f``'s size and modification time are those it had ``settle`` seconds ago (or more)."""
        nonlocal last_activity
        try:
            st = f.stat()
        except OSError:
            return False                   # removed or renamed meanwhile
        sig, t = (st.st_size, st.st_mtime_ns), time.monotonic()
        old = seen.get(f)
        if old is None or old[0] != sig:
            seen[f] = (sig, t)
            last_activity = t
            return False
        return t - old[1] >= settle

    while not stop.is_set():
        files = [f for f in _frame_files(folder) if f not in handled]
        present = set(files)
        for f in [f for f in seen if f not in present]:
            del seen[f]
        for f in files:                    # every file's signature now: the settling of the next frames
            settled(f)                     # runs while the current one is tracked
        for n, f in enumerate(files):
            if last_key is not None and natural_key(f.name) <= last_key:
                if f not in warned:
                    warned.add(f)
                    log.warning("%s arrived after a later frame was tracked: not tracked by this run "
                                "(a later 'track' of the folder takes it)", f.name)
                continue
            if not settled(f):
                break                      # not complete yet: later frames wait for it (natural order)
            if not run.reader.try_read(f):
                now = time.monotonic()
                since = broken.setdefault(f, now)
                seen[f] = (seen[f][0], now)  # parse again after another settling interval
                later = files[n + 1] if n + 1 < len(files) else None
                if (later is not None and now - since >= max(1.0, 5 * settle) and settled(later)
                        and run.reader.try_read(later)):
                    handle(f)              # it stays unreadable while a later frame is complete: recorded as failed
                    continue
                break
            if not run.started:
                _start_when_ready(run, files[n:], settled)
            handle(f)
            last_activity = time.monotonic()
            if stop.is_set():
                break
        if stop.is_set():
            break
        if idle is not None and time.monotonic() - last_activity >= idle:
            for f in sorted(broken, key=lambda p: natural_key(p.name)):  # what a plain 'track' would record
                if f not in handled:
                    handle(f)
            log.info("track --follow: no new frame for %g s; stopping", idle)
            break
        stop.wait(poll)
    if stop.is_set():
        log.info("track --follow: stopped; %d frames tracked, a later 'track' of the folder resumes",
                 len(summary.done))
    output.stage["warnings"] = check_sequence(run.frames)
    output.save_report()
    summary.seconds = time.perf_counter() - t_start
    return summary


def _warm_up(*, automatic_start: bool, meshset: bool = True) -> None:
    """Import what reading and tracking the first frame needs (the mesh reader and writer, pymeshlab and
    its custom filters when a preset needs a MeshSet, the segmentation, the automatic initialisation)
    before the first frame arrives, so that a followed capture does not pay them on its first frame."""
    t0 = time.perf_counter()
    import meshlab_filters.io.read_mesh  # noqa: F401
    import meshlab_filters.io.write_mesh  # noqa: F401

    if meshset:
        adapter.pymeshlab.MeshSet  # noqa: B018 (the import is the point)
    import meshlab_filters.segmentation.segment_by_skeleton  # noqa: F401

    if automatic_start:
        import meshlab_filters.skeleton.initialise_from_geodesic_bands  # noqa: F401
    log.debug("track --follow: imports done in %.2f s", time.perf_counter() - t0)


def _start_when_ready(run: "_TrackingRun", files, settled) -> None:
    """Start ``run`` before its first frame ``files[0]`` (read already): the sequence's unit from it and
    the frames after it that are complete now (up to 5 in all)."""
    ready = [files[0]]
    for g in files[1:5]:
        if not (settled(g) and run.reader.try_read(g)):
            break
        ready.append(g)
    run.start(ready)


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


def _check_initial_skeleton(init: Skeleton, frames, name: str, reader: "_FrameReader") -> None:
    """Check the given first-frame skeleton against the first readable frame (unit, position)."""
    for f in frames:
        try:
            v0 = reader.read(f)[1]
        except Exception:
            continue
        check_skeleton_fits(init, v0[np.isfinite(v0).all(axis=1)], name=name)
        break


class _FrameReader:
    """Reads each input frame from disk once per run.

    A frame read before its turn (to find the sequence's unit, to check the
    initial skeleton, to see that a followed file is complete) is kept until
    :meth:`take` hands it to :func:`prepare_frame`. A read that fails is kept
    too (the same error is raised again) unless it was a :meth:`try_read`.
    """

    def __init__(self, *, meshset: bool = True):
        self._kept: dict[Path, object] = {}
        #: whether reads give a MeshSet (``adapter.load_frame(..., meshset=...)``)
        self.meshset = meshset

    def __contains__(self, frame) -> bool:
        return Path(frame) in self._kept

    def read(self, frame):
        """``adapter.load_frame(frame)``, read now or kept from an earlier read (and still kept)."""
        key = Path(frame)
        if key not in self._kept:
            try:
                self._kept[key] = adapter.load_frame(frame, meshset=self.meshset)
            except Exception as exc:
                self._kept[key] = exc
        got = self._kept[key]
        if isinstance(got, Exception):
            raise got
        return got

    def try_read(self, frame) -> bool:
        """Read ``frame`` if it parses (kept); False, and nothing kept, when it does not (yet)."""
        key = Path(frame)
        if key in self._kept and not isinstance(self._kept[key], Exception):
            return True
        try:
            self._kept[key] = adapter.load_frame(frame, meshset=self.meshset)
        except Exception as exc:
            self._kept.pop(key, None)
            log.debug("%s does not parse yet: %s", key.name, exc)
            return False
        return True

    def discard(self, frame) -> None:
        """Forget the kept read of ``frame`` (a frame done by an earlier run)."""
        self._kept.pop(Path(frame), None)

    def take(self, frame):
        """The kept read of ``frame`` (removed from the cache), or None when it was not read yet."""
        got = self._kept.pop(Path(frame), None)
        if isinstance(got, Exception):
            raise got
        return got


class _TrackingRun:
    """The state of one :func:`track_folder` run: the tracker's history, the read-ahead pool.

    :meth:`process` is the per-frame function given to
    :func:`~meshlab_filters.pipeline.run_frames.run_frames`; frames are added
    with :meth:`add_frames` (all at once, or one by one as they arrive) and
    :meth:`start` is called before the first is processed.
    """

    def __init__(self, frames, output: RunFolder, tracker, *, init, preset, color: bool, force: bool,
                 workers: int, reader: _FrameReader, skeleton_name: str = "the given skeleton"):
        self.frames: list[Path] = []
        self.output = output
        self.tracker = tracker
        self.init = init
        self.preset = preset
        self.color = color
        self.force = force
        self.workers = workers
        self.reader = reader
        self.skeleton_name = skeleton_name
        self.reference_diagonal = None
        self.started = False
        self.stems: list[str] = []
        self.position: dict[str, int] = {}
        #: frame index -> its final skeleton (or, for a failed frame, its prediction)
        self.known: dict[int, Skeleton] = {}
        # area ratios (part order, rounded as in report.json) of the tracked frames: the confidence's history
        self.known_areas: dict[int, np.ndarray] = {}
        # their recovery records and surface centroids (report.json): the rest of the tracker's state
        self.known_recovery: dict[int, dict] = {}
        self.known_centroid: dict[int, list] = {}
        # Loading, checking and the preset do not depend on other frames: with
        # workers > 1 they run ahead on a process pool while frames are tracked in order.
        self.pool = None
        self.pending: dict = {}
        if workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(max_workers=max(1, workers - 1), mp_context=mp.get_context("spawn"))
        self.add_frames(frames)

    def add_frames(self, frames) -> None:
        for f in frames:
            f = Path(f)
            if f.stem not in self.position:
                self.position[f.stem] = len(self.frames)
            self.frames.append(f)
            self.stems.append(f.stem)

    def start(self, frames=None) -> None:
        """Find the sequence's unit (the frames read for it are kept for their turn) and check the
        initial skeleton against it, before any frame is tracked."""
        frames = self.frames if frames is None else frames
        self.reference_diagonal = _reference_diagonal(frames, self.reader)
        if self.init is not None:  # a skeleton in another unit or frame stops the run before any frame
            _check_initial_skeleton(self.init, frames, self.skeleton_name, self.reader)
        self.started = True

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
                    m = adapter.load_mesh(output.mesh_path(stem), normals=False)
                    tracker.set_reference(m.vertices, m.faces, sk)
                if tracker.color_model is not None:
                    loaded = (self.reader.take(self.frames[k])
                              or adapter.load_frame(self.frames[k], meshset=self.reader.meshset))
                    # the input file's colours, in its vertex order as the labels (what the MeshSet gave
                    # for a file without NaN vertices)
                    colors = loaded[3]
                    if colors is not None:
                        tracker.color_model.update(colors, np.load(output.labels_path(stem)))
                else:
                    self.reader.discard(self.frames[k])
                self.known[k] = sk
                e = output.frame_entry(stem) or {}
                if "area_ratios" in e:
                    self.known_areas[k] = np.array([float(e["area_ratios"][p]) for p in PART_NAMES])
                self.known_recovery[k] = e.get("recovery") or {}
                if e.get("centroid") is not None:
                    self.known_centroid[k] = e["centroid"]
        before = sorted(k for k in self.known if k < i)
        tracker.resume([self.known[k] for k in before],
                       area_history=[self.known_areas[k] for k in sorted(self.known_areas) if k < i],
                       recovery=[self.known_recovery.get(k) or {} for k in before],
                       last_centroid=self.known_centroid.get(i - 1))

    def prefetch(self, i: int) -> None:
        """Submit the preparation of frame ``i`` and the next ones still to do to the pool
        (not those already read here: they are prepared from that read)."""
        if self.pool is None:
            return
        for k in range(i, min(len(self.frames), i + self.workers + 1)):
            if (k not in self.pending and self.frames[k] not in self.reader
                    and (k == i or self.force or not self._is_done(self.stems[k]))):
                self.pending[k] = self.pool.submit(prepare_frame, self.frames[k], self.preset, self.reference_diagonal)

    #: A first frame whose own initialisation scores at least this is used without trying others
    #: (:func:`~meshlab_filters.tracking.choose_initial_frame.choose_initial_frame`'s ``good_score``).
    GOOD_INITIALISATION = 0.8

    def automatic_start(self, i: int, data) -> tuple:
        """Frame ``i``'s starting skeleton without a given one, and what was done (for ``report.json``).

        Frame ``i`` itself when its initialisation is well defined (score >= :attr:`GOOD_INITIALISATION`);
        otherwise the best-defined frame of the rest of the sequence
        (:func:`~meshlab_filters.tracking.choose_initial_frame.choose_initial_frame`, through contact when no
        frame is well defined), tracked backwards to frame ``i`` in memory. The frames of that backward pass
        are read once more.
        """
        from meshlab_filters.errors import SkeletonInitialisationError
        from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

        try:
            own = initialise_skeleton(data.vertices, data.faces)
            if own.score >= self.GOOD_INITIALISATION:
                return own.skeleton, {"frame": self.stems[i], "score": round(float(own.score), 4)}
        except SkeletonInitialisationError as exc:
            log.info("frame %s cannot be initialised (%s): choosing the best-defined frame of the sequence",
                     self.stems[i], exc)
        from meshlab_filters.tracking.choose_initial_frame import choose_initial_frame
        from meshlab_filters.tracking.track_frame import SequenceTracker

        cache = {0: data}

        def load(k):
            if k not in cache:
                cache.clear()
                cache[k] = prepare_frame(self.frames[i + k], self.preset, self.reference_diagonal)[2]
            return cache[k].vertices, cache[k].faces

        n = len(self.frames) - i
        # every 5th frame of a long sequence; of a short one, more of its frames
        choice = choose_initial_frame(load, n, step=max(1, min(5, n // 10)))
        record = {"frame": self.stems[i + choice.index], **choice.record()}
        record["candidates"] = [self.stems[i + k] for k in choice.candidates]
        record["scores"] = {self.stems[i + int(k)]: v for k, v in record["scores"].items()}
        record["reasons"] = {self.stems[i + int(k)]: v for k, v in record["reasons"].items()}
        del record["index"]
        skeleton = choice.skeleton
        if choice.index > 0:
            # track from the chosen frame back to frame i: its skeleton starts the sequence
            back = SequenceTracker(options=self.tracker.options)
            for k in range(choice.index, -1, -1):
                v, f = load(k)
                skeleton = back.track(v, f, initial_skeleton=choice.skeleton if k == choice.index else None).skeleton
            record["tracked_back"] = choice.index
        log.info("initialised on %s (score %.2f%s)%s", record["frame"], choice.score,
                 ", through contact" if choice.through_contact else "",
                 f", tracked back {choice.index} frames to {self.stems[i]}" if choice.index else "")
        return skeleton, record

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
                raw_v, check, data, (t_load, t_preset) = prepare_frame(frame, self.preset, self.reference_diagonal,
                                                                       loaded=self.reader.take(frame))
        except Exception:
            if tracker.history:
                self.known[i] = tracker.predict()
            raise
        input_vertices = raw_v
        t2 = time.perf_counter()
        t1 = min(t0 + t_load, t2)
        first = not tracker.history
        start = None
        initialisation = None
        if first:
            start = self.init
            if start is None:
                start, initialisation = self.automatic_start(i, data)
        try:
            result = tracker.track(data.vertices, data.faces, initial_skeleton=start,
                                   vertex_colors=data.vertex_colors if self.color else None)
        except Exception:
            if tracker.history:
                self.known[i] = tracker.predict()      # tracking continues from the prediction
            raise
        self.known[i] = result.skeleton
        self.known_areas[i] = np.array([round(float(x), 6) for x in tracker.area_history[-1]])
        self.known_recovery[i] = tracker.recovery[-1] if tracker.recovery else {}
        centroid = tracker.last_centroid
        if centroid is not None:
            self.known_centroid[i] = [float(x) for x in centroid]
        t3 = time.perf_counter()
        from meshlab_filters.segmentation.segment_by_skeleton import part_colors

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
            m = adapter.load_mesh(output.mesh_path(stem), normals=False)
            tracker.set_reference(m.vertices, m.faces, read_skeleton(output.skeleton_path(stem)))
        t4 = time.perf_counter()
        return {**check.as_dict(), "input_vertices": int(len(input_vertices)), "vertices": int(len(data.vertices)),
                "faces": int(len(data.faces)), "total_area": seg.total_area,
                "area_ratios": {k: round(x, 6) for k, x in seg.area_ratios.items()},
                "fused_regions": ["+".join(g) for g in seg.fused_regions],
                "missing_parts": list(seg.missing_parts), "realignments": result.iterations,
                "moves": [round(m, 5) for m in result.moves], "converged": result.converged,
                **({"recovery": tracker.recovery[-1]} if tracker.recovery and tracker.recovery[-1] else {}),
                **({"centroid": self.known_centroid[i]} if i in self.known_centroid else {}),
                **({"initialisation": initialisation} if initialisation else {}),
                **({"confidence": conf["confidence"], "confidence_weakest": {p: w for p, w in conf["weakest"].items() if w},
                    "uncertain_parts": list(result.confidence.uncertain())} if conf is not None else {}),
                "timings": {"load": round(t1 - t0, 4), "preset": round(t2 - t1, 4),
                            "track": round(t3 - t2, 4), "save": round(t4 - t3, 4)}}


def prepare_frame(frame, preset, reference_diagonal, *, loaded=None):
    """Load, check (and repair) one frame and run the preset on it: the per-frame work
    that does not depend on any other frame.

    Parameters
    ----------
    frame : path
    preset : Preset or None
    reference_diagonal : float or None
        The sequence's unit (:func:`~meshlab_filters.preprocessing.check_frame.check_frame`).
    loaded : tuple, optional
        ``adapter.load_frame(frame, ...)`` when the file was read already (it is not read again).
        Without a preset the file is read with numpy where it can be (no MeshSet, pymeshlab not
        imported), a repaired frame too (:func:`_working_data`); a preset goes through a MeshSet.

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
    source, raw_v, raw_f, raw_c = adapter.load_frame(frame, meshset=preset is not None) if loaded is None else loaded
    check = check_frame(raw_v, raw_f, vertex_colors=raw_c, name=Path(frame).name, reference_diagonal=reference_diagonal)
    ms = None
    if check.repairs:
        if preset is None and not hasattr(source, "current_mesh"):
            source = _working_data(check.data)  # read with numpy: no MeshSet needed
        else:
            ms = _meshset_from_data(check.data)
    t1 = time.perf_counter()
    if preset is not None:
        from meshlab_filters.meshlab.mlx import run_preset

        ms = ms if ms is not None else adapter.frame_meshset(source, frame)
        run_preset(ms, preset)
    if ms is not None:
        data = adapter.current_data(ms)
    elif isinstance(source, MeshData):
        data = source
    else:
        data = adapter.frame_data(source, Path(frame).name)
    return raw_v, check, data, (t1 - t0, time.perf_counter() - t1)


def _reference_diagonal(frames, reader: _FrameReader | None = None, k: int = 5):
    """Median bounding-box diagonal of the first ``k`` readable frames (the sequence's unit).

    The frames are read through ``reader`` (kept there for their turn)."""
    reader = reader or _FrameReader()
    diags = []
    for f in frames:
        if len(diags) >= k:
            break
        try:
            v = reader.read(f)[1]
        except Exception:
            continue
        v = v[np.isfinite(v).all(axis=1)]
        if len(v) > 2:
            diags.append(float(np.linalg.norm(np.ptp(v, axis=0))))
    return float(np.median(diags)) if diags else None


def _working_data(data) -> MeshData:
    """What ``adapter.current_data(_meshset_from_data(data))`` gives, without pymeshlab: the same vertices
    and faces, colours as pymeshlab stores them (bytes ``floor(255 c)``, read back as ``k / 255``; the
    colours of a frame are its file's ``k / 255``, which this keeps; white when none), quality (zero when
    none), the same name; no normals (the tracker does not take them). ``tests/io/test_numpy_mesh_io.py``
    compares the two."""
    # a pymeshlab Mesh built from arrays has vertex colours (white unless given) and quality (zero)
    colors = np.ones((len(data.vertices), 4))
    if data.vertex_colors is not None:
        colors = np.floor(np.clip(data.vertex_colors, 0.0, 1.0) * 255.0) / 255.0
    quality = data.vertex_quality if data.vertex_quality is not None else np.zeros(len(data.vertices))
    return MeshData(data.vertices, data.faces, vertex_colors=colors, vertex_quality=quality, name=data.name or "frame")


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
