"""Small array geometry shared by the pipeline stages.

Plain functions on numpy arrays, no pymeshlab: triangle areas, area-weighted
vertex normals, point-to-segment distances, the smallest rotation between two
directions and the least-squares rigid transform of corresponding points.

References
----------
.. [1] G. Taubin, "Estimating the tensor of curvature of a surface from a
   polyhedral approximation", ICCV 1995 (area-weighted normals, as MeshLab's
   *Re-Compute Vertex Normals* "By Area").
.. [2] K. S. Arun, T. S. Huang and S. D. Blostein, "Least-squares fitting of two
   3-D point sets", IEEE TPAMI 1987; P. J. Besl and N. D. McKay, "A method for
   registration of 3-D shapes", IEEE TPAMI 1992.
"""
from __future__ import annotations

import numpy as np

__all__ = ["face_areas", "vertex_areas", "vertex_normals", "point_segment_distance", "rotation_between",
           "best_rigid_transform"]


def face_areas(vertices, faces) -> np.ndarray:
    """Area of every triangle.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64

    Returns
    -------
    (m,) ndarray of float64
    """
    v, f = vertices, faces
    return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)


def vertex_areas(vertices, faces) -> np.ndarray:
    """A third of the area of the triangles around every vertex (they sum to the surface area).

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64

    Returns
    -------
    (n,) ndarray of float64
    """
    out = np.zeros(len(vertices))
    np.add.at(out, faces.ravel(), np.repeat(face_areas(vertices, faces) / 3.0, 3))
    return out


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64

    Returns
    -------
    (n, 3) ndarray of float64
        Unit normals; a vertex in no face (or with a degenerate fan) gets ``(0, 0, 0)``.

    References
    ----------
    .. [1] Taubin 1995 (see the module).
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    n = np.zeros((len(v), 3))
    if len(f):
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 * area
        for k in range(3):
            np.add.at(n, f[:, k], fn)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def point_segment_distance(points, a, b) -> np.ndarray:
    """Distance of every point to the segment from ``a`` to ``b``.

    Parameters
    ----------
    points : (n, 3) ndarray of float64
    a, b : (3,) ndarray of float64
        The segment's ends (a zero-length segment is the point ``a``).

    Returns
    -------
    (n,) ndarray of float64
    """
    d = b - a
    t = np.clip((points - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * d), axis=1)


def rotation_between(a, b) -> np.ndarray:
    """Smallest rotation taking direction ``a`` to direction ``b``.

    Parameters
    ----------
    a, b : (3,) array_like of float
        Non-zero directions.

    Returns
    -------
    (3, 3) ndarray of float64
        A half turn about an axis orthogonal to ``a`` when the two are opposite.
    """
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:
        perp = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        perp /= np.linalg.norm(perp)
        return 2 * np.outer(perp, perp) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def best_rigid_transform(source, target, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``R @ source + t ≈ target`` (Kabsch / Besl-McKay).

    Parameters
    ----------
    source, target : (n, 3) ndarray of float64
        Corresponding points.
    weights : (n,) ndarray of float64, optional
        Non-negative weights (default: all 1).

    Returns
    -------
    R : (3, 3) ndarray of float64
        A proper rotation (det = +1).
    t : (3,) ndarray of float64

    References
    ----------
    .. [1] Arun, Huang and Blostein 1987; Besl and McKay 1992 (see the module).
    """
    w = np.ones(len(source)) if weights is None else weights
    ws = w.sum()
    cs, cd = (w[:, None] * source).sum(0) / ws, (w[:, None] * target).sum(0) / ws
    H = ((source - cs) * w[:, None]).T @ (target - cd)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, cd - R @ cs
