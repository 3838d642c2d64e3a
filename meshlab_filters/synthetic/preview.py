"""Quick shaded renders of frames (numpy z-buffer, matplotlib only to save the picture).

Used to make the pictures in ``docs/`` and to eyeball generated sequences.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.model.body_model import part_color_table


def render(vertices, faces, vertex_colors, *, up=(0.0, 1.0, 0.0), view_azimuth: float = 0.0,
           pixel_size: float | None = None, image_height: int = 360, bounds=None) -> np.ndarray:
    """Orthographic Lambert-shaded render, ``(h, w, 3)`` float image in [0, 1].

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    vertex_colors : (n, 3) ndarray of float in [0, 1]
    up : (3,) array_like
        World up direction (image up).
    view_azimuth : float
        Degrees about ``up``; 0 looks along -z (at the front of a +z-facing body when up is +y).
    bounds : tuple of (center (3,), half_height, half_width), optional
        Fixed framing (to put several frames side by side at the same scale).
    """
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    ref = np.array([0.0, 0.0, 1.0]) if abs(up[2]) < 0.9 else np.array([0.0, -1.0, 0.0])
    fwd0 = ref - up * (ref @ up)
    fwd0 /= np.linalg.norm(fwd0)
    a = np.radians(view_azimuth)
    side0 = np.cross(up, fwd0)
    toward = np.cos(a) * fwd0 + np.sin(a) * side0   # direction from the subject to the viewer
    right = np.cross(up, toward)
    x, y, d = V @ right, V @ up, V @ toward
    if bounds is None:
        c = np.array([(x.min() + x.max()) / 2, (y.min() + y.max()) / 2])
        hh = (y.max() - y.min()) / 2 * 1.05
        hw = max((x.max() - x.min()) / 2 * 1.05, hh * 0.35)
    else:
        cen, hh, hw = bounds
        c = np.array([np.asarray(cen) @ right, np.asarray(cen) @ up])
    H = int(image_height)
    W = int(round(H * hw / hh))
    px = (x - c[0] + hw) / (2 * hw) * W
    py = (c[1] + hh - y) / (2 * hh) * H
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    light = 0.35 + 0.65 * np.abs(fn @ (0.8 * toward + 0.45 * up + 0.3 * right) / np.linalg.norm(0.8 * toward + 0.45 * up + 0.3 * right))
    col = np.asarray(vertex_colors, np.float64)[:, :3][F].mean(1) * light[:, None]
    tu, tv, td = px[F], py[F], d[F]
    x0 = np.clip(np.ceil(tu.min(1)), 0, W - 1).astype(int)
    x1 = np.clip(np.floor(tu.max(1)), 0, W - 1).astype(int)
    y0 = np.clip(np.ceil(tv.min(1)), 0, H - 1).astype(int)
    y1 = np.clip(np.floor(tv.max(1)), 0, H - 1).astype(int)
    w = np.maximum(x1 - x0 + 1, 0)
    h = np.maximum(y1 - y0 + 1, 0)
    cnt = w * h
    tri = np.repeat(np.arange(len(F)), cnt)
    start = np.repeat(np.cumsum(cnt) - cnt, cnt)
    local = np.arange(len(tri)) - start
    qx = x0[tri] + local % np.maximum(w[tri], 1)
    qy = y0[tri] + local // np.maximum(w[tri], 1)
    ax, ay = tu[tri, 0], tv[tri, 0]
    bx, by = tu[tri, 1], tv[tri, 1]
    cx, cy = tu[tri, 2], tv[tri, 2]
    den = (by - cy) * (ax - cx) + (cx - bx) * (ay - cy)
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    l1 = ((by - cy) * (qx - cx) + (cx - bx) * (qy - cy)) / den
    l2 = ((cy - ay) * (qx - cx) + (ax - cx) * (qy - cy)) / den
    l3 = 1 - l1 - l2
    ins = (l1 >= -1e-6) & (l2 >= -1e-6) & (l3 >= -1e-6)
    depth = l1 * td[tri, 0] + l2 * td[tri, 1] + l3 * td[tri, 2]
    tri, qx, qy, depth = tri[ins], qx[ins], qy[ins], depth[ins]
    order = np.argsort(depth)              # far first, nearest written last
    img = np.ones((H, W, 3))
    img[qy[order], qx[order]] = col[tri[order]]
    return img


def label_colors(labels) -> np.ndarray:
    """``(n, 3)`` float colours of part ids (contract palette, 0 = grey)."""
    return part_color_table()[np.asarray(labels, np.int64)] / 255.0


def save_strip(path, frames, *, by: str = "labels", image_height: int = 360, title: str | None = None,
               view_azimuth: float = 20.0) -> None:
    """Save frames side by side (same scale) as a PNG, coloured by ground-truth label or vertex colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshlab_filters.synthetic.generate_sequence import up_rotation

    ups = [up_rotation(f.params.get("up", "y"))[:, 1] for f in frames]
    allv = np.vstack([f.vertices for f in frames])
    cen = (allv.min(0) + allv.max(0)) / 2
    hh = max(float((f.vertices @ ups[0]).max() - (f.vertices @ ups[0]).min()) for f in frames) / 2 * 1.08
    cols = []
    for f, u in zip(frames, ups):
        c = label_colors(f.labels) if by == "labels" else f.vertex_colors[:, :3]
        span = f.vertices - f.vertices.mean(0)
        hw = max(hh * 0.55, float(np.abs(span - np.outer(span @ u, u)).max()) * 1.05)
        cf = (f.vertices.min(0) + f.vertices.max(0)) / 2
        cf = cf - u * (cf @ u) + u * (cen @ u)
        cols.append(render(f.vertices, f.faces, c, up=u, view_azimuth=view_azimuth, image_height=image_height,
                           bounds=(cf, hh, hw)))
    fig, axes = plt.subplots(1, len(cols), figsize=(sum(c.shape[1] for c in cols) / 100 + 0.2 * len(cols),
                                                     image_height / 100 + 0.5), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, img, f in zip(axes, cols, frames):
        ax.imshow(img)
        ax.set_axis_off()
        ax.set_title(f"frame {f.index}", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
