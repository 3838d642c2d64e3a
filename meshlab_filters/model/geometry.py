"""Small array geometry shared by the pipeline stages.

Plain functions on numpy arrays, no pymeshlab: triangle areas, area-weighted
vertex normals, point-to-segment distances, the smallest rotation between two
directions, the angle of a rotation and the least-squares rotation and rigid
transform of corresponding points (Kabsch), the generalised winding number
(is a point inside a closed surface). Each exists once in the package:
the other subpackages call these.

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

__all__ = ["face_areas", "face_cross_products", "vertex_areas", "vertex_normals", "point_segment_distance", "point_segment_distances",
           "rotation_between",
           "rotation_angle_degrees", "best_rotation", "best_rigid_transform", "winding_number"]


def face_cross_products(vertices, faces) -> np.ndarray:
    """``np.cross(v[f1] - v[f0], v[f2] - v[f0])`` of every triangle, the same bits, coordinate by coordinate.

    ``np.cross`` works on strided views of the ``(m, 3)`` differences; this gathers each coordinate
    into a contiguous row and makes the same multiplications and subtractions
    (``a1 b2 - a2 b1``, ...), about 3x faster on a 50,000-face frame.

    Parameters
    ----------
    vertices : (n, 3) array_like of float64
    faces : (m, 3) array_like of int

    Returns
    -------
    (m, 3) ndarray of float64
        Fortran-ordered (a transposed ``(3, m)`` array); its length is twice the triangle's area.
    """
    vt = np.ascontiguousarray(np.asarray(vertices, np.float64).T)
    f = np.asarray(faces)
    f0, f1, f2 = (np.ascontiguousarray(f[:, k]) for k in range(3))
    a = [vt[c][f1] - vt[c][f0] for c in range(3)]
    b = [vt[c][f2] - vt[c][f0] for c in range(3)]
    out = np.empty((3, len(f0)))
    for c, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        np.multiply(a[i], b[j], out=out[c])
        out[c] -= a[j] * b[i]
    return out.T


def _row_norms3(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` of an ``(m, 3)`` array: the squares summed in order, the same bits."""
    s = x[:, 0] * x[:, 0]
    s += x[:, 1] * x[:, 1]
    s += x[:, 2] * x[:, 2]
    return np.sqrt(s, out=s)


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
    return 0.5 * _row_norms3(face_cross_products(vertices, faces))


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
        fn = face_cross_products(v, f)  # length = 2 * area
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


def point_segment_distances(points, starts, ends) -> np.ndarray:
    """Distance of every point to every segment: :func:`point_segment_distance` for many segments at once.

    The same floating-point operations as calling :func:`point_segment_distance` once per segment
    and stacking the columns, hence the same bits (``tests/tracking/test_track_speedups.py`` checks
    it): the foot parameter is the very ``(points - a) @ d`` product of one BLAS call per segment,
    the rest runs coordinate by coordinate on contiguous rows instead of the short-row reduction of
    ``np.linalg.norm`` (about 3x faster for the 19 bones of a 25,000-vertex frame).

    Parameters
    ----------
    points : (n, 3) array_like of float
    starts, ends : (k, 3) array_like of float
        The segments' ends (a zero-length segment is the point of ``starts``).

    Returns
    -------
    (n, k) ndarray of float64
        Column ``j`` is the distance to segment ``j``. Fortran-ordered (a transposed ``(k, n)`` array).
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    A = np.asarray(starts, np.float64).reshape(-1, 3)
    B = np.asarray(ends, np.float64).reshape(-1, 3)
    k, n = len(A), len(P)
    out = np.empty((k, n))
    if n == 0 or k == 0:
        return out.T
    Pt = np.ascontiguousarray(P.T)
    tm = np.empty(n)
    for j in range(k):
        a = A[j]
        d = B[j] - a
        # exactly point_segment_distance's foot parameter
        t = np.clip((P - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        acc = out[j]
        for c in range(3):
            # points - (a + t d), squared, summed over x, y, z in order (as the norm's reduction does)
            np.multiply(t, d[c], out=tm)
            tm += a[c]
            np.subtract(Pt[c], tm, out=tm)
            tm *= tm
            if c == 0:
                acc[...] = tm
            else:
                acc += tm
        np.sqrt(acc, out=acc)
    return out.T


def _skew(v) -> np.ndarray:
    """The cross-product matrix ``K`` of a 3-vector (``K @ x == np.cross(v, x)``)."""
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def rotation_between(a, b) -> np.ndarray:
    """Smallest rotation taking direction ``a`` to direction ``b`` (Rodrigues' formula).

    Parameters
    ----------
    a, b : (3,) array_like of float
        Non-zero directions (any length).

    Returns
    -------
    (3, 3) ndarray of float64
        ``I + K + K² / (1 + cos)`` with ``K`` the cross-product matrix of
        ``â × b̂`` (the identity for equal directions), and a half turn about
        an axis orthogonal to ``a`` when they are opposite
        (``cos < -1 + 1e-9``, where the formula loses its accuracy).

    Notes
    -----
    ``1 / (1 + cos)`` rather than the equal ``(1 - cos) / sin²``: it keeps its
    accuracy for small angles (a bone between two frames), where ``1 - cos``
    cancels. This is the one minimal rotation of the package (tracking, the
    registration's initial bone swing, BVH export, the synthetic poses).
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
    K = _skew(v)
    return np.eye(3) + K + K @ K / (1 + c)


def rotation_angle_degrees(rotation):
    """Angle of a rotation, in degrees (of ``R_a @ R_b.T`` for the angle between two rotations).

    Parameters
    ----------
    rotation : (3, 3) or (4, 4) array_like of float, or a stack (..., 3, 3)
        Rotation matrices (the rotation block of a homogeneous transform is used).

    Returns
    -------
    float, or ndarray of float64 for a stack
        In [0, 180].

    Notes
    -----
    ``atan2(|w|, trace R - 1)`` with ``w`` the axis vector of the
    antisymmetric part (``2 sin θ`` and ``2 cos θ``): accurate at every angle,
    unlike ``arccos((trace R - 1) / 2)``, which reads 0 below about 1e-6 degree
    and loses digits near 180 degrees.
    """
    R = np.asarray(rotation, np.float64)[..., :3, :3]
    c = np.trace(R, axis1=-2, axis2=-1) - 1.0
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    angle = np.degrees(np.arctan2(np.linalg.norm(w, axis=-1), c))
    return float(angle) if angle.ndim == 0 else angle


def best_rotation(source, target, weights=None) -> np.ndarray:
    """Least-squares rotation with ``R @ source[i] ≈ target[i]`` (Kabsch), vectors not centred.

    The one SVD fit of the package: :func:`best_rigid_transform` calls it on
    centred points; applied to bone vectors it gives the rotation of a joint
    with several child bones.

    Parameters
    ----------
    source, target : (n, 3) array_like of float
        Corresponding vectors.
    weights : (n,) array_like of float, optional
        Non-negative weights (default: all 1).

    Returns
    -------
    (3, 3) ndarray of float64
        A proper rotation (det = +1) maximising ``sum w_i target_i · R source_i``.

    References
    ----------
    .. [1] Arun, Huang and Blostein 1987 (see the module).
    """
    P = np.asarray(source, np.float64)
    Q = np.asarray(target, np.float64)
    H = P.T @ Q if weights is None else (P * np.asarray(weights, np.float64)[:, None]).T @ Q
    U, _, Vt = np.linalg.svd(H)
    R = Vt.T @ U.T
    if np.linalg.det(R) < 0:                      # a reflection: flip the least significant axis
        Vt[2] *= -1.0
        R = Vt.T @ U.T
    return R


def best_rigid_transform(source, target, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation and translation with ``R @ source + t ≈ target`` (Kabsch / Besl-McKay).

    Parameters
    ----------
    source, target : (n, 3) array_like of float
        Corresponding points, ``n >= 3`` not all collinear for a unique answer.
    weights : (n,) array_like of float, optional
        Non-negative weights (default: all 1).

    Returns
    -------
    R : (3, 3) ndarray of float64
        A proper rotation (det = +1).
    t : (3,) ndarray of float64
        The identity (``R = I``, ``t = 0``) when the weights sum to zero or less.

    See Also
    --------
    best_rotation : the fit of the centred points.
    meshlab_filters.registration.icp.make_transform : the (4, 4) matrix of ``(R, t)``.

    References
    ----------
    .. [1] Arun, Huang and Blostein 1987; Besl and McKay 1992 (see the module).
    """
    P = np.asarray(source, np.float64)
    Q = np.asarray(target, np.float64)
    if weights is None:
        w = None
        mp, mq = P.mean(axis=0), Q.mean(axis=0)
    else:
        w = np.asarray(weights, np.float64)
        ws = w.sum()
        if ws <= 0:
            return np.eye(3), np.zeros(3)
        mp, mq = (w @ P) / ws, (w @ Q) / ws
    R = best_rotation(P - mp, Q - mq, w)
    return R, mq - R @ mp


def winding_number(points, vertices, faces) -> np.ndarray:
    """Generalised winding number of ``points (k, 3)`` w.r.t. a closed mesh (1 inside, 0 outside).

    Parameters
    ----------
    points : (k, 3) array_like of float
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
        Consistently oriented, outwards (an inward mesh gives -1 inside).

    Returns
    -------
    (k,) ndarray of float64
        About 1 inside, 0 outside and 0.5 on the surface; holes in the mesh
        make it fractional near them, not wrong everywhere.

    References
    ----------
    .. [1] A. Jacobson, L. Kavan, O. Sorkine-Hornung, "Robust inside-outside
       segmentation using generalized winding numbers", SIGGRAPH 2013.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    corners = [V[F[:, k]].T.copy() for k in range(3)]     # per corner: (3, m), one row per axis
    out = np.zeros(len(P))
    step = max(1, (1 << 20) // max(len(F), 1))            # chunks bound memory: ~20 arrays of step x m
    for i in range(0, len(P), step):
        Q = P[i:i + step]
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = [[c[d][None, :] - Q[:, d, None] for d in range(3)] for c in corners]
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la
               + (cx * ax + cy * ay + cz * az) * lb)
        out[i:i + step] = np.arctan2(det, den).sum(1) / (2 * np.pi)
    return out
