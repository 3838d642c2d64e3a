"""The main job on built-in data: generate a synthetic sequence, then run every stage on it.

Stages run through the same code paths as the command line, so the demo is
what a user would do by hand: ``synth`` → ``track`` → ``register`` →
``report`` (a stage whose module is not installed is skipped with a notice;
without tracking the cleanup preset runs instead).
"""
from __future__ import annotations

import importlib
import logging
import time
from pathlib import Path

from .errors import MeshlabFiltersError

log = logging.getLogger(__name__)


class DemoError(MeshlabFiltersError):
    """A stage of the demo failed (its own messages say why)."""


def _available(module: str) -> bool:
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        return False


def run_demo(out, *, frames: int = 20, vertices: int = 15000, motion: str = "turn360", seed: int = 7) -> Path:
    """Run the whole pipeline on a generated sequence; return the run's output folder.

    Writes ``out/synthetic`` (frames and ground truth) and ``out/run`` (the
    contract's output folder of a sequence run).
    """
    from .cli import main as cli

    out = Path(out)
    synth_dir, run_dir = out / "synthetic", out / "run"
    t0 = time.perf_counter()
    if not _available("meshlab_filters.synthetic.command"):
        raise DemoError("the synthetic data generator is not installed; the demo needs it")
    _stage(cli, ["synth", "--motion", motion, "--frames", str(frames), "--vertices", str(vertices),
                 "--seed", str(seed), "--out", str(synth_dir)])
    frames_dir = synth_dir / "frames"
    if _available("meshlab_filters.track_command"):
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
    log.info("== meshlab-filters %s", " ".join(argv))
    code = cli(argv)
    if code not in (0, None):
        raise DemoError(f"stage 'meshlab-filters {' '.join(argv)}' exited with status {code}")
