"""Preview pictures: a mesh coloured by part with its skeleton drawn over it, front and side.

A small software renderer (numpy only): faces are sampled densely, projected
orthographically and z-buffered, then shaded by their normal. The views come
from the skeleton, not from any axis convention: *up* is pelvis → neck,
*front* faces where the chest faces (see :func:`body_frame`).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ._atomic import atomic_path
from .body_model import BONES, JOINT_INDEX, part_color_table
from .skeleton import Skeleton
from .validation import validate_mesh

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
    # 2x2 splats close the gaps between samples; painted far to near, the nearest stays
    idx = np.concatenate([np.clip(py + dy, 0, H - 1) * W + np.clip(px + dx, 0, W - 1) for dx in (0, 1) for dy in (0, 1)])
    z4, col4 = np.tile(z, 4), np.tile(col, (4, 1))
    order = np.argsort(z4, kind="stable")
    zbest = np.full(H * W, -np.inf)
    np.maximum.at(zbest, idx, z4)
    front = z4[order] >= zbest[idx[order]]
    img.reshape(-1, 3)[idx[order][front]] = col4[order][front].astype(np.uint8)
    return img, project


def render_preview(path, vertices, faces, labels, skeleton: Skeleton, *, title: str = "", size: int = 480) -> None:
    """Write a PNG with front and side views of the labelled mesh and the skeleton over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = part_color_table()[np.clip(np.asarray(labels, int), 0, 15)]
    frame = body_frame(skeleton)
    right, up, fwd = frame
    views = {"front": np.stack([-right, up, fwd]), "side": np.stack([fwd, up, right])}
    fig, axes = plt.subplots(1, 2, figsize=(8, 6))
    for ax, (name, view) in zip(axes, views.items()):
        img, project = render_view(vertices, faces, colors, view=view, size=size)
        ax.imshow(img)
        j = project(skeleton.joints)
        for _, a, b in BONES:
            ia, ib = JOINT_INDEX[a], JOINT_INDEX[b]
            ax.plot(j[[ia, ib], 0], j[[ia, ib], 1], "-", color="black", lw=1.5)
        ax.plot(j[:, 0], j[:, 1], "o", color="black", ms=3)
        ax.set_title(name)
        ax.axis("off")
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)


def write_run_previews(out_dir) -> list:
    """A preview per frame of a tracked run into ``OUT/previews/<stem>.png``."""
    from . import adapter
    from .skeleton import read_skeleton
    from .sequence import natural_key

    out = Path(out_dir)
    written = []
    for mesh in sorted((out / "meshes").glob("*.ply"), key=lambda p: natural_key(p.name)):
        sk = out / "skeletons" / f"{mesh.stem}.json"
        if not sk.is_file():
            continue
        data = adapter.load_mesh(mesh)
        labels = np.rint(data.vertex_quality).astype(int) if data.vertex_quality is not None else np.zeros(data.n_vertices, int)
        dest = out / "previews" / f"{mesh.stem}.png"
        render_preview(dest, data.vertices, data.faces, labels, read_skeleton(sk), title=mesh.stem)
        written.append(dest)
    log.info("wrote %d previews in %s", len(written), out / "previews")
    return written
