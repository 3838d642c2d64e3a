"""Check one frame before it is processed: refuse what cannot work, repair what can, say which.

Capture frames arrive broken in many ways. :func:`check_frame` turns each into
one clear sentence: a *problem* (the frame cannot be processed: it is recorded
as failed and the run goes on), a *repair* (done, and recorded), or a
*warning*. :func:`check_sequence` does the same for the folder as a whole (gaps
in the numbering, mixed formats).
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.segmentation import _kernels as _kernels
from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.geometry import face_areas
from meshlab_filters.model.mesh_data import MeshData

log = logging.getLogger(__name__)

#: Fewer faces than this cannot be a human body.
MIN_FACES = 200
#: A frame whose bounding-box diagonal differs from the reference by more than this factor is refused.
MAX_SCALE_RATIO = 5.0
#: Frames with more vertices are decimated to a working mesh first (labels still go to every input vertex).
MAX_WORKING_VERTICES = 200_000
#: Faces of that working mesh (about 50,000 vertices: finer than the 30,000 the benchmarks use).
WORKING_FACES = 100_000


class FrameRefused(InvalidMeshError):
    """The frame cannot be processed; the message says why."""


@dataclass
class FrameCheck:
    """Outcome of :func:`check_frame`: the (repaired) mesh and what was found."""

    data: MeshData
    kept_vertices: np.ndarray  # (n_input,) bool: input vertices kept in the (pre-decimation) mesh
    repairs: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    diagonal: float = 0.0

    def as_dict(self) -> dict:
        return {"repairs": list(self.repairs), "warnings": list(self.warnings)}

    def __repr__(self) -> str:
        return f"<FrameCheck {self.data.n_vertices} vertices, {len(self.repairs)} repairs, {len(self.warnings)} warnings>"


def check_frame(vertices, faces, *, vertex_colors=None, name: str | None = None,
                reference_diagonal: float | None = None, min_faces: int = MIN_FACES,
                max_scale_ratio: float = MAX_SCALE_RATIO, max_working_vertices: int = MAX_WORKING_VERTICES) -> FrameCheck:
    """Check and repair one frame given as raw arrays (NaN allowed: they are what is checked).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    vertex_colors : (n, 4) array_like of float, optional
    name : str, optional
        Frame name for messages.
    reference_diagonal : float, optional
        Bounding-box diagonal of the sequence's first good frame: a frame far
        larger or smaller is in another unit, and refused.

    Returns
    -------
    FrameCheck

    Raises
    ------
    FrameRefused
        Empty mesh, point cloud, no finite vertex, too few faces, wrong unit.
    """
    name = name or "frame"
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    repairs, warnings = [], []
    if len(v) == 0:
        raise FrameRefused(f"{name}: empty mesh (no vertices)")
    if len(f) == 0:
        raise FrameRefused(f"{name}: a point cloud without faces ({len(v)} points); a triangle mesh is needed")
    if f.min() < 0 or f.max() >= len(v):
        raise FrameRefused(f"{name}: face indices outside 0..{len(v) - 1}")
    keep_v = np.isfinite(v).all(axis=1)
    if not keep_v.all():
        bad = int((~keep_v).sum())
        if bad == len(v):
            raise FrameRefused(f"{name}: every vertex has NaN/Inf coordinates")
        repairs.append(f"removed {bad} vertices with NaN/Inf coordinates and the faces using them")
    good_f = keep_v[f].all(axis=1)
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    ff = f[good_f & ~degenerate]
    if (good_f & degenerate).any():
        repairs.append(f"removed {int((good_f & degenerate).sum())} degenerate faces (repeated vertex)")
    vv = np.where(keep_v[:, None], v, 0.0)
    if len(ff):
        area = face_areas(vv, ff)
        zero = area <= 1e-14 * max(float(np.ptp(vv[keep_v], axis=0).max()) ** 2, 1e-300)
        if zero.any():
            repairs.append(f"removed {int(zero.sum())} zero-area faces")
            ff = ff[~zero]
    if len(ff):
        first = _kernels.first_row_occurrences(_sorted_rows3(ff), len(v))  # np.unique(axis=0) is ~100x slower
        if len(first) < len(ff):
            repairs.append(f"removed {len(ff) - len(first)} duplicate faces")
            ff = ff[first]
    if len(ff) < min_faces:
        raise FrameRefused(f"{name}: only {len(ff)} usable faces (need at least {min_faces} for a body)")
    used = np.zeros(len(v), bool)
    used[ff.ravel()] = True
    n_unused = int((keep_v & ~used).sum())
    remap = np.full(len(v), -1, np.int64)
    remap[used] = np.arange(int(used.sum()))
    nv, nf = v[used], remap[ff]
    if n_unused:
        repairs.append(f"removed {n_unused} vertices used by no face")
    diag = float(np.linalg.norm(np.ptp(nv, axis=0)))
    if reference_diagonal:
        ratio = diag / reference_diagonal
        if ratio > max_scale_ratio or ratio < 1.0 / max_scale_ratio:
            raise FrameRefused(f"{name}: its size (bounding-box diagonal {diag:.4g}) is {ratio:.3g}× that of the first "
                               f"frame ({reference_diagonal:.4g}): a different unit? (every frame must use the same unit)")
    # orientation: a closed body has positive signed volume when its faces point outwards
    tri = nv[nf]
    signed = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
    if signed < 0:
        nf = nf[:, [0, 2, 1]]
        repairs.append("faces were inside out (normals pointing inwards): flipped")
    # non-manifold edges: reported; the cleanup preset repairs them
    u, w = np.concatenate([nf[:, 0], nf[:, 1], nf[:, 2]]), np.concatenate([nf[:, 1], nf[:, 2], nf[:, 0]])
    edges = np.column_stack([np.minimum(u, w), np.maximum(u, w)])   # = np.sort(..., axis=1), without the sort
    counts = _kernels.unique_row_counts(edges, len(nv))
    nonmanifold = int((counts > 2).sum())
    if nonmanifold:
        warnings.append(f"{nonmanifold} non-manifold edges (the cleanup preset repairs them)")
    colors = None if vertex_colors is None else np.asarray(vertex_colors, np.float64)[used]
    if colors is not None and len(colors) and float(np.ptp(colors[:, :3], axis=0).max()) == 0.0:
        colors = None  # readers fill a default colour where the file has none
    if colors is None:
        warnings.append("no vertex colours (colour refinement is off for this frame)")
    out = MeshData(nv, nf, vertex_colors=colors, name=name)
    if out.n_vertices > max_working_vertices:
        from meshlab_filters.preprocessing.decimate_with_fast_simplification import decimate_mesh

        target = min(WORKING_FACES, int(1.8 * max_working_vertices))
        res = decimate_mesh(out.vertices, out.faces, target_face_count=target)
        repairs.append(f"{out.n_vertices} vertices: decimated to a working mesh of {len(res.vertices)} vertices "
                       "(labels are still given for every input vertex)")
        out = MeshData(res.vertices, res.faces,
                       vertex_colors=None if colors is None else colors[res.source_vertex], name=name)
    for r in repairs:
        log.info("%s: %s", name, r)
    for w in warnings:
        log.warning("%s: %s", name, w)
    return FrameCheck(out, used, repairs, warnings, diag)


def _sorted_rows3(rows: np.ndarray) -> np.ndarray:
    """``np.sort(rows, axis=1)`` for ``(m, 3)`` integer rows, by a three-comparator sorting network
    (``np.sort`` along rows of three costs ~5x more)."""
    a, b, c = rows[:, 0], rows[:, 1], rows[:, 2]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    first, rest = np.minimum(lo, c), np.maximum(lo, c)
    return np.column_stack([first, np.minimum(hi, rest), np.maximum(hi, rest)])


def check_sequence(frames) -> list:
    """Warnings about a sequence as a whole: gaps in the frame numbering, mixed file formats."""
    frames = [Path(p) for p in frames]
    warnings = []
    numbers = []
    for p in frames:
        m = re.search(r"(\d+)(?!.*\d)", p.stem)
        if m:
            numbers.append(int(m.group(1)))
    if len(numbers) > 1:
        s = sorted(numbers)
        missing = sorted(set(range(s[0], s[-1] + 1)) - set(s))
        if missing:
            shown = ", ".join(map(str, missing[:10])) + (" ..." if len(missing) > 10 else "")
            warnings.append(f"gap in the frame numbering: {len(missing)} numbers missing ({shown}); "
                            "motion prediction treats neighbours in the folder as consecutive")
    formats = sorted({p.suffix.lower() for p in frames})
    if len(formats) > 1:
        warnings.append(f"mixed file formats in one folder: {', '.join(formats)}")
    for w in warnings:
        log.warning("%s", w)
    return warnings


def check_skeleton_fits(skeleton, vertices, *, name: str = "skeleton") -> None:
    """Refuse a skeleton that is far outside the mesh it should describe (wrong unit or frame).

    At least half of the joints must lie inside the mesh's bounding box
    grown by 10 % of its diagonal.

    Raises
    ------
    meshlab_filters.errors.InvalidSkeletonError
    """
    from meshlab_filters.errors import InvalidSkeletonError

    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    pad = 0.1 * float(np.linalg.norm(hi - lo))
    inside = np.all((skeleton.joints >= lo - pad) & (skeleton.joints <= hi + pad), axis=1)
    if inside.mean() < 0.5:
        c = skeleton.joints.mean(axis=0)
        raise InvalidSkeletonError(
            f"{name}: only {int(inside.sum())} of 20 joints lie near the mesh (joints centred at "
            f"[{c[0]:.4g} {c[1]:.4g} {c[2]:.4g}], mesh box [{lo[0]:.4g} {lo[1]:.4g} {lo[2]:.4g}]–"
            f"[{hi[0]:.4g} {hi[1]:.4g} {hi[2]:.4g}]): is it in another unit or frame?")
