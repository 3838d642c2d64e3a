"""Each input mesh of a run written back with its labels, in its own file format.

``labels/<stem>.npy`` holds one part id per vertex of the *input* file, in
its vertex order (the contract). :func:`export_labelled` reads each input
frame again and writes a copy of it into another folder with vertex quality =
part id and vertex colour = part colour (``body_model.PART_COLORS``, grey for
unassigned vertices), keeping its vertices, their order and its faces, so
that any tool that opens the input file opens the labelled one the same way.

What each format holds:

- PLY: colour and quality (part id);
- OBJ and OFF: colour only (neither format has a per-vertex quality), so
  there the part is told by its colour, or by ``labels/<stem>.npy``;
- STL holds triangles only, no per-vertex colour or value, so an STL frame
  (and any other format MeshLab cannot save colours in) is written as PLY
  under the same stem.

Other per-vertex data of the input (its own colours, texture coordinates) is
not carried over: the copy is the geometry and the labels.
"""
from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import N_PARTS, part_color_table
from meshlab_filters.errors import InvalidMeshError, MeshlabFiltersError
from meshlab_filters.io.run_folder import LABELS_DIR, MESHES_DIR, SKELETONS_DIR, is_inside

log = logging.getLogger(__name__)

#: Formats written back as they came, with what they keep of the labels.
KEEPS = {".ply": ("colour", "quality"), ".obj": ("colour",), ".off": ("colour",)}
#: The format of a frame whose own format cannot hold vertex colours.
FALLBACK = ".ply"


class LabelledExportError(MeshlabFiltersError, ValueError):
    """An export of labelled input meshes was asked for with arguments that do not fit the run."""


def labelled_name(input_path) -> str:
    """File name of the labelled copy of ``input_path`` (same name; ``<stem>.ply`` for formats without colours)."""
    p = Path(input_path)
    return p.name if p.suffix.lower() in KEEPS else p.stem + FALLBACK


def plan_labelled_export(out_dir, dest=None, *, frames_dir=None) -> tuple:
    """Check the arguments against the run, writing nothing; return ``(run, [(stem, input, output)], dest)``.

    Raises
    ------
    LabelledExportError
        No frames folder known, a destination inside the input folder or the
        run's own ``meshes/``/``labels/``/``skeletons/``, or no labelled frame.
    meshlab_filters.run_data.RunFolderError
        Not a run folder.
    """
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.io.run_folder import list_frames

    run = load_run(out_dir)
    if frames_dir is None:
        frames_dir = run.input_dir
        if frames_dir is None:
            raise LabelledExportError(f"{out_dir}: report.json does not say which folder of frames was tracked; "
                                      "give it with --frames")
        log.info("input frames taken from report.json: %s", frames_dir)
    frames_dir = Path(frames_dir).absolute()
    files = {p.stem: p for p in list_frames(frames_dir)}
    dest = Path(dest).absolute() if dest is not None else run.layout.labelled_dir
    real_dest, real_frames = Path(os.path.realpath(dest)), Path(os.path.realpath(frames_dir))
    if is_inside(real_dest, real_frames):
        raise LabelledExportError(f"{dest}: inside the input folder {frames_dir}; expected a folder elsewhere "
                                  "(inputs are never written to)")
    for sub in (MESHES_DIR, LABELS_DIR, SKELETONS_DIR):
        if is_inside(real_dest, Path(os.path.realpath(run.path / sub))):
            raise LabelledExportError(f"{dest}: inside the run's own {sub}/ folder; expected a folder of its own")
    if dest.exists() and not dest.is_dir():
        raise LabelledExportError(f"{dest}: expected a folder to write into, found a file")
    jobs, no_labels, no_input = [], [], []
    for frame in run.frames:
        if not frame.labels_path.is_file():
            no_labels.append(frame.stem)
            continue
        recorded = frame.entry.get("file")
        src = frames_dir / recorded if recorded and (frames_dir / recorded).is_file() else files.get(frame.stem)
        if src is None:
            no_input.append(frame.stem)
            continue
        jobs.append((frame.stem, src, dest / labelled_name(src)))
    if no_input:
        raise LabelledExportError(f"{frames_dir}: no input file for {len(no_input)} labelled frames "
                                  f"({', '.join(no_input[:3])}{', ...' if len(no_input) > 3 else ''}); expected the "
                                  "folder of frames this run tracked")
    if not jobs:
        raise LabelledExportError(f"{run.path}: no labels/*.npy to export; did every frame fail?")
    if no_labels:
        log.warning("%d frames have no labels and are left out: %s", len(no_labels),
                    ", ".join(no_labels[:5]) + (", ..." if len(no_labels) > 5 else ""))
    return run, jobs, dest


def write_labelled_mesh(src, labels, path) -> None:
    """Write the mesh file ``src`` to ``path`` (atomically) with vertex colour = part colour, quality = part id.

    Raises
    ------
    InvalidMeshError
        ``src`` cannot be read, or its vertex count is not that of ``labels``.
    """
    from meshlab_filters.meshlab import adapter

    labels = np.asarray(labels)
    vertices, faces, _ = adapter.load_raw_arrays(src)
    if len(vertices) != len(labels):
        raise InvalidMeshError(f"{src}: {len(vertices)} vertices, but the run's labels are for {len(labels)}; "
                               "expected the input file this run tracked")
    if not np.isfinite(vertices).all():
        raise InvalidMeshError(f"{src}: {int((~np.isfinite(vertices).all(axis=1)).sum())} vertices with NaN or "
                               "infinite coordinates, which no mesh format can write back in place")
    ids = np.clip(labels.astype(np.int64), 0, N_PARTS)
    colours = np.hstack([part_color_table()[ids] / 255.0, np.ones((len(ids), 1))])
    m = adapter.pymeshlab.Mesh(vertex_matrix=np.asarray(vertices, np.float64),
                               face_matrix=np.asarray(faces, np.int32).reshape(-1, 3),
                               v_color_matrix=colours, v_scalar_array=ids.astype(np.float64))
    ms = adapter.pymeshlab.MeshSet()
    ms.add_mesh(m, Path(src).stem)
    ext = Path(path).suffix.lower()
    kw = {"save_vertex_color": True}
    if ext == ".ply":
        kw.update(save_vertex_quality=True, binary=True)
    else:  # pymeshlab's OFF writer puts colours before normals, which its reader takes the other way round
        kw.update(save_vertex_normal=False)
    adapter.save_current_mesh_atomic(ms, Path(path), **kw)


def export_labelled(out_dir, dest=None, *, frames_dir=None, progress: bool | None = None) -> list:
    """Write every labelled input frame of a run, with its labels, into ``dest`` in its own format.

    Parameters
    ----------
    out_dir : path
        The run's output folder.
    dest : path, optional
        Folder to write into (default ``OUT/labelled``); never the input folder.
    frames_dir : path, optional
        The folder of input frames the run tracked (default: the one
        ``report.json`` names).
    progress : bool, optional
        False: no progress display.

    Returns
    -------
    list of Path
        The files written, in frame order.

    Raises
    ------
    LabelledExportError
        Arguments that do not fit the run (checked before anything is written).
    InvalidMeshError
        An input file that cannot be read or does not match its labels.
    """
    from meshlab_filters.progress import progress_bar

    t0 = time.perf_counter()
    run, jobs, dest = plan_labelled_export(out_dir, dest, frames_dir=frames_dir)
    converted = sorted({src.suffix.lower() for _, src, _ in jobs if src.suffix.lower() not in KEEPS})
    if converted:
        log.warning("%s files hold no vertex colours or quality, so those frames are written as PLY",
                    "/".join(s.lstrip(".").upper() for s in converted))
    no_quality = sorted({src.suffix.lower() for _, src, _ in jobs if src.suffix.lower() in KEEPS
                         and "quality" not in KEEPS[src.suffix.lower()]})
    if no_quality:
        log.info("%s files hold vertex colours but no vertex quality: there the part is told by its colour",
                 "/".join(s.lstrip(".").upper() for s in no_quality))
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, src, path in progress_bar(jobs, desc="export-labelled", enabled=progress):
        write_labelled_mesh(src, run[stem].labels, path)
        written.append(path)
    log.info("wrote %d labelled meshes in %s", len(written), dest)
    from meshlab_filters.io.run_folder import record_stage

    record_stage(run.path, "export-labelled", parameters={"frames": str(jobs[0][1].parent), "out": str(dest)},
                 seconds=time.perf_counter() - t0, summary={"written": len(written), "as_ply": converted},
                 outputs=[dest])
    return written
