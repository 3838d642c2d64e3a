"""Find the free limbs of a frame again from its surface alone: geodesic extremities, then bands.

Between frames the tracker only knows where the limbs *should* be (the motion
prediction). Real human motion at a studio's 10 frames per second moves a hand
by up to a third of the body height between two frames, farther than any
prediction is right, and a limb started on the wrong side of the body is
realigned to the wrong surface and stays lost. The surface itself says where a
free limb is: its tip is a maximum of the geodesic distance from the trunk
(thesis 3.2 and 4.1, as the initialisation uses), whatever the motion.

:func:`find_extremities` finds those tips; :func:`limb_hypotheses` assigns them
to the limbs by the geodesic distance from each limb's root (shoulder, hip) on
the trunk, so that a limb tracked on the wrong side is given back its own tip,
and places each limb's joints at the centroids of the geodesic bands at its
bone lengths from the tip (thesis 4.3.1). A limb that touches the body has no
tip of its own and gets no hypothesis: it keeps its prediction.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 3.2, 4.1 and 4.3.1.
.. [2] R. Tadano, T. Yamasaki, K. Aizawa, "Fast and robust motion tracking for
   time-varying mesh featuring Reeb-graph-based skeleton fitting and its
   application to motion retrieval", ICME 2007.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import dijkstra

from meshlab_filters.model.skeleton import JOINT_INDEX, Skeleton
from meshlab_filters.model.topology import MeshTopology

log = logging.getLogger(__name__)

__all__ = ["LIMB_CHAINS", "Extremities", "LimbHypothesis", "find_extremities", "limb_hypotheses",
           "limb_band_distances", "calibrated_band_distances", "recover_limbs", "explained_distance"]

#: Joints of each limb from its root on the trunk to its tip (the tip is a geodesic extremity when the limb is free).
LIMB_CHAINS: dict[str, tuple[str, ...]] = {
    "head": ("neck", "head_top"),
    "l_arm": ("l_shoulder", "l_elbow", "l_wrist", "l_hand_tip"),
    "r_arm": ("r_shoulder", "r_elbow", "r_wrist", "r_hand_tip"),
    "l_leg": ("l_hip", "l_knee", "l_ankle", "l_toe"),
    "r_leg": ("r_hip", "r_knee", "r_ankle", "r_toe"),
}


@dataclass(eq=False)
class Extremities:
    """The tips of a frame's protrusions: maxima of the geodesic distance from the trunk.

    Attributes
    ----------
    vertices : (k,) ndarray of int64
        Tip vertex indices, farthest first.
    distances : (k,) ndarray of float64
        Their geodesic distance from the trunk seeds.
    trunk_distance : (n,) ndarray of float64
        Geodesic distance of every vertex from the trunk seeds.
    """

    vertices: np.ndarray
    distances: np.ndarray
    trunk_distance: np.ndarray = field(repr=False)

    def __repr__(self) -> str:
        return f"<Extremities {len(self.vertices)} tips, geodesic distances {np.round(self.distances, 3).tolist()}>"


@dataclass(eq=False)
class LimbHypothesis:
    """Where one limb's joints are if its tip is the extremity assigned to it.

    Attributes
    ----------
    limb : str
        A key of :data:`LIMB_CHAINS`.
    tip_vertex : int
        The extremity assigned to the limb.
    joints : dict of str to (3,) ndarray
        New positions of the limb's joints after the root (the root stays).
    tip_offset : float
        Distance from the skeleton's tip joint to the extremity, as a fraction of the body height.
    cost : float
        Assignment cost (relative mismatch of the root-to-tip geodesic distance and the limb length).
    """

    limb: str
    tip_vertex: int
    joints: dict
    tip_offset: float
    cost: float

    def __repr__(self) -> str:
        return (f"<LimbHypothesis {self.limb}: tip vertex {self.tip_vertex}, {100 * self.tip_offset:.1f} % of the "
                f"height from the skeleton's tip, cost {self.cost:.2f}>")


def _neighbour_max(values: np.ndarray, adjacency, rings: int) -> np.ndarray:
    """Maximum of ``values`` over the ``rings``-ring neighbourhood of every vertex."""
    indptr, idx = adjacency.indptr, adjacency.indices
    has = np.diff(indptr) > 0
    starts = indptr[:-1][has]
    out = values.copy()
    if not len(idx):
        return out
    # buffers reused round after round; vertices without neighbours never change
    gathered = np.empty(len(idx), out.dtype)
    red = np.empty(len(starts), out.dtype)
    for _ in range(rings):
        np.take(out, idx, out=gathered)
        np.maximum.reduceat(gathered, starts, out=red)
        own = out[has]
        np.maximum(own, red, out=red)
        if np.array_equal(red, own):
            break
        out[has] = red
    return out


def find_extremities(vertices, skeleton: Skeleton, topology: MeshTopology, *, radius: float = 0.1,
                     min_distance: float = 0.2, n_seeds: int = 30) -> Extremities:
    """Tips of the frame's protrusions: local maxima of the geodesic distance from the trunk.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    skeleton : Skeleton
        The frame's current skeleton: the surface nearest the middle of pelvis and chest seeds the
        distance, its height is the scale.
    topology : MeshTopology
    radius : float
        A tip is the farthest vertex within this many body heights along the mesh (in rings of the
        mean edge length).
    min_distance : float
        Tips nearer the trunk than this fraction of the body height are bumps, not extremities.
    n_seeds : int
        Vertices nearest the spine that seed the distance.

    Returns
    -------
    Extremities
    """
    v = np.asarray(vertices, np.float64)
    h = skeleton.height()
    # the trunk's surface nearest the middle of the spine (not the neck, the thinnest place along it)
    middle = 0.5 * (skeleton["pelvis"] + skeleton["chest"])
    seeds = _smallest(np.linalg.norm(v - middle, axis=1), n_seeds)
    graph = _edge_graph(v, topology)
    dist = dijkstra(graph, directed=True, indices=seeds, min_only=True)
    finite = np.isfinite(dist)
    d = np.where(finite, dist, -1.0)
    mean_edge = float(graph.data.mean()) if graph.nnz else 1.0       # each edge twice: the same mean
    rings = int(np.clip(np.ceil(radius * h / max(mean_edge, 1e-12)), 1, 80))
    peak = _neighbour_max(d, topology.adjacency, rings)
    cand = np.flatnonzero((d >= peak) & (d > min_distance * h))
    cand = cand[np.argsort(-d[cand], kind="stable")]
    tips: list[int] = []
    for c in cand:   # plateaus: one tip per neighbourhood
        if all(np.linalg.norm(v[c] - v[t]) > radius * h for t in tips):
            tips.append(int(c))
    tips_arr = np.array(tips, np.int64)
    return Extremities(tips_arr, d[tips_arr], d)


def _smallest(values: np.ndarray, k: int) -> np.ndarray:
    """``np.argsort(values, kind="stable")[:k]`` without sorting everything (ties in index order, NaN last)."""
    n = len(values)
    if k >= n or k <= 0 or not np.isfinite(values).all():
        return np.argsort(values, kind="stable")[:max(k, 0)]
    kth = np.partition(values, k - 1)[k - 1]
    cand = np.flatnonzero(values <= kth)            # ascending indices: a stable sort keeps ties in order
    return cand[np.argsort(values[cand], kind="stable")][:k]


def _edge_graph(v, topology: MeshTopology):
    """The frame's edge-length graph (kept in the topology's cache).

    It is symmetric, entry for entry (:func:`~meshlab_filters.model.geodesic.edge_length_graph` of the
    topology's unique edges), so every Dijkstra here runs on it as a directed graph: the same
    distances, bit for bit, as ``directed=False``, without scipy transposing the graph at every call
    (a quarter to four fifths of a limited search's time on a 25,000-vertex frame).
    """
    cached = topology.cache.get("edge_length_graph", same=(v,))
    if cached is not None:
        return cached
    from meshlab_filters.model.geodesic import edge_length_graph

    g = edge_length_graph(v, topology.edges)
    topology.cache.put("edge_length_graph", g, same=(v,))
    return g


def _chain_lengths(chain, lengths: dict) -> list[float]:
    out = []
    for a, b in zip(chain[:-1], chain[1:]):
        out.append(float(lengths.get((a, b), lengths.get((b, a), 0.0))))
    return out


def limb_hypotheses(vertices, skeleton: Skeleton, topology: MeshTopology, *, lengths: dict | None = None,
                    extremities: Extremities | None = None, band_distances: dict | None = None,
                    max_cost: float = 0.45, offset_weight: float = 0.5, max_offset: float = 0.45,
                    far_cost: float = 0.2, length_tolerance: float = 0.3, head_offset: float = 0.12,
                    root_tolerance: float = 0.03,
                    path_slack: float = 0.2,
                    band_width: float = 0.02, max_band_radius: float = 0.09,
                    limbs=("l_arm", "r_arm", "l_leg", "r_leg")) -> dict[str, LimbHypothesis]:
    """Joints of each free limb re-extracted from its extremity (thesis 4.3.1's geodesic bands).

    Each extremity is assigned to at most one limb (the head included, so that the top of the head is
    never taken for a hand) by minimising, over the limbs, the mismatch between the geodesic distance
    from the limb's root joint (its nearest vertex) to the extremity and the limb's length along its
    bones; a mismatch above ``max_cost`` leaves the limb unassigned. Walking back from the tip, each
    joint is the centroid of the band of vertices at the summed bone lengths' geodesic distance from
    the tip, taken among the vertices nearer the tip than the root. A band wider than
    ``max_band_radius`` (the limb touches something there) ends the limb's hypothesis.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    skeleton : Skeleton
        The frame's current skeleton (roots, tips and trunk).
    topology : MeshTopology
    lengths : dict, optional
        Bone lengths (default: the skeleton's own).
    extremities : Extremities, optional
        From :func:`find_extremities` (computed when omitted).
    band_distances : dict of str to float, optional
        Geodesic distance from the limb's tip to the band around each joint, measured on the sequence's
        reference frame (:func:`limb_band_distances`); default: the summed bone lengths (a surface path
        is longer than the bones it follows, so they place the joints nearer the tip).
    max_cost : float
        Largest relative length mismatch of an assignment.
    offset_weight : float
        Weight of the distance from the skeleton's tip to the extremity (fraction of the body height) in
        the assignment cost: between two extremities the limb's length fits alike, the nearer wins.
    max_offset : float
        Largest distance, as a fraction of the body height, from the skeleton's tip to the extremity
        assigned to it (a hand moves up to a third of the height between frames at 10 fps).
    far_cost : float
        Largest relative length mismatch with which a limb farther than ``max_offset`` from every
        tip takes a tip no other limb took (second round of the assignment).
    root_tolerance : float
        A tip is assigned only to a limb whose root is the nearest of the five roots (neck, shoulders,
        hips) to it along the surface, to this fraction of the body height.
    head_offset : float
        The extremity nearest the skeleton's head top, when nearer than this fraction of the body
        height, is the head's (assigned first).
    length_tolerance : float
        The found joints must lie at the bone lengths from each other (root to the first, and so on;
        the tip is not checked) to this relative tolerance, or the limb gets no hypothesis.
    path_slack : float
        A vertex belongs to the limb when its detour via the vertex, tip to vertex to root, is at most
        this fraction of the body height longer than the shortest tip-to-root path.
    band_width : float
        Half-width of a band, as a fraction of the body height.
    max_band_radius : float
        Largest RMS radius of a joint's band, as a fraction of the body height.
    limbs : sequence of str
        Limbs to give hypotheses for (keys of :data:`LIMB_CHAINS`).

    Returns
    -------
    dict of str to LimbHypothesis
        Only the limbs that got a tip and whose bands are all narrow.
    """
    v = np.asarray(vertices, np.float64)
    h = skeleton.height()
    L = lengths if lengths is not None else skeleton.bone_lengths()
    ext = extremities if extremities is not None else find_extremities(v, skeleton, topology)
    if len(ext.vertices) == 0:
        return {}
    graph = _edge_graph(v, topology)
    names = list(LIMB_CHAINS)
    roots = [int(np.argmin(np.linalg.norm(v - skeleton[LIMB_CHAINS[n][0]], axis=1))) for n in names]
    chain_len = np.array([sum(_chain_lengths(LIMB_CHAINS[n], L)) for n in names])
    # only the limbs' reach matters: a tip farther along the surface than the longest limb allows is no one's
    root_d = dijkstra(graph, directed=True, indices=roots,
                      limit=(1 + max_cost) * float(chain_len.max()) + path_slack * h)      # (limbs, n)
    g = root_d[:, ext.vertices]
    tips_now = np.array([skeleton[LIMB_CHAINS[n][-1]] for n in names])
    off = np.linalg.norm(v[ext.vertices][None, :, :] - tips_now[:, None, :], axis=2) / h
    cost = np.abs(g - chain_len[:, None]) / chain_len[:, None] + offset_weight * off
    big = 1e6
    # a tip belongs to the limb whose root is nearest along the surface: a hand hanging by the thigh is
    # reached from the hip only over the shoulder, a foot from the shoulder only over the hip
    nearest = g <= np.min(g, axis=0, keepdims=True) + root_tolerance * h
    c = np.where(np.isfinite(cost) & (cost <= max_cost) & (off <= max_offset) & nearest, cost, big)
    # the head moves least and its top is an extremity in nearly every pose: the tip nearest its
    # predicted top is the head's, never a hand's (a hand on the chest has no tip to offer)
    hk = int(np.argmin(off[0]))
    if off[0, hk] <= head_offset:
        c[1:, hk] = big
        c[0, :] = big
        c[0, hk] = 0.0
    rows, cols = linear_sum_assignment(c)
    pairs = [(r, k) for r, k in zip(rows, cols) if c[r, k] < big]
    # a limb far from every tip (a wrong frame turned it away) takes a tip nobody took, when its
    # length alone fits well
    free_r = [r for r in range(len(names)) if r not in {p[0] for p in pairs}]
    free_k = [k for k in range(len(ext.vertices)) if k not in {p[1] for p in pairs}]
    if free_r and free_k:
        rel = np.abs(g - chain_len[:, None]) / chain_len[:, None]
        c2 = np.where(np.isfinite(rel) & (rel <= far_cost) & nearest, rel, big)[np.ix_(free_r, free_k)]
        for r2, k2 in zip(*linear_sum_assignment(c2)):
            if c2[r2, k2] < big:
                pairs.append((free_r[r2], free_k[k2]))
    out: dict[str, LimbHypothesis] = {}
    for r, k in pairs:
        name = names[r]
        if name not in limbs:
            continue
        tip = int(ext.vertices[k])
        chain = LIMB_CHAINS[name]
        seg = _chain_lengths(chain, L)
        d_tip = dijkstra(graph, directed=True, indices=tip, limit=1.5 * chain_len[r])
        # the limb: vertices near a shortest path from the tip to the root (not the trunk beyond)
        limb_idx = np.flatnonzero(d_tip + root_d[r] <= root_d[r, tip] + path_slack * h)
        d_limb, v_limb = d_tip[limb_idx], v[limb_idx]
        targets = {chain[-1]: 0.3 * seg[-1]}
        acc = 0.0
        for j in range(len(chain) - 2, 0, -1):
            acc += seg[j]
            targets[chain[j]] = acc
        if band_distances is not None:
            targets = {j: float(band_distances.get(j, t)) for j, t in targets.items()}
        joints = {}
        ok = True
        for joint, target in targets.items():
            pts_band = v_limb[np.abs(d_limb - target) <= band_width * h]
            if len(pts_band) < 3:
                ok = False
                break
            centre = pts_band.mean(axis=0)
            radius = float(np.sqrt(((pts_band - centre) ** 2).sum(axis=1).mean()))
            if joint != chain[-1] and radius > max_band_radius * h:
                ok = False
                break
            joints[joint] = centre
        if not ok:
            continue
        # the bands must be where the bones can reach: a folded limb's elbow or knee taken for its tip
        # puts them at the wrong distances
        pts = [skeleton[chain[0]]] + [joints[j] for j in chain[1:-1]]
        if any(not (1 - length_tolerance) * seg[i] <= np.linalg.norm(pts[i + 1] - pts[i]) <= (1 + length_tolerance) * seg[i]
               for i in range(len(pts) - 1)):
            continue
        out[name] = LimbHypothesis(name, tip, joints, float(off[r, k]), float(cost[r, k]))
    return out


def limb_band_distances(vertices, skeleton: Skeleton, topology: MeshTopology, *, extremities: Extremities | None = None,
                        lengths: dict | None = None, n_nearest: int = 24) -> dict[str, float]:
    """Calibrate the band of each limb joint on a frame whose skeleton is right (the sequence's reference).

    For each free limb (one assigned an extremity by :func:`limb_hypotheses`' rule), the geodesic distance
    from its tip to each of its joints after the root: the median distance from the tip of the
    ``n_nearest`` vertices nearest the joint (the ring of surface around it).

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    skeleton : Skeleton
        The frame's trusted skeleton.
    topology : MeshTopology
    extremities : Extremities, optional
    lengths : dict, optional
    n_nearest : int

    Returns
    -------
    dict of str to float
        Joint name to geodesic distance from its limb's tip (limbs not free in this frame are absent).
    """
    v = np.asarray(vertices, np.float64)
    hyp = limb_hypotheses(v, skeleton, topology, lengths=lengths, extremities=extremities)
    graph = _edge_graph(v, topology)
    out: dict[str, float] = {}
    for name, hy in hyp.items():
        chain = LIMB_CHAINS[name]
        d_tip = dijkstra(graph, directed=True, indices=hy.tip_vertex)
        for j in chain[1:]:
            near = _smallest(np.linalg.norm(v - skeleton[j], axis=1), n_nearest)
            dj = d_tip[near]
            dj = dj[np.isfinite(dj)]
            if len(dj):
                out[j] = float(np.median(dj))
    return out


def _mirror(joint: str) -> str:
    return ("r_" + joint[2:]) if joint.startswith("l_") else ("l_" + joint[2:]) if joint.startswith("r_") else joint


def calibrated_band_distances(vertices, skeleton: Skeleton, topology: MeshTopology, *,
                              lengths: dict | None = None) -> dict[str, float]:
    """:func:`limb_band_distances` of every limb joint, a limb not free in this frame calibrated from its mirror.

    A joint of neither side keeps no entry (:func:`limb_hypotheses` then uses the bone lengths).
    """
    bd = limb_band_distances(vertices, skeleton, topology, lengths=lengths)
    for chain in LIMB_CHAINS.values():
        for j in chain[1:]:
            if j not in bd and _mirror(j) in bd:
                bd[j] = bd[_mirror(j)]
    return bd


def recover_limbs(vertices, skeleton: Skeleton, topology: MeshTopology, *, lengths: dict | None = None,
                  band_distances: dict | None = None, min_distance: float = 0.04,
                  max_samples: int = 3000, hypotheses: dict | None = None) -> tuple[Skeleton, tuple[str, ...]]:
    """Replace each free limb of ``skeleton`` that its extremity places elsewhere by the found one.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    skeleton : Skeleton
        The frame's starting skeleton (the motion prediction).
    topology : MeshTopology
    lengths : dict, optional
        Bone lengths to re-impose (the sequence's).
    band_distances : dict, optional
        Calibration of the bands (:func:`calibrated_band_distances` on the reference frame).
    min_distance : float
        A limb is replaced when one of its found joints is farther than this fraction of the body
        height from the skeleton's, and the surface near the limb's old and new places is no worse
        explained with it (:func:`explained_distance` over those of ``max_samples`` vertices within
        15 % of the height of either): a tip taken from another limb leaves this limb's own surface
        far from every bone.
    max_samples : int
    hypotheses : dict, optional
        :func:`limb_hypotheses` of ``skeleton`` on this frame, when the caller has them already.

    Returns
    -------
    skeleton : Skeleton
        The starting skeleton with the replaced limbs (bone lengths re-imposed).
    recovered : tuple of str
        The limbs replaced (keys of :data:`LIMB_CHAINS`).
    """
    v = np.asarray(vertices, np.float64)
    h = skeleton.height()
    hyp = hypotheses if hypotheses is not None else limb_hypotheses(v, skeleton, topology, lengths=lengths,
                                                                      band_distances=band_distances)
    out = skeleton
    done = []
    sample = v[np.linspace(0, len(v) - 1, min(len(v), max_samples)).astype(np.int64)]
    for name, hy in hyp.items():
        d = max(np.linalg.norm(p - skeleton[j]) for j, p in hy.joints.items()) / h
        if d <= min_distance:
            continue
        trial = out.copy()
        for j, p in hy.joints.items():
            trial.joints[JOINT_INDEX[j]] = p
        region = sample[_near_chain(sample, out, LIMB_CHAINS[name], 0.15 * h) | _near_chain(sample, trial, LIMB_CHAINS[name], 0.15 * h)]
        if len(region) and explained_distance(region, trial, cap=0.1 * h) > explained_distance(region, out, cap=0.1 * h):
            # the surface is explained worse with the limb there: the tip was another limb's
            log.debug("recover_limbs: %s kept (its tip would leave the surface less explained)", name)
            continue
        if out is skeleton:
            out = skeleton.copy()
        for j, p in hy.joints.items():
            out.joints[JOINT_INDEX[j]] = p
        done.append(name)
    if done:
        out = out.with_bone_lengths(lengths if lengths is not None else skeleton.bone_lengths())
        log.debug("recover_limbs: started %s from their extremities", ", ".join(done))
    return out, tuple(done)



def explained_distance(points, skeleton: Skeleton, *, cap: float) -> float:
    """Mean distance of ``points`` to their nearest bone of ``skeleton``, each capped at ``cap``.

    How well the skeleton explains a surface: a limb moved off its surface leaves it far from every
    bone. The cap keeps a few far points (phantom volume, a bump) from deciding.
    """
    from meshlab_filters.model.geometry import point_segment_distances

    a, b, _ = skeleton.bone_segments()
    if len(a) == 0:
        d = np.full(len(points), np.inf)
    else:
        d = point_segment_distances(points, a, b).min(axis=1)     # the bits of the per-bone np.minimum
    return float(np.minimum(d, cap).mean())


def _near_chain(points, skeleton: Skeleton, chain, radius: float) -> np.ndarray:
    """Points within ``radius`` of the bones of a limb chain."""
    from meshlab_filters.model.geometry import point_segment_distances

    if len(chain) < 2:
        return np.zeros(len(points), bool)
    starts = np.array([skeleton[a] for a in chain[:-1]])
    ends = np.array([skeleton[b] for b in chain[1:]])
    return (point_segment_distances(points, starts, ends) <= radius).any(axis=1)
