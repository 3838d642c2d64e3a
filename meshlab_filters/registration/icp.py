"""Rigid ICP registration with the normal-weighted error of the thesis (section 6.2).

An Open3D-style API over plain arrays::

    result = register_icp(source_points, source_normals, target_points, target_normals,
                          init=np.eye(4), error="normal_weighted",
                          criteria=ICPCriteria(max_iterations=50, relative_error_change=1e-3))
    result.transformation   # (4, 4): maps source onto target

Each iteration finds, for every (transformed) source point, its nearest
target point with a KD-tree (:class:`scipy.spatial.cKDTree`; optionally
nearest in position *and* normal), evaluates the disparity of the chosen
error, and computes the rigid update in closed form: ``update="svd"``, the
SVD solution of Besl & McKay / Arun (default of ``"point_to_point"``),
``update="point_to_plane"``, the linearised least-squares step of Chen &
Medioni (default of ``"point_to_plane"``), or ``update="symmetric"``, the
same step on the symmetric objective of Rusinkiewicz (residuals along
``n_i + n_j``; default of ``"normal_weighted"``; see :func:`register_icp`
for the measured reasons). The linearised steps are solved about the
source centroid with a truncated eigen-decomposition and a bounded step, so
that a flat or round part does not slide off to infinity along a direction
the pairs do not constrain. The errors are

- ``"point_to_point"``  (eq. 6.2): ``sum_i min_j |p_i - p_j|``
- ``"normal_weighted"`` (eq. 6.3): ``sum_i (1 - n_i . n_j) min_j |p_i - p_j|``
- ``"point_to_plane"``: ``sum_i |(p_i - p_j) . n_j|``

For ``"normal_weighted"`` the pairs of the update are weighted by
``max(n_i . n_j, 0)``, so that a pair whose normals disagree (a wrong match
between a surface and its far side, or a lost piece of surface) pulls less,
which is what makes eq. 6.3 decrease.

The loop stops when the disparity has stabilised (relative change below
:attr:`ICPCriteria.relative_error_change`) or after
:attr:`ICPCriteria.max_iterations` updates. Results are deterministic.

Optionally (``refinement_points``) the loop converged on the features is
followed by a few updates with a larger source set of the same part (e.g.
its lowest 50 % of eq. 6.1, or all its vertices): the features make the
registration fast and keep it out of the sliding minima, the larger set
averages out the per-frame noise of the features (follow-up of issue 6).
:func:`register_twist` is the same ICP restricted to a rotation about a
given axis (the twist of a limb about its tracked bone).

References
----------
.. [1] P. J. Besl and N. D. McKay, "A method for registration of 3-D shapes",
   IEEE TPAMI 14(2), 1992.
.. [2] K. S. Arun, T. S. Huang and S. D. Blostein, "Least-squares fitting of
   two 3-D point sets", IEEE TPAMI 9(5), 1987.
.. [3] Y. Chen and G. Medioni, "Object modelling by registration of multiple
   range images", Image and Vision Computing 10(3), 1992.
.. [5] S. Rusinkiewicz, "A symmetric objective function for ICP", ACM
   Transactions on Graphics 38(4), 2019.
.. [4] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 6.2 (eqs. 6.2, 6.3).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.model.geometry import best_rigid_transform, rotation_angle_degrees
from meshlab_filters.model.validation import validate_per_vertex, validate_points

log = logging.getLogger(__name__)

__all__ = ["ERRORS", "UPDATES", "ICPCriteria", "RegistrationResult", "register_icp", "register_twist",
           "make_transform", "apply_transform"]

#: Error (disparity) definitions accepted by :func:`register_icp`.
ERRORS = ("normal_weighted", "point_to_point", "point_to_plane")
#: Rigid-update rules accepted by :func:`register_icp`.
UPDATES = ("svd", "point_to_plane", "symmetric")


@dataclass(frozen=True)
class ICPCriteria:
    """When the ICP loop stops.

    Parameters
    ----------
    max_iterations : int
        Maximum number of rigid updates applied. Reaching it without the
        disparity having stabilised gives ``converged = False``.
    relative_error_change : float
        The "disparity stabilised" stop of the thesis: the loop stops (and
        ``converged = True``) as soon as the error of the current pose differs
        from the error of the previous pose by at most
        ``relative_error_change * previous error`` (or from one of the two
        poses before it: the correspondences may cycle between two or three
        sets, :data:`CYCLE_LENGTH`). ``0`` disables it (then only an exactly
        repeated error, or ``max_iterations``, stops the loop).
    coarse_relative_error_change : float, optional
        The same stop for the feature stage when a refinement stage follows
        (``refinement_points`` of :func:`register_icp`): the refinement
        finishes the job, so the feature stage may stop earlier. Default
        ``None``: ``COARSE_FACTOR`` (10) × ``relative_error_change``.
    """

    max_iterations: int = 50
    relative_error_change: float = 1e-3
    coarse_relative_error_change: float | None = None

    def __post_init__(self):
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, (int, np.integer)) or self.max_iterations < 0:
            raise InvalidParameterError(f"ICPCriteria.max_iterations: expected an integer >= 0, got {self.max_iterations!r}")
        r = self.relative_error_change
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating)) or not math.isfinite(r) or r < 0:
            raise InvalidParameterError(f"ICPCriteria.relative_error_change: expected a finite number >= 0, got {r!r}")
        c = self.coarse_relative_error_change
        if c is not None and (isinstance(c, bool) or not isinstance(c, (int, float, np.floating)) or not math.isfinite(c) or c < 0):
            raise InvalidParameterError(f"ICPCriteria.coarse_relative_error_change: expected None or a finite number >= 0, got {c!r}")

    @property
    def coarse_tolerance(self) -> float:
        """Relative error change that stops the feature stage when a refinement follows."""
        c = self.coarse_relative_error_change
        return COARSE_FACTOR * self.relative_error_change if c is None else float(c)


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """Outcome of :func:`register_icp`.

    Attributes
    ----------
    transformation : (4, 4) ndarray of float64
        Rigid transform mapping the source onto the target.
    error : float
        Disparity of the chosen error definition at ``transformation`` (sum
        over the inlier correspondences).
    fitness : float
        Fraction of source points with a target point within
        ``max_correspondence_distance``.
    inlier_rmse : float
        Root mean square distance of those correspondences.
    n_iterations : int
        Rigid updates applied.
    converged : bool
        True when the disparity-stabilised criterion stopped the loop.
    error_name : str
        Which error was minimised.
    n_correspondences : int
        Number of inlier correspondences.
    """

    transformation: np.ndarray
    error: float
    fitness: float
    inlier_rmse: float
    n_iterations: int
    converged: bool
    error_name: str = "normal_weighted"
    n_correspondences: int = 0

    @property
    def rotation(self) -> np.ndarray:
        return self.transformation[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        return self.transformation[:3, 3]

    @property
    def rotation_angle(self) -> float:
        """Rotation angle of the transformation, in degrees."""
        return rotation_angle_degrees(self.transformation[:3, :3])

    def to_dict(self) -> dict:
        return {"transformation": self.transformation.tolist(), "error": self.error, "fitness": self.fitness,
                "inlier_rmse": self.inlier_rmse, "n_iterations": self.n_iterations, "converged": self.converged,
                "error_name": self.error_name, "n_correspondences": self.n_correspondences}

    def __repr__(self) -> str:
        t = self.translation
        return (f"<RegistrationResult {self.error_name}: rotation {self.rotation_angle:.3f}°, "
                f"translation [{t[0]:.4g} {t[1]:.4g} {t[2]:.4g}], error={self.error:.6g}, "
                f"fitness={self.fitness:.3f}, inlier_rmse={self.inlier_rmse:.4g}, "
                f"{self.n_iterations} iterations, {'converged' if self.converged else 'NOT converged'}>")


# ---------------------------------------------------------------------------
# small rigid-transform helpers
def make_transform(rotation=None, translation=None) -> np.ndarray:
    """Build a (4, 4) homogeneous transform from a 3×3 rotation and a 3-vector."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, np.float64)
    if translation is not None:
        T[:3, 3] = np.asarray(translation, np.float64)
    return T


def apply_transform(transformation, points) -> np.ndarray:
    """Apply a (4, 4) rigid transform to ``(n, 3)`` points."""
    T = np.asarray(transformation, np.float64)
    return np.asarray(points, np.float64) @ T[:3, :3].T + T[:3, 3]


def _rotation_from_vector(w) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    k = w / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * (K @ K)


#: Default coarse (feature-stage) tolerance, as a multiple of ``ICPCriteria.relative_error_change``.
COARSE_FACTOR = 10.0
#: Largest rotation (radians) and translation (in source diameters) of one ICP update.
MAX_STEP_ROTATION = math.radians(30.0)
MAX_STEP_TRANSLATION = 0.5
#: The disparity-stabilised stop also accepts an error equal to one of this many previous ones (a cycle).
CYCLE_LENGTH = 3
#: Directions of the point-to-plane normal equations weaker than this fraction of the strongest are not moved.
DEGENERATE_EIGENVALUE = 1e-6


def _point_to_plane_step(P, Q, NQ, weights=None) -> np.ndarray:
    """Linearised (weighted) point-to-plane update (Chen & Medioni 1992).

    Solved about the centroid of ``P`` in units of its RMS radius, with a
    truncated eigen-decomposition of the 6×6 normal equations: a direction the
    pairs do not constrain (a flat or round part sliding in itself) is left
    where it is instead of being sent to infinity by a near-singular solve;
    one update is at most :data:`MAX_STEP_ROTATION` and
    :data:`MAX_STEP_TRANSLATION` source diameters.

    Every floating-point operation is that of the previous version (the same
    products and sums in the same order: a registration's poses are bit for bit
    those of before, see ``tests/test_golden_pipeline.py``); only copies and
    temporaries are fewer.
    """
    c = P.mean(axis=0)
    Pc = P - c
    s = float(np.sqrt(np.mean(np.einsum("ij,ij->i", Pc, Pc))))
    if not s > 0:
        return np.eye(4)
    Pc /= s
    A = np.empty((len(P), 6))
    x, y, z = Pc[:, 0], Pc[:, 1], Pc[:, 2]
    nx, ny, nz = NQ[:, 0], NQ[:, 1], NQ[:, 2]
    np.subtract(y * nz, z * ny, out=A[:, 0])
    np.subtract(z * nx, x * nz, out=A[:, 1])
    np.subtract(x * ny, y * nx, out=A[:, 2])
    A[:, 3:] = NQ
    Pc = np.subtract(P, Q, out=Pc)  # the buffer is free again: P - Q
    b = np.einsum("ij,ij->i", Pc, NQ)
    np.negative(b, out=b)
    b /= s
    Aw = A if weights is None else A * weights[:, None]
    AtA = Aw.T @ A
    Atb = Aw.T @ b
    if not (np.isfinite(AtA).all() and np.isfinite(Atb).all()):
        return np.eye(4)
    lam, U = np.linalg.eigh(AtA)
    top = float(lam[-1])
    if not top > 0:
        return np.eye(4)
    keep = lam > DEGENERATE_EIGENVALUE * top
    x = U[:, keep] @ ((U[:, keep].T @ Atb) / lam[keep])
    w, tau = x[:3], x[3:] * s
    angle = float(np.linalg.norm(w))
    if angle > MAX_STEP_ROTATION:
        w = w * (MAX_STEP_ROTATION / angle)
    limit = MAX_STEP_TRANSLATION * 2.0 * s
    shift = float(np.linalg.norm(tau))
    if shift > limit:
        tau = tau * (limit / shift)
    R = _rotation_from_vector(w)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c + tau - R @ c
    return T


def _symmetric_normals(N, NQ) -> np.ndarray:
    """Normals of the symmetric point-to-plane objective: ``(n_i + n_j) / |n_i + n_j|`` (Rusinkiewicz 2019).

    Where the two normals cancel (``|n_i + n_j| <= 1e-9``) the target normal is kept.
    """
    m = N + NQ
    length = np.linalg.norm(m, axis=1, keepdims=True)
    ok = length > 1e-9
    if ok.all():
        m /= length
        return m
    out = NQ.copy()
    np.divide(m, length, out=out, where=ok)
    return out


def _check_criteria_and_distance(criteria, max_correspondence_distance) -> tuple["ICPCriteria", float]:
    """The stopping criteria (default :class:`ICPCriteria`) and the largest pair distance (> 0, may be inf)."""
    criteria = ICPCriteria() if criteria is None else criteria
    if not isinstance(criteria, ICPCriteria):
        raise InvalidParameterError(f"criteria: expected an ICPCriteria, got {type(criteria).__name__}")
    try:
        dmax = float(max_correspondence_distance)
    except (TypeError, ValueError):
        dmax = float("nan")
    if not dmax > 0:
        raise InvalidParameterError(f"max_correspondence_distance: expected a positive distance, got {max_correspondence_distance!r}")
    return criteria, dmax


def _check_normals(normals, n, what):
    """``(n, 3)`` finite normals, scaled to unit length (zero rows stay zero)."""
    a = np.asarray(validate_per_vertex(normals, n, what=what, columns=3), np.float64)
    length = np.linalg.norm(a, axis=1, keepdims=True)
    if (length > 0).all():
        return a / length
    out = np.zeros_like(a)
    np.divide(a, length, out=out, where=length > 0)
    return out


def _check_transform(init) -> np.ndarray:
    T = np.asarray(init, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidParameterError(f"init: expected a finite (4, 4) rigid transform, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InvalidParameterError("init: expected a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)")
    return T.copy()


# ---------------------------------------------------------------------------
def register_icp(source_points, source_normals, target_points, target_normals, *, init=None,
                 error: str = "normal_weighted", criteria: ICPCriteria | None = None,
                 max_correspondence_distance: float = math.inf, normal_scale: float | None = None,
                 update: str | None = None, refinement_points=None, refinement_normals=None,
                 refinement_iterations: int = 1) -> RegistrationResult:
    """Rigidly register a source point set onto a target point set (ICP).

    Parameters
    ----------
    source_points : (n, 3) array_like of float
        Points to move (e.g. the curvature features of a part in frame n).
    source_normals : (n, 3) array_like of float or None
        Their normals; required for ``"normal_weighted"`` and whenever
        ``normal_scale > 0``.
    target_points : (m, 3) array_like of float
        Fixed points (e.g. the same part in frame n + k).
    target_normals : (m, 3) array_like of float or None
        Their normals; required for ``"normal_weighted"``, ``"point_to_plane"``
        and whenever ``normal_scale > 0``.
    init : (4, 4) array_like of float, optional
        Initial rigid transform of the source (default identity).
    error : {"normal_weighted", "point_to_point", "point_to_plane"}
        Disparity evaluated at every pose (stop test, reported ``error``):
        eq. 6.3 (default), eq. 6.2, or the point-to-plane distance.
    criteria : ICPCriteria, optional
        Stop rules (default ``ICPCriteria()``).
    max_correspondence_distance : float
        Correspondences longer than this (Euclidean, in mesh units) are not
        inliers: they do not enter the update, the error, the fitness or the
        RMSE. Default: no limit (the thesis imposes no outlier threshold).
    normal_scale : float, optional
        How much normals count when correspondences are searched, relative to
        the bounding-box diagonal ``D`` of the source points: the partner of a
        source point ``(p, n)`` is the target point ``(q, m)`` nearest in the
        6-D space ``(x, normal_scale * D * normal)``, i.e. minimising
        ``|p - q|^2 + (normal_scale D)^2 |n - m|^2`` (one KD-tree query).
        ``0`` is the plain closest point of Besl–McKay. Default: 0.3 for
        ``"normal_weighted"`` with the SVD update (which needs it to slide
        along round shapes), otherwise 0 (with the point-to-plane update the
        normal term brought no accuracy on the benchmark heads and doubles the
        search time).
    update : {"svd", "point_to_plane", "symmetric"}, optional
        The closed-form rigid step from the current pairs. ``"svd"``: the
        least-squares rigid fit of Besl & McKay / Arun (weighted by
        ``max(n_i . n_j, 0)`` for ``"normal_weighted"``). ``"point_to_plane"``:
        the linearised least-squares step of Chen & Medioni on the target's
        tangent planes (same weights). ``"symmetric"``: the same step with the
        residuals along ``(n_i + n_j) / |n_i + n_j|`` (Rusinkiewicz 2019;
        needs source normals). Default: ``"svd"`` for ``"point_to_point"``,
        ``"symmetric"`` for ``"normal_weighted"``, ``"point_to_plane"`` for
        ``"point_to_plane"`` (which needs a linearised step).
    refinement_points : (r, 3) array_like of float, optional
        A second, larger source set (typically *all* vertices of the part
        whose features are ``source_points``), in the same frame as
        ``source_points``. When given, the ICP first converges on
        ``source_points`` (the fast, robust feature stage of the thesis) and
        then applies at most ``refinement_iterations`` further updates with
        these points as the source (same error, update, target, KD-tree,
        distance limit and stop rule). The reported ``error``, ``fitness``,
        ``inlier_rmse`` and ``n_correspondences`` are those of the refinement
        set; ``n_iterations`` counts both stages. Default: no refinement (the
        thesis' method).
    refinement_normals : (r, 3) array_like of float, optional
        Normals of ``refinement_points`` (needed whenever source normals are).
    refinement_iterations : int
        Maximum updates of the refinement stage (default 1; ignored without
        ``refinement_points``).

    Returns
    -------
    RegistrationResult

    Raises
    ------
    InvalidMeshError
        Bad point or normal arrays (shape, NaN, empty, missing normals).
    InvalidParameterError
        Unknown ``error`` or ``update``, bad ``init``, criteria, distance or scale.

    Notes
    -----
    Each iteration: correspondences for the current pose (KD-tree), the error
    of that pose, the stop test, then the rigid update. The error of eq. 6.3
    is evaluated on the chosen pairs, ``sum (1 - n_i . n_j) |p_i - q_j|``.

    Why the default update of ``"normal_weighted"`` is a linearised step: on
    visual-hull heads turning 9° per frame the SVD step stops in a local
    minimum of the sliding rotation (about 3.6° mean error per step from
    identity, against 1.2° with the point-to-plane step on the same 20 %
    features). The symmetric variant of that step lowers the error again
    (procedural body, 20 % features: 0.96° against 1.02° per pair); see
    ``docs/benchmarks/registration.md``. The thesis' SVD variant is
    ``update="svd"``.

    Why a refinement stage: on the procedural visual-hull heads the error of
    the feature stage is mostly noise of the yaw about the neck (rms 1.09°
    about the neck axis against 0.35° off it; bias only -0.22°; consecutive
    steps anti-correlated, i.e. each frame's hull has its own orientation
    error). One final update with the lowest 50 % of eq. 6.1 (normals
    smoothed over the 1-ring 10 times on both sides) averages much of it out:
    0.96° → 0.79° mean per step on the procedural turn360 head pairs from
    identity, 0.57° → 0.48° on MakeHuman
    (``docs/benchmarks/registration.md``, section "Follow-up").

    References
    ----------
    .. [1] Besl and McKay 1992; Arun et al. 1987; Chen and Medioni 1992.
    .. [2] N. S. Lee, 2008, thesis section 6.2, eqs. 6.2 and 6.3.
    """
    if error not in ERRORS:
        raise InvalidParameterError(f"error: expected one of {', '.join(ERRORS)}, got {error!r}")
    if update is None:
        update = {"point_to_point": "svd", "normal_weighted": "symmetric"}.get(error, "point_to_plane")
    if update not in UPDATES:
        raise InvalidParameterError(f"update: expected one of {', '.join(UPDATES)}, got {update!r}")
    if error == "point_to_plane" and update == "svd":
        raise InvalidParameterError("error='point_to_plane' needs update='point_to_plane' or 'symmetric'")
    criteria, dmax = _check_criteria_and_distance(criteria, max_correspondence_distance)
    if normal_scale is None:
        normal_scale = 0.3 if (error == "normal_weighted" and update == "svd") else 0.0
    if isinstance(normal_scale, bool) or not isinstance(normal_scale, (int, float, np.floating)) or not (0 <= normal_scale < math.inf):
        raise InvalidParameterError(f"normal_scale: expected a finite number >= 0, got {normal_scale!r}")
    P0 = validate_points(source_points, what="source points", name="source")
    Q = validate_points(target_points, what="target points", name="target")
    need_src_n = error == "normal_weighted" or normal_scale > 0 or update == "symmetric"
    need_tgt_n = need_src_n or update != "svd"
    if need_src_n and source_normals is None:
        raise InvalidMeshError(f"error={error!r} with normal_scale={normal_scale:g} needs source normals, got None")
    if need_tgt_n and target_normals is None:
        raise InvalidMeshError(f"error={error!r}, update={update!r} needs target normals, got None")
    N0 = _check_normals(source_normals, len(P0), "source normals") if need_src_n else None
    NQ = _check_normals(target_normals, len(Q), "target normals") if need_tgt_n else None
    T = np.eye(4) if init is None else _check_transform(init)
    refine = refinement_points is not None
    if refine:
        if isinstance(refinement_iterations, bool) or not isinstance(refinement_iterations, (int, np.integer)) \
                or refinement_iterations < 0:
            raise InvalidParameterError(f"refinement_iterations: expected an integer >= 0, got {refinement_iterations!r}")
        P1 = validate_points(refinement_points, what="refinement points", name="refinement")
        if need_src_n and refinement_normals is None:
            raise InvalidMeshError(f"error={error!r}, update={update!r} needs refinement normals, got None")
        N1 = _check_normals(refinement_normals, len(P1), "refinement normals") if need_src_n else None
    elif refinement_normals is not None:
        raise InvalidParameterError("refinement_normals given without refinement_points")
    lam = float(normal_scale) * float(np.linalg.norm(P0.max(axis=0) - P0.min(axis=0)))
    use_normals = lam > 0
    # one KD-tree of the target for every iteration of both stages (scipy's default balanced tree: an unbalanced
    # one builds 30 % faster but answers the ~7 queries of a registration 5-7 % slower)
    tree = cKDTree(np.hstack([Q, lam * NQ]) if use_normals else Q)
    bounded = math.isfinite(dmax)

    # with a pair distance limit the tree search is bounded by it (the points with no target point that close are
    # excluded anyway): the same pairs, most of the tree pruned
    limit = math.nextafter(dmax, math.inf) if bounded else math.inf

    def evaluate(T, P0, N0, query):
        """Pairs of the pose T: (P, N, d, Q[j], NQ[j], weights, error); target rows gathered once."""
        R, t = T[:3, :3], T[:3, 3]
        P = P0 @ R.T
        P += t
        N = None if N0 is None else N0 @ R.T
        if use_normals:
            query[:, :3] = P
            np.multiply(N, lam, out=query[:, 3:])
            _, j = tree.query(query)
            QJ = Q.take(j, axis=0)
            diff = P - QJ
            d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        else:
            d, j = tree.query(P, distance_upper_bound=limit) if bounded else tree.query(P)
            QJ = None
        if bounded:
            ok = d <= dmax
            if not ok.all():
                P, d, j = P[ok], d[ok], j[ok]
                N = None if N is None else N[ok]
                QJ = None if QJ is None else QJ[ok]
        if QJ is None:
            QJ = Q.take(j, axis=0)
        NJ = None if NQ is None else NQ.take(j, axis=0)
        if error == "point_to_point":
            return P, N, d, QJ, NJ, None, float(d.sum())
        if error == "normal_weighted":
            dots = np.einsum("ij,ij->i", N, NJ)
            w = np.maximum(dots, 0.0)
            np.subtract(1.0, dots, out=dots)
            np.maximum(dots, 0.0, out=dots)
            dots *= d
            return P, N, d, QJ, NJ, w, float(dots.sum())
        return P, N, d, QJ, NJ, None, float(np.abs(np.einsum("ij,ij->i", P - QJ, NJ)).sum())

    def iterate(T, P0, N0, max_iterations, tolerance):
        """ICP loop from pose T on source (P0, N0): (T, final state, updates applied, converged)."""
        query = np.empty((len(P0), 6)) if use_normals else None
        history: list = []  # errors of the previous poses, newest last
        iterations = 0
        state = evaluate(T, P0, N0, query)
        while True:
            P, N, d, QJ, NJ, w, e = state
            # stabilised: the error repeats that of the previous pose, or (a two- or three-pose cycle of the
            # correspondences, seen with the symmetric step) of one of the two before it
            if any(abs(h - e) <= tolerance * h for h in history[-CYCLE_LENGTH:]):
                return T, state, iterations, True
            if iterations >= max_iterations or len(d) < 3:
                return T, state, iterations, False
            if update == "point_to_plane":
                dT = _point_to_plane_step(P, QJ, NJ, w)
            elif update == "symmetric":
                dT = _point_to_plane_step(P, QJ, _symmetric_normals(N, NJ), w)
            else:
                dT = make_transform(*best_rigid_transform(P, QJ, w))
            T = dT @ T
            iterations += 1
            history.append(e)
            state = evaluate(T, P0, N0, query)

    T, state, iterations, converged = iterate(T, P0, N0, criteria.max_iterations,
                                              criteria.coarse_tolerance if refine else criteria.relative_error_change)
    if refine:
        T, state, extra, converged_refinement = iterate(T, P1, N1, int(refinement_iterations),
                                                        criteria.relative_error_change)
        iterations += extra
        # the refinement stops on its iteration budget by design: it is converged when the feature stage was
        converged = converged and (converged_refinement or extra == refinement_iterations)
        P0 = P1
    d, e = state[2], state[6]
    n_in = len(d)
    if n_in < 3:
        log.warning("ICP: only %d correspondences within %g; registration left at its last pose", n_in, dmax)
    return RegistrationResult(T, e, n_in / len(P0), float(np.sqrt(np.mean(d * d))) if n_in else 0.0,
                              iterations, converged, error, n_in)


def register_twist(source_points, source_normals, target_points, target_normals, *, axis_point, axis_direction,
                   init=None, criteria: ICPCriteria | None = None, max_correspondence_distance: float = math.inf,
                   refinement_points=None, refinement_normals=None,
                   refinement_iterations: int = 1) -> RegistrationResult:
    """ICP restricted to a rotation about a fixed axis (the twist of a limb about its bone).

    The source is first moved by ``init`` (which should already put the
    part's bone onto the target's, e.g. the bone swing predicted from the
    tracked skeleton); then only the angle ``theta`` of a rotation about the
    line ``axis_point + s * axis_direction`` (target frame) is solved for, by
    the linearised symmetric point-to-plane step on the pairs of eq. 6.3
    (weights ``max(n_i . n_j, 0)``), one unknown instead of six. The bone
    direction and position are therefore the skeleton's; the surface decides
    only the rotation about the bone, the one degree of freedom segmentation
    cannot give. Correspondences, the eq. 6.3 error, the stop rule and the
    optional refinement stage are those of :func:`register_icp`.

    Parameters
    ----------
    source_points, source_normals, target_points, target_normals : (n, 3) / (m, 3) array_like of float
        As in :func:`register_icp` (normals required).
    axis_point : (3,) array_like of float
        A point of the twist axis, in the target frame (e.g. the bone's midpoint).
    axis_direction : (3,) array_like of float
        Direction of the twist axis in the target frame (e.g. the bone vector); normalised here.
    init : (4, 4) array_like of float, optional
        Initial rigid transform of the source (default identity).
    criteria : ICPCriteria, optional
    max_correspondence_distance : float
    refinement_points, refinement_normals, refinement_iterations
        As in :func:`register_icp`.

    Returns
    -------
    RegistrationResult
        ``transformation = Rot(axis, theta) @ init``.

    References
    ----------
    .. [1] Chen and Medioni 1992 (linearised point-to-plane step); Rusinkiewicz
       2019 (symmetric objective).
    .. [2] N. S. Lee, 2008, thesis sections 6.2-6.3 (the rotation about the bone
       is what the registration has to recover).
    """
    criteria, dmax = _check_criteria_and_distance(criteria, max_correspondence_distance)
    c = np.asarray(axis_point, np.float64).reshape(-1)
    a = np.asarray(axis_direction, np.float64).reshape(-1)
    if c.shape != (3,) or a.shape != (3,) or not (np.isfinite(c).all() and np.isfinite(a).all()) or not np.linalg.norm(a) > 0:
        raise InvalidParameterError(f"axis_point, axis_direction: expected two finite 3-vectors, the direction non-zero; "
                                   f"got shapes {c.shape} and {a.shape}")
    a = a / np.linalg.norm(a)
    P0 = validate_points(source_points, what="source points", name="source")
    Q = validate_points(target_points, what="target points", name="target")
    if source_normals is None or target_normals is None:
        raise InvalidMeshError("register_twist needs source and target normals, got None")
    N0 = _check_normals(source_normals, len(P0), "source normals")
    NQ = _check_normals(target_normals, len(Q), "target normals")
    stages = [(P0, N0, criteria.max_iterations)]
    if refinement_points is not None:
        if isinstance(refinement_iterations, bool) or not isinstance(refinement_iterations, (int, np.integer)) \
                or refinement_iterations < 0:
            raise InvalidParameterError(f"refinement_iterations: expected an integer >= 0, got {refinement_iterations!r}")
        P1 = validate_points(refinement_points, what="refinement points", name="refinement")
        if refinement_normals is None:
            raise InvalidMeshError("register_twist needs refinement normals, got None")
        stages.append((P1, _check_normals(refinement_normals, len(P1), "refinement normals"), int(refinement_iterations)))
    T = np.eye(4) if init is None else _check_transform(init)
    tree = cKDTree(Q)
    bounded = math.isfinite(dmax)
    limit = math.nextafter(dmax, math.inf) if bounded else math.inf

    def evaluate(T, P0, N0):
        P = P0 @ T[:3, :3].T
        P += T[:3, 3]
        N = N0 @ T[:3, :3].T
        d, j = tree.query(P, distance_upper_bound=limit) if bounded else tree.query(P)
        if bounded:
            ok = d <= dmax
            P, N, d, j = P[ok], N[ok], d[ok], j[ok]
        dots = np.einsum("ij,ij->i", N, NQ.take(j, axis=0))
        w = np.maximum(dots, 0.0)
        np.subtract(1.0, dots, out=dots)
        np.maximum(dots, 0.0, out=dots)
        dots *= d
        return P, N, d, j, w, float(dots.sum())

    iterations, converged = 0, False
    for stage, (PS, NS, budget) in enumerate(stages):
        tolerance = criteria.coarse_tolerance if (stage == 0 and len(stages) > 1) else criteria.relative_error_change
        history: list = []
        state = evaluate(T, PS, NS)
        done = 0
        while True:
            P, N, d, j, w, e = state
            if any(abs(h - e) <= tolerance * h for h in history[-CYCLE_LENGTH:]):
                stage_converged = True
                break
            if done >= budget or len(d) < 3:
                stage_converged = stage > 0 and done >= budget
                break
            m = _symmetric_normals(N, NQ[j])
            r = np.einsum("ij,ij->i", P - Q[j], m)
            J = np.einsum("ij,ij->i", np.cross(a, P - c), m)
            denom = float((w * J * J).sum())
            theta = -float((w * J * r).sum()) / denom if denom > 0 else 0.0
            theta = float(np.clip(theta, -MAX_STEP_ROTATION, MAX_STEP_ROTATION))
            R = _rotation_from_vector(a * theta)
            dT = np.eye(4)
            dT[:3, :3] = R
            dT[:3, 3] = c - R @ c
            T = dT @ T
            done += 1
            history.append(e)
            state = evaluate(T, PS, NS)
        iterations += done
        converged = stage_converged if stage == 0 else (converged and stage_converged)
    P, N, d, j, w, e = state
    n_in = len(d)
    return RegistrationResult(T, e, n_in / len(stages[-1][0]), float(np.sqrt(np.mean(d * d))) if n_in else 0.0,
                              iterations, converged, "normal_weighted", n_in)
