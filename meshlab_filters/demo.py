"""The main job on built-in data: generate a synthetic sequence, then run every stage on it.

Stages run through the same code paths as the command line, so the demo is
what a user would do by hand: ``synth`` → ``track`` → ``register`` →
``report`` (a stage whose module is not installed is skipped with a notice;
without tracking the cleanup preset runs instead).
"""
from __future__ import annotations

import contextlib
import importlib
import logging
import re
import time
from pathlib import Path

from .errors import MeshlabFiltersError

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
    check_log = logging.getLogger("meshlab_filters.check_frame")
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


def _available(module: str) -> bool:
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        return False


def run_demo(out, *, frames: int = 20, vertices: int = 15000, motion: str = "turn360", seed: int = 7,
             progress: bool | None = None) -> Path:
    """Run the whole pipeline on a generated sequence; return the run's output folder.

    Writes ``out/synthetic`` (frames and ground truth) and ``out/run`` (the
    contract's output folder of a sequence run). ``progress=False`` runs every
    stage with ``--no-progress``.
    """
    from .cli import main as _main

    def cli(argv):
        return _main((["--no-progress"] if progress is False else []) + list(argv))

    out = Path(out)
    synth_dir, run_dir = out / "synthetic", out / "run"
    t0 = time.perf_counter()
    if not _available("meshlab_filters.synthetic.command"):
        raise DemoError("the synthetic data generator is not installed; the demo needs it")
    _stage(cli, ["synth", "--motion", motion, "--frames", str(frames), "--vertices", str(vertices),
                 "--seed", str(seed), "--out", str(synth_dir)])
    frames_dir = synth_dir / "frames"
    if _available("meshlab_filters.track_command"):
        with _known_defects_quiet():
            _stage(cli, ["track", str(frames_dir), "--out", str(run_dir)])
        if _available("meshlab_filters.register_command"):
            _stage(cli, ["register", str(run_dir), "--window", "2", "--features", "20"])
        if _available("meshlab_filters.report_command"):
            _stage(cli, ["report", str(run_dir), "--gt", str(synth_dir / "gt")])
    else:
        log.warning("tracking is not installed: running the cleanup preset only")
        _stage(cli, ["run-preset", "cleanup", str(frames_dir), "--out", str(run_dir)])
    log.info("demo finished in %.1f s: results in %s (ground truth in %s)", time.perf_counter() - t0,
             run_dir.resolve(), (synth_dir / "gt").resolve())
    return run_dir


def _stage(cli, argv) -> None:
    log.info("== meshlab-filters %s", " ".join(argv))  # what a user would type (global options left out)
    code = cli(argv)
    if code not in (0, None):
        raise DemoError(f"stage 'meshlab-filters {' '.join(argv)}' exited with status {code}")
