"""MeshLab project files (``.mlp``) of a tracked run: the segmented mesh and the skeleton as layers.

For every frame, ``OUT/projects/<stem>.mlp`` opens in MeshLab with two layers:
the segmented working mesh (``meshes/<stem>.ply``: colour = part colour,
quality = part id) and its skeleton, an edge mesh written to
``skeleton_layers/<stem>.ply`` (joints as vertices, bones as PLY ``edge``
elements, which MeshLab reads). A project for a range of frames holds every
frame of the range as layers, only the first visible.

Every file a project names sits in a folder beside ``projects/`` and is named
``../<folder>/<file>``: MeshLab (and pymeshlab) resolve each layer's path from
the folder of the layer loaded before it, and such a path is right from all
of them.
"""
from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.run_folder import MESHES_DIR, SKELETON_LAYERS_DIR, RunLayout
from meshlab_filters.model.skeleton import read_skeleton, write_skeleton_ply

log = logging.getLogger(__name__)


_IDENTITY = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 "


def project_text(layers) -> str:
    """MeshLab project XML for ``layers``: a list of ``(label, relative filename, visible)``."""
    out = io.StringIO()
    out.write("<!DOCTYPE MeshLabDocument>\n<MeshLabProject>\n <MeshGroup>\n")
    for label, filename, visible in layers:
        out.write(f"  <MLMesh filename={quoteattr(filename)} label={quoteattr(label)} visible=\"{int(bool(visible))}\">\n")
        out.write(f"   <MLMatrix44>\n{_IDENTITY}\n</MLMatrix44>\n  </MLMesh>\n")
    out.write(" </MeshGroup>\n <RasterGroup/>\n</MeshLabProject>\n")
    return out.getvalue()


class ExportError(MeshlabFiltersError, ValueError):
    """An export of a run was asked for with arguments that do not fit the run."""


def _frames(out: Path) -> list:
    layout = RunLayout(out)
    if not out.is_dir():
        raise ExportError(f"{out}: no such folder; expected the output folder of a 'track' run")
    if not layout.meshes_dir.is_dir():
        raise ExportError(f"{out}: no meshes/ folder: is this the output folder of a 'track' run?")
    stems = layout.mesh_stems()
    if not stems:
        raise ExportError(f"{layout.meshes_dir}: no segmented meshes (*.ply) to export; did every frame fail?")
    return stems


def check_frame_range(frame_range, n_frames: int) -> tuple | None:
    """``frame_range`` as ``(a, b)`` ints with ``1 <= a <= b <= n_frames``, or :class:`ExportError`."""
    if frame_range is None:
        return None
    try:
        a, b = (int(x) for x in frame_range)
    except (TypeError, ValueError):
        raise ExportError(f"expected a frame range (first, last), got {frame_range!r}") from None
    if not (1 <= a <= b <= n_frames):
        raise ExportError(f"expected a frame range within 1-{n_frames} (the run has {n_frames} frames), "
                          f"got {a}-{b}")
    return a, b


@dataclass
class ExportPlan:
    """What an export of a run's MeshLab projects (and previews) will write, checked before anything is.

    Attributes
    ----------
    out : Path
        The run's output folder.
    stems : list of str
        Frames with a segmented mesh, in natural order.
    skeletons : dict
        stem -> Skeleton, for the frames that have one (all read, so a bad file stops the export first).
    frame_range : (int, int) or None
        1-based inclusive range for the range project.
    project_dir : Path
        Where the ``.mlp`` files go.
    preview_dir : Path or None
        Where the preview PNGs go (None: no previews).
    """

    out: Path
    stems: list
    skeletons: dict
    frame_range: tuple | None
    project_dir: Path
    preview_dir: Path | None = None

    @property
    def relative_layers(self) -> bool:
        """Whether layers are named ``../<folder>/<file>`` (projects in ``OUT/projects``) or by absolute path."""
        return self.project_dir == RunLayout(self.out).projects_dir


def plan_export(out_dir, *, frame_range=None, previews: bool = False, project_dir=None, preview_dir=None) -> ExportPlan:
    """Check every argument of an export against the run, writing nothing.

    Parameters
    ----------
    out_dir : path
        A tracked run's output folder.
    frame_range : (int, int), optional
        1-based inclusive range of frames for a range project.
    previews : bool
        Whether preview pictures will be drawn (they need skeletons).
    project_dir, preview_dir : path, optional
        Where to write (default ``OUT/projects`` and ``OUT/previews``).

    Raises
    ------
    ExportError
        Not a run folder, no meshes, a range outside the run, previews without
        any skeleton, or a destination that is a file.
    InvalidSkeletonError
        A skeleton file of the run is unreadable.
    """
    out = Path(out_dir).absolute()
    layout = RunLayout(out)
    stems = _frames(out)
    rng = check_frame_range(frame_range, len(stems))
    skeletons = {}
    for stem in stems:
        sk = layout.skeleton_path(stem)
        if sk.is_file():
            skeletons[stem] = read_skeleton(sk)
    proj = Path(project_dir).absolute() if project_dir is not None else layout.projects_dir
    prev = None
    if previews:
        if not skeletons:
            raise ExportError(f"{out}: previews draw each frame's skeleton, and no frame has one in skeletons/")
        prev = Path(preview_dir).absolute() if preview_dir is not None else layout.previews_dir
    for d in (proj, prev):
        if d is not None and d.exists() and not d.is_dir():
            raise ExportError(f"{d}: expected a folder to write into, found a file")
    return ExportPlan(out, stems, skeletons, rng, proj, prev)


def write_projects(out_dir, *, frame_range: tuple | None = None, project_dir=None, plan: ExportPlan | None = None) -> list:
    """Write one ``.mlp`` per frame (and one for ``frame_range``) into ``OUT/projects``.

    Every argument is checked (:func:`plan_export`) before anything is written.

    Parameters
    ----------
    out_dir : path
        A tracked run's output folder.
    frame_range : (int, int), optional
        1-based inclusive range of frames (in natural order) for a range project.
    project_dir : path, optional
        Where to write the projects instead of ``OUT/projects`` (layers are
        then named by absolute path).
    plan : ExportPlan, optional
        An already checked plan (then the other arguments are not used).

    Returns
    -------
    list of Path
        The project files written.

    Raises
    ------
    ExportError
        See :func:`plan_export`; nothing is written.
    """
    import time

    t_start = time.perf_counter()
    if plan is None:
        plan = plan_export(out_dir, frame_range=frame_range, project_dir=project_dir)
    out, stems, proj, frame_range = plan.out, plan.stems, plan.project_dir, plan.frame_range
    skel_dir = RunLayout(out).skeleton_layers_dir

    def name(folder, stem):
        return f"../{folder}/{stem}.ply" if plan.relative_layers else str(out / folder / f"{stem}.ply")

    proj.mkdir(parents=True, exist_ok=True)
    skel_dir.mkdir(parents=True, exist_ok=True)
    written = []
    have_skel = set(plan.skeletons)
    for stem in stems:
        layers = [(f"{stem} segmented", name(MESHES_DIR, stem), True)]
        if stem in have_skel:
            write_skeleton_ply(skel_dir / f"{stem}.ply", plan.skeletons[stem])
            layers.append((f"{stem} skeleton", name(SKELETON_LAYERS_DIR, stem), True))
        atomic_write_text(proj / f"{stem}.mlp", project_text(layers))
        written.append(proj / f"{stem}.mlp")
    if frame_range is not None:
        a, b = frame_range
        layers = []
        for k, stem in enumerate(stems[a - 1:b]):
            layers.append((f"{stem} segmented", name(MESHES_DIR, stem), k == 0))
            if stem in have_skel:
                layers.append((f"{stem} skeleton", name(SKELETON_LAYERS_DIR, stem), k == 0))
        path = proj / f"frames_{a}-{b}.mlp"
        atomic_write_text(path, project_text(layers))
        written.append(path)
    log.info("wrote %d MeshLab projects in %s", len(written), proj)
    from meshlab_filters.io.run_folder import record_stage

    record_stage(out, "export-mlp", parameters={"frame_range": None if frame_range is None else list(frame_range)},
                 seconds=time.perf_counter() - t_start,
                 summary={"projects": len(written), "frames_without_skeleton": [s for s in stems if s not in have_skel]},
                 outputs=[proj, skel_dir])
    return written


def write_previews(plan: ExportPlan, *, progress: bool | None = None) -> list:
    """A front/side preview PNG per frame with a skeleton, into ``plan.preview_dir``, with a progress display.

    Parameters
    ----------
    plan : ExportPlan
        From :func:`plan_export` with ``previews=True``.
    progress : bool, optional
        False: no progress display (see :func:`meshlab_filters.progress.progress_bar`).

    Returns
    -------
    list of Path
        The pictures written.
    """
    import numpy as np

    from meshlab_filters.meshlab import adapter
    from meshlab_filters.progress import progress_bar
    from meshlab_filters.io.render_previews import render_preview

    if plan.preview_dir is None:
        raise ExportError("expected a plan made with previews=True, got one without previews")
    import time

    t_start = time.perf_counter()
    stems = [s for s in plan.stems if s in plan.skeletons]
    skipped = len(plan.stems) - len(stems)
    if skipped:
        log.info("previews: %d frames have no skeleton and get no picture", skipped)
    written = []
    for stem in progress_bar(stems, desc="previews", enabled=progress):
        data = adapter.load_mesh(RunLayout(plan.out).mesh_path(stem))
        labels = (np.rint(data.vertex_quality).astype(int) if data.vertex_quality is not None
                  else np.zeros(data.n_vertices, int))
        dest = plan.preview_dir / f"{stem}.png"
        render_preview(dest, data.vertices, data.faces, labels, plan.skeletons[stem], title=stem)
        written.append(dest)
    log.info("wrote %d previews in %s", len(written), plan.preview_dir)
    from meshlab_filters.io.run_folder import record_stage

    record_stage(plan.out, "previews", parameters={}, seconds=time.perf_counter() - t_start,
                 summary={"pictures": len(written), "frames_without_skeleton": len(plan.stems) - len(stems)},
                 outputs=[plan.preview_dir])
    return written


def export_meshlab(out_dir, *, frame_range=None, previews: bool = False, project_dir=None, preview_dir=None,
                   progress: bool | None = None) -> list:
    """MeshLab projects of a run (and, with ``previews``, a preview picture per frame).

    Every argument is checked against the run first (:func:`plan_export`);
    when one does not fit, nothing is written.

    Returns
    -------
    list of Path
        The projects, then the pictures, written.
    """
    plan = plan_export(out_dir, frame_range=frame_range, previews=previews, project_dir=project_dir,
                       preview_dir=preview_dir)
    written = write_projects(plan.out, plan=plan)
    if previews:
        written += write_previews(plan, progress=progress)
    return written
