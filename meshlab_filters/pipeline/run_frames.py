"""The loop over the frames of a sequence run: resumable, one failed frame does not stop the others.

:func:`run_frames` calls ``process(frame_path, stem) -> dict`` on every frame
of a sequence in order; :func:`run_frames_parallel` does the same for
independent frames on a pool of processes. Both skip the frames the
:class:`~meshlab_filters.io.run_folder.RunFolder` says are done (same
parameters, outputs present), record each frame's status, timings and error
in its ``report.json``, and return a :class:`RunSummary`. Frames whose stems
collide (``f1.ply`` and ``f1.obj``: outputs are named by stem) are recorded as
failed, all but the first.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.run_folder import RunFolder

log = logging.getLogger(__name__)

__all__ = ["RunSummary", "run_frames", "run_frames_parallel", "unique_stems"]

@dataclass
class RunSummary:
    """What a sequence run did."""

    done: list = field(default_factory=list)
    skipped: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def exit_status(self) -> int:
        """0 when the run went on to the end (failed frames are recorded in report.json),
        1 when no frame could be processed at all."""
        return 0 if (self.done or self.skipped or not self.failed) else 1

    def __repr__(self) -> str:
        return (f"<RunSummary {len(self.done)} done, {len(self.skipped)} already done, {len(self.failed)} failed, "
                f"{self.seconds:.1f} s>")


def unique_stems(frames: list[Path]) -> tuple[list[Path], dict]:
    """Split frames into those with a unique stem and duplicates (``{file: reason}``)."""
    seen, keep, dup = {}, [], {}
    for f in frames:
        if f.stem in seen:
            dup[f.name] = f"same stem as {seen[f.stem].name}: outputs are named by stem, so only the first is used"
        else:
            seen[f.stem] = f
            keep.append(f)
    return keep, dup


def _drop_duplicate_stems(frames, output: RunFolder, summary: RunSummary) -> list:
    """Frames with a unique stem; the others are recorded as failed (outputs are named by stem)."""
    frames, dups = unique_stems(list(frames))
    for name, why in dups.items():
        log.error("%s: %s", name, why)
        summary.failed[name] = why
        output.record(name, "failed", file=name, error=why)
    return frames


def run_frames(frames: list[Path], output: RunFolder, process: Callable, *, outputs: Callable = lambda stem: (),
               force: bool = False, desc: str = "frames", progress: bool | None = None) -> RunSummary:
    """Run ``process(frame_path, stem) -> dict`` over frames, resumably.

    Frames already done (same parameters, outputs present) are skipped unless
    ``force``. A frame whose ``process`` raises is recorded as failed with its
    error and the run goes on. ``outputs(stem)`` lists the files (relative to
    the output folder) a finished frame must have.
    """
    from meshlab_filters.progress import progress_bar

    summary = RunSummary()
    t0 = time.perf_counter()
    frames = _drop_duplicate_stems(frames, output, summary)
    bar = progress_bar(frames, desc=desc, unit="frame", enabled=progress)
    for frame in bar:
        stem = frame.stem
        if not force and output.is_done(stem, outputs(stem)):
            summary.skipped.append(stem)
            continue
        t = time.perf_counter()
        try:
            info = process(frame, stem) or {}
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # one bad frame must not stop the others
            msg = f"{type(exc).__name__}: {exc}" if not isinstance(exc, MeshlabFiltersError) else str(exc)
            log.error("%s failed: %s", frame.name, msg)
            log.debug("traceback", exc_info=True)
            summary.failed[stem] = msg
            output.record(stem, "failed", file=frame.name, error=msg, seconds=round(time.perf_counter() - t, 4))
            continue
        output.record(stem, "done", file=frame.name, seconds=round(time.perf_counter() - t, 4), **info)
        summary.done.append(stem)
    summary.seconds = time.perf_counter() - t0
    return summary


def run_frames_parallel(frames: list[Path], output: RunFolder, process: Callable, *, workers: int = 2,
                        outputs: Callable = lambda stem: (), force: bool = False, desc: str = "frames",
                        progress: bool | None = None) -> RunSummary:
    """:func:`run_frames` for independent frames, on a pool of ``workers`` processes.

    ``process(frame_path, stem) -> dict`` must be picklable (a module-level
    function or a :func:`functools.partial` of one); it writes its own output
    files (atomically). Only this process writes ``report.json``, as frames
    finish, in any order.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from meshlab_filters.progress import progress_bar

    if workers <= 1:
        return run_frames(frames, output, process, outputs=outputs, force=force, desc=desc, progress=progress)
    summary = RunSummary()
    t0 = time.perf_counter()
    frames = _drop_duplicate_stems(frames, output, summary)
    todo = []
    for frame in frames:
        if not force and output.is_done(frame.stem, outputs(frame.stem)):
            summary.skipped.append(frame.stem)
        else:
            todo.append(frame)
    bar = progress_bar(total=len(todo), desc=desc, unit="frame", enabled=progress)
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_timed, process, frame, frame.stem): frame for frame in todo}
        for fut in as_completed(futures):
            frame = futures[fut]
            stem = frame.stem
            ok, info, seconds = fut.result()
            if ok:
                output.record(stem, "done", file=frame.name, seconds=round(seconds, 4), **(info or {}))
                summary.done.append(stem)
            else:
                log.error("%s failed: %s", frame.name, info)
                summary.failed[stem] = info
                output.record(stem, "failed", file=frame.name, error=info, seconds=round(seconds, 4))
            bar.update(1)
    bar.close()
    summary.seconds = time.perf_counter() - t0
    return summary


def _timed(process, frame, stem):
    """Run one frame in a worker; never raises (the error comes back as text)."""
    t = time.perf_counter()
    try:
        return True, process(frame, stem), time.perf_counter() - t
    except Exception as exc:
        msg = f"{type(exc).__name__}: {exc}" if not isinstance(exc, MeshlabFiltersError) else str(exc)
        return False, msg, time.perf_counter() - t
