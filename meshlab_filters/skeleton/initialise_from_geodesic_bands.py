"""Automatic skeleton initialisation from geodesic-distance bands.

From one well-defined frame (genus 0, limbs apart) and no other input, build
the 20-joint :class:`~meshlab_filters.skeleton.Skeleton` of the contract body
model, after Tadano et al. (2007) as used in section 4.1 of the thesis:

1. geodesic distance over the mesh (edge-length Dijkstra on the vertex graph,
   :class:`~meshlab_filters.model.geodesic.GeodesicSolver`) from a seed ring
   at the body's central cross-section;
2. the distances are quantised into bands; the area-weighted centre of mass of
   each connected component of each band is a node, nodes of adjacent bands
   are joined: the *unstructured skeleton graph* (a Reeb-graph-like tree,
   :func:`~meshlab_filters.model.geodesic.geodesic_band_graph`).
   Loops spanning a few bands (saddles cut by a band) are contracted, always
   on a genus-0 mesh; a longer loop on a mesh of genus > 0 refuses the frame.
   Short leaf branches (fingers, heels, bumps, phantom hull volume) are pruned;
3. the five extremities (leaves of the pruned tree) are told apart by the
   tree's structure and by intrinsic (geodesic) proportions only — never by
   an up axis or a unit: the two feet are the pair of leaves cut off from the
   other three by the longest internal path of the tree (the torso); of the
   remaining three, the hands are the two leaves farthest apart along the
   surface, and the head's branch must be clearly the shortest of the three;
4. the structured skeleton is fitted with the body proportions of
   :data:`VITRUVIAN_PROPORTIONS` (thesis 3.2): each limb joint is the centre
   of a level set of geodesic distance from its limb's tip, at a fixed
   fraction of a length measured on the mesh between tips (so every limb
   scales itself); the shoulder continues the upper-arm axis, the pelvis and
   chest follow from the hips and neck.

The central cross-section needs the extremities, so steps 2 and 3 are first
run on the distance from one extremity (the vertex farthest from the centre of
mass, whose level sets are cross-sections too); the seed ring is then the
level set of ``d(head) − d(feet)`` one third of the way from head to feet.

Left/right convention
---------------------
``l_``/``r_`` are the *subject's own* left and right (the contract's
convention). The body's *up* direction is pelvis → neck of the fitted
skeleton. The *facing* direction is the chest normal — the normal of the plane
spanned by the up direction and the shoulder line — oriented towards the
side the feet point to (ankle → toe); when the knees are bent the other way
(a bent knee lies in front of its hip → ankle line), the knees win: the feet's
tips were then their heels (a foot raised behind the body); they also decide
when the feet point nowhere clearly. The subject's left is then
``left = up × facing`` (right-handed cross product), whatever the mesh's axes
or handedness of its coordinate labels; a limb whose shoulder (hip) lies on the
``left`` side of the other is the left limb. Frames whose feet and knees do
not point clearly to one side of the body are refused (reason
``"facing_direction"``).

Refusals
--------
Whenever the frame does not allow an answer, :class:`SkeletonInitialisationError`
is raised with a named ``reason`` attribute: ``"too_small"`` (not a body
mesh), ``"extremity_count"`` (not five extremities: limbs fused to the body
or to each other), ``"loop"`` (a long loop of the band graph on a mesh of
genus > 0: touching limbs), ``"ambiguous_extremities"`` (head and hands, or
feet, cannot be told apart by structure and proportions), ``"fused_limbs"``
(a mid-limb level set is far wider than a limb), ``"facing_direction"`` (neither
the feet nor the knees tell front from back), ``"proportions"`` (geodesic lengths not
those of a body). The user can then pass a skeleton JSON file instead
(:func:`~meshlab_filters.skeleton.read_skeleton`), choose another frame
(:func:`meshlab_filters.tracking.choose_initial_frame.choose_initial_frame`),
or ask for initialisation through contact.

Through contact
---------------
With ``through_contact=True`` a refused frame is fitted anyway, when it can be:
the mesh's vertex graph is cut across the band graph's loop at its thinnest
place (the crossing between two band patches of the loop with the shortest
total edge length: a wrist whose hand lies on the chest, knees touching), the
stubs the cut leaves are pruned, a limb shortened by the cut takes its length
from the other side, and the fit runs again; when four extremities are found
(an arm lying along the body) the head, the free arm and the legs are fitted
first and the fused arm is given the free one's bone lengths, hanging along the
torso's side. Every result carries a well-definedness score and the list of
what was done (:class:`InitialisationResult`); fits through contact score at
most half of a plain one (docs/benchmarks/skeleton_init.md measures them).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 3.2 and 4.1.
.. [2] R. Tadano, T. Yamasaki, K. Aizawa, "Fast and robust motion tracking for
   time-varying mesh featuring Reeb-graph-based skeleton fitting and its
   application to motion retrieval", IEEE ICME 2007, pp. 2010–2013.
.. [3] W. T. Dempster / R. Drillis & R. Contini, body segment lengths as
   fractions of stature (via D. A. Winter, "Biomechanics and Motor Control of
   Human Movement", 2009, fig. 4.1).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES
from meshlab_filters.errors import InvalidParameterError, SkeletonInitialisationError
from meshlab_filters.model.geodesic import GeodesicSolver, geodesic_band_graph
from meshlab_filters.model.geometry import vertex_areas
from meshlab_filters.model.topology import unique_edges
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.validation import validate_mesh

log = logging.getLogger(__name__)

#: Extremity names, in the order of :attr:`InitialisationResult.extremities`.
EXTREMITY_NAMES = ("head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe")

#: Body proportions (thesis 3.2: head ≈ 1/7 of the height, arm span ≈ height,
#: pelvis about midway between the feet and the neck; segment ratios after
#: Drillis & Contini). They are *intrinsic*: each is a fraction of a geodesic
#: length measured on the mesh between extremity tips, so no unit or axis is
#: assumed and each limb scales itself:
#:
#: * arm span ``S_arm`` = geodesic hand tip → hand tip / 2 (tip to sternum);
#: * leg span ``S_leg`` = geodesic toe → toe / 2 (toe tip to crotch);
#: * head span ``S_head`` = geodesic head tip → nearer toe − ``S_leg``.
#:
#: A joint is the centre of the level set of geodesic distance from its limb's
#: tip at ``fraction × span`` (e.g. the elbow at 0.55 of the way from finger
#: tip to sternum). The interior lengths (neck → chest → pelvis) stay
#: flexible: ``chest`` is the neck → chest fraction of neck → pelvis, the
#: pelvis sits a little above the hips' mid-point. ``height_*`` convert the
#: spans to a body-height estimate. The values were checked on the procedural
#: (Vitruvian) and MakeHuman synthetic bodies (docs/benchmarks/skeleton_init.md).
VITRUVIAN_PROPORTIONS = {
    "head_top": 0.115, "neck": 0.32,                                  # of S_head
    "hand_tip": 0.11, "wrist": 0.25, "elbow": 0.55, "shoulder": 0.88,    # of S_arm
    "toe": 0.072, "ankle": 0.248, "knee": 0.63, "hip": 1.075,           # of S_leg
    # the shoulder continues the upper-arm axis through the level-set centre
    # at this fraction (the level set around the shoulder is skewed by the
    # torso beside it); the hip is the level-set centre itself
    "shoulder_axis": 0.70, "hip_axis": 1.075,
    "chest": 0.32,
    # the knees decide the facing against the feet when their bend (knee off the
    # hip -> ankle line, both legs, over the legs' length) is at least this
    "knee_bend_min": 0.01,
    "knee_bend_alone": 0.03,  # ... and alone when the feet point nowhere clearly
    # one arm's span (tip to sternum) is its tip -> head-top geodesic minus this
    # fraction of S_head (median 0.34, quartiles 0.30-0.38 on well-defined frames
    # of both bodies): used when the other arm lies along the body
    "arm_from_head": 0.34,
    "spine_behind_centre": 0.012,  # neck and chest sit behind the cross-section centre (fraction of H)
    "pelvis_above_hips": 0.017,   # fraction of the height
    "height_per_head_foot": 1.11,  # geodesic head tip -> toe tip / height
    "height_per_foot_foot": 1.03,  # geodesic toe tip -> toe tip / height
}


def _refuse(reason: str, message: str):
    exc = SkeletonInitialisationError(f"cannot initialise the skeleton ({reason}): {message}; "
                                      "pass a skeleton JSON file instead")
    exc.reason = reason
    exc.detail = message
    raise exc


# ---------------------------------------------------------------------------
@dataclass(eq=False, repr=False)
class InitialisationResult:
    """Outcome of :func:`initialise_skeleton`.

    Attributes
    ----------
    skeleton : Skeleton
        The fitted 20-joint skeleton, in the unit and frame of the mesh.
    graph : networkx.Graph
        The unstructured skeleton graph (pruned tree) of the bands from the
        central cross-section. Nodes carry ``position`` (3,) (area-weighted
        centre of the band component), ``band``, ``n_vertices``, ``area``,
        ``dmax`` (largest geodesic distance from the seed ring in the node),
        ``far_vertex`` (input vertex index where it is reached) and ``role``
        (the extremity name for the five leaves, ``""`` otherwise); edges
        carry ``length`` (between node positions).
    extremities : dict of str to int
        Mesh vertex index of each extremity tip (keys :data:`EXTREMITY_NAMES`).
    extremity_positions : dict of str to (3,) ndarray
    n_bands : int
        Number of distance bands actually used.
    band_width : float
        Width of one band, in mesh units.
    seed_vertices : (k,) ndarray of int64
        The central cross-section ring the distances start from.
    body_height : float
        Height estimated from the geodesic head → toe and toe → toe lengths
        (mesh units).
    up, facing, left : (3,) ndarray of float64
        Unit vectors of the body frame (see the module's left/right convention).
    genus : int
        Genus of the component used (Euler characteristic).
    n_vertices_ignored : int
        Vertices outside the largest connected component (not used).
    score : float
        Well-definedness of the frame, in [0, 1]: the geometric mean of
        :attr:`score_terms` (each floored at 0.05, so that one failed term sinks
        the frame), halved for every cut made through contact (so a frame fitted without
        any cut scores above every frame that needed one, unless its own terms
        are poor). 1 = five clearly separate extremities, no loop, limbs apart,
        symmetric limb lengths, feet clearly pointing to one side.
    score_terms : dict of str to float
        The terms of :attr:`score`, each in [0, 1]: ``head`` (the head's branch
        clearly shorter than an arm's), ``facing`` (the feet point clearly to
        the front: left and right well defined), ``limbs_apart`` (mid-limb level
        sets one limb wide), ``symmetry`` (left and right arm, and leg, lengths
        alike), ``genus`` (1 / (1 + genus of the mesh): loops made by contact).
    actions : list of str
        What was done beyond the plain method, in words (empty for a
        well-defined frame): the cuts through contact, the limbs whose length
        was taken from the other side because a cut shortened them, and an arm
        lying along the body placed from the free one.
    cuts : list of (k, 2) ndarray of int64
        Mesh edges (input vertex indices) removed from the vertex graph by each cut.
    """

    skeleton: Skeleton
    graph: object
    extremities: dict
    extremity_positions: dict
    n_bands: int
    band_width: float
    seed_vertices: np.ndarray
    body_height: float
    up: np.ndarray
    facing: np.ndarray
    left: np.ndarray
    genus: int
    n_vertices_ignored: int = 0
    pruned_branches: int = 0
    timings: dict = field(default_factory=dict)
    score: float = 1.0
    score_terms: dict = field(default_factory=dict)
    actions: list = field(default_factory=list)
    cuts: list = field(default_factory=list)

    @property
    def joints(self) -> dict:
        """Joint name → position (3,) of the fitted skeleton."""
        return {n: self.skeleton.joints[i].copy() for i, n in enumerate(JOINT_NAMES)}

    def __repr__(self) -> str:
        return (f"<InitialisationResult height≈{self.body_height:.4g}, graph {self.graph.number_of_nodes()} nodes/"
                f"{self.graph.number_of_edges()} edges, extremities "
                + ", ".join(f"{k}=v{v}" for k, v in self.extremities.items())
                + f", {self.n_bands} bands of width {self.band_width:.3g}, seed ring {len(self.seed_vertices)} vertices,"
                f" genus {self.genus}, {self.pruned_branches} short branches pruned, well-definedness {self.score:.2f}"
                + (f"; {'; '.join(self.actions)}" if self.actions else "") + ">")


# ---------------------------------------------------------------------------
# mesh graph helpers
def _genus(n_vertices, edges, edge_face_counts, n_faces) -> int:
    """Genus from the Euler characteristic, counting boundary loops."""
    boundary = edges[edge_face_counts == 1]
    n_loops = 0
    if len(boundary):
        nb = sp.coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(n_vertices, n_vertices))
        used = np.unique(boundary)
        _, lab = connected_components(nb, directed=False)
        n_loops = len(np.unique(lab[used]))
    chi = n_vertices - len(edges) + n_faces
    return max(0, int(round((2 - n_loops - chi) / 2)))


def _merge_nodes(G, nodes):
    nodes = list(nodes)
    keep = nodes[0]
    ar = np.array([G.nodes[u]["area"] for u in nodes])
    pos = np.array([G.nodes[u]["position"] for u in nodes])
    w = ar if ar.sum() > 0 else np.ones(len(nodes))
    d = G.nodes[keep]
    far = max(nodes, key=lambda u: G.nodes[u]["dmax"])
    d.update(position=(pos * w[:, None]).sum(0) / w.sum(), area=float(ar.sum()),
             n_vertices=int(sum(G.nodes[u]["n_vertices"] for u in nodes)),
             band=int(min(G.nodes[u]["band"] for u in nodes)),
             band_hi=int(max(G.nodes[u].get("band_hi", G.nodes[u]["band"]) for u in nodes)), dmax=G.nodes[far]["dmax"],
             far_vertex=G.nodes[far]["far_vertex"],
             members=[m for u in nodes for m in G.nodes[u]["members"]])
    for u in nodes[1:]:
        for nb in list(G.neighbors(u)):
            if nb not in nodes:
                G.add_edge(keep, nb)
        G.remove_node(u)
    return keep


def _remove_small_loops(G, loop_tolerance: int, genus: int):
    """Contract cycles spanning few bands (noise); refuse on a real loop (genus > 0)."""
    import networkx as nx

    while True:
        cycles = nx.cycle_basis(G)
        if not cycles:
            return
        cycles.sort(key=len)
        cyc = cycles[0]
        span = max(G.nodes[u].get("band_hi", G.nodes[u]["band"]) for u in cyc) - min(G.nodes[u]["band"] for u in cyc)
        # a genus-0 surface has a tree as Reeb graph: its loops are all
        # discretisation noise (saddles inside one band) and are contracted
        if span > loop_tolerance and genus > 0:
            pos = np.array([G.nodes[u]["position"] for u in cyc])
            try:
                _refuse("loop", f"the band graph has a loop over {span} bands (around {np.round(pos.mean(0), 4).tolist()}); "
                        f"mesh genus {genus}: limbs touching each other or the body (fused hands, legs together)")
            except SkeletonInitialisationError as exc:
                exc.loop = (G, list(cyc))  # the band graph and its cycle, for the cut of initialisation through contact
                raise
        _merge_nodes(G, cyc)


def _branch_from_leaf(G, leaf, root):
    """Nodes from ``leaf`` up to (excluding) the first node of degree ≥ 3 or the root."""
    path = [leaf]
    prev, cur = None, leaf
    while True:
        nbs = [u for u in G.neighbors(cur) if u != prev]
        if len(nbs) != 1:
            return path, None
        nxt = nbs[0]
        if G.degree(nxt) >= 3 or nxt == root:
            return path, nxt
        path.append(nxt)
        prev, cur = cur, nxt


def _prune(G, root, min_length: float, width: float, min_tip_distance: float = 0.0) -> int:
    """Remove leaf branches shorter than ``min_length`` (geodesic), shortest first.

    A leaf whose tip is nearer the seed than ``min_tip_distance`` is no
    extremity either (a bump or phantom hull volume on the torso). Each round
    removes, at every junction, the shortest short branches that leave the
    junction at least two other neighbours (so a branch that becomes part of
    a longer one once its sibling is gone is judged again next round).
    """
    n_pruned = 0
    while True:
        short = {}
        for leaf in [u for u in G.nodes if G.degree(u) == 1 and u != root]:
            path, junction = _branch_from_leaf(G, leaf, root)
            if junction is None:
                continue
            # the branch's own extent (a piece hanging on a long edge that
            # skips bands is short even if its junction is far below it)
            start = min(G.nodes[u]["band"] for u in path)
            length = G.nodes[leaf]["dmax"] - max(start - 1, G.nodes[junction]["band"]) * width
            if G.nodes[leaf]["dmax"] < min_tip_distance:
                length = -1.0
            if length < min_length:
                short.setdefault(junction, []).append((length, path))
        removed = 0
        for junction, branches in short.items():
            branches.sort(key=lambda b: b[0])
            for _, path in branches[:max(0, G.degree(junction) - 2)]:
                G.remove_nodes_from(path)
                removed += 1
        if not removed:
            # only junctions of degree 2 left with a short branch: remove the shortest one
            cand = [b for bs in short.values() for b in bs]
            if not cand:
                return n_pruned
            G.remove_nodes_from(min(cand, key=lambda b: b[0])[1])
            removed = 1
        n_pruned += removed


def _drop_cut_stubs(G, root, width, cut_distance, n_keep=5) -> int:
    """Remove the stubs a cut leaves: branches ending at the cut, beyond the five extremities.

    A cut across a limb lying on the body (a hand on the chest cut at the
    forearm) leaves a stub hanging on the body beside the free part of the same
    limb; a cut across the web of hull volume between an elbow and the waist
    leaves a ridge on the torso. While more than ``n_keep`` leaves (the root
    apart) remain and some end at the cut (tip within two band widths of it),
    the shortest of those branches is removed.
    """
    removed = 0
    while True:
        leaves = [u for u in G.nodes if G.degree(u) == 1 and u != root]
        if len(leaves) <= n_keep:
            return removed
        at_cut = []
        for leaf in leaves:
            if cut_distance[G.nodes[leaf]["far_vertex"]] <= 2.0 * width:
                path, junction = _branch_from_leaf(G, leaf, root)
                if junction is None:
                    continue
                length = G.nodes[leaf]["dmax"] - G.nodes[junction]["band"] * width
                at_cut.append((length, path))
        if not at_cut:
            return removed
        G.remove_nodes_from(min(at_cut, key=lambda b: b[0])[1])
        removed += 1


def _tree_graph(vertices, edges, areas, dist, width, root_vertex, loop_tolerance, prune_length, genus,
                min_tip_distance=0.0, cut_distance=None, n_leaves=5):
    G, comp = geodesic_band_graph(vertices, edges, areas, dist, width)
    root = int(comp[root_vertex])
    try:
        _remove_small_loops(G, loop_tolerance, genus)
    except SkeletonInitialisationError as exc:
        exc.loop = exc.loop + (comp,)
        raise
    # the root may have been merged into another node
    for u in G.nodes:
        if comp[root_vertex] in G.nodes[u]["members"]:
            root = u
    n_pruned = _prune(G, root, prune_length, width, min_tip_distance)
    if cut_distance is not None:
        n_pruned += _drop_cut_stubs(G, root, width, cut_distance, n_leaves)
    for a, b in G.edges:
        G.edges[a, b]["length"] = float(np.linalg.norm(G.nodes[a]["position"] - G.nodes[b]["position"]))
    leaves = [u for u in G.nodes if G.degree(u) == 1 and u != root]
    return G, root, leaves, n_pruned


# ---------------------------------------------------------------------------
def _classify(G, leaves, tip_vertices, tip_dist, diagnostics=None):
    """Return indices into ``leaves`` as (head, hand_a, hand_b, foot_a, foot_b).

    ``diagnostics`` (a dict), when given, receives ``head_ratio``: the head's
    branch over the shorter arm's (below 0.8 to be told apart).
    """
    import networkx as nx

    paths = {}

    def path(a, b):
        if (a, b) not in paths:
            paths[(a, b)] = nx.shortest_path(G, a, b, weight="length")
            paths[(b, a)] = paths[(a, b)][::-1]
        return paths[(a, b)]

    best = None
    for i, j in combinations(range(5), 2):
        rest = [k for k in range(5) if k not in (i, j)]
        s_pair = set(path(leaves[i], leaves[j]))
        s_rest = set(path(leaves[rest[0]], leaves[rest[1]])) | set(path(leaves[rest[0]], leaves[rest[2]]))
        if s_pair & s_rest:
            continue
        bridge = _bridge_length(G, path(leaves[i], leaves[rest[0]]), s_pair, s_rest)
        if best is None or bridge > best[0]:
            best = (bridge, (i, j), rest)
    if best is None or best[0] <= 0:
        _refuse("ambiguous_extremities", "the graph has no torso: no path separates two extremities (feet) from the other three")
    (fa, fb), upper = best[1], best[2]
    # hands: the two upper extremities farthest apart along the surface
    pair_d = {(a, b): tip_dist[a][tip_vertices[b]] for a, b in combinations(upper, 2)}
    ha, hb = max(pair_d, key=pair_d.get)
    head = [k for k in upper if k not in (ha, hb)][0]
    # proportions: the branch of each upper extremity off the path joining the
    # other two (a Gromov product of geodesic distances); the head's (≈ head +
    # neck) must be clearly shorter than an arm's
    def branch(c, a, b):
        return 0.5 * (tip_dist[c][tip_vertices[a]] + tip_dist[c][tip_vertices[b]] - tip_dist[a][tip_vertices[b]])

    head_branch = branch(head, ha, hb)
    arm_branch = min(branch(ha, head, hb), branch(hb, head, ha))
    if diagnostics is not None:
        diagnostics["head_ratio"] = float(head_branch / arm_branch) if arm_branch > 0 else np.inf
    if not head_branch < 0.8 * arm_branch:
        _refuse("ambiguous_extremities", f"head and hands cannot be told apart: the head's branch ({head_branch:.4g}) is "
                f"not clearly shorter than the arms' ({arm_branch:.4g})")
    return head, ha, hb, fa, fb


def _bridge_length(G, p, first: set, second: set) -> float:
    """Length of path ``p`` between its last node on the path set ``first`` and its first on ``second``:
    the internal path (the torso) that separates two groups of extremities."""
    a = max(k for k, u in enumerate(p) if u in first)
    b = min(k for k, u in enumerate(p) if u in second)
    return sum(G.edges[p[k], p[k + 1]]["length"] for k in range(a, b))


def _classify_one_arm(G, leaves, tip_vertices, tip_dist, diagnostics=None):
    """Four extremities (one arm lying along the body): (head, hand, foot_a, foot_b) indices into ``leaves``.

    The feet are the pair cut off from the other two by the longest internal
    path (as in :func:`_classify`); of the other two, the head's branch off the
    path to the feet must be clearly the shorter.
    """
    import networkx as nx

    best = None
    for i, j in combinations(range(4), 2):
        rest = [k for k in range(4) if k not in (i, j)]
        pa = set(nx.shortest_path(G, leaves[i], leaves[j], weight="length"))
        pr = set(nx.shortest_path(G, leaves[rest[0]], leaves[rest[1]], weight="length"))
        if pa & pr:
            continue
        bridge = _bridge_length(G, nx.shortest_path(G, leaves[i], leaves[rest[0]], weight="length"), pa, pr)
        if best is None or bridge > best[0]:
            best = (bridge, (i, j), rest)
    if best is None or best[0] <= 0:
        _refuse("ambiguous_extremities", "the graph has no torso: no path separates two extremities (feet) from the other two")
    (fa, fb), (u, w) = best[1], best[2]

    def branch(c, o):  # c's branch off the path from o to the nearer foot
        foot = fa if tip_dist[o][tip_vertices[fa]] < tip_dist[o][tip_vertices[fb]] else fb
        return 0.5 * (tip_dist[c][tip_vertices[o]] + tip_dist[c][tip_vertices[foot]] - tip_dist[o][tip_vertices[foot]])

    bu, bw = branch(u, w), branch(w, u)
    head, hand = (u, w) if bu < bw else (w, u)
    ratio = min(bu, bw) / max(bu, bw) if max(bu, bw) > 0 else np.inf
    if diagnostics is not None:
        diagnostics["head_ratio"] = float(ratio)
    if not ratio < 0.8:
        _refuse("ambiguous_extremities", f"head and hand cannot be told apart: branches {bu:.4g} and {bw:.4g}")
    return head, hand, fa, fb


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 0 else v



# ---------------------------------------------------------------------------
@dataclass(eq=False)
class _Mesh:
    """The largest connected component of a frame and its vertex graph."""

    v_all: np.ndarray
    keep: np.ndarray
    v: np.ndarray
    f: np.ndarray
    edges: np.ndarray
    counts: np.ndarray
    geo: GeodesicSolver
    areas: np.ndarray
    genus: int
    width_floor: float
    ignored: int


def _prepare(vertices, faces, min_band_width) -> _Mesh:
    v_all, f_all = validate_mesh(vertices, faces, name="frame")
    if len(f_all) < 100:
        _refuse("too_small", f"expected a body mesh, found only {len(f_all)} faces")
    e_all, c_all = unique_edges(f_all, len(v_all), return_counts=True)
    geo_all = GeodesicSolver(v_all, edges=e_all)
    n_comp, lab = connected_components(geo_all.graph, directed=False)
    keep = lab == np.argmax(np.bincount(lab))
    ignored = int((~keep).sum())
    if ignored:
        log.info("initialise_skeleton: ignoring %d vertices outside the largest of %d components", ignored, n_comp)
    old_to_new = -np.ones(len(v_all), np.int64)
    old_to_new[keep] = np.arange(int(keep.sum()))
    v = v_all[keep]
    f = old_to_new[f_all[keep[f_all].all(axis=1)]]
    if len(f) < 100:
        _refuse("too_small", f"the largest connected component has only {len(f)} faces")
    if n_comp == 1 and len(v) == len(v_all):
        edges, counts, geo = e_all, c_all, geo_all
    else:
        edges, counts = unique_edges(f, len(v), return_counts=True)
        geo = GeodesicSolver(v, edges=edges)
    return _Mesh(v_all=v_all, keep=keep, v=v, f=f, edges=edges, counts=counts, geo=geo, areas=vertex_areas(v, f),
                 genus=_genus(len(v), edges, counts, len(f)), width_floor=min_band_width * float(geo.edge_lengths.mean()),
                 ignored=ignored)


def _fit(m: _Mesh, geo: GeodesicSolver, edges: np.ndarray, P: dict, opts, cut_vertices=None, missing_arm=False,
         five_first=False):
    """The method on the vertex graph ``edges`` (all of the mesh's, or some cut away); returns (result, diagnostics).

    ``cut_vertices`` (vertices at the cuts made through contact): a limb whose
    tip lies at a cut was shortened by it; its length is then taken from the
    limb on the other side. ``missing_arm``: the frame has four extremities, one
    arm lying along the body; the head, the free arm and the legs are fitted
    first, and the fused arm is given the free arm's bone lengths, its shoulder
    mirrored across the body's midplane, hanging along the torso's side; with
    ``five_first`` the five extremities of the first pass are also accepted (the
    fused hand is then the one the central cross-section does not find again).
    """
    n_ext = 4 if missing_arm else 5
    import time

    t0 = time.perf_counter()
    timings = {}
    diag = {}
    v, areas, genus, width_floor = m.v, m.areas, m.genus, m.width_floor
    n_bands, prune_fraction, extremity_fraction = opts.n_bands, opts.prune_fraction, opts.extremity_fraction
    loop_tolerance, seed_fraction, max_limb_radius = opts.loop_tolerance, opts.seed_fraction, opts.max_limb_radius
    lengths = geo.edge_lengths
    d_cut = None
    if cut_vertices is not None and len(cut_vertices):
        d_cut = geo.compute_distance(cut_vertices)
        d_cut = np.where(np.isfinite(d_cut), d_cut, np.inf)

    # -- pass 1: from one extremity tip (the vertex farthest from the centre),
    # whose level sets are cross-sections everywhere, to find and name the
    # extremities. From a raised hand the head can look like a bump beside the
    # shoulder: then the other end of the body's geodesic diameter is tried.
    centroid = (v * areas[:, None]).sum(0) / areas.sum()
    s0 = int(np.argmin(np.linalg.norm(v - centroid, axis=1)))
    d_s0 = geo.compute_distance(s0)
    reach = np.isfinite(d_s0)
    if not reach.all():  # a cut may leave a sliver apart: the body is the piece of the centre
        d_s0 = np.where(reach, d_s0, -1.0)
    first_tip = int(np.argmax(d_s0))
    attempts = []
    for _attempt in range(2):
        d0 = geo.compute_distance(first_tip)
        d0 = np.where(np.isfinite(d0), d0, np.nanmax(np.where(np.isfinite(d0), d0, np.nan)))
        width1 = max(d0.max() / n_bands, width_floor)
        G1, root1, leaves1, _ = _tree_graph(v, edges, areas, d0, width1, first_tip, loop_tolerance,
                                            0.5 * prune_fraction * d0.max(), genus, extremity_fraction * d0.max(),
                                            d_cut, n_ext - 1)
        G1.nodes[root1]["far_vertex"] = first_tip
        leaves1 = [root1] + leaves1
        attempts.append([np.round(v[G1.nodes[u]["far_vertex"]], 4).tolist() for u in leaves1])
        if len(leaves1) == n_ext or (five_first and len(leaves1) == 5):
            break
        first_tip = int(np.argmax(d0))
    else:
        _refuse("extremity_count", f"found {len(attempts[0])} extremities, expected {n_ext} (head, "
                f"{'one hand' if missing_arm else 'two hands'}, two feet); "
                f"tips at {attempts[0]} (and {len(attempts[1])} from the other end of the body: {attempts[1]})")
    tips = [G1.nodes[u]["far_vertex"] for u in leaves1]
    tip_dist = geo.compute_distance_per_source(tips)
    if not np.isfinite(tip_dist).all():
        tip_dist = np.where(np.isfinite(tip_dist), tip_dist, np.nanmax(np.where(np.isfinite(tip_dist), tip_dist, np.nan)))
    if len(leaves1) == 4:
        head_i, ha, fa, fb = _classify_one_arm(G1, leaves1, tips, tip_dist, diag)
        hb = None
    else:
        head_i, ha, hb, fa, fb = _classify(G1, leaves1, tips, tip_dist, diag)
    timings["pass1"] = time.perf_counter() - t0

    # -- pass 2: central cross-section ring, then the final band graph --------
    d_head = tip_dist[head_i]
    d_feet = np.minimum(tip_dist[fa], tip_dist[fb])
    L_hf = float(min(d_head[tips[fa]], d_head[tips[fb]]))
    g = d_head - d_feet
    c = (2.0 * seed_fraction - 1.0) * L_hf
    ring_width = max(2.0 * width_floor, 0.02 * L_hf)
    ring = np.flatnonzero(np.abs(g - c) <= ring_width / 2)
    if len(ring) == 0:
        _refuse("too_small", "no central cross-section found between head and feet")
    # keep the largest connected piece of the ring
    sub = geo.graph[ring][:, ring]
    _, rl = connected_components(sub, directed=False)
    ring = ring[rl == np.argmax(np.bincount(rl))]
    d = geo.compute_distance(ring)
    if not np.isfinite(d).all():
        d = np.where(np.isfinite(d), d, np.nanmax(np.where(np.isfinite(d), d, np.nan)))
    width = max(d.max() / n_bands, width_floor)
    G, root, leaves, n_pruned = _tree_graph(v, edges, areas, d, width, int(ring[0]), loop_tolerance,
                                            prune_fraction * d.max(), genus, extremity_fraction * d.max(), d_cut,
                                            n_ext)
    if len(leaves) == 5 and hb is not None:
        missing_arm, n_ext = False, 5  # both arms after all
    if len(leaves) != n_ext or (n_ext == 5 and hb is None):
        pos = [np.round(v[G.nodes[u]["far_vertex"]], 4).tolist() for u in leaves]
        _refuse("extremity_count", f"found {len(leaves)} extremities from the central cross-section, expected {n_ext}; "
                f"tips at {pos}")
    order = [k for k in (head_i, ha, hb, fa, fb) if k is not None]
    # name the final leaves by the nearest pass-1 tip (geodesic)
    names = {}
    for u in leaves:
        fv = G.nodes[u]["far_vertex"]
        k = int(np.argmin([tip_dist[o][fv] for o in order]))
        if k in names.values():
            _refuse("ambiguous_extremities", "two branches of the final graph end at the same extremity")
        names[u] = k
    by_role = {order[k]: u for u, k in names.items()}  # pass-1 index -> final leaf
    if hb is not None and missing_arm:
        # five extremities in pass 1, four from the central cross-section: the hand not found
        # again lies along the body
        lost = [k for k in (head_i, ha, hb, fa, fb) if k not in by_role]
        if lost not in ([ha], [hb]):
            _refuse("extremity_count", "the extremity lost from the central cross-section is not a hand")
        if lost == [ha]:
            ha = hb
        hb = None
        order = [head_i, ha, fa, fb]
        names = {u: order.index(o) for u, o in ((u, [k for k in by_role if by_role[k] == u][0]) for u in leaves)}
    timings["pass2"] = time.perf_counter() - t0

    # the tips of the final graph's leaves (farthest from the central ring)
    # are the limbs' axial ends; re-measure from those that moved
    moved = [k for k in by_role if G.nodes[by_role[k]]["far_vertex"] != tips[k]]
    if moved:
        tips = [G.nodes[by_role[k]]["far_vertex"] if k in by_role else tips[k] for k in range(len(tips))]
        tip_dist = tip_dist.copy()
        tip_dist[moved] = geo.compute_distance_per_source([tips[k] for k in moved])
        if not np.isfinite(tip_dist).all():
            tip_dist = np.where(np.isfinite(tip_dist), tip_dist,
                                np.nanmax(np.where(np.isfinite(tip_dist), tip_dist, np.nan)))
        L_hf = float(min(tip_dist[head_i][tips[fa]], tip_dist[head_i][tips[fb]]))

    # -- limbs shortened by a cut through contact ------------------------------
    # a cut across a limb (at the wrist of a hand lying on the chest) leaves
    # that limb's tip at the cut: its missing length is the difference of the
    # two sides' tip -> head-tip distances (symmetric limb lengths)
    offset = dict.fromkeys(range(len(tips)), 0.0)
    shortened = []
    if d_cut is not None:
        for a, b in ((ha, hb), (fa, fb)) if not missing_arm else ((fa, fb),):
            at_cut = [d_cut[tips[k]] <= 2.0 * width for k in (a, b)]
            if at_cut[0] != at_cut[1]:
                short, other = (a, b) if at_cut[0] else (b, a)
                missing = float(tip_dist[other][tips[head_i]] - tip_dist[short][tips[head_i]])
                if missing > 0:
                    offset[short] = missing
                    shortened.append(short)
        if fa in shortened or fb in shortened:
            L_hf = float(tip_dist[head_i][tips[fb if fa in shortened else fa]])

    # -- fit the structured skeleton ----------------------------------------
    tip_v = {k: tips[k] for k in order}
    L_ff = float(tip_dist[fa][tips[fb]]) + offset[fa] + offset[fb]
    span = {"leg": 0.5 * L_ff, "head": L_hf - 0.5 * L_ff}
    if missing_arm:  # tip -> sternum from the hand -> head-top distance
        span["arm"] = float(tip_dist[ha][tips[head_i]]) - P["arm_from_head"] * span["head"]
    else:
        span["arm"] = 0.5 * (float(tip_dist[ha][tips[hb]]) + offset[ha] + offset[hb])
    H = 0.5 * (L_hf / P["height_per_head_foot"] + L_ff / P["height_per_foot_foot"])
    if not (0.3 * H < span["head"] < 0.9 * H and 0.25 * H < span["arm"] < 0.8 * H):
        _refuse("proportions", f"the geodesic spans (head {span['head']:.4g}, arm {span['arm']:.4g}, leg {span['leg']:.4g}) "
                f"are not those of a body about {H:.4g} tall")
    half_width = max(0.5 * width, float(lengths.mean()))

    spread = {}  # RMS radius of each level set used

    def ring_centroid(k, s, other=None):
        """Centre of the level set at geodesic distance ``s`` from tip ``k``."""
        s = s - offset[k]
        if s < half_width and offset[k] > 0:
            # before the cut end of a shortened limb: continue its end's axis
            end = v[tip_v[k]]
            axis = _unit(end - ring_centroid(k, offset[k] + 4.0 * half_width, other))
            return end + axis * (half_width - s) if s < 0 else end
        dk = tip_dist[k]
        mask = np.ones(len(v), bool) if other is None else dk <= tip_dist[other]
        for grow in (1.0, 2.0, 4.0):
            sel = mask & (np.abs(dk - s) <= grow * half_width)
            if sel.sum() >= 3:
                w = areas[sel]
                c = (v[sel] * w[:, None]).sum(0) / w.sum()
                spread[(k, round(s + offset[k], 12))] = float(np.sqrt((w * ((v[sel] - c) ** 2).sum(1)).sum() / w.sum()))
                return c
        return v[tip_v[k]]

    def limb(k, other, names, which):
        pts = [ring_centroid(k, P[n] * span[which], other) for n in names[:3]]
        # the root joint (shoulder, hip) continues the limb's upper axis: the
        # level set around a limb root is skewed by the torso beside it
        a = ring_centroid(k, P[names[3] + "_axis"] * span[which], other)
        u = _unit(a - pts[2])
        pts.append(a + u * (P[names[3]] - P[names[3] + "_axis"]) * span[which])
        return pts

    arm_names = ("hand_tip", "wrist", "elbow", "shoulder")
    leg_names = ("toe", "ankle", "knee", "hip")
    if missing_arm:
        arms = [limb(ha, None, arm_names, "arm")]
    else:
        arms = [limb(ha, hb, arm_names, "arm"), limb(hb, ha, arm_names, "arm")]
    legs = [limb(fa, fb, leg_names, "leg"), limb(fb, fa, leg_names, "leg")]
    # limbs apart: the level set at a mid-limb joint is one limb's cross-section
    limb_radii = {}
    for k, which, mid_joints in ((ha, "arm", ("wrist", "elbow")), (hb, "arm", ("wrist", "elbow")),
                                 (fa, "leg", ("ankle", "knee")), (fb, "leg", ("ankle", "knee"))):
        if k is None:
            continue
        for n in mid_joints:
            if (k, round(P[n] * span[which], 12)) in spread:
                limb_radii[(k, n)] = spread[(k, round(P[n] * span[which], 12))] / H
    worst = max(limb_radii, key=limb_radii.get) if limb_radii else None
    diag["limb_radius"] = limb_radii[worst] if worst else 0.0
    log.debug("initialise_skeleton: mid-limb level-set radii / H: %s", {f"{k}:{n}": round(r, 4) for (k, n), r in limb_radii.items()})
    if worst and limb_radii[worst] > max_limb_radius:
        _refuse("fused_limbs", f"the level set at a {worst[1]} is {limb_radii[worst]:.3f} × the height across "
                f"(more than {max_limb_radius:g}): that limb touches the body or another limb")
    head_top = ring_centroid(head_i, P["head_top"] * span["head"])
    neck = ring_centroid(head_i, P["neck"] * span["head"])
    hip_mid = 0.5 * (legs[0][3] + legs[1][3])
    # the interior joints: pelvis above the hips' mid-point, chest on the
    # neck -> pelvis line (both interior lengths stay flexible)
    up = _unit(neck - hip_mid)
    pelvis = hip_mid + up * P["pelvis_above_hips"] * H
    chest = neck + P["chest"] * (pelvis - neck)
    up = _unit(neck - pelvis)
    # -- left / right from the facing direction -------------------------------
    foot_dirs = [lg[0] - lg[1] for lg in legs]  # ankle -> toe
    fwd = np.mean([fd - up * (fd @ up) for fd in foot_dirs], axis=0)
    # the chest normal: across the shoulders, or across the hips when an arm is fused
    shoulder_line = arms[0][3] - arms[1][3] if not missing_arm else legs[0][3] - legs[1][3]
    normal = _unit(np.cross(up, shoulder_line))
    diag["facing_cos"] = float(abs(normal @ _unit(fwd)))
    diag["foot_length"] = float(np.linalg.norm(fwd) / ((P["ankle"] - P["toe"]) * span["leg"]))
    # second opinion, from the knees: a bent knee lies in front of its hip -> ankle
    # line. Where the feet's tips are their heels (feet pointed, a foot raised
    # behind, a dance step) the feet point backwards; the knees then say so, and
    # win when bent enough (on the benchmark's well-defined frames they agree,
    # cos >= 0.7); they also decide when the feet point nowhere clearly
    bend = np.zeros(3)
    for lg in legs:
        hk, ha_ = lg[2] - lg[3], lg[1] - lg[3]
        off = hk - ha_ * np.clip((hk @ ha_) / max(ha_ @ ha_, 1e-300), 0.0, 1.0)
        bend += off - up * (off @ up)
    leg_len = sum(np.linalg.norm(lg[1] - lg[3]) for lg in legs)
    diag["knee_bend"] = float(np.linalg.norm(bend) / leg_len) if leg_len > 0 else 0.0
    feet_unclear = np.linalg.norm(fwd) < 0.25 * (P["ankle"] - P["toe"]) * span["leg"] or abs(normal @ _unit(fwd)) < 0.3
    if feet_unclear:
        if diag["knee_bend"] < P["knee_bend_alone"] or abs(normal @ _unit(bend)) < 0.3:
            _refuse("facing_direction", "neither the feet nor the knees point clearly to the front or back of the "
                    "body, so left and right cannot be told")
        facing = normal if normal @ bend > 0 else -normal
        diag["facing_cos"] = float(abs(normal @ _unit(bend)))
        diag["facing_from_knees"] = True
    else:
        facing = normal if normal @ fwd > 0 else -normal
        if diag["knee_bend"] >= P["knee_bend_min"] and _unit(bend) @ facing < -0.5:
            facing = -facing
            diag["facing_from_knees"] = True
    left = _unit(np.cross(up, facing))
    # the spine runs along the back of the neck and chest
    neck = neck - facing * P["spine_behind_centre"] * H
    chest = chest - facing * P["spine_behind_centre"] * H
    if missing_arm:
        # the fused arm: shoulder mirrored across the midplane (pelvis, neck, facing), the free arm's
        # bone lengths, hanging along the side of the torso (where an arm fused along its length lies)
        free = arms[0]
        mid = 0.5 * (neck + pelvis)
        sh = free[3] - 2.0 * ((free[3] - mid) @ left) * left
        bones = [np.linalg.norm(free[i + 1] - free[i]) for i in range(3)]  # tip-wrist, wrist-elbow, elbow-shoulder
        elbow = sh - up * bones[2]
        wrist = elbow - up * bones[1]
        fused = [wrist - up * bones[0], wrist, elbow, sh]
        on_left = (free[3] - mid) @ left > 0
        arms = [free, fused] if on_left else [fused, free]
        ha, hb = (ha, None) if on_left else (None, ha)
        diag["fused_arm"] = "r" if on_left else "l"
    elif (arms[0][3] - arms[1][3]) @ left < 0:
        arms = arms[::-1]
        ha, hb = hb, ha
    if (legs[0][3] - legs[1][3]) @ left < 0:
        legs = legs[::-1]
        fa, fb = fb, fa

    J = np.zeros((20, 3))
    J[JOINT_INDEX["head_top"]] = head_top
    J[JOINT_INDEX["neck"]] = neck
    J[JOINT_INDEX["chest"]] = chest
    J[JOINT_INDEX["pelvis"]] = pelvis
    for side, pts in zip("lr", arms):
        for name, p in zip(arm_names, pts):
            J[JOINT_INDEX[f"{side}_{name}"]] = p
    for side, pts in zip("lr", legs):
        for name, p in zip(leg_names, pts):
            J[JOINT_INDEX[f"{side}_{name}"]] = p
    try:
        skeleton = Skeleton(J)
    except Exception as exc:  # zero-length bone etc.
        _refuse("proportions", f"the fitted skeleton is degenerate: {exc}")

    roles = {k: n for k, n in zip([ha, hb, fa, fb, head_i], ["l_hand_tip", "r_hand_tip", "l_toe", "r_toe", "head_top"])
             if k is not None}
    diag["shortened"] = [roles[k] for k in shortened]
    for u in G.nodes:
        G.nodes[u]["role"] = ""
        G.nodes[u].pop("members", None)
    for u, k in names.items():
        G.nodes[u]["role"] = roles[order[k]]
    old_index = np.flatnonzero(m.keep)
    for u in G.nodes:  # vertex indices of the input mesh
        G.nodes[u]["far_vertex"] = int(old_index[G.nodes[u]["far_vertex"]])
        G.nodes[u].pop("band_hi", None)
    extremities = {}
    for u, k in names.items():
        extremities[roles[order[k]]] = G.nodes[u]["far_vertex"]
    extremities = {n: extremities[n] for n in EXTREMITY_NAMES if n in extremities}
    timings["total"] = time.perf_counter() - t0
    res = InitialisationResult(
        skeleton=skeleton, graph=G, extremities=extremities,
        extremity_positions={n: m.v_all[i].copy() for n, i in extremities.items()},
        n_bands=int(np.ceil(d.max() / width)), band_width=float(width), seed_vertices=old_index[ring],
        body_height=float(H), up=up, facing=facing, left=left, genus=genus, n_vertices_ignored=m.ignored,
        pruned_branches=n_pruned, timings=timings)
    return res, diag


def _limb_length(J, names) -> float:
    return float(sum(np.linalg.norm(J[JOINT_INDEX[a]] - J[JOINT_INDEX[b]]) for a, b in zip(names, names[1:])))


def _score_terms(res: InitialisationResult, diag: dict, opts) -> dict:
    """The well-definedness terms of a fit, each in [0, 1] (see :attr:`InitialisationResult.score_terms`)."""
    J = res.skeleton.joints
    sym = []
    for chain in (("shoulder", "elbow", "wrist", "hand_tip"), ("hip", "knee", "ankle", "toe")):
        lo, hi = sorted(_limb_length(J, [f"{s}_{n}" for n in chain]) for s in "lr")
        sym.append(lo / hi if hi > 0 else 0.0)
    clip = lambda x: float(np.clip(x, 0.0, 1.0))  # noqa: E731
    return {
        # head's branch / arm's branch: refused at 0.8, about 0.45 on a body standing apart
        "head": clip((0.8 - diag.get("head_ratio", 0.8)) / 0.3),
        # |chest normal . toe direction|: refused below 0.3; halved when the knees overruled the feet
        "facing": clip((diag.get("facing_cos", 0.3) - 0.3) / 0.5) * (0.5 if diag.get("facing_from_knees") else 1.0),
        # widest mid-limb level set: refused above max_limb_radius, about 0.03 H on a limb apart
        "limbs_apart": clip((opts.max_limb_radius - diag.get("limb_radius", 0.0)) / (0.5 * opts.max_limb_radius)),
        # shorter over longer side, 1 when symmetric, 0 at 20 % difference
        "symmetry": clip((min(sym) - 0.8) / 0.2),
        "genus": 1.0 / (1.0 + res.genus),
    }


def _finish(res: InitialisationResult, diag: dict, opts, actions, cuts) -> InitialisationResult:
    res.score_terms = _score_terms(res, diag, opts)
    res.actions = list(actions) + [f"{n} limb shortened by the cut: its length taken from the other side"
                                   for n in diag.get("shortened", [])]
    if diag.get("facing_from_knees"):
        res.actions.append("facing direction (left/right) from the knees' bend: the feet pointed the other way "
                           "or nowhere clearly")
    res.cuts = list(cuts)
    # geometric mean: one failed term (an upside-down fit has no symmetric limbs) sinks the frame
    terms = np.maximum(np.array(list(res.score_terms.values())), 0.05)
    res.score = float(np.exp(np.log(terms).mean()) * 0.5 ** len(cuts))
    return res


def _cut_candidates(m: _Mesh, geo: GeodesicSolver, edges: np.ndarray, exc, opts, limit: int = 3) -> list:
    """Where to cut the vertex graph so that a loop of the band graph (contact) opens.

    Each candidate is ``(cross-section length, mask of the edges to remove, where)``:
    the crossing between two consecutive band patches of a loop with the
    shortest total edge length (the loop's thinnest place), thinnest first.
    The loop is the one the refusal named (``exc.loop``) or, for another
    refusal, the longest loops of the band graph from the farthest vertex.
    """
    import networkx as nx

    loops = []
    if getattr(exc, "loop", None) is not None and len(exc.loop) == 3:
        G, cyc, comp = exc.loop
        loops.append((G, cyc, comp))
    elif m.genus > 0:
        v, areas = m.v, m.areas
        centroid = (v * areas[:, None]).sum(0) / areas.sum()
        d_s0 = geo.compute_distance(int(np.argmin(np.linalg.norm(v - centroid, axis=1))))
        d0 = geo.compute_distance(int(np.argmax(np.where(np.isfinite(d_s0), d_s0, -1.0))))
        d0 = np.where(np.isfinite(d0), d0, 0.0)
        width = max(d0.max() / opts.n_bands, m.width_floor)
        G, comp = geodesic_band_graph(v, edges, areas, d0, width)
        cycles = []
        for cyc in nx.cycle_basis(G):
            span = max(G.nodes[u]["band"] for u in cyc) - min(G.nodes[u]["band"] for u in cyc)
            if span >= 2:
                cycles.append((span, cyc))
        cycles.sort(key=lambda c: -c[0])
        loops += [(G, cyc, comp) for _, cyc in cycles[:limit]]
    lengths = geo.edge_lengths if len(geo.edge_lengths) == len(edges) else np.linalg.norm(
        m.v[edges[:, 0]] - m.v[edges[:, 1]], axis=1)
    out = []
    for G, cyc, comp in loops:
        node_of = np.full(int(comp.max()) + 1, -1, np.int64)
        for u in G.nodes:
            for c in G.nodes[u]["members"]:
                node_of[c] = u
        n0, n1 = node_of[comp[edges[:, 0]]], node_of[comp[edges[:, 1]]]
        cands = []
        ring = list(cyc) + [cyc[0]]
        for a, b in zip(ring, ring[1:]):
            mask = ((n0 == a) & (n1 == b)) | ((n0 == b) & (n1 == a))
            if mask.any():
                where = 0.5 * (G.nodes[a]["position"] + G.nodes[b]["position"])
                cands.append((float(lengths[mask].sum()), mask, where))
        cands.sort(key=lambda c: c[0])
        out += cands[:limit]
    return out


def _through_contact(m: _Mesh, P: dict, opts, first_exc) -> InitialisationResult:
    """Fit a frame whose limbs touch: the best-scored of the fits tried.

    Two ways, combined: cut the loops of contact at their thinnest places
    (:func:`_cut_candidates`) and fit again; and, when four extremities are
    found (an arm lying along the body), fit the limbs that are apart first and
    give the fused arm the free one's lengths (``missing_arm`` of :func:`_fit`).
    Each cut and the fused arm halve the score.
    """
    from collections import deque

    old_index = np.flatnonzero(m.keep)
    best, tried, reasons = None, 0, [first_exc.reason]

    def attempt(masks, geo, edges, missing_arm, five_first=False):
        nonlocal best, tried
        tried += 1
        cut_vertices = np.unique(np.concatenate([c.ravel() for c in masks])) if masks else None
        try:
            res, diag = _fit(m, geo, edges, P, opts, cut_vertices=cut_vertices, missing_arm=missing_arm,
                             five_first=five_first)
        except SkeletonInitialisationError as exc:
            reasons.append(exc.reason + (" (one arm along the body)" if missing_arm else ""))
            return exc
        actions = [f"cut {len(c)} mesh edges across a loop of the band graph (contact) at its thinnest place, "
                   f"near {np.round(m.v[c].mean(axis=(0, 1)), 4).tolist()}" for c in masks]
        if missing_arm:
            actions.append(f"{diag['fused_arm']} arm lying along the body (four extremities): head, free arm and legs "
                           f"fitted first; the {diag['fused_arm']} arm hangs along the torso's side with the free "
                           f"arm's bone lengths")
        res = _finish(res, diag, opts, actions, [old_index[c] for c in masks])
        if missing_arm:
            res.score *= 0.5
        log.debug("initialise_skeleton through contact: attempt %d, %d cut(s)%s: score %.3f", tried, len(masks),
                  ", one arm along the body" if missing_arm else "", res.score)
        if best is None or res.score > best.score:
            best = res
        return None

    def four_found(exc) -> bool:
        return exc.reason == "extremity_count" and "found 4 extremities" in exc.detail

    if four_found(first_exc):
        attempt((), m.geo, m.edges, True)
        if "from the central cross-section" in first_exc.detail:
            attempt((), m.geo, m.edges, True, True)
    queue = deque([((), m.geo, m.edges, first_exc)])
    while queue and tried < opts.max_attempts:
        cut_masks, geo, edges, exc = queue.popleft()
        for length, mask, where in _cut_candidates(m, geo, edges, exc, opts):
            if tried >= opts.max_attempts:
                break
            kept = edges[~mask]
            g2 = GeodesicSolver(m.v, edges=kept)
            masks = cut_masks + (edges[mask],)
            exc2 = attempt(masks, g2, kept, False)
            if exc2 is None:
                continue
            if four_found(exc2) and tried < opts.max_attempts:
                attempt(masks, g2, kept, True)
            if len(masks) < opts.max_cuts and exc2.reason != "too_small":
                queue.append((masks, g2, kept, exc2))
    if best is None:
        _refuse(first_exc.reason, f"{first_exc.detail}; through contact: {tried} fit(s) tried, none gave a skeleton "
                f"(refusals: {', '.join(reasons[1:]) or 'no loop to cut'})")
    return best


def initialise_skeleton(vertices, faces, *, options=None, **keywords) -> InitialisationResult:
    """Fit the 20-joint skeleton to one frame from geodesic bands.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Mesh vertices, any unit, any orientation.
    faces : (m, 3) array_like of int
        Triangles. Only the largest connected component is used.
    options : InitialisationOptions, optional
        The knobs (:class:`~meshlab_filters.skeleton.options.InitialisationOptions`);
        the defaults when omitted.
    **keywords
        Fields of :class:`~meshlab_filters.skeleton.options.InitialisationOptions`
        overriding ``options``:

        - ``n_bands`` (40): geodesic-distance bands between the seed ring and
          the farthest vertex (the band width is never below ``min_band_width``
          mean edge lengths);
        - ``min_band_width`` (2.0): smallest band width, in mean edge lengths,
          so that each band is a connected ring of the mesh;
        - ``prune_fraction`` (0.1): leaf branches shorter than this fraction of
          the largest geodesic distance from the seed (fingers, heels, bumps)
          are pruned;
        - ``extremity_fraction`` (0.35): a leaf whose tip is nearer the seed
          than this fraction of the largest distance is a bump or phantom hull
          volume, not an extremity;
        - ``loop_tolerance`` (3): loops of the band graph spanning at most this
          many bands are noise and contracted; a longer loop refuses the frame
          (reason ``"loop"``) unless ``through_contact``;
        - ``seed_fraction`` (0.33): position of the central cross-section along
          the geodesic head → foot distance (fraction from the head);
        - ``max_limb_radius`` (0.08): largest RMS radius of the level set at a
          wrist, elbow, knee or ankle, as a fraction of the body height; a wider
          one means the limb touches something (reason ``"fused_limbs"``);
        - ``proportions`` (None): overrides of :data:`VITRUVIAN_PROPORTIONS`;
        - ``through_contact`` (False): instead of refusing a frame whose limbs
          touch, cut the mesh's vertex graph across a loop of the band graph at
          its thinnest place (the shortest crossing between two band patches:
          a wrist whose hand lies on the chest, the contact of two knees) and
          fit again, up to ``max_cuts`` cuts and ``max_attempts`` fits, keeping
          the best-scored; a limb whose tip is then at a cut gets its length from
          the other side's.

    Returns
    -------
    InitialisationResult
        The skeleton, the unstructured graph, the extremities, the band
        parameters, the well-definedness ``score`` (with its ``score_terms``)
        and the ``actions`` taken through contact (empty on a well-defined frame).

    Raises
    ------
    InvalidMeshError
        Bad arrays.
    InvalidParameterError
        An option out of its range (``n_bands < 8``, an unknown proportion, ...).
    TypeError
        A keyword that names no option.
    SkeletonInitialisationError
        The frame does not allow an answer (even through contact, when asked);
        ``exc.reason`` names why (``"too_small"``, ``"extremity_count"``,
        ``"loop"``, ``"ambiguous_extremities"``, ``"fused_limbs"``,
        ``"facing_direction"``, ``"proportions"``; see the module docstring).

    Notes
    -----
    Left/right convention: ``left = up × facing`` with up = pelvis → neck and
    facing = the chest normal oriented towards the toes (see the module
    docstring). Nothing depends on the mesh's axes or unit.

    The well-definedness score ranks frames for the choice of the initial frame
    (:func:`meshlab_filters.tracking.choose_initial_frame.choose_initial_frame`):
    it is the geometric mean of terms in [0, 1] (head clearly shorter than the arms, feet
    clearly pointing to one side, limbs one limb wide, symmetric limb lengths,
    no handle in the mesh) halved for each cut made through contact.

    References
    ----------
    .. [1] N. S. Lee, thesis (2008), sections 3.2 and 4.1.
    .. [2] R. Tadano et al., ICME 2007 (geodesic-distance skeleton extraction).
    """
    import time

    from meshlab_filters.skeleton.options import InitialisationOptions

    t0 = time.perf_counter()
    opts = InitialisationOptions.from_keywords(options, **keywords)
    P = dict(VITRUVIAN_PROPORTIONS)
    if opts.proportions:
        unknown = set(opts.proportions) - set(P)
        if unknown:
            raise InvalidParameterError(f"unknown proportion(s) {sorted(unknown)}; expected some of {sorted(P)}")
        P.update(opts.proportions)
    m = _prepare(vertices, faces, opts.min_band_width)
    t_graph = time.perf_counter() - t0
    try:
        res, diag = _fit(m, m.geo, m.edges, P, opts)
        res = _finish(res, diag, opts, [], [])
    except SkeletonInitialisationError as exc:
        if not opts.through_contact or exc.reason == "too_small":
            raise
        log.info("initialise_skeleton: %s; trying through contact", exc.reason)
        res = _through_contact(m, P, opts, exc)
    res.timings = {"graph": t_graph, **{k: t_graph + t for k, t in res.timings.items()},
                   "total": time.perf_counter() - t0}
    log.debug("initialise_skeleton timings: %s", res.timings)
    return res
