"""How much to trust each part of a tracked frame, from signals that need no ground truth.

For every part of the body model, :func:`part_confidence` scores the frame's
skeleton against the frame's surface and labels with six signals, each mapped
to [0, 1] by a smooth threshold relative to the body height or to the part
itself:

``inside``
    Share of the part's bone samples (its joints and the points at 1/4, 1/2,
    3/4 of each of its bones) inside the closed surface (generalised winding
    number > 0.5). A bone that leaves the body is wrong.
``explained``
    Share of the part's segment (vertices labelled with it) whose nearest bone
    of the 19 is one of the part's bones: how much of the segment its bone
    explains, i.e. the agreement of the segmentation and the skeleton.
``distance``
    Mean distance of the segment's vertices to the part's bones, divided by the
    part's typical radius ``area / (2 pi L)`` (the radius of a cylinder of the
    segment's area around the main bone of length ``L``; a sphere's radius for a
    head): 1 when the bone runs through its segment, larger when it is off.
``area``
    The part's area ratio (part area / total area, the thesis's measure, 5.2)
    against the median of its previous frames: a part that suddenly loses or
    gains surface was lost or has taken a neighbour's.
``speed``
    The largest displacement of the part's joints since the previous skeleton,
    as a fraction of the body height per frame (the default thresholds, 0.3 to
    0.6 of the height, let a sprinter's foot through at 25 fps; lower them for
    slow motion or a high frame rate).
``twist`` (chest and body only)
    Angle between the shoulder line and the hip line about the spine
    (pelvis -> neck). A spine twists by some 45 degrees, with the pelvis
    rarely more than 75; past 90 one side is swapped (the left arm tracked on
    the right one, or the legs), which every other signal finds consistent.

A part with no vertex gets 0. The signals that cannot be computed (no history,
no previous skeleton) are left out (``None``). The confidence of a part is the
**minimum** of its available signal scores: each signal alone can reveal a
failure, and a part is as trustworthy as its weakest evidence; the signal that
decided is reported.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 5.2 (the area ratio of
   each part over the sequence).
.. [2] A. Jacobson, L. Kavan, O. Sorkine-Hornung, "Robust inside-outside
   segmentation using generalized winding numbers", SIGGRAPH 2013.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.body_model import BONE_JOINT_INDICES, BONE_PART_IDS, BONES, MAIN_BONE, N_PARTS, PART_IDS, PART_NAMES
from meshlab_filters.model.geometry import point_segment_distances, winding_number
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.topology import MeshTopology, mesh_topology
from meshlab_filters.model.validation import validate_mesh

__all__ = ["ConfidenceOptions", "PartConfidence", "part_confidence", "inside_surface", "torso_twist_degrees", "SIGNALS"]

#: The signals, in the order they are reported.
SIGNALS = ("inside", "explained", "distance", "area", "speed", "twist")
_BONE_T = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class ConfidenceOptions:
    """Thresholds of the per-signal scores: full score at ``*_good``, zero at ``*_bad``.

    Attributes
    ----------
    inside_good, inside_bad : float
        Share of the part's bone samples inside the surface.
    explained_good, explained_bad : float
        Share of the segment whose nearest bone is the part's.
    distance_good, distance_bad : float
        Mean vertex-to-bone distance over the part's typical radius.
    area_good, area_bad : float
        Factor between the area ratio and its history's median (either way).
    speed_good, speed_bad : float
        Largest joint displacement per frame, as a fraction of the body height.
    twist_good, twist_bad : float
        Degrees between the shoulder and hip lines about the spine.
    """

    inside_good: float = 0.9
    inside_bad: float = 0.5
    explained_good: float = 0.6
    explained_bad: float = 0.3
    distance_good: float = 1.6
    distance_bad: float = 3.0
    area_good: float = 1.5
    area_bad: float = 2.5
    speed_good: float = 0.3
    speed_bad: float = 0.6
    twist_good: float = 75.0
    twist_bad: float = 120.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise InvalidParameterError(f"ConfidenceOptions.{f.name}: expected a finite number >= 0, got {v!r}")
        for name in ("inside", "explained"):
            if not 0 <= getattr(self, f"{name}_bad") < getattr(self, f"{name}_good") <= 1:
                raise InvalidParameterError(f"ConfidenceOptions: expected 0 <= {name}_bad < {name}_good <= 1")
        for name in ("distance", "area", "speed", "twist"):
            if not getattr(self, f"{name}_good") < getattr(self, f"{name}_bad"):
                raise InvalidParameterError(f"ConfidenceOptions: expected {name}_good < {name}_bad")
        if self.area_good < 1:
            raise InvalidParameterError("ConfidenceOptions.area_good: expected a factor >= 1")


@dataclass(eq=False)
class PartConfidence:
    """Per-part confidence of one frame and the signals behind it.

    Attributes
    ----------
    confidence : dict of str to float
        Part -> value in [0, 1] (the minimum of its signal scores; 0 for a part without vertices).
    scores : dict of str to dict of str to float or None
        Part -> signal -> score in [0, 1] (``None``: not computed).
    measures : dict of str to dict of str to float or None
        Part -> signal -> the raw measure (share, ratio, factor or fraction of height).
    weakest : dict of str to str or None
        Part -> the signal that decided its confidence (``None`` when every score is 1,
        ``"no vertices"`` for an empty part).
    height : float
        Body height of the skeleton (the unit of the speed).
    """

    confidence: dict
    scores: dict
    measures: dict
    weakest: dict
    height: float

    def __getitem__(self, part: str) -> float:
        return self.confidence[part]

    def as_array(self) -> np.ndarray:
        """The confidences as a ``(15,)`` array in part-id order."""
        return np.array([self.confidence[p] for p in PART_NAMES])

    def uncertain(self, threshold: float = 0.5) -> tuple[str, ...]:
        """Parts whose confidence is below ``threshold``."""
        return tuple(p for p in PART_NAMES if self.confidence[p] < threshold)

    def to_dict(self) -> dict:
        """Plain JSON-ready dict: ``{"confidence": {...}, "signals": {part: {signal: {"score", "measure"}}}, ...}``."""
        sig = {p: {s: {"score": _round(self.scores[p][s]), "measure": _round(self.measures[p][s])} for s in SIGNALS}
               for p in PART_NAMES}
        return {"confidence": {p: _round(self.confidence[p]) for p in PART_NAMES}, "weakest": dict(self.weakest),
                "signals": sig, "height": float(self.height)}

    def __repr__(self) -> str:
        low = sorted(PART_NAMES, key=lambda p: self.confidence[p])[:3]
        worst = ", ".join(f"{p} {self.confidence[p]:.2f}" + (f" ({self.weakest[p]})" if self.weakest[p] else "")
                          for p in low)
        return (f"<PartConfidence 15 parts, min {min(self.confidence.values()):.2f}, "
                f"mean {np.mean(list(self.confidence.values())):.2f}, "
                f"uncertain (<0.5): {', '.join(self.uncertain()) or 'none'}; lowest: {worst}>")


def _round(x):
    return None if x is None else float(round(float(x), 6))


def _falling(x, good, bad) -> float:
    """1 at ``x <= good``, 0 at ``x >= bad``, a smoothstep between."""
    t = min(max((x - good) / (bad - good), 0.0), 1.0)
    return float(1.0 - t * t * (3.0 - 2.0 * t))


def _rising(x, bad, good) -> float:
    """0 at ``x <= bad``, 1 at ``x >= good``, a smoothstep between."""
    return 1.0 - _falling(x, bad, good)


def _area_history_array(area_history) -> np.ndarray | None:
    if area_history is None:
        return None
    if isinstance(area_history, dict):
        unknown = set(area_history) - set(PART_NAMES)
        if unknown:
            raise InvalidParameterError(f"area_history: unknown parts {sorted(unknown)}")
        k = {len(np.atleast_1d(v)) for v in area_history.values()}
        n = max(k) if k else 0
        h = np.full((n, N_PARTS), np.nan)
        for p, v in area_history.items():
            v = np.asarray(v, np.float64).ravel()
            h[n - len(v):, PART_IDS[p] - 1] = v
    else:
        try:
            h = np.asarray(area_history, np.float64)
        except (TypeError, ValueError):
            raise InvalidParameterError("area_history: expected a (k, 15) array of area ratios or a dict part -> ratios") from None
        if h.ndim == 1 and h.size == N_PARTS:
            h = h[None]
        if h.ndim != 2 or h.shape[1] != N_PARTS:
            raise InvalidParameterError(f"area_history: expected shape (k, 15) (area ratios in part order), got {h.shape}")
    if np.any(h[np.isfinite(h)] < 0) or np.any(np.isinf(h)):
        raise InvalidParameterError("area_history: expected area ratios >= 0 (NaN for unknown)")
    return h


def torso_twist_degrees(skeleton: Skeleton) -> float | None:
    """Angle (degrees, 0..180) between the shoulder line and the hip line seen along the spine.

    Both lines (``r -> l`` shoulder, ``r -> l`` hip) are projected on the plane
    normal to ``pelvis -> neck``; ``None`` when either projection vanishes.
    """
    spine = skeleton["neck"] - skeleton["pelvis"]
    n = np.linalg.norm(spine)
    if n == 0:
        return None
    u = spine / n
    a = skeleton["l_shoulder"] - skeleton["r_shoulder"]
    b = skeleton["l_hip"] - skeleton["r_hip"]
    a, b = a - (a @ u) * u, b - (b @ u) * u
    if np.linalg.norm(a) < 1e-9 * n or np.linalg.norm(b) < 1e-9 * n:
        return None
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def inside_surface(points, vertices, faces, topology: MeshTopology) -> np.ndarray:
    """Which points are inside the closed surface: the nearest vertex's normal, the winding number where unsure.

    A point whose nearest vertex is more than a median edge length away and
    lies clearly along (``cos > 0.5``: outside) or against (``cos < -0.5``:
    inside) that vertex's outward normal is decided by it; the others (near the
    surface or beside a crease) by the generalised winding number (> 0.5), which
    costs O(m) per point.

    Parameters
    ----------
    points : (k, 3) ndarray of float64
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    topology : MeshTopology
        Of the same mesh (its normals and edges).

    Returns
    -------
    (k,) ndarray of bool
    """
    from meshlab_filters.segmentation._kernels import cached_kdtree

    # the frame's k-d tree, shared with the realignments of the frame through the topology's cache
    d, i = cached_kdtree(vertices, cache=topology.cache).query(points)
    n = topology.vertex_normals[i]
    cos = np.einsum("ij,ij->i", points - vertices[i], n) / np.maximum(d, 1e-300)
    e = topology.edges
    edge = float(np.median(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1))) if len(e) else 0.0
    inside = cos < 0
    unsure = (np.abs(cos) < 0.5) | (d < edge) | ~np.isfinite(cos) | (np.linalg.norm(n, axis=1) == 0)
    if unsure.any():
        inside[unsure] = winding_number(points[unsure], vertices, faces) > 0.5
    return inside


def part_confidence(vertices, faces, labels, skeleton: Skeleton, *, previous: Skeleton | None = None,
                    area_history=None, topology: MeshTopology | None = None,
                    options: ConfidenceOptions | None = None) -> PartConfidence:
    """Score how much each part of a frame's skeleton and labels can be trusted.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
        A closed, outward-oriented surface (for the inside test; holes make the
        winding number fractional near them).
    labels : (n,) array_like of int
        Part id per vertex (0 = unassigned, ignored), e.g. ``SegmentationResult.labels``.
    skeleton : Skeleton
        The frame's skeleton, same unit and frame as the mesh.
    previous : Skeleton, optional
        The previous frame's skeleton (enables the ``speed`` signal).
    area_history : (k, 15) array_like or dict of str to sequence of float, optional
        Area ratios (part area / total area) of the previous frames, in part
        order (NaN = unknown); the median of each part's history is its
        reference (enables the ``area`` signal).
    topology : MeshTopology, optional
        :func:`~meshlab_filters.model.topology.mesh_topology` of the same mesh (its vertex areas are used).
    options : ConfidenceOptions, optional

    Returns
    -------
    PartConfidence

    Raises
    ------
    InvalidMeshError
        Bad vertices or faces.
    InvalidParameterError
        Labels of the wrong length or outside 0..15, a skeleton that is not a
        :class:`Skeleton`, a malformed area history or topology of another mesh.

    Notes
    -----
    Cost: the distance of every vertex to the 19 bones (O(19 n)), a k-d tree
    of the vertices and the winding number (O(m) each) of the few bone
    samples near the surface (:func:`inside_surface`).

    References
    ----------
    .. [1] Lee 2008, section 5.2 (area ratio); Jacobson et al. 2013 (winding number).
    """
    v, f = validate_mesh(vertices, faces)
    if not isinstance(skeleton, Skeleton):
        raise InvalidParameterError(f"skeleton: expected a Skeleton, got {type(skeleton).__name__}")
    if previous is not None and not isinstance(previous, Skeleton):
        raise InvalidParameterError(f"previous: expected a Skeleton or None, got {type(previous).__name__}")
    try:
        lab = np.asarray(labels)
    except (TypeError, ValueError):
        raise InvalidParameterError("labels: expected an (n,) array of part ids") from None
    if lab.shape != (len(v),):
        raise InvalidParameterError(f"labels: expected shape ({len(v)},) (one part id per vertex), got {lab.shape}")
    if lab.size and (not np.issubdtype(lab.dtype, np.integer) and not np.all(np.mod(lab, 1) == 0)):
        raise InvalidParameterError(f"labels: expected integer part ids, got dtype {lab.dtype}")
    lab = lab.astype(np.int64)
    if lab.size and (lab.min() < 0 or lab.max() > N_PARTS):
        raise InvalidParameterError(f"labels: expected part ids in 0..{N_PARTS}, found range [{lab.min()}, {lab.max()}]")
    opt = options if options is not None else ConfidenceOptions()
    if not isinstance(opt, ConfidenceOptions):
        raise InvalidParameterError(f"options: expected ConfidenceOptions, got {type(opt).__name__}")
    hist = _area_history_array(area_history)
    if topology is None:
        topology = mesh_topology(v, f)
    elif topology.n_vertices != len(v):
        raise InvalidParameterError(f"topology: built for {topology.n_vertices} vertices, the mesh has {len(v)}")

    J = skeleton.joints
    height = skeleton.height()
    idx = np.array(BONE_JOINT_INDICES)
    bone_part = np.array(BONE_PART_IDS)
    starts, ends = J[idx[:, 0]], J[idx[:, 1]]

    # inside: joints and inner bone samples
    samples = np.vstack([J] + [starts + t * (ends - starts) for t in _BONE_T])
    inside = inside_surface(samples, v, f, topology)
    joint_in, bone_in = inside[:len(J)], inside[len(J):].reshape(len(_BONE_T), len(BONES))

    # nearest bone of every vertex
    dist = point_segment_distances(v, starts, ends)          # (n, 19), = a point_segment_distance per bone
    nearest_part = bone_part[np.argmin(dist, axis=1)]
    areas = np.bincount(lab, weights=topology.vertex_areas, minlength=N_PARTS + 1)
    total = topology.total_area if topology.total_area > 0 else 1.0
    ratios = areas[1:] / total

    twist = torso_twist_degrees(skeleton)
    conf, scores, measures, weakest = {}, {}, {}, {}
    for p in PART_NAMES:
        pid = PART_IDS[p]
        bones = np.flatnonzero(bone_part == pid)
        sel = lab == pid
        m = dict.fromkeys(SIGNALS)
        s = dict.fromkeys(SIGNALS)
        if not sel.any():
            conf[p], weakest[p] = 0.0, "no vertices"
            scores[p], measures[p] = s, m
            continue
        joints = np.unique(idx[bones].ravel())
        m["inside"] = float((joint_in[joints].sum() + bone_in[:, bones].sum()) / (len(joints) + bone_in[:, bones].size))
        s["inside"] = _rising(m["inside"], opt.inside_bad, opt.inside_good)
        m["explained"] = float(np.mean(nearest_part[sel] == pid))
        s["explained"] = _rising(m["explained"], opt.explained_bad, opt.explained_good)
        a, b = MAIN_BONE[p]
        length = float(np.linalg.norm(skeleton[b] - skeleton[a]))
        radius = areas[pid] / (2.0 * np.pi * max(length, 1e-12 * height))
        mean_d = float(dist[sel][:, bones].min(axis=1).mean())
        m["distance"] = float(mean_d / radius) if radius > 0 else float("inf")
        s["distance"] = _falling(m["distance"], opt.distance_good, opt.distance_bad)
        if hist is not None:
            h = hist[:, pid - 1]
            h = h[np.isfinite(h) & (h > 0)]
            if len(h):
                ref = float(np.median(h))
                factor = max(ratios[pid - 1], 1e-300) / ref
                m["area"] = float(max(factor, 1.0 / factor))
                s["area"] = _falling(m["area"], opt.area_good, opt.area_bad)
        if previous is not None and height > 0:
            m["speed"] = float(np.linalg.norm(J[joints] - previous.joints[joints], axis=1).max() / height)
            s["speed"] = _falling(m["speed"], opt.speed_good, opt.speed_bad)
        if p in ("chest", "body") and twist is not None:
            m["twist"] = twist
            s["twist"] = _falling(twist, opt.twist_good, opt.twist_bad)
        avail = {k: x for k, x in s.items() if x is not None}
        worst = min(avail, key=avail.get)
        conf[p] = float(avail[worst])
        weakest[p] = worst if conf[p] < 1.0 else None
        scores[p], measures[p] = s, m
    return PartConfidence(conf, scores, measures, weakest, float(height))
