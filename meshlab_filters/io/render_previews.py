"""Preview pictures: a mesh coloured by part with its skeleton drawn over it, front and side.

A small software renderer (numpy only): faces are sampled densely, projected
orthographically and z-buffered, then shaded by their normal. The views come
from the skeleton, not from any axis convention: *up* is pelvis → neck,
*front* faces where the chest faces (see :func:`body_frame`).
"""
from __future__ import annotations

from meshlab_filters.errors import InvalidParameterError

import logging
import time

import numpy as np

from meshlab_filters.model.body_model import BONES, JOINT_INDEX, part_color_table
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.validation import validate_mesh

log = logging.getLogger(__name__)


def body_frame(skeleton: Skeleton) -> np.ndarray:
    """Rows: the body's right, up and forward unit axes (a rotation matrix).

    Up is pelvis → neck; right is the subject's right (left shoulder → right
    shoulder, made orthogonal to up); forward = right × up... chosen so that
    (right, up, forward) is right-handed and forward is where the chest faces.
    """
    up = skeleton["neck"] - skeleton["pelvis"]
    up /= np.linalg.norm(up)
    right = skeleton["r_shoulder"] - skeleton["l_shoulder"]
    right -= up * np.dot(right, up)
    right /= np.linalg.norm(right)
    forward = np.cross(right, up)
    return np.stack([right, up, forward])


def render_view(vertices, faces, colors, *, view: np.ndarray, size: int = 480, samples: int = 6,
                bounds=None):
    """Render an orthographic view; returns an ``(H, W, 3)`` uint8 image and the projection.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    colors : (n, 3) array_like of uint8
    view : (3, 3) ndarray
        Rows: screen-right, screen-up and towards-the-viewer axes.
    size : int
        Image height in pixels.
    bounds : (xmin, xmax, ymin, ymax), optional
        Screen window in mesh units (default: the mesh's extent plus a margin).

    Returns
    -------
    image : (H, W, 3) ndarray of uint8
    project : callable
        Maps ``(k, 3)`` points to ``(k, 2)`` pixel coordinates.
    """
    v, f = validate_mesh(vertices, faces)
    colors = np.asarray(colors, np.uint8)
    p = v @ view.T
    if bounds is None:
        lo, hi = p[:, :2].min(0), p[:, :2].max(0)
        pad = 0.05 * (hi - lo).max()
        bounds = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)
    x0, x1, y0, y1 = bounds
    scale = size / (y1 - y0)
    W, H = int(np.ceil((x1 - x0) * scale)), size

    def project(q):
        q = np.asarray(q) @ view.T
        return np.stack([(q[:, 0] - x0) * scale, (y1 - q[:, 1]) * scale], axis=1)

    # dense barycentric samples per face, more for large faces
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    nn = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.where(nn > 0, nn, 1)
    shade = 0.35 + 0.65 * np.abs(n @ view[2])
    r = np.random.default_rng(0).random((samples, 2))
    r = np.where(r.sum(1, keepdims=True) > 1, 1 - r, r)
    bary = np.vstack([[1 / 3, 1 / 3], [0, 0], [1, 0], [0, 1], r])
    pts = a[None] + bary[:, 0, None, None] * (b - a)[None] + bary[:, 1, None, None] * (c - a)[None]
    fc = colors[f].mean(axis=1) * shade[:, None]
    pts = pts.reshape(-1, 3)
    col = np.tile(fc, (len(bary), 1))
    px = ((pts[:, 0] - x0) * scale).astype(np.int64)
    py = ((y1 - pts[:, 1]) * scale).astype(np.int64)
    ok = (px >= 0) & (px < W) & (py >= 0) & (py < H)
    px, py, z, col = px[ok], py[ok], pts[ok, 2], col[ok]
    img = np.full((H, W, 3), 255, np.uint8)
    # 2x2 splats close the gaps between samples; each pixel takes its nearest sample (z-buffer)
    idx = np.concatenate([np.clip(py + dy, 0, H - 1) * W + np.clip(px + dx, 0, W - 1) for dx in (0, 1) for dy in (0, 1)])
    z4, col4 = np.tile(z, 4), np.tile(col, (4, 1))
    zbest = np.full(H * W, -np.inf)
    np.maximum.at(zbest, idx, z4)
    front = z4 >= zbest[idx]
    img.reshape(-1, 3)[idx[front]] = col4[front].astype(np.uint8)
    return img, project


#: Colour of correctly labelled vertices in the error view of :func:`preview_figure`.
RIGHT_COLOR = (215, 215, 215)
#: Colour of wrongly labelled vertices in the error view (darker than every part colour).
WRONG_COLOR = (20, 20, 20)


def preview_figure(vertices, faces, labels, skeleton: Skeleton, *, title: str = "", size: int = 480, truth=None):
    """A matplotlib figure with front and side views of the labelled mesh, its skeleton drawn over them.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    labels : (n,) array_like of int
        Part id per vertex (0 = unassigned, grey).
    skeleton : Skeleton
        Drawn in black; it also sets the views (:func:`body_frame`).
    title : str
    size : int
        Height of each view in pixels.
    truth : (n,) array_like of int, optional
        Ground-truth part ids of the same vertices: a third view shows the
        wrongly labelled vertices in black (vertices whose true id is 0 are not
        counted).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = np.clip(np.asarray(labels, int), 0, 15)
    colors = part_color_table()[labels]
    frame = body_frame(skeleton)
    right, up, fwd = frame
    views = {"front": (np.stack([-right, up, fwd]), colors, True), "side": (np.stack([fwd, up, right]), colors, True)}
    if truth is not None:
        truth = np.asarray(truth, int)
        if truth.shape != labels.shape:
            raise InvalidParameterError(f"expected {labels.shape[0]} ground-truth labels (one per vertex), got {truth.shape[0]}")
        wrong = (labels != truth) & (truth > 0)
        err = np.where(wrong[:, None], np.array(WRONG_COLOR, np.uint8), np.array(RIGHT_COLOR, np.uint8))
        share = wrong.sum() / max(int((truth > 0).sum()), 1)
        views[f"wrong labels: {share:.1%}"] = (np.stack([-right, up, fwd]), err, False)
    rendered = [render_view(vertices, faces, col, view=view, size=size) for view, col, _ in views.values()]
    # one scale for every view: each panel as wide as its picture (all are ``size`` pixels high)
    widths = [max(img.shape[1], 0.3 * size) for img, _ in rendered]
    fig, axes = plt.subplots(1, len(views), figsize=(5.6 * sum(widths) / size * 1.15, 5.6),
                             gridspec_kw={"width_ratios": widths, "wspace": 0.06})
    for ax, (name, (view, col, bones)), (img, project) in zip(np.atleast_1d(axes), views.items(), rendered):
        ax.imshow(img)
        if bones:
            j = project(skeleton.joints)
            for _, a, b in BONES:
                ia, ib = JOINT_INDEX[a], JOINT_INDEX[b]
                ax.plot(j[[ia, ib], 0], j[[ia, ib], 1], "-", color="black", lw=1.5)
            ax.plot(j[:, 0], j[:, 1], "o", color="black", ms=3)
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    if title:
        fig.suptitle(title)
    return fig


def preview_png(vertices, faces, labels, skeleton: Skeleton, *, title: str = "", size: int = 480, truth=None,
                dpi: int = 90) -> bytes:
    """:func:`preview_figure` as PNG bytes."""
    import io

    import matplotlib.pyplot as plt

    fig = preview_figure(vertices, faces, labels, skeleton, title=title, size=size, truth=truth)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def render_preview(path, vertices, faces, labels, skeleton: Skeleton, *, title: str = "", size: int = 480) -> None:
    """Write a PNG with front and side views of the labelled mesh and the skeleton over it (atomically)."""
    from meshlab_filters.io.atomic import atomic_write_bytes

    atomic_write_bytes(path, preview_png(vertices, faces, labels, skeleton, title=title, size=size))


def write_run_previews(out_dir) -> list:
    """A preview per frame of a tracked run into ``OUT/previews/<stem>.png``."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.skeleton import read_skeleton
    from meshlab_filters.io.run_folder import RunLayout, record_stage

    t_start = time.perf_counter()
    layout = RunLayout(out_dir)
    written = []
    for stem in layout.mesh_stems():
        sk = layout.skeleton_path(stem)
        if not sk.is_file():
            continue
        data = adapter.load_mesh(layout.mesh_path(stem))
        labels = np.rint(data.vertex_quality).astype(int) if data.vertex_quality is not None else np.zeros(data.n_vertices, int)
        dest = layout.previews_dir / f"{stem}.png"
        render_preview(dest, data.vertices, data.faces, labels, read_skeleton(sk), title=stem)
        written.append(dest)
    log.info("wrote %d previews in %s", len(written), layout.previews_dir)
    record_stage(layout.path, "previews", parameters={}, seconds=time.perf_counter() - t_start,
                 summary={"pictures": len(written)}, outputs=[layout.previews_dir])
    return written
