"""Reconstruct a frame like a multi-view studio does: silhouettes, visual hull, marching cubes.

Per frame the posed skin is rendered as a binary silhouette in each of K
virtual pinhole cameras on a ring around the subject; a voxel is kept when it
projects inside every silhouette (shape from silhouette [1]_).  The hull
fills concavities no camera sees into and fuses limbs that touch, as real
visual hulls do.  Carving is an exact octree (blocks decided from the
silhouettes' distance transforms, single voxels tested in the cameras still
undecided).  The occupancy grid is blurred lightly, meshed by marching
cubes [2]_, Taubin-smoothed [3]_ and decimated to the target vertex count.

All functions work on numpy arrays in the canonical body frame (+y up).

References
----------
.. [1] A. Laurentini, "The visual hull concept for silhouette-based image
   understanding", IEEE TPAMI 16(2), 1994.
.. [2] W. E. Lorensen, H. E. Cline, "Marching cubes", SIGGRAPH 1987.
.. [3] G. Taubin, "A signal processing approach to fair surface design",
   SIGGRAPH 1995.
.. [4] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, chapter 2 (TVM capture).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from meshlab_filters.errors import InvalidMeshError, InvalidParameterError
from meshlab_filters.model.validation import validate_mesh

log = logging.getLogger(__name__)


@dataclass(eq=False)
class Camera:
    """A pinhole camera: ``u = f * x_c / z_c + cx`` in pixels, square images.

    Attributes
    ----------
    center : (3,) ndarray of float64
    rotation : (3, 3) ndarray of float64
        Rows are the camera's right, down and viewing axes in world coordinates.
    focal : float
        Focal length in pixels.
    resolution : int
        Image width = height in pixels.
    """

    center: np.ndarray
    rotation: np.ndarray
    focal: float
    resolution: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates ``(u, v)`` and depth of ``points (n, 3)``."""
        c = (np.asarray(points) - self.center) @ self.rotation.T
        z = c[:, 2]
        half = self.resolution / 2.0
        return self.focal * c[:, 0] / z + half, self.focal * c[:, 1] / z + half, z

    def __repr__(self) -> str:
        return f"<Camera at {np.round(self.center, 3).tolist()}, f={self.focal:.0f}px, {self.resolution}²>"


def ring_cameras(target, radius_of_subject: float, *, n_cameras: int, distance: float, up=(0.0, 1.0, 0.0),
                 heights=(0.5, 0.8), resolution: int = 400, azimuth_offset: float = 0.0) -> list[Camera]:
    """K cameras evenly spaced on a horizontal ring, all aimed at ``target``.

    Parameters
    ----------
    target : (3,) array_like
        Point the cameras look at (the subject's bounding-box centre).
    radius_of_subject : float
        Radius of a sphere around ``target`` that must fit in every image.
    n_cameras : int
    distance : float
        Horizontal distance of the ring from the target.
    heights : tuple of float
        Camera heights relative to the target height, alternating
        (multiplies ``radius_of_subject``).
    resolution : int
        Image size in pixels.
    """
    if n_cameras < 1:
        raise InvalidParameterError(f"expected at least 1 camera, got {n_cameras}")
    target = np.asarray(target, np.float64)
    up = np.asarray(up, np.float64)
    cams = []
    for i in range(n_cameras):
        phi = azimuth_offset + 2 * np.pi * i / n_cameras
        h = heights[i % len(heights)] * radius_of_subject - 0.5 * radius_of_subject
        C = target + np.array([distance * np.sin(phi), h, distance * np.cos(phi)])
        fwd = target - C
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        rng = np.linalg.norm(target - C)
        half_angle = np.arcsin(min(radius_of_subject / rng, 0.99))
        focal = 0.96 * (resolution / 2.0) / np.tan(half_angle)
        cams.append(Camera(C, np.stack([right, down, fwd]), float(focal), int(resolution)))
    return cams


def render_silhouette(vertices: np.ndarray, faces: np.ndarray, camera: Camera) -> np.ndarray:
    """Binary silhouette ``(res, res)`` of a triangle mesh seen by ``camera``.

    Every triangle is rasterised (pixel centres inside it, plus the pixel of
    its centroid so that sub-pixel triangles leave no holes); the union of the
    projected triangles of a closed surface is its silhouette.
    """
    res = camera.resolution
    u, v, z = camera.project(vertices)
    if np.any(z <= 0):
        raise InvalidMeshError("the subject is behind a camera; cameras must surround the subject")
    img = np.zeros((res, res), bool)
    tu, tv = u[faces], v[faces]
    # centroid pixels
    cu = np.clip(np.round(tu.mean(1)).astype(np.int64), 0, res - 1)
    cv = np.clip(np.round(tv.mean(1)).astype(np.int64), 0, res - 1)
    img[cv, cu] = True
    x0 = np.clip(np.ceil(tu.min(1)), 0, res - 1).astype(np.int64)
    x1 = np.clip(np.floor(tu.max(1)), 0, res - 1).astype(np.int64)
    y0 = np.clip(np.ceil(tv.min(1)), 0, res - 1).astype(np.int64)
    y1 = np.clip(np.floor(tv.max(1)), 0, res - 1).astype(np.int64)
    w = np.maximum(x1 - x0 + 1, 0)
    h = np.maximum(y1 - y0 + 1, 0)
    cnt = w * h
    ok = cnt > 0
    tri = np.repeat(np.flatnonzero(ok), cnt[ok])
    if len(tri) == 0:
        return img
    start = np.repeat(np.cumsum(cnt[ok]) - cnt[ok], cnt[ok])
    local = np.arange(len(tri)) - start
    px = x0[tri] + local % w[tri]
    py = y0[tri] + local // w[tri]
    a = np.stack([tu[tri, 0], tv[tri, 0]], 1)
    b = np.stack([tu[tri, 1], tv[tri, 1]], 1)
    c = np.stack([tu[tri, 2], tv[tri, 2]], 1)
    p = np.stack([px, py], 1).astype(np.float64)

    def edge(p0, p1, q):
        return (p1[:, 0] - p0[:, 0]) * (q[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (q[:, 0] - p0[:, 0])

    e0, e1, e2 = edge(a, b, p), edge(b, c, p), edge(c, a, p)
    eps = 1e-9
    inside = ((e0 >= -eps) & (e1 >= -eps) & (e2 >= -eps)) | ((e0 <= eps) & (e1 <= eps) & (e2 <= eps))
    img[py[inside], px[inside]] = True
    return img


def _inside_all(points: np.ndarray, silhouettes, cameras) -> np.ndarray:
    """Bool mask of ``points (n, 3)`` projecting inside every silhouette (survivors tested camera by camera).

    Points are float32; silhouettes are padded by one empty pixel so that
    clipped coordinates of points outside an image fall on "empty".
    """
    alive = np.arange(len(points))
    P = np.asarray(points, np.float32)
    for sil, cam in zip(silhouettes, cameras):
        if len(alive) == 0:
            break
        res = cam.resolution
        pad = np.zeros((res + 2, res + 2), bool)
        pad[1:-1, 1:-1] = sil
        pix, _ = _pixel_index(P, cam)
        keep = pad.ravel()[pix]
        alive, P = alive[keep], P[keep]
    mask = np.zeros(len(points), bool)
    mask[alive] = True
    return mask


def _grid_points(origin, voxel_size, shape, flat_index) -> np.ndarray:
    ii, jj, kk = np.unravel_index(flat_index, shape)
    return np.stack([origin[0] + voxel_size * ii, origin[1] + voxel_size * jj, origin[2] + voxel_size * kk], 1)


def _pixel_index(P: np.ndarray, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Flat index into the camera's one-pixel-padded image of the pixel each point rounds to, and depth."""
    res = cam.resolution
    R = cam.rotation.astype(np.float32)
    c = P @ R.T
    c -= (R @ cam.center.astype(np.float32))
    iz = np.float32(cam.focal) / c[:, 2]
    off = np.float32(res / 2.0 + 1.5)   # +1 for the padding, +0.5 to round by truncation
    u = c[:, 0] * iz
    u += off
    np.clip(u, 0, res + 1, out=u)
    v = c[:, 1] * iz
    v += off
    np.clip(v, 0, res + 1, out=v)
    return v.astype(np.int32) * (res + 2) + u.astype(np.int32), c[:, 2]


def _distance_maps(sil: np.ndarray, *, far: float = 1e9, crop_margin: int = 12):
    """Per padded pixel: distance to the nearest outside pixel (inside map) and to the nearest inside pixel.

    Computed on the silhouette's bounding box grown by ``crop_margin`` pixels;
    beyond it the outside distance is reported as ``far`` (true value >= the margin).
    """
    from scipy.ndimage import distance_transform_edt

    res = sil.shape[0]
    pad = np.zeros((res + 2, res + 2), bool)
    pad[1:-1, 1:-1] = sil
    din = np.zeros(pad.shape, np.float32)
    dout = np.full(pad.shape, far, np.float32)
    rows, cols = np.flatnonzero(pad.any(1)), np.flatnonzero(pad.any(0))
    if len(rows) == 0:
        return din.ravel(), dout.ravel()
    r0, r1 = max(rows[0] - crop_margin, 0), min(rows[-1] + crop_margin + 1, res + 2)
    c0, c1 = max(cols[0] - crop_margin, 0), min(cols[-1] + crop_margin + 1, res + 2)
    crop = pad[r0:r1, c0:c1]
    din[r0:r1, c0:c1] = distance_transform_edt(crop)
    dout[r0:r1, c0:c1] = distance_transform_edt(~crop)
    return din.ravel(), dout.ravel()


def carve_visual_hull(silhouettes, cameras, origin, voxel_size: float, shape, *, coarse_to_fine: bool = True,
                      levels: int = 3) -> np.ndarray:
    """Occupancy ``(nx, ny, nz)`` bool grid of voxels projecting inside every silhouette.

    Voxel ``(i, j, k)`` has centre ``origin + voxel_size * (i, j, k)`` and is
    kept when the pixel its centre projects to is inside every silhouette.

    With ``coarse_to_fine`` the grid is carved as an octree: blocks of
    ``2**levels`` voxels per side are classified with the distance transforms
    of the silhouettes: a block whose whole projected footprint is outside one
    silhouette is empty, a block inside all of them is full, otherwise it is
    split into 8 and only the cameras that are still undecided are tested
    again.  Single voxels are finally tested exactly, so the result is
    identical to testing every voxel in every camera (the naive method,
    ``coarse_to_fine=False``), only faster.
    """
    shape = tuple(int(s) for s in shape)
    origin = np.asarray(origin, np.float64)
    if not coarse_to_fine or levels < 1:
        cand = np.arange(int(np.prod(shape)))
        keep = _inside_all(_grid_points(origin, voxel_size, shape, cand).astype(np.float32), silhouettes, cameras)
        occ = np.zeros(int(np.prod(shape)), bool)
        occ[cand[keep]] = True
        return occ.reshape(shape)
    K = len(cameras)
    maps = [_distance_maps(sil) for sil in silhouettes]
    pads = []
    for sil in silhouettes:
        res = sil.shape[0]
        pad = np.zeros((res + 2, res + 2), bool)
        pad[1:-1, 1:-1] = sil
        pads.append(pad.ravel())
    top = 2 ** int(levels)
    tshape = tuple(-(-s // top) for s in shape)
    cells = np.stack(np.unravel_index(np.arange(int(np.prod(tshape))), tshape), 1).astype(np.int64)
    undecided = np.ones((len(cells), K), bool)
    full_blocks = []          # (block size, cell indices) known to be entirely inside
    offs = np.array([(a, b, c) for a in (0, 1) for b in (0, 1) for c in (0, 1)], np.int64)
    size = top
    while size > 1 and len(cells):
        centre = (origin + voxel_size * (size * cells + (size - 1) / 2.0)).astype(np.float32)
        r = voxel_size * (size - 1) * np.sqrt(3.0) / 2.0   # block centre -> farthest voxel centre
        empty = np.zeros(len(cells), bool)
        for c, cam in enumerate(cameras):
            sel = np.flatnonzero(undecided[:, c] & ~empty)
            if len(sel) == 0:
                continue
            pix, z = _pixel_index(centre[sel], cam)
            # |projected offset| <= f r (1 + tan(diagonal half field of view)) / (z - r), + rounding of both ends
            margin = cam.focal * r * 1.7 / np.maximum(z - r, 1e-6) + 1.5
            din, dout = maps[c]
            empty[sel[dout[pix] > margin]] = True
            undecided[sel[din[pix] > margin], c] = False
        keep = ~empty
        cells, undecided = cells[keep], undecided[keep]
        done = ~undecided.any(1)
        if done.any():
            full_blocks.append((size, cells[done]))
        cells, undecided = cells[~done], undecided[~done]
        # split the undecided blocks
        cells = (2 * cells[:, None, :] + offs[None]).reshape(-1, 3)
        undecided = np.repeat(undecided, 8, axis=0)
        size //= 2
        inb = (cells[:, 0] * size < shape[0]) & (cells[:, 1] * size < shape[1]) & (cells[:, 2] * size < shape[2])
        cells, undecided = cells[inb], undecided[inb]
    occ = np.zeros(shape, bool)
    if len(cells):   # single voxels: exact test in the cameras still undecided
        P = (origin + voxel_size * cells).astype(np.float32)
        alive = np.ones(len(cells), bool)
        for c, cam in enumerate(cameras):
            sel = np.flatnonzero(alive & undecided[:, c])
            if len(sel) == 0:
                continue
            pix, _ = _pixel_index(P[sel], cam)
            alive[sel[~pads[c][pix]]] = False
        v = cells[alive]
        occ[v[:, 0], v[:, 1], v[:, 2]] = True
    for bsize, blocks in full_blocks:
        bshape = tuple(-(-s // bsize) for s in shape)
        g = np.zeros(bshape, bool)
        g[blocks[:, 0], blocks[:, 1], blocks[:, 2]] = True
        up = g.repeat(bsize, 0).repeat(bsize, 1).repeat(bsize, 2)[:shape[0], :shape[1], :shape[2]]
        occ |= up
    return occ


def taubin_smooth(vertices, faces, *, iterations: int = 3, lam: float = 0.5, mu: float = -0.53) -> np.ndarray:
    """Taubin λ|μ smoothing (no shrinkage) with uniform umbrella weights."""
    import scipy.sparse as sp

    n = len(vertices)
    i = faces[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = faces[:, [1, 2, 0, 0, 1, 2]].ravel()
    A = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    A.data[:] = 1.0
    deg = np.asarray(A.sum(1)).ravel()
    deg[deg == 0] = 1
    Dinv = sp.diags(1.0 / deg)
    M = Dinv @ A
    V = np.asarray(vertices, np.float64).copy()
    for _ in range(iterations):
        V = V + lam * (M @ V - V)
        V = V + mu * (M @ V - V)
    return V


def decimate(vertices, faces, *, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse decimation to about ``target_vertices`` (fast-simplification)."""
    import fast_simplification

    V, F = validate_mesh(vertices, faces)
    if len(V) <= target_vertices:
        return V, F
    target_faces = int(2 * target_vertices)
    V2, F2 = fast_simplification.simplify(V, F.astype(np.int32), target_count=max(target_faces, 4))
    V2, F2 = remove_unreferenced(np.asarray(V2, np.float64), np.asarray(F2, np.int64))
    return V2, F2


def fill_small_holes(image: np.ndarray, *, max_pixels: int) -> np.ndarray:
    """Fill holes of at most ``max_pixels`` pixels in a binary image (rasterisation pin-holes)."""
    from scipy.ndimage import binary_fill_holes, label

    rows, cols = np.flatnonzero(image.any(1)), np.flatnonzero(image.any(0))
    if len(rows) == 0:
        return image
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1   # holes lie inside the bounding box
    crop = image[r0:r1, c0:c1]
    holes = binary_fill_holes(crop) & ~crop
    if not holes.any():
        return image
    lab, n = label(holes)
    size = np.bincount(lab.ravel())
    small = size <= max_pixels
    small[0] = False
    out = image.copy()
    out[r0:r1, c0:c1] |= small[lab]
    return out


def drop_small_components(vertices, faces, *, min_vertices: int):
    """Remove connected components with fewer than ``min_vertices`` vertices (decimation debris)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    F = np.asarray(faces, np.int64)
    A = sp.csr_matrix((np.ones(3 * len(F)), (F.ravel(), F[:, [1, 2, 0]].ravel())), shape=(n, n))
    _, lab = connected_components(A, directed=False)
    size = np.bincount(lab, minlength=lab.max() + 1)
    bad = size[lab] < min_vertices
    if not bad.any():
        return vertices, faces
    keep_face = ~bad[F[:, 0]]
    return remove_unreferenced(vertices, F[keep_face])


def remove_unreferenced(vertices, faces):
    """Drop vertices no face uses; drop degenerate faces."""
    F = np.asarray(faces, np.int64)
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    used = np.zeros(len(vertices), bool)
    used[F.ravel()] = True
    remap = np.cumsum(used) - 1
    return np.asarray(vertices)[used], remap[F]


def topology(vertices, faces) -> tuple[int, int]:
    """``(n_components, genus)`` of a closed triangle mesh (Euler: V - E + F = 2 (C - g))."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    from meshlab_filters.model.topology import unique_edge_keys

    n = len(vertices)
    F = np.asarray(faces, np.int64)
    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    E = len(unique_edge_keys(F, n))
    A = sp.csr_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    ncomp, lab = connected_components(A, directed=False)
    C = len(np.unique(lab[used]))
    chi = int(used.sum()) - E + len(F)
    genus = max(int(round(C - chi / 2)), 0)
    return C, genus


@dataclass(eq=False)
class HullResult:
    """The reconstructed frame (canonical frame) and its per-stage timings."""

    vertices: np.ndarray
    faces: np.ndarray
    voxel_size: float
    hull_voxels: int
    timings: dict

    def __repr__(self) -> str:
        return f"<HullResult {len(self.vertices)} vertices, voxel {self.voxel_size:.4g}, {sum(self.timings.values()):.2f} s>"


def reconstruct_visual_hull(skin_vertices, skin_faces, *, n_cameras: int = 12, voxel_size: float,
                            target_vertices: int, resolution: int = 400, smoothing_iterations: int = 6,
                            blur_sigma: float = 0.8, up=(0.0, 1.0, 0.0)) -> HullResult:
    """Visual-hull reconstruction of a posed closed skin surface.

    Parameters
    ----------
    skin_vertices : (n, 3) ndarray of float64
    skin_faces : (m, 3) ndarray of int64
    n_cameras : int
        Number of virtual cameras on the ring (K).
    voxel_size : float
        Carving grid step (units of the body).
    target_vertices : int
        Vertex count after decimation.
    resolution : int
        Silhouette image size in pixels.
    smoothing_iterations : int
        Taubin iterations after marching cubes.
    blur_sigma : float
        Gaussian blur of the occupancy grid before marching cubes, in voxels.

    Returns
    -------
    HullResult
    """
    import time

    from scipy.ndimage import gaussian_filter
    from skimage.measure import marching_cubes

    t = {}
    t0 = time.perf_counter()
    V, F = validate_mesh(skin_vertices, skin_faces, name="posed skin")
    lo, hi = V.min(0), V.max(0)
    centre = (lo + hi) / 2
    rad = float(np.linalg.norm(hi - lo) / 2) * 1.02
    cams = ring_cameras(centre, rad, n_cameras=n_cameras, distance=2.2 * rad, up=up, resolution=resolution)
    sils = [fill_small_holes(render_silhouette(V, F, c), max_pixels=12) for c in cams]
    t["silhouettes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    pad = 3
    origin = lo - pad * voxel_size
    shape = np.ceil((hi - lo) / voxel_size).astype(int) + 2 * pad + 1
    occ = carve_visual_hull(sils, cams, origin, voxel_size, shape)
    occ[:pad - 1], occ[-pad + 1:] = False, False
    occ[:, :pad - 1], occ[:, -pad + 1:] = False, False
    occ[:, :, :pad - 1], occ[:, :, -pad + 1:] = False, False
    t["carving"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    field = gaussian_filter(occ.astype(np.float32), blur_sigma) if blur_sigma > 0 else occ.astype(np.float32)
    verts, faces, _, _ = marching_cubes(field, level=0.5, spacing=(voxel_size,) * 3)
    verts = verts.astype(np.float64) + origin
    faces = faces[:, ::-1].astype(np.int64)  # outward normals (occupancy is high inside)
    t["marching_cubes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if smoothing_iterations:
        verts = taubin_smooth(verts, faces, iterations=smoothing_iterations)
    t["smoothing"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    verts, faces = decimate(verts, faces, target_vertices=target_vertices)
    verts, faces = drop_small_components(verts, faces, min_vertices=max(20, len(verts) // 1000))
    t["decimation"] = time.perf_counter() - t0
    return HullResult(verts, faces, voxel_size, int(occ.sum()), t)
