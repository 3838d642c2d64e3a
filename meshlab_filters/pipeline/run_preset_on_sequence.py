"""Run an MLX preset on every frame of a sequence (``meshlab-filters run-preset``)."""
from __future__ import annotations

import functools
import hashlib
import logging
import time
from pathlib import Path

from meshlab_filters.meshlab import adapter
from meshlab_filters.meshlab.mlx import preset_to_text, read_preset, check_preset, run_preset
from meshlab_filters.io.run_folder import MESHES_DIR, RunFolder, RunLayout, list_frames
from meshlab_filters.pipeline.run_frames import RunSummary, run_frames_parallel

log = logging.getLogger(__name__)


def _preset_frame(preset, out_dir: str, frame: Path, stem: str) -> dict:
    """Load one frame, run the preset, save ``meshes/<stem>.ply`` of ``out_dir``; return its record."""
    t0 = time.perf_counter()
    ms = adapter.load_meshset(frame)
    n_in = ms.current_mesh().vertex_number()
    t1 = time.perf_counter()
    run_preset(ms, preset)
    t2 = time.perf_counter()
    m = ms.current_mesh()
    adapter.save_current_mesh_atomic(ms, RunLayout(out_dir).mesh_path(stem), binary=True,
                                     save_vertex_color=m.has_vertex_color(), save_vertex_quality=m.has_vertex_scalar())
    t3 = time.perf_counter()
    return {"input_vertices": n_in, "vertices": m.vertex_number(), "faces": m.face_number(),
            "timings": {"load": round(t1 - t0, 4), "preset": round(t2 - t1, 4), "save": round(t3 - t2, 4)}}


def run_preset_on_sequence(preset, frames_dir, out_dir, *, force: bool = False, workers: int = 1,
                           progress: bool | None = None) -> RunSummary:
    """Apply ``preset`` to each frame of ``frames_dir``; write ``out_dir/meshes/<stem>.ply``.

    Parameters
    ----------
    preset : str or path
        An MLX file or the name of a shipped preset (``cleanup``, ``decimate``).
    frames_dir : path
        Folder of frames (never written to).
    out_dir : path
        Output folder (contract layout; ``report.json`` records every frame).
    force : bool
        Redo frames already done.
    workers : int
        Frames are independent here: with ``workers > 1`` they run on a pool of
        processes (the outputs are the same).

    Returns
    -------
    RunSummary
    """
    parsed = read_preset(preset)
    check_preset(parsed)  # a bad preset stops the run before any frame
    text = preset_to_text(parsed)
    params = {"preset": str(preset), "preset_sha256": hashlib.sha256(text.encode()).hexdigest()[:16]}
    frames = list_frames(frames_dir)
    with RunFolder(out_dir, input_dir=frames_dir, command="run-preset", parameters=params) as output:
        output.subdir(MESHES_DIR)
        process = functools.partial(_preset_frame, parsed, str(output.path))
        return run_frames_parallel(frames, output, process, workers=workers, outputs=RunLayout.mesh_output, force=force,
                                   desc="run-preset", progress=progress)
