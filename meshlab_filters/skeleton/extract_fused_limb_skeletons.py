"""Skeletons of fused limbs from geodesic-distance bands (thesis section 4.3.1).

When two subparts that are not joined in the kinematic tree touch (a hand on
a thigh, two hands clasped, an arm against the head), the visual hull merges
them and the centre-of-mass realignment of section 4.3 is pulled towards the
other limb. The thesis then re-extracts the skeleton of each touching limb from
geodesic distances, as in Tadano et al.'s initialisation but one subpart at a
time:

1. geodesic distance of every vertex of the fused region from the limb's own
   attachment ring (its border with the trunk), quantised into bands;
2. the centre of mass of every connected patch of every band: an unstructured
   skeleton (Fig. 4.11);
3. from the ring, follow the branch whose direction is closest to that of the
   previous segment, which separates the limb from the one it touches
   (Fig. 4.12, left) and gives the path from start to end;
4. fit the limb's fixed bone lengths along that path (Fig. 4.12, right).

The functions here work on arrays only; :func:`fused_limb_skeletons` returns a
:class:`FusedLimbSkeletons` with the corrected skeleton and the extracted
paths, for pictures and diagnostics.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 4.3.1, Figs. 4.11-4.14.
.. [2] R. Tadano et al., "Fast and robust motion tracking for time-varying
   mesh featuring Reeb-graph-based skeleton fitting and its application to
   motion retrieval", IEEE ICME 2007.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.model.body_model import BONES, JOINT_INDEX, PART_IDS, SUBPARTS
from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.geodesic import GeodesicSolver, geodesic_band_graph
from meshlab_filters.model.geometry import best_rigid_transform, point_segment_distance, rotation_between
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.topology import MeshTopology, mesh_topology
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex, validate_points

log = logging.getLogger(__name__)

#: Limb subparts whose skeleton can be re-extracted: ``subpart -> (root joint, chain joints)``.
LIMB_CHAINS: dict[str, tuple[str, tuple[str, ...]]] = {
    "l_arm": ("l_shoulder", ("l_elbow", "l_wrist", "l_hand_tip")),
    "r_arm": ("r_shoulder", ("r_elbow", "r_wrist", "r_hand_tip")),
    "l_leg": ("l_hip", ("l_knee", "l_ankle", "l_toe")),
    "r_leg": ("r_hip", ("r_knee", "r_ankle", "r_toe")),
}
_TORSO_IDS = np.array([PART_IDS[p] for p in SUBPARTS["torso"]])


@dataclass
class LimbPath:
    """The extracted path of one limb: band centres followed from its ring.

    Attributes
    ----------
    subpart : str
    points : (k, 3) ndarray of float64
        Centres of mass of the followed band patches, from the ring outwards.
    n_bands : int
        Number of distance bands in the fused region (as seen from this ring).
    complete : bool
        Whether the path was long enough for the limb's whole chain.
    """

    subpart: str
    points: np.ndarray
    n_bands: int
    complete: bool

    def __repr__(self) -> str:
        return f"<LimbPath {self.subpart}: {len(self.points)} points of {self.n_bands} bands, complete={self.complete}>"


@dataclass
class FusedLimbSkeletons:
    """Result of :func:`fused_limb_skeletons`.

    Attributes
    ----------
    skeleton : Skeleton
        The input skeleton with the chains of the re-extracted limbs replaced.
    paths : dict of str to LimbPath
        The followed path of every re-extracted limb.
    skipped : dict of str to str
        Fused limbs left as they were, with the reason.
    """

    skeleton: Skeleton
    paths: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)

    @property
    def limbs(self) -> tuple[str, ...]:
        return tuple(self.paths)

    def __repr__(self) -> str:
        done = ", ".join(self.paths) or "none"
        skipped = ", ".join(f"{k} ({v})" for k, v in self.skipped.items()) or "none"
        return f"<FusedLimbSkeletons re-extracted: {done}; skipped: {skipped}>"


def follow_band_path(band_graph, start_node, direction, *, min_area_fraction: float = 0.1,
                     smoothing: int = 3, min_depth: float = 0.0) -> list:
    """Walk a band graph outwards, always taking the branch closest to the current direction.

    Parameters
    ----------
    band_graph : networkx.Graph
        Nodes with ``band`` (int), ``position`` ((3,) float) and ``area`` attributes,
        edges between touching patches of neighbouring bands
        (:func:`~meshlab_filters.model.geodesic.geodesic_band_graph`).
    start_node : hashable
    direction : (3,) array_like of float
        Direction of the limb before the first step (e.g. its predicted first bone).
    min_area_fraction : float
        Patches smaller than this fraction of the largest candidate are not
        followed (noise), unless they are the only way on.
    smoothing : int
        The current direction is taken over the last ``smoothing`` steps.
    min_depth : float
        Geodesic depth (``dmax`` of the deepest patch reachable outwards) a
        branch must lead to, in mesh units: among the branches, those leading
        at least that far (or the deepest, when none does) are preferred, so
        that a short side branch (a hand lying on the limb) is not taken for
        the limb's way on (step 4, the longest path).

    Returns
    -------
    list
        The nodes of the path, ``start_node`` first (step 3 of section 4.3.1).
    """
    d0 = np.asarray(direction, np.float64)
    n0 = np.linalg.norm(d0)
    if not np.isfinite(n0) or n0 == 0:
        raise InvalidParameterError(f"direction must be a non-zero finite 3-vector, got {direction!r}")
    depth = {}
    for u in sorted(band_graph.nodes, key=lambda u: -band_graph.nodes[u]["band"]):
        b = band_graph.nodes[u]["band"]
        depth[u] = max([band_graph.nodes[u]["dmax"]] + [depth[x] for x in band_graph.neighbors(u)
                                                      if band_graph.nodes[x]["band"] > b])
    path = [start_node]
    band = band_graph.nodes[start_node]["band"]
    while True:
        u = path[-1]
        cands = [v for v in band_graph.neighbors(u) if band_graph.nodes[v]["band"] > band]
        if not cands:
            break
        pos = np.array([band_graph.nodes[v]["position"] for v in cands])
        area = np.array([band_graph.nodes[v]["area"] for v in cands])
        deep = np.array([depth[v] for v in cands])
        big = (area >= min_area_fraction * area.max()) & (deep >= min(min_depth, deep.max()))
        if len(path) > smoothing:
            d = band_graph.nodes[u]["position"] - band_graph.nodes[path[-1 - smoothing]]["position"]
        else:
            d = band_graph.nodes[u]["position"] - band_graph.nodes[path[0]]["position"]
            d = d0 / n0 if np.linalg.norm(d) == 0 else d / np.linalg.norm(d) + d0 / n0
        steps = pos - band_graph.nodes[u]["position"]
        cos = steps @ d / np.maximum(np.linalg.norm(steps, axis=1) * np.linalg.norm(d), 1e-300)
        cos[~big] = -np.inf
        v = cands[int(np.argmax(cos))]
        path.append(v)
        band = band_graph.nodes[v]["band"]
    return path


def fit_chain_to_path(root, lengths, path_points, fallback_directions) -> tuple[np.ndarray, bool]:
    """Place a chain of fixed bone lengths along a polyline (step 5 of section 4.3.1).

    Each joint is put where the polyline, walked forwards, first leaves the
    sphere of the bone's length around the previous joint.

    Parameters
    ----------
    root : (3,) array_like of float
        The chain's fixed root joint (shoulder or hip).
    lengths : (k,) array_like of float
        Bone lengths, root outwards.
    path_points : (p, 3) array_like of float
        The polyline, from the root's end outwards.
    fallback_directions : (k, 3) array_like of float
        Directions of the bones in a previous estimate. Once the polyline is
        exhausted, a bone keeps its angle to its parent bone from there (the
        first bone aims at the polyline's end).

    Returns
    -------
    joints : (k, 3) ndarray of float64
        The chain's joints (excluding the root).
    complete : bool
        False when the polyline ended before the last joint.
    """
    P = np.asarray(path_points, np.float64).reshape(-1, 3)
    L = np.asarray(lengths, np.float64).ravel()
    F = np.asarray(fallback_directions, np.float64).reshape(-1, 3)
    prev = np.asarray(root, np.float64)
    seg = 0  # the polyline is searched from segment `seg` on (points seg -> seg+1)
    out = np.empty((len(L), 3))
    complete = True
    for k, length in enumerate(L):
        found = None
        start = prev
        for s in range(seg, len(P)):
            a = start if s == seg else P[s - 1]
            b = P[s]
            if np.linalg.norm(b - prev) < length:
                continue
            # a inside (or on) the sphere, b outside: solve |a + t (b - a) - prev| = length
            d = b - a
            f = a - prev
            A, B, C = d @ d, 2 * f @ d, f @ f - length ** 2
            t = (-B + np.sqrt(max(B * B - 4 * A * C, 0.0))) / (2 * A) if A > 0 else 0.0
            found = a + np.clip(t, 0.0, 1.0) * d
            seg = s
            break
        if found is None:
            complete = False
            fd = F[k] / max(np.linalg.norm(F[k]), 1e-300)
            if k == 0:
                if len(P) and np.linalg.norm(P[-1] - prev) > 1e-9 * length:
                    fd = (P[-1] - prev) / np.linalg.norm(P[-1] - prev)
            else:
                # keep the bone's angle to its parent bone as in the fallback directions
                fd = rotation_between(F[k - 1], out[k - 1] - (out[k - 2] if k > 1 else np.asarray(root, float))) @ fd
            found = prev + length * fd
            seg = len(P)
        out[k] = found
        prev = found
    return out, complete


def _chain_bones(subpart: str) -> list[tuple[str, str]]:
    """The bones ``(joint, joint)`` of a subpart: a limb's chain from its root, or the head's or torso's bones.

    A limb may be fused with any subpart (limb-limb, limb-torso, limb-head), so its partners are not
    always limbs.
    """
    if subpart in LIMB_CHAINS:
        root, chain = LIMB_CHAINS[subpart]
        names = (root,) + chain
        return list(zip(names[:-1], names[1:]))
    if subpart not in SUBPARTS:
        raise InvalidParameterError(f"unknown subpart {subpart!r}; expected one of {sorted(SUBPARTS)}")
    return [(a, b) for part, a, b in BONES if part in SUBPARTS[subpart]]


def _surface_fit(points, weights, skeleton: Skeleton, bones) -> float:
    """Weighted mean distance of ``points`` to the nearest of ``bones`` of ``skeleton``."""
    d = np.min([point_segment_distance(points, skeleton[a], skeleton[b]) for a, b in bones], axis=0)
    return float(np.average(d, weights=weights))


def _limb_region_path(v, topo, lab, region, ring, root, first_direction, width, needed_length,
                      min_area_fraction):
    """Geodesic bands of ``region`` from ``ring``, and the followed path; None when unusable."""
    idx = np.flatnonzero(region)
    local = np.full(len(v), -1, np.int64)
    local[idx] = np.arange(len(idx))
    e = topo.edges
    keep = region[e[:, 0]] & region[e[:, 1]]
    el = local[e[keep]]
    # the region's own edge graph (renumbered): distances stay inside the fused region
    dist = GeodesicSolver(v[idx], edges=el).compute_distance(local[ring])
    reach = np.isfinite(dist)
    if reach.sum() < 10:
        return None
    sub = np.flatnonzero(reach)
    sub_local = np.full(len(idx), -1, np.int64)
    sub_local[sub] = np.arange(len(sub))
    ek = reach[el[:, 0]] & reach[el[:, 1]]
    bg, _ = geodesic_band_graph(v[idx[sub]], sub_local[el[ek]], topo.vertex_areas[idx[sub]], dist[sub], width)
    band0 = [u for u in bg.nodes if bg.nodes[u]["band"] == 0]
    if not band0:
        return None
    start = max(band0, key=lambda u: bg.nodes[u]["area"])
    nodes = follow_band_path(bg, start, first_direction, min_area_fraction=min_area_fraction,
                             min_depth=needed_length)
    n_bands = 1 + max(bg.nodes[u]["band"] for u in bg.nodes)
    return np.array([bg.nodes[u]["position"] for u in nodes]), n_bands


def trunk_surface_points(reference, skeleton: Skeleton) -> np.ndarray:
    """The reference frame's trunk segments moved rigidly with the trunk joints of ``skeleton``.

    Parameters
    ----------
    reference : RealignmentReference
        Frame-1 templates (:func:`~meshlab_filters.realign_skeleton.realignment_reference`).
    skeleton : Skeleton
        This frame's skeleton (its trunk is reliable: fitted to the whole mesh).

    Returns
    -------
    (k, 3) ndarray of float64
        Points of the chest and body templates in this frame.
    """
    from meshlab_filters.skeleton.realign_to_segmentation import RIGID_PARTS

    pts = []
    for part, joints in RIGID_PARTS.items():
        tpl = reference.templates.get(part)
        if tpl is None:
            continue
        src = np.array([reference.skeleton[j] for j in joints])
        dst = np.array([skeleton[j] for j in joints])
        R, t = best_rigid_transform(src, dst)
        pts.append(tpl @ R.T + t)
    if not pts:
        raise InvalidParameterError("reference has no trunk templates (chest, body); build it with "
                                   "realignment_reference from a segmented frame")
    return np.concatenate(pts)


def fused_limb_skeletons(vertices, faces, labels, skeleton: Skeleton, *, fused_regions=None,
                         topology: MeshTopology | None = None,
                         lengths: dict | None = None, band_width: float = 0.02, min_contact_edges: int = 3,
                         ring_radius: float = 0.6, bone_margin: float = 0.05, require_complete: bool = True,
                         keep_better_fit: bool = True, trunk_surface=None, trunk_margin: float = 0.03,
                         min_area_fraction: float = 0.1) -> FusedLimbSkeletons:
    """Re-extract the skeleton of every limb that touches a limb it is not joined to.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    labels : (n,) array_like of int
        Part ids of the current segmentation. A limb's region is the union of
        its own subpart and of the subparts it touches, so mislabelling inside
        that region does not matter.
    skeleton : Skeleton
        The current skeleton; its trunk, limb roots (shoulders, hips) and the
        limbs that touch nothing are kept.
    fused_regions : sequence of sequence of str, optional
        Only limbs of these subpart groups (``SegmentationResult.fused_regions``)
        are considered; default: every limb.
    topology : MeshTopology, optional
        Precomputed :func:`~meshlab_filters.model.topology.mesh_topology`.
    lengths : dict of (str, str) to float, optional
        Bone lengths to impose (default: the skeleton's own).
    band_width : float
        Width of a geodesic band, as a fraction of the skeleton's height.
    min_contact_edges : int
        Mesh edges between two subparts needed to call them touching. The two
        legs touching at the crotch do not count.
    ring_radius : float
        The attachment ring is the limb's border with the trunk within this
        fraction of the limb's first bone (upper arm, thigh) from its root joint.
    bone_margin : float
        Trunk-labelled vertices within this fraction of the height of the
        limb's current bones join the limb's region (0: labels only).
    require_complete : bool
        Keep a limb as it was (listed in ``skipped``) when its path is too
        short for its whole chain; such paths end where the labels cut the limb.
    keep_better_fit : bool
        Replace a limb's chain only when the new one explains the surface of
        the fused region better: a smaller area-weighted mean distance from
        the region to the nearest bone of the limb and of the limbs it touches.
        A path that wandered into the other limb leaves its own limb's surface
        unexplained and is refused.
    trunk_surface : (k, 3) array_like of float, optional
        Points of the trunk's surface expected in this frame (the reference
        frame's trunk segment moved with the trunk, :func:`trunk_surface_points`).
        When given, a limb's region is every vertex labelled as any limb plus
        the trunk-labelled vertices farther than ``trunk_margin`` from that
        surface (a forearm lying on the trunk sticks out of it), the other leg
        excepted for a leg: mislabelling between limbs, and limbs labelled as
        trunk, no longer cut the limb short.
    trunk_margin : float
        Fraction of the height; see ``trunk_surface``.
    min_area_fraction : float
        See :func:`follow_band_path`.

    Returns
    -------
    FusedLimbSkeletons

    References
    ----------
    .. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
       Master's thesis, University of Tokyo, 2008, section 4.3.1.
    """
    from meshlab_filters.segmentation.segment_by_skeleton import SUBPART_OF_PART_ID, fused_subpart_pairs

    v, f = validate_mesh(vertices, faces)
    lab = validate_per_vertex(labels, len(v), what="part labels").astype(np.int64)
    if lab.min(initial=0) < 0 or lab.max(initial=0) > len(PART_IDS):
        raise InvalidParameterError(f"labels must be part ids 0..{len(PART_IDS)}, found {lab.min()}..{lab.max()}")
    if not (0 < band_width < 1):
        raise InvalidParameterError(f"band_width must be a fraction of the body height in (0, 1), got {band_width!r}")
    allowed = set(LIMB_CHAINS)
    if fused_regions is not None:
        groups = [tuple(g) for g in fused_regions]
        unknown = sorted({m for g in groups for m in g} - set(SUBPARTS))
        if unknown:
            raise InvalidParameterError(f"unknown subpart(s) {unknown} in fused_regions; "
                                       f"expected names among {sorted(SUBPARTS)}")
        allowed &= {m for g in groups for m in g}
    topo = topology if topology is not None else mesh_topology(v, f)
    lengths = dict(lengths) if lengths is not None else skeleton.bone_lengths()
    height = skeleton.height()
    width = band_width * height
    pairs = [p for p in fused_subpart_pairs(SUBPART_OF_PART_ID[lab], topo, min_contact_edges=min_contact_edges)
             if set(p) != {"l_leg", "r_leg"}]
    partners = {g: sorted({b for a, b in pairs if a == g} | {a for a, b in pairs if b == g}) for g in LIMB_CHAINS}
    torso = np.isin(lab, _TORSO_IDS)
    e = topo.edges
    near_torso = np.zeros(len(v), bool)
    for x, y in ((0, 1), (1, 0)):
        near_torso[e[torso[e[:, y]], x]] = True
    free = None
    if trunk_surface is not None:
        from scipy.spatial import cKDTree

        ts_pts = validate_points(trunk_surface, what="trunk surface points")
        d_trunk, _ = cKDTree(ts_pts).query(v, k=1, distance_upper_bound=trunk_margin * height)
        limb_label = (lab > 0) & (lab != PART_IDS["head"]) & ~torso
        free = limb_label | (torso & ~np.isfinite(d_trunk))
        torso = torso & ~free
        near_torso = np.zeros(len(v), bool)
        for x, y in ((0, 1), (1, 0)):
            near_torso[e[torso[e[:, y]], x]] = True
    out = skeleton.copy()
    paths: dict[str, LimbPath] = {}
    skipped: dict[str, str] = {}
    for g, (root_name, chain) in LIMB_CHAINS.items():
        if g not in allowed or not partners[g]:
            continue
        own = np.isin(lab, [PART_IDS[p] for p in SUBPARTS[g]])
        if free is not None:
            other_leg = {"l_leg": "r_leg", "r_leg": "l_leg"}.get(g)
            region = free.copy()
            if other_leg:
                region &= ~np.isin(lab, [PART_IDS[p] for p in SUBPARTS[other_leg]])
        else:
            region = np.isin(lab, [PART_IDS[p] for m in [g, *partners[g]] for p in SUBPARTS[m]])
        if bone_margin > 0 and free is None:
            # trunk-labelled surface close to the limb's current bones is taken in: a forearm lying
            # against the trunk is often labelled trunk, which would cut the limb's bands short
            names0 = (root_name,) + chain
            t_idx = np.flatnonzero(torso)
            d_bone = np.min([point_segment_distance(v[t_idx], skeleton[a], skeleton[b])
                             for a, b in zip(names0[:-1], names0[1:])], axis=0)
            region[t_idx[d_bone < bone_margin * height]] = True
        names = (root_name,) + chain
        bones = list(zip(names[:-1], names[1:]))
        L = [lengths.get((a, b), lengths.get((b, a))) for a, b in bones]
        if any(x is None for x in L):
            raise InvalidParameterError(f"lengths lacks a bone of {g}: expected keys like ({root_name!r}, {chain[0]!r})")
        root = skeleton[root_name]
        # the attachment ring: the limb's border with the trunk near its root joint (a limb lying
        # against the trunk borders it all along; only the part near the shoulder or hip counts)
        near_root = np.linalg.norm(v - root, axis=1) < ring_radius * L[0]
        ring = np.flatnonzero(own & near_torso & ~torso & near_root)
        if len(ring) < 3:
            # no border with the trunk: start from the region's vertices nearest the root joint
            idx = np.flatnonzero(region)
            if len(idx) < 10:
                skipped[g] = "region too small"
                continue
            d_root = np.linalg.norm(v[idx] - root, axis=1)
            ring = idx[np.argsort(d_root)[:max(3, min(20, len(idx) // 50))]]
        found = _limb_region_path(v, topo, lab, region, ring, root, skeleton[chain[0]] - root, width,
                                  0.8 * sum(L), min_area_fraction)
        if found is None:
            skipped[g] = "too few vertices reached from the ring"
            continue
        pts, n_bands = found
        fallback = np.array([skeleton[b] - skeleton[a] for a, b in bones])
        joints, complete = fit_chain_to_path(root, L, pts, fallback)
        if require_complete and not complete:
            skipped[g] = f"path of {len(pts)} band patches too short for the chain"
            continue
        if keep_better_fit:
            # the chain must explain the fused region's surface better than the one it replaces:
            # area-weighted mean distance of the region to the nearest bone of the limb and its partners
            group_bones = [bb for m in [g, *partners[g]] for bb in _chain_bones(m)]
            w_area = topo.vertex_areas[region]
            trial = out.copy()
            for name, p in zip(chain, joints):
                trial.joints[JOINT_INDEX[name]] = p
            fit_old = _surface_fit(v[region], w_area, out, group_bones)
            fit_new = _surface_fit(v[region], w_area, trial, group_bones)
            if fit_new >= fit_old:
                skipped[g] = f"no better fit ({fit_new:.4g} >= {fit_old:.4g})"
                continue
        for name, p in zip(chain, joints):
            out.joints[JOINT_INDEX[name]] = p
        paths[g] = LimbPath(g, pts, n_bands, complete)
        log.debug("%s touching %s: %r", g, partners[g], paths[g])
    return FusedLimbSkeletons(out, paths, skipped)


__all__ = ["LIMB_CHAINS", "LimbPath", "FusedLimbSkeletons", "follow_band_path", "fit_chain_to_path",
           "fused_limb_skeletons", "trunk_surface_points"]
