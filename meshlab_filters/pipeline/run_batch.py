"""Many sequences at once: a local process pool, or a Dask distributed cluster.

``meshlab-filters batch SEQUENCES_DIR --out OUT`` finds every sequence under
``SEQUENCES_DIR`` (a sub-folder holding frames, or holding a ``frames/``
folder as synthetic sequences do), and tracks
(:func:`~meshlab_filters.pipeline.track_folder.track_folder`) then registers
(:func:`~meshlab_filters.pipeline.register_folder.register_tracked_folder`)
each, writing ``OUT/<sequence>/``. A sequence folder may hold its own first-frame
skeleton as ``init_skeleton.json`` (the ``skeleton`` of ``track_folder``); without
one, tracking starts from automatic initialisation. Sequences are independent, so they run in
parallel: ``--workers N`` local processes, or every worker of a Dask cluster
when ``--scheduler tcp://host:port`` is given. Each sequence runs exactly the
library functions of the single-sequence commands, so it is resumable the same
way, and a sequence that fails is recorded in ``OUT/batch_report.json`` while
the others go on.
"""
from __future__ import annotations

import json
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.io.run_folder import FRAME_EXTENSIONS, RunLayout, natural_key

log = logging.getLogger(__name__)

#: The batch's own record in its output folder: one entry per sequence.
BATCH_REPORT_NAME = "batch_report.json"


class BatchError(MeshlabFiltersError):
    """A batch cannot start (no sequences, bad scheduler address, ...)."""


def _has_frames(folder: Path) -> bool:
    return any(p.is_file() and p.suffix.lower() in FRAME_EXTENSIONS and not p.name.startswith(".") for p in folder.iterdir())


def find_sequences(root) -> dict:
    """``{name: frames folder}`` (absolute paths) for every sequence under ``root``, in natural order."""
    given = Path(root)
    root = given.absolute()
    if not root.is_dir():
        raise BatchError(f"{given}: not a folder of sequences")
    found = {}
    for sub in sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")), key=lambda p: natural_key(p.name)):
        if (sub / "frames").is_dir() and _has_frames(sub / "frames"):
            found[sub.name] = sub / "frames"
        elif _has_frames(sub):
            found[sub.name] = sub
    if not found:
        raise BatchError(f"{root}: no sequences found (expected sub-folders holding mesh frames, or a frames/ folder)")
    return found


def process_sequence(name: str, frames_dir: str, out_dir: str, *, track_options: dict | None = None,
                     register: bool = True, registration=None, worker: bool = True,
                     progress: bool | None = None) -> dict:
    """Track (and register) one sequence with the library functions of ``track`` and ``register``; never raises.

    Parameters
    ----------
    name, frames_dir, out_dir
        The sequence's name, its folder of frames, its output folder.
    track_options : dict, optional
        Keyword arguments of :func:`~meshlab_filters.pipeline.track_folder.track_folder`
        (``skeleton``, ``predictor``, ``max_iterations``, ...).
    register : bool
        Also run :func:`~meshlab_filters.pipeline.register_folder.register_tracked_folder`
        with the options ``registration`` when tracking went to the end.
    registration : TemporalRegistrationOptions, optional
        Default: ``TemporalRegistrationOptions()``.
    worker : bool
        Running in a worker process (its log lines get the sequence's name).
    progress : bool or None
        ``False``: no progress display.

    Returns
    -------
    dict
        ``status`` (``"done"``, ``"partial"``: some frames or the registration
        failed, ``"failed"``), ``track_exit`` and ``register_exit`` (the exit
        statuses the commands would give: 0, 1 when no frame could be tracked,
        2 for an error), ``error``, ``seconds``, and the track stage's ``frames`` summary.
    """
    import logging as _logging

    from meshlab_filters.pipeline.register_folder import register_tracked_folder
    from meshlab_filters.pipeline.track_folder import track_folder

    if worker:
        root = _logging.getLogger()
        for h in list(root.handlers):
            root.removeHandler(h)
        _logging.basicConfig(level=_logging.INFO, format=f"%(levelname)s [{name}]: %(message)s")
    t0 = time.perf_counter()
    result = {"sequence": name, "frames_dir": str(frames_dir), "out": str(out_dir)}
    # a worker process on the same terminal as the parent's bar draws no bars of its own (its progress
    # lines, without a terminal, are kept: they carry the sequence's name)
    quiet = progress is False or (worker and sys.stderr is not None and sys.stderr.isatty())
    stage_progress = False if quiet else None
    try:
        try:
            summary = track_folder(frames_dir, out_dir, **dict(track_options or {}), progress=stage_progress)
            code = summary.exit_status
        except MeshlabFiltersError as exc:
            log.error("track: %s", exc)
            code, result["error"] = 2, f"track: {exc}"
        result["track_exit"] = code
        if register and code == 0:
            try:
                register_tracked_folder(out_dir, options=registration, progress=stage_progress)
                result["register_exit"] = 0
            except MeshlabFiltersError as exc:
                log.error("register: %s", exc)
                result["register_exit"], result["error"] = 2, f"register: {exc}"
        failed_frames = _track_summary(out_dir).get("failed", 0)
        if code != 0:
            result["status"] = "failed"
        elif failed_frames or result.get("register_exit", 0) != 0:
            result["status"] = "partial"
        else:
            result["status"] = "done"
    except BaseException as exc:  # a worker must report, not die
        result["status"] = "failed"
        result["error"] = f"{type(exc).__name__}: {exc}"
    result["seconds"] = round(time.perf_counter() - t0, 3)
    result["frames"] = _track_summary(out_dir)
    return result


def _track_summary(out_dir) -> dict:
    try:
        rep = json.loads(RunLayout(out_dir).report_json.read_text())
        return rep.get("stages", {}).get("track", {}).get("summary", {})
    except (OSError, json.JSONDecodeError):
        return {}


@dataclass
class BatchSummary:
    """What a batch did, per sequence."""

    results: dict = field(default_factory=dict)
    seconds: float = 0.0
    backend: str = "processes"

    @property
    def ok(self) -> bool:
        return all(r.get("status") == "done" for r in self.results.values())

    def __repr__(self) -> str:
        n = len(self.results)
        done = sum(r.get("status") == "done" for r in self.results.values())
        return f"<BatchSummary {done}/{n} sequences done, {self.seconds:.1f} s on {self.backend}>"


def run_batch(sequences_dir, out_dir, *, workers: int = 1, scheduler: str | None = None,
              track_options: dict | None = None, register: bool = True, registration=None,
              progress: bool | None = None, connect_timeout: float = 30.0) -> BatchSummary:
    """Run every sequence of ``sequences_dir``; write ``out_dir/<name>/`` and ``out_dir/batch_report.json``.

    Parameters
    ----------
    workers : int
        Local worker processes (ignored with ``scheduler``).
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``); the
        sequences then run on its workers, which must see the same paths.
    track_options : dict, optional
        Keyword arguments of :func:`~meshlab_filters.pipeline.track_folder.track_folder`
        for every sequence; without ``skeleton``, a sequence's ``init_skeleton.json`` is used when it has one.
    register : bool
        Register each tracked sequence.
    registration : TemporalRegistrationOptions, optional
        The options of that registration (default: ``TemporalRegistrationOptions()``).
    progress : bool or None
        ``False``: no progress display.
    connect_timeout : float
        Seconds to wait for the scheduler.
    """
    from meshlab_filters.progress import progress_bar

    seqs = find_sequences(sequences_dir)
    out = Path(out_dir).resolve()
    src = Path(sequences_dir).resolve()
    if out == src or src in out.parents:
        raise BatchError(f"output folder {out} is inside the input folder {src}; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    kw = dict(register=register, registration=registration, progress=progress)
    jobs = {name: (name, str(frames), str(out / name)) for name, frames in seqs.items()}
    per_seq_options = {}
    for name, frames in seqs.items():
        opts = dict(track_options or {})
        init = next((p for p in (frames / "init_skeleton.json", frames.parent / "init_skeleton.json") if p.is_file()), None)
        if init is not None and opts.get("skeleton") is None:
            opts["skeleton"] = str(init)
        per_seq_options[name] = opts
    summary = BatchSummary(backend="dask" if scheduler else f"{workers} process{'' if workers == 1 else 'es'}")
    t0 = time.perf_counter()
    bar = progress_bar(total=len(jobs), desc="batch", unit="sequence", enabled=progress)

    def done(res):
        summary.results[res["sequence"]] = res
        bar.update(1)
        log.info("%s: %s in %.1f s", res["sequence"], res["status"], res["seconds"])
        _write_batch_report(out, summary, src)

    if scheduler:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise BatchError("--scheduler needs Dask distributed: pip install 'meshlab_filters[dask]'") from None
        try:
            client = Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise BatchError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        try:
            futures = [client.submit(process_sequence, *args, pure=False, track_options=per_seq_options[n], **kw)
                       for n, args in jobs.items()]
            for fut in as_completed(futures):
                done(fut.result())
        finally:
            client.close()
    elif workers <= 1:
        for n, args in jobs.items():
            done(process_sequence(*args, worker=False, track_options=per_seq_options[n], **kw))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed

        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futures = [pool.submit(process_sequence, *args, track_options=per_seq_options[n], **kw)
                       for n, args in jobs.items()]
            for fut in cf_completed(futures):
                done(fut.result())
    bar.close()
    summary.seconds = time.perf_counter() - t0
    _write_batch_report(out, summary, src)
    return summary


def _write_batch_report(out: Path, summary: BatchSummary, src: Path) -> None:
    data = {"format": "meshlab-filters-batch-report", "version": 1, "sequences_dir": str(src), "backend": summary.backend,
            "seconds": round(summary.seconds, 3), "sequences": summary.results}
    atomic_write_text(out / BATCH_REPORT_NAME, json.dumps(data, indent=1) + "\n")
