"""The twist of a part about its own bone: how well a surface constrains it, and its fusion over time.

The kinematic chain (:mod:`~meshlab_filters.registration.kinematic_rotations`)
sees every part's bone swing but not its twist about the bone. ICP restricted
to that one degree of freedom
(:func:`~meshlab_filters.registration.icp.register_twist`) measures the twist
between two frames, but only where the part's surface constrains it: a round,
featureless segment (a lower arm in a visual hull) slides about its axis at no
cost, and whatever angle ICP returns there is noise. This module gives

- :func:`twist_conditioning`: how much the surface constrains the twist, a
  number in [0, 1]: the RMS cosine between each feature's normal and the
  direction a twist would move it (0 for a surface of revolution about the
  axis, larger for flat or ridged shapes), and the twist's standard error from
  the point-to-plane residuals (the inverse of the objective's curvature);
- :func:`signed_twist_angle`: the angle of a rotation about a given axis;
- :func:`fuse_twists`: the residual twist of every frame relative to the
  chain, the least-squares solution of the measured pairwise twists (the
  multi-temporal window of thesis eq. 6.4, each link weighted by eq. 6.4's
  weight over its variance), a prior towards the chain's value, and a
  smoothness term between consecutive frames; frames no link reaches get the
  chain's value (smoothly joined to their measured neighbours), with their
  confidence saying so.

Arrays in, arrays out; :mod:`meshlab_filters.model` only.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 6.3 (eq. 6.4).
.. [2] A. Censi, "An accurate closed-form estimate of ICP's covariance", ICRA
   2007 (the covariance of an ICP estimate from the objective's Hessian).
.. [3] N. Gelfand, L. Ikemoto, S. Rusinkiewicz and M. Levoy, "Geometrically
   stable sampling for the ICP algorithm", 3DIM 2003 (the twist of a surface
   of revolution is unconstrained: the rotational part of the ICP's 6x6
   covariance).
.. [4] Issue 17: the chain first, ICP only for what it cannot see.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.errors import InvalidParameterError

__all__ = ["twist_conditioning", "signed_twist_angle", "fuse_twists", "TwistFusion", "OUTLIER_SIGMAS"]

#: A link is dropped as an outlier only when its residual is also more than this many of its standard errors.
OUTLIER_SIGMAS = 3.0


def _unit(v, name) -> np.ndarray:
    a = np.asarray(v, np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not np.isfinite(a).all() or n == 0:
        raise InvalidParameterError(f"{name}: expected a finite non-zero 3-vector, got {np.asarray(v).tolist()!r}")
    return a / n


def twist_conditioning(points, normals, *, axis_point, axis_direction, residuals=None) -> tuple[float, float]:
    """How well a set of oriented points constrains a rotation about an axis.

    Parameters
    ----------
    points, normals : (n, 3) array_like of float
        The part's feature points and their unit normals, in the frame of the axis.
    axis_point : (3,) array_like of float
        A point of the axis (e.g. the bone's midpoint).
    axis_direction : (3,) array_like of float
        Its direction (normalised here).
    residuals : (n,) array_like of float, optional
        Point-to-plane distances of the points to their matches after ICP; when
        given, the twist's standard error is estimated from them.

    Returns
    -------
    conditioning : float
        In [0, 1]: ``sqrt(sum (u_i . n_i)^2 / sum |u_i|^2)`` with
        ``u_i = a × (p_i - c)`` the velocity of point ``i`` under a unit twist:
        the RMS cosine between the normals and the directions the twist moves
        the points. 0 for any surface of revolution about the axis (the twist
        changes nothing the ICP can see), about 0.3-0.7 for a flat box.
    sigma : float
        Standard error of the twist in radians, ``sqrt(mean(r^2) / sum (u_i .
        n_i)^2)`` (the inverse curvature of the point-to-plane objective about
        the axis, scaled by the residual variance); ``inf`` when the twist is not
        constrained at all, NaN when ``residuals`` is None.

    References
    ----------
    .. [1] Gelfand et al. 2003; Censi 2007 (see the module).
    """
    P = np.asarray(points, np.float64)
    N = np.asarray(normals, np.float64)
    if P.ndim != 2 or P.shape[1:] != (3,) or N.shape != P.shape or len(P) == 0:
        raise InvalidParameterError(f"points, normals: expected two (n, 3) arrays with n >= 1, got "
                                    f"{P.shape} and {N.shape}")
    a = _unit(axis_direction, "axis_direction")
    c = np.asarray(axis_point, np.float64).reshape(-1)
    if c.shape != (3,) or not np.isfinite(c).all():
        raise InvalidParameterError(f"axis_point: expected a finite 3-vector, got {np.asarray(axis_point).tolist()!r}")
    u = np.cross(a, P - c)
    J = np.einsum("ij,ij->i", u, N)
    uu = float(np.einsum("ij,ij->", u, u))
    JJ = float(J @ J)
    cond = float(np.sqrt(JJ / uu)) if uu > 0 else 0.0
    if residuals is None:
        return cond, float("nan")
    r = np.asarray(residuals, np.float64).reshape(-1)
    if r.shape != (len(P),):
        raise InvalidParameterError(f"residuals: expected {len(P)} values, got {r.shape}")
    if JJ <= 0:
        return cond, float("inf")
    return cond, float(np.sqrt(np.mean(r * r) / JJ))


def signed_twist_angle(rotation, axis) -> float:
    """The signed angle (radians, in (-pi, pi]) of a rotation about ``axis``, right-handed.

    For a rotation about another axis this is the angle of its twist
    component about ``axis`` (swing-twist decomposition).
    """
    R = np.asarray(rotation, np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise InvalidParameterError(f"rotation: expected a finite 3x3 matrix, got shape {R.shape}")
    a = _unit(axis, "axis")
    # quaternion (w, v) of R; the twist about a is (w, (v.a) a) normalised
    w = 0.5 * np.sqrt(max(1.0 + np.trace(R), 0.0))
    v = 0.5 * np.array([np.copysign(np.sqrt(max(1 + R[0, 0] - R[1, 1] - R[2, 2], 0.0)), R[2, 1] - R[1, 2]),
                        np.copysign(np.sqrt(max(1 - R[0, 0] + R[1, 1] - R[2, 2], 0.0)), R[0, 2] - R[2, 0]),
                        np.copysign(np.sqrt(max(1 - R[0, 0] - R[1, 1] + R[2, 2], 0.0)), R[1, 0] - R[0, 1])])
    return float(2.0 * np.arctan2(v @ a, w)) if (w != 0 or v @ a != 0) else 0.0


class TwistFusion:
    """What :func:`fuse_twists` returns.

    Attributes
    ----------
    twist : (n_frames,) ndarray of float
        Residual twist (radians) of every frame relative to the chain; ``twist[0] = 0``.
    information : (n_frames,) ndarray of float
        Sum of the weights (1 / rad^2) of the accepted links that touch each frame (0: no measurement).
    confidence : (n_frames,) ndarray of float
        ``information / (information + 1 / prior_sigma^2)``, in [0, 1): how much of the
        frame's twist comes from measurements rather than the chain (frame 0: 1, the reference).
    rejected : list of (n, m)
        Links dropped as outliers (residual over ``max_disagreement``).
    """

    def __init__(self, twist, information, confidence, rejected):
        self.twist, self.information, self.confidence, self.rejected = twist, information, confidence, rejected

    def __repr__(self) -> str:
        return (f"<TwistFusion {len(self.twist)} frames, {int((self.information > 0).sum())} measured, "
                f"max |twist| {np.degrees(np.abs(self.twist).max()):.2f}°, {len(self.rejected)} rejected>")


def _solve(n, links, prior_w, smooth_w):
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    m = n - 1  # unknowns: frames 1..n-1 (frame 0 is the reference)
    if m == 0:
        return np.zeros(1)
    rows, cols, vals = [np.arange(m)], [np.arange(m)], [np.full(m, prior_w)]
    b = np.zeros(m)

    def add(i, j, w, d):  # w * (x_j - x_i - d)^2, frame indices (0 fixed at 0)
        for p, sp in ((i, -1.0), (j, 1.0)):
            if p == 0:
                continue
            b[p - 1] += w * sp * d
            for q, sq in ((i, -1.0), (j, 1.0)):
                if q == 0:
                    continue
                rows.append(np.array([p - 1]))
                cols.append(np.array([q - 1]))
                vals.append(np.array([w * sp * sq]))

    for k in range(n - 1):
        add(k, k + 1, smooth_w, 0.0)
    for (i, j), (d, w) in links.items():
        add(i, j, w, d)
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)).tocsc()
    x = np.atleast_1d(spsolve(A, b))
    return np.concatenate([[0.0], x])


def _posterior_variance(n, links, prior_w, smooth_w) -> np.ndarray:
    """Diagonal of the inverse of the normal matrix of :func:`_solve` (frame 0: 0); ``1 / A_nn`` beyond 1500 frames."""
    m = n - 1
    A = np.zeros((m, m)) if m <= 1500 else None
    diag = np.full(m, prior_w)

    def add(i, j, w):
        for p, sp in ((i, -1.0), (j, 1.0)):
            if p == 0:
                continue
            diag[p - 1] += w
            if A is not None:
                for q, sq in ((i, -1.0), (j, 1.0)):
                    if q != 0 and q != p:
                        A[p - 1, q - 1] += w * sp * sq

    for k in range(n - 1):
        add(k, k + 1, smooth_w)
    for (i, j), (_, w) in links.items():
        add(i, j, w)
    if A is None:
        return np.concatenate([[0.0], 1.0 / diag])
    A[np.diag_indices(m)] = diag
    return np.concatenate([[0.0], np.diag(np.linalg.inv(A))])


def fuse_twists(n_frames: int, links: dict, *, prior_sigma: float, smoothness_sigma: float,
                max_disagreement: float | None = None, max_rounds: int | None = None,
                significance: float = 0.0) -> TwistFusion:
    """Residual twist of every frame from pairwise twist measurements, the chain's prior and smoothness.

    Minimises, over the twists ``x_1 ... x_{n-1}`` (``x_0 = 0``)::

        sum_links w_nm (x_m - x_n - d_nm)^2 + sum_n x_n^2 / prior_sigma^2
            + sum_n (x_{n+1} - x_n)^2 / smoothness_sigma^2

    a sparse linear system. ``d_nm`` is the twist ICP measured from frame n to
    m on top of the chain's step, ``w_nm`` its weight (eq. 6.4's temporal weight
    over its variance); the prior says the chain's value (``x = 0``) holds within
    ``prior_sigma``; the smoothness term joins frames without measurements to
    their neighbours. After solving, the link that disagrees most with the
    solution by more than ``max_disagreement`` and by more than
    :data:`OUTLIER_SIGMAS` of its own standard errors (``1 / sqrt(w_nm)``) is
    dropped (with, in the same round, only links farther from it than the
    longest link: an outlier drags its neighbours' links off too) and the
    system solved again.

    Parameters
    ----------
    n_frames : int
    links : dict of (int, int) to (float, float)
        ``(n, m) -> (d_nm radians, w_nm > 0)``, ``0 <= n < m < n_frames``.
    prior_sigma, smoothness_sigma : float
        Radians, > 0.
    max_disagreement : float or None
        Radians (> 0); None keeps every link.
    max_rounds : int or None
        Rounds of outlier rejection (None: up to ``n_frames``).
    significance : float
        ``k`` >= 0: each frame's twist is then shrunk towards the chain's,
        ``x <- x * x^2 / (x^2 + k^2 var)`` with ``var`` its posterior variance (the
        diagonal of the inverse normal matrix): a correction of ``k`` standard
        errors keeps half its size, a smaller one little, a larger one nearly
        all. 0 (default here): none.

    Returns
    -------
    TwistFusion

    References
    ----------
    .. [1] Lee 2008, eq. 6.4 (the multi-temporal window); issue 17.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise InvalidParameterError(f"n_frames: expected an integer >= 1, got {n_frames!r}")
    for name, v in (("prior_sigma", prior_sigma), ("smoothness_sigma", smoothness_sigma)):
        if not (isinstance(v, (int, float, np.floating)) and np.isfinite(v) and v > 0):
            raise InvalidParameterError(f"{name}: expected a finite number > 0 (radians), got {v!r}")
    clean = {}
    for key, val in links.items():
        try:
            (i, j), (d, w) = key, val
        except (TypeError, ValueError):
            raise InvalidParameterError(f"links: expected (n, m) -> (twist, weight), got {key!r}: {val!r}") from None
        if not (0 <= i < j < n_frames) or not (np.isfinite(d) and np.isfinite(w) and w > 0):
            raise InvalidParameterError(f"links: expected 0 <= n < m < {n_frames}, a finite twist and a weight > 0, "
                                        f"got {key!r}: {val!r}")
        clean[(int(i), int(j))] = (float(d), float(w))
    prior_w, smooth_w = 1.0 / prior_sigma ** 2, 1.0 / smoothness_sigma ** 2
    rejected = []
    x = _solve(n_frames, clean, prior_w, smooth_w)
    rounds = (n_frames if max_rounds is None else int(max_rounds)) if max_disagreement is not None else 0
    for _ in range(rounds):
        # a link is an outlier when it is both farther than max_disagreement and more than 3 of its own
        # standard errors from the solution (a noisy link, e.g. a slightly bent hinge, is not dropped for its noise)
        res = sorted(((abs(x[j] - x[i] - d) * np.sqrt(w), abs(x[j] - x[i] - d), (i, j))
                      for (i, j), (d, w) in clean.items()), reverse=True)
        # the worst link, and others only far from it: an outlier pulls its neighbours' links off too
        drop, reach = [], max((j - i for i, j in clean), default=1)
        for z, r, (i, j) in res:
            if z <= OUTLIER_SIGMAS:
                break
            if r <= max_disagreement or any(min(abs(i - a), abs(i - b), abs(j - a), abs(j - b)) <= reach
                                            for a, b in drop):
                continue
            drop.append((i, j))
        if not drop:
            break
        for key in drop:
            clean.pop(key)
        rejected += drop
        x = _solve(n_frames, clean, prior_w, smooth_w)
    # the links' stated standard errors are the ICP's own (optimistic, and blind to a bias from a wrong bone
    # axis): scale them by the a-posteriori variance of unit weight when the links disagree among themselves
    # more than they say (redundancy: links beyond the n - 1 a chain of consecutive ones needs)
    dof = len(clean) - (n_frames - 1)
    scale = 1.0
    if dof > 0:
        s2 = sum(w * (x[j] - x[i] - d) ** 2 for (i, j), (d, w) in clean.items()) / dof
        if s2 > 1.0:
            scale = 1.0 / s2
            clean = {k: (d, w * scale) for k, (d, w) in clean.items()}
            x = _solve(n_frames, clean, prior_w, smooth_w)
    if significance and n_frames > 1:
        # a correction within ``significance`` posterior standard errors of the chain's value is mostly noise:
        # shrink it towards the chain, x <- x * x^2 / (x^2 + (k sigma)^2)
        # frames without a measurement of their own take the factor of their measured neighbours (interpolated),
        # so that the twist stays continuous across a gap instead of dropping to the chain's in it
        var = _posterior_variance(n_frames, clean, prior_w, smooth_w)
        factor = x ** 2 / (x ** 2 + significance ** 2 * var + 1e-300)
        measured = np.zeros(n_frames, bool)
        for i, j in clean:
            measured[i] = measured[j] = True
        measured[0] = False
        if measured.any():
            k = np.flatnonzero(measured)
            factor = np.interp(np.arange(n_frames), k, factor[k])
        x = x * factor
    info = np.zeros(n_frames)
    for (i, j), (_, w) in clean.items():
        info[i] += w
        info[j] += w
    conf = info / (info + prior_w)
    conf[0] = 1.0
    return TwistFusion(x, info, conf, rejected)
