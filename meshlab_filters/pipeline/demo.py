"""The main job on built-in data: generate a synthetic sequence, then run every stage on it.

Each stage calls the library function its command calls, so the demo is what
a user would do by hand: ``synth`` → ``track`` → ``register`` → ``report``
(:func:`~meshlab_filters.synthetic.generate_sequence`,
:func:`~meshlab_filters.pipeline.track_folder.track_folder`,
:func:`~meshlab_filters.pipeline.register_folder.register_tracked_folder`,
:func:`~meshlab_filters.io.write_report.write_report`); the log shows the
command line of each stage.
"""
from __future__ import annotations

import contextlib
import logging
import re
import time
from pathlib import Path

from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.run_folder import RunLayout
from meshlab_filters.io.write_report import write_report
from meshlab_filters.pipeline.register_folder import register_tracked_folder
from meshlab_filters.pipeline.track_folder import track_folder

log = logging.getLogger(__name__)


class DemoError(MeshlabFiltersError):
    """A stage of the demo failed (its own messages say why)."""


#: What the synthetic generator's frames are known to hold, as :mod:`meshlab_filters.check_frame` words it.
#: A few frames have a doubled triangle (two faces on the same three vertices, back to back) left by the
#: decimation to the target vertex count: the check removes one of the two, which leaves one non-manifold
#: edge per pair. Neither matters for tracking; the demo says so once instead of once per frame.
KNOWN_SYNTHETIC_DEFECTS = (re.compile(r": removed \d+ duplicate faces$"),
                           re.compile(r": \d+ non-manifold edges \(the cleanup preset repairs them\)$"))


class _KnownDefectsToDebug(logging.Filter):
    """Demote the check's messages about the generator's known defects to DEBUG; count them."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno > logging.DEBUG and any(p.search(record.getMessage()) for p in KNOWN_SYNTHETIC_DEFECTS):
            self.count += 1
            record.levelno, record.levelname = logging.DEBUG, "DEBUG"
            return logging.getLogger(record.name).isEnabledFor(logging.DEBUG)
        return True


@contextlib.contextmanager
def _known_defects_quiet():
    """While tracking the demo's own frames: the known defects of the generator at debug level only."""
    check_log = logging.getLogger("meshlab_filters.preprocessing.check_frame")
    quiet = _KnownDefectsToDebug()
    check_log.addFilter(quiet)
    log.debug("the synthetic generator's frames have known defects: a few hold a doubled triangle (two faces on the "
              "same three vertices, back to back, left by decimation); the frame check removes one of the pair, which "
              "leaves one non-manifold edge; both are harmless here (the cleanup preset would repair them) and are "
              "reported at debug level only (recorded per frame in report.json)")
    try:
        yield quiet
    finally:
        check_log.removeFilter(quiet)


def run_demo(out, *, frames: int = 20, vertices: int = 15000, motion: str = "turn360", seed: int = 7,
             progress: bool | None = None) -> Path:
    """Run the whole pipeline on a generated sequence; return the run's output folder.

    Writes ``out/synthetic`` (frames and ground truth) and ``out/run`` (the
    contract's output folder of a sequence run). ``progress=False``: no
    progress display in any stage.

    Raises
    ------
    DemoError
        A stage failed (the message names it and says why).
    """
    from meshlab_filters.synthetic import generate_sequence

    out = Path(out)
    synth_dir, run_dir = out / "synthetic", out / "run"
    gt_dir = synth_dir / "gt"
    frames_dir = synth_dir / "frames"
    t0 = time.perf_counter()
    with _stage("synth", "--motion", motion, "--frames", frames, "--vertices", vertices, "--seed", seed,
                "--out", synth_dir):
        written = generate_sequence(synth_dir, motion=motion, frames=frames, vertices=vertices, seed=seed,
                                    progress=progress is not False)
        log.info("wrote %s", written)
    with _stage("track", frames_dir, "--out", run_dir), _known_defects_quiet():
        summary = track_folder(frames_dir, run_dir, progress=progress)
        log.info("track: %d frames tracked, %d already done, %d failed", len(summary.done), len(summary.skipped),
                 len(summary.failed))
        if summary.exit_status != 0:
            raise DemoError(f"no frame could be tracked (details in {RunLayout(run_dir).report_json})")
    with _stage("register", run_dir):
        reg = register_tracked_folder(run_dir, progress=progress)
        log.info("register: %d of %d frames registered in %.1f s", reg["written"], reg["frames"], reg["seconds"])
    with _stage("report", run_dir, "--gt", gt_dir):
        page = write_report(run_dir, gt_dir=gt_dir)
        log.info("report: open %s", page.resolve())
    log.info("demo finished in %.1f s: results in %s (ground truth in %s)", time.perf_counter() - t0,
             run_dir.resolve(), gt_dir.resolve())
    return run_dir


@contextlib.contextmanager
def _stage(command: str, *args):
    """Log the command line of a stage (what a user would type; global options left out); a failure
    inside becomes a :class:`DemoError` that names the stage."""
    argv = " ".join([command, *(str(a) for a in args)])
    log.info("== meshlab-filters %s", argv)
    try:
        yield
    except (MeshlabFiltersError, ValueError, FileExistsError, ImportError, OSError) as exc:
        raise DemoError(f"stage 'meshlab-filters {argv}' failed: {exc}") from exc
