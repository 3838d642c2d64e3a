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
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ._atomic import atomic_write_text
from .errors import MeshlabFiltersError
from .sequence import natural_key
from .skeleton import read_skeleton, write_skeleton_ply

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


def _frames(out: Path) -> list:
    if not (out / "meshes").is_dir():
        raise MeshlabFiltersError(f"{out}: no meshes/ folder: is this the output folder of a 'track' run?")
    return sorted((p.stem for p in (out / "meshes").glob("*.ply")), key=natural_key)


def write_projects(out_dir, *, frame_range: tuple | None = None) -> list:
    """Write one ``.mlp`` per frame (and one for ``frame_range``) into ``OUT/projects``.

    Parameters
    ----------
    out_dir : path
        A tracked run's output folder.
    frame_range : (int, int), optional
        1-based inclusive range of frames (in natural order) for a range project.

    Returns
    -------
    list of Path
        The project files written.
    """
    out = Path(out_dir)
    stems = _frames(out)
    proj = out / "projects"
    proj.mkdir(parents=True, exist_ok=True)
    skel_dir = out / "skeleton_layers"
    skel_dir.mkdir(parents=True, exist_ok=True)
    written = []
    have_skel = set()
    for stem in stems:
        layers = [(f"{stem} segmented", f"../meshes/{stem}.ply", True)]
        sk = out / "skeletons" / f"{stem}.json"
        if sk.is_file():
            write_skeleton_ply(skel_dir / f"{stem}.ply", read_skeleton(sk))
            layers.append((f"{stem} skeleton", f"../skeleton_layers/{stem}.ply", True))
            have_skel.add(stem)
        atomic_write_text(proj / f"{stem}.mlp", project_text(layers))
        written.append(proj / f"{stem}.mlp")
    if frame_range is not None:
        a, b = frame_range
        if not (1 <= a <= b <= len(stems)):
            raise MeshlabFiltersError(f"frame range {a}-{b} is outside 1-{len(stems)}")
        layers = []
        for k, stem in enumerate(stems[a - 1:b]):
            layers.append((f"{stem} segmented", f"../meshes/{stem}.ply", k == 0))
            if stem in have_skel:
                layers.append((f"{stem} skeleton", f"../skeleton_layers/{stem}.ply", k == 0))
        path = proj / f"frames_{a}-{b}.mlp"
        atomic_write_text(path, project_text(layers))
        written.append(path)
    log.info("wrote %d MeshLab projects in %s", len(written), proj)
    return written
