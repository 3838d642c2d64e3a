"""Hierarchical skeleton-based segmentation of one frame (thesis section 4.2).

Every vertex of a frame is labelled with one of the 15 parts of the contract
body model, given a :class:`~meshlab_filters.skeleton.Skeleton` of the frame:

1. the distance from every vertex to every bone (point-to-segment distance,
   counting only *inward* rays: a bone on the outer side of the vertex normal
   is ignored for that vertex, section 4.2.1);
2. a first labelling into the 6 top-level subparts, then each subpart is
   decomposed into its parts independently (section 4.2.2, Fig. 4.4);
3. filtering: every label keeps only its largest connected patch, the rest is
   unassigned and relabelled from its neighbours, by the majority label of the
   adjacent labelled faces (case 1) or else of the neighbouring vertices
   (case 2) (Fig. 4.6);
4. intersection detection: two subparts that are not joined in the kinematic
   tree but whose patches touch (left arm against right arm, arm against leg,
   arm against head) mark a fused region; the fused subparts are decomposed
   together into their parts so that no segment is lost (section 4.2.3,
   Fig. 4.7); a part that still ends up with no vertex (a hand sunk into a
   thigh, which no inward ray reaches) gets the surface nearest its bone
   (:func:`restore_lost_parts`);
5. optional colour refinement: per-part RGB histograms learnt on earlier frames
   decide boundary vertices whose neighbours carry illegitimate labels
   (section 4.2.4).

Everything is vectorised with numpy/scipy; no Python loop runs over vertices.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, sections 4.2.1-4.2.4.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from meshlab_filters.segmentation import _kernels as _kernels
from meshlab_filters.model.body_model import (BONE_JOINT_INDICES, BONE_PART_IDS, N_PARTS, PART_IDS, PART_NAMES,
                         SUBPART_OF, SUBPARTS, UNASSIGNED, parts_adjacent)
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.topology import MeshTopology, mesh_topology  # noqa: F401 (their home is model/topology)
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex
from meshlab_filters.segmentation.options import SegmentationOptions

log = logging.getLogger(__name__)

#: Subpart names in the order used for subpart ids 1..6 (0 = unassigned).
SUBPART_NAMES: tuple[str, ...] = tuple(SUBPARTS)
SUBPART_IDS: dict[str, int] = {s: i + 1 for i, s in enumerate(SUBPART_NAMES)}
#: ``SUBPART_OF_PART_ID[part_id]`` is the subpart id of a part (index 0 -> 0).
SUBPART_OF_PART_ID = np.array([0] + [SUBPART_IDS[SUBPART_OF[p]] for p in PART_NAMES], dtype=np.int64)
_BONE_PART = np.array(BONE_PART_IDS, dtype=np.int64)
_BONE_IDX = np.array(BONE_JOINT_INDICES, dtype=np.int64)


def _kinematic_adjacency(names, adjacent) -> np.ndarray:
    k = len(names) + 1
    a = np.zeros((k, k), dtype=bool)
    for i, p in enumerate(names, 1):
        for j, q in enumerate(names, 1):
            a[i, j] = i == j or adjacent(p, q)
    return a


#: ``(16, 16)`` bool: part ids joined in the kinematic tree (or equal).
PART_ADJACENCY = _kinematic_adjacency(PART_NAMES, parts_adjacent)
#: ``(7, 7)`` bool: subparts joined in the kinematic tree (every limb and the head join the torso).
SUBPART_ADJACENCY = _kinematic_adjacency(SUBPART_NAMES, lambda a, b: "torso" in (a, b))


# ---------------------------------------------------------------------------
# 4.2.1 distance computation
def vertex_bone_distances(vertices, joints, *, vertex_normals=None, inward_rays: bool = True,
                          inward_cosine: float = SegmentationOptions.inward_cosine,
                          topology: MeshTopology | None = None) -> np.ndarray:
    """Distance from every vertex to every bone, counting only inward rays.

    The distance to a bone is the length of the perpendicular to it when the
    foot of the perpendicular lies inside the bone, else the distance to the
    nearer joint. With ``inward_rays``, only bones whose nearest point lies
    inward of the vertex count: the ray from the vertex to it must make an
    angle of at most ``arccos(inward_cosine)`` with the inward normal (the
    thesis's rule, "opposite to the vertex normal", is ``inward_cosine = 0``:
    the inner half-space); other bones get distance ``inf``. A vertex with no
    bone inside the cone falls back to the half-space test, and one with every
    ray outward (a bad normal) keeps its plain distances.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    joints : (20, 3) array_like of float or Skeleton
    vertex_normals : (n, 3) array_like of float, optional
        Required when ``inward_rays`` is true.
    inward_rays : bool
    inward_cosine : float
        Cosine of the half-angle of the inward cone (0: inner half-space).
        A narrow cone keeps a limb lying against the torso from claiming the
        torso's surface beside it (the visual hull fuses them).
    topology : MeshTopology, optional
        The mesh's topology: the distance terms are kept in its cache, so the
        segmentations of a frame with the same skeleton (and the plain
        distances of :func:`restore_lost_parts`) compute them once.

    Returns
    -------
    (n, 19) ndarray of float64
        Column ``b`` is the distance to bone ``b`` of
        :data:`~meshlab_filters.body_model.BONES`. Two bones meeting at a
        joint are exactly as far from a vertex beyond both; that tie goes to
        the bone the vertex lies beside rather than beyond (a relative change
        of at most 1e-7 of the distance).

    References
    ----------
    .. [1] Lee 2008, section 4.2.1 and Fig. 4.3.
    """
    v = np.asarray(vertices, np.float64)
    j = joints.joints if isinstance(joints, Skeleton) else np.asarray(joints, np.float64)
    a, b = j[_BONE_IDX[:, 0]], j[_BONE_IDX[:, 1]]
    if inward_rays and vertex_normals is None:
        raise InvalidMeshError("inward rays need vertex normals; pass vertex_normals or inward_rays=False")
    nrm = np.asarray(vertex_normals, np.float64) if inward_rays else None
    # |v - a - t d| with t the clipped foot of the perpendicular, times 1 + 1e-7 overshoot / distance
    # (how far the foot lies beyond the bone: breaks the exact ties of two bones meeting at a joint in
    # favour of the bone the vertex lies beside), and (a + t d - v) . n > 0 when the bone lies on the
    # outer side of the vertex; computed block by block, the terms kept in the topology's cache for
    # the same vertex and normal arrays and skeleton (_kernels.cached_bone_distance_terms)
    dist, ray = _kernels.cached_bone_distance_terms(v, a, b, nrm, cache=None if topology is None else topology.cache)
    if not inward_rays:
        return dist.copy(order="K")
    # no bone inside the cone: the half-space test alone; a bad normal (every bone outward): plain distances
    return _kernels.apply_inward_rays(dist, ray, inward_cosine)


def part_distances(bone_distances: np.ndarray) -> np.ndarray:
    """Reduce ``(n, 19)`` bone distances to ``(n, 15)`` part distances (min over a part's bones)."""
    starts = np.flatnonzero(np.r_[True, _BONE_PART[1:] != _BONE_PART[:-1]])
    return _kernels.min_over_column_groups(bone_distances, starts)     # = np.minimum.reduceat(..., axis=1)


# ---------------------------------------------------------------------------
# 4.2.2 filtering
def label_patches(labels: np.ndarray, topology: MeshTopology) -> tuple[int, np.ndarray]:
    """Connected patches of equal non-zero label: ``(count, patch id per vertex)`` (-1 for label 0).

    Patches are numbered in the order of their smallest vertex index (a CSR
    graph of the equal-label edges, the last answer kept in ``topology.cache``:
    :func:`meshlab_filters.segmentation._kernels.label_patches`).
    """
    return _kernels.label_patches(np.asarray(labels), topology)


def keep_largest_patches(labels: np.ndarray, topology: MeshTopology, *, groups: np.ndarray | None = None,
                         min_patch_ratio: float = 1.0) -> np.ndarray:
    """Keep for every label only its largest connected patch (by area); unassign the rest.

    Parameters
    ----------
    labels : (n,) ndarray of int64
    topology : MeshTopology
    groups : (k,) ndarray of int64, optional
        ``groups[label]`` is the fused region of a label (labels of one region
        are decomposed together); a secondary patch of a label is also kept
        when it touches the main patch of another label of its fused region
        (section 4.2.3: a fused region must not lose a segment).
    min_patch_ratio : float
        A secondary patch at least this fraction of its label's largest patch
        (by area) is kept too; 1.0 keeps only the largest (the thesis's rule).
        A part cut in two by a limb lying across it (an arm against the belly)
        keeps both halves with e.g. 0.2.

    Returns
    -------
    (n,) ndarray of int64
        The filtered labels, 0 where a vertex was unassigned.
    """
    count, comp = label_patches(labels, topology)
    valid = comp >= 0
    area = np.bincount(comp[valid], weights=topology.vertex_areas[valid], minlength=count)
    patch_label = np.zeros(count, np.int64)
    patch_label[comp[valid]] = labels[valid]
    # largest patch per label: sort by (label, area) and take the last of each label
    order = np.lexsort((area, patch_label))
    last = np.r_[patch_label[order][1:] != patch_label[order][:-1], True]
    main = np.zeros(count, bool)
    main[order[last]] = True
    main[patch_label == UNASSIGNED] = False
    if min_patch_ratio < 1.0:
        largest = np.zeros(int(patch_label.max()) + 1 if count else 1)
        np.maximum.at(largest, patch_label, area)
        big = area >= min_patch_ratio * largest[patch_label]
        main_only = main.copy()
        main |= big & (patch_label != UNASSIGNED)
    else:
        main_only = main
    if groups is not None:
        g = np.asarray(groups)[patch_label]
        e = topology.edges
        ca, cb = comp[e[:, 0]], comp[e[:, 1]]
        ok = (ca >= 0) & (cb >= 0) & (ca != cb)
        ca, cb = ca[ok], cb[ok]
        # a secondary patch touching the main patch of a different label of its fused group
        fused_pair = (g[ca] == g[cb]) & (patch_label[ca] != patch_label[cb]) & (g[ca] > 0)
        extra = np.zeros(count, bool)
        extra[ca[fused_pair & main_only[cb]]] = True
        extra[cb[fused_pair & main_only[ca]]] = True
        main |= extra
    out = labels.copy()
    out[valid & ~main[np.where(valid, comp, 0)]] = UNASSIGNED
    return out


def relabel_from_neighbours(labels: np.ndarray, topology: MeshTopology, *, allowed: np.ndarray | None = None,
                            n_labels: int = N_PARTS + 1, max_rounds: int = 10_000) -> np.ndarray:
    """Relabel unassigned vertices (label 0) from their neighbours, front by front.

    Each round, an unassigned vertex with labelled neighbours takes the most
    common label of its adjacent labelled faces (case 1; a face is labelled
    when two of its vertices share a label). Only for an unassigned patch where
    no vertex has a labelled face, the most common label of the neighbouring
    vertices is used (case 2). Ties go to the smaller label id.

    Parameters
    ----------
    labels : (n,) ndarray of int64
    topology : MeshTopology
    allowed : (n, n_labels) ndarray of bool, optional
        Labels a vertex may take (e.g. the parts of its subpart); others are ignored.
    n_labels : int
        Number of label values including 0.

    Returns
    -------
    (n,) ndarray of int64
        Vertices that no labelled neighbour can reach stay 0.

    References
    ----------
    .. [1] Lee 2008, section 4.2.2 and Fig. 4.6.
    """
    # the rounds run on the unassigned vertices and their rings only (_mesh_kernels.relabel_from_neighbours)
    return _kernels.relabel_from_neighbours(np.asarray(labels), topology, allowed=allowed, n_labels=n_labels,
                                            max_rounds=max_rounds)


# ---------------------------------------------------------------------------
# 4.2.3 intersection detection
def fused_subpart_pairs(subpart_labels: np.ndarray, topology: MeshTopology, *,
                        min_contact_edges: int = SegmentationOptions.min_contact_edges) -> list[tuple[str, str]]:
    """Pairs of subparts not joined in the kinematic tree whose patches touch.

    Parameters
    ----------
    subpart_labels : (n,) ndarray of int64
        Subpart ids (1..6, see :data:`SUBPART_NAMES`; 0 = unassigned).
    topology : MeshTopology
    min_contact_edges : int
        Mesh edges between the two patches needed to call them fused.

    Returns
    -------
    list of (str, str)
        Subpart name pairs, e.g. ``[("l_arm", "r_arm")]``.

    References
    ----------
    .. [1] Lee 2008, section 4.2.3.
    """
    e = topology.edges
    la, lb = subpart_labels[e[:, 0]], subpart_labels[e[:, 1]]
    lo, hi = np.minimum(la, lb), np.maximum(la, lb)
    m = (lo > 0) & (lo != hi) & ~SUBPART_ADJACENCY[lo, hi]
    k = len(SUBPART_NAMES) + 1
    counts = np.bincount(lo[m] * k + hi[m], minlength=k * k).reshape(k, k)
    return [(SUBPART_NAMES[i - 1], SUBPART_NAMES[j - 1]) for i, j in zip(*np.nonzero(counts >= min_contact_edges))]


def fused_groups(pairs) -> np.ndarray:
    """Union the fused subpart pairs: ``(7,)`` group id per subpart id (own id when not fused)."""
    group = np.arange(len(SUBPART_NAMES) + 1)
    for a, b in pairs:
        ga, gb = group[SUBPART_IDS[a]], group[SUBPART_IDS[b]]
        group[group == max(ga, gb)] = min(ga, gb)
    return group


def restore_lost_parts(labels: np.ndarray, vertices, skeleton: Skeleton, topology: MeshTopology, *,
                       plain_distances: np.ndarray | None = None,
                       min_vertices: int = 3) -> tuple[np.ndarray, tuple[str, ...]]:
    """Give every part that lost all its vertices the surface nearest its bone (no segment is lost).

    A hand pressed into a thigh sinks into the visual hull: no surface normal
    looks inward at its bone, so the inward-ray labelling gives it no vertex
    at all (section 4.2.3: "no segment should be lost"). For every such part,
    the vertices whose nearest bone (plain point-to-segment distance, no
    inward-ray test) is one of the part's bones are taken; when there are
    fewer than ``min_vertices``, the ``max(min_vertices, n // 1000)`` vertices
    nearest the part's bones. Of these, the largest connected patch becomes
    the part; vertices whose removal would make another part vanish are left
    alone.

    Parameters
    ----------
    labels : (n,) ndarray of int64
        Part ids (1..15).
    vertices : (n, 3) array_like of float
    skeleton : Skeleton
    topology : MeshTopology
    plain_distances : (n, 15) ndarray of float64, optional
        :func:`part_distances` without inward rays (computed when needed).
    min_vertices : int

    Returns
    -------
    labels : (n,) ndarray of int64
    restored : tuple of str
        Names of the parts given back their surface.

    References
    ----------
    .. [1] Lee 2008, section 4.2.3 and Fig. 4.7.
    """
    lab = np.asarray(labels, np.int64).copy()
    present = np.bincount(lab, minlength=N_PARTS + 1) > 0
    lost = [i for i in range(1, N_PARTS + 1) if not present[i]]
    if not lost:
        return lab, ()
    v = np.asarray(vertices, np.float64)
    if plain_distances is None:
        plain_distances = part_distances(vertex_bone_distances(v, skeleton, inward_rays=False, topology=topology))
    nearest = plain_distances.argmin(axis=1) + 1
    restored = []
    n = len(lab)
    for p in lost:
        cand = nearest == p
        if cand.sum() < min_vertices:
            k = min(n, max(min_vertices, n // 1000))
            cand = np.zeros(n, bool)
            cand[np.argpartition(plain_distances[:, p - 1], k - 1)[:k]] = True
        # never empty another part: drop the candidates of a part they would take entirely
        total = np.bincount(lab, minlength=N_PARTS + 1)
        taken = np.bincount(lab[cand], minlength=N_PARTS + 1)
        cand &= ~(taken == total)[lab]
        if not cand.any():
            continue
        count, comp = label_patches(cand.astype(np.int64), topology)
        area = np.bincount(comp[cand], weights=topology.vertex_areas[cand], minlength=count)
        lab[comp == int(area.argmax())] = p
        restored.append(PART_NAMES[p - 1])
    if restored:
        log.info("parts lost by the labelling, restored from their bones: %s", ", ".join(restored))
    return lab, tuple(restored)


# ---------------------------------------------------------------------------
# 4.2.4 colour refinement
@dataclass(eq=False)
class ColorModel:
    """Per-part RGB histograms accumulated over earlier frames (thesis 4.2.4).

    Parameters
    ----------
    bins : int
        Bins per channel (colours in [0, 1]).

    Attributes
    ----------
    histograms : (16, 3, bins) ndarray of float64
        Area-weighted counts per part id, channel and bin.
    """

    bins: int = 16
    histograms: np.ndarray = field(default=None)
    n_frames: int = 0

    def __post_init__(self):
        if self.histograms is None:
            self.histograms = np.zeros((N_PARTS + 1, 3, self.bins))

    def _bin(self, colors) -> np.ndarray:
        c = np.asarray(colors, np.float64)[:, :3]
        return np.clip((c * self.bins).astype(np.int64), 0, self.bins - 1)

    def update(self, colors, labels, weights=None) -> "ColorModel":
        """Add one segmented frame: ``colors (n, 3|4)`` in [0, 1], ``labels (n,)`` part ids."""
        b = self._bin(colors)
        labels = np.asarray(labels, np.int64)
        w = np.ones(len(labels)) if weights is None else np.asarray(weights, np.float64)
        for ch in range(3):
            self.histograms[:, ch] += np.bincount(labels * self.bins + b[:, ch], weights=w,
                                                  minlength=(N_PARTS + 1) * self.bins).reshape(N_PARTS + 1, self.bins)
        self.n_frames += 1
        return self

    def probabilities(self, colors) -> np.ndarray:
        """``(n, 16)`` probability of each vertex colour under each part's histograms."""
        b = self._bin(colors)
        tot = self.histograms.sum(axis=2, keepdims=True)
        h = (self.histograms + 1e-3) / (tot + 1e-3 * self.bins)
        p = h[:, 0, b[:, 0]] * h[:, 1, b[:, 1]] * h[:, 2, b[:, 2]]
        p[0] = 0.0
        return p.T

    def __repr__(self) -> str:
        seen = int((self.histograms.sum(axis=(1, 2)) > 0)[1:].sum())
        return f"<ColorModel {self.bins} bins/channel, {self.n_frames} frames, {seen} parts seen>"


def refine_by_color(labels: np.ndarray, colors, model: ColorModel, topology: MeshTopology, *, rounds: int = 2) -> tuple[np.ndarray, int]:
    """Relabel edge vertices whose neighbours carry illegitimate labels, by colour.

    An edge vertex is a vertex with a neighbour whose part is neither its own
    nor joined to it in the kinematic tree. For edge vertices (shrinking) and
    their neighbours (growing), the label changes to the candidate label (own
    or a neighbour's) whose colour histograms give the vertex colour the
    highest probability, when it beats the current label's.

    Returns
    -------
    labels : (n,) ndarray of int64
    changed : int
        Number of vertices relabelled.

    References
    ----------
    .. [1] Lee 2008, section 4.2.4 and Fig. 4.8.
    """
    lab = labels.copy()
    prob = model.probabilities(colors)
    e = topology.edges
    changed = 0
    n = len(lab)
    for _ in range(rounds):
        la, lb = lab[e[:, 0]], lab[e[:, 1]]
        bad = (la > 0) & (lb > 0) & ~PART_ADJACENCY[la, lb]
        edge_v = np.zeros(n, bool)
        edge_v[e[bad, 0]] = edge_v[e[bad, 1]] = True
        if not edge_v.any():
            break
        cand = edge_v | (topology.adjacency @ edge_v.astype(np.float32) > 0)
        idx = np.flatnonzero(cand & (lab > 0))
        lv = np.flatnonzero(lab)
        onehot = sp.csr_matrix((np.ones(len(lv), np.float32), (lv, lab[lv])), shape=(n, N_PARTS + 1))
        present = (topology.adjacency[idx] @ onehot).toarray() > 0
        present[np.arange(len(idx)), lab[idx]] = True
        present[:, 0] = False
        score = np.where(present, prob[idx], -1.0)
        best = score.argmax(axis=1)
        better = (best != lab[idx]) & (score[np.arange(len(idx)), best] > prob[idx, lab[idx]] * 1.5)
        if not better.any():
            break
        lab[idx[better]] = best[better]
        changed += int(better.sum())
    return lab, changed


# ---------------------------------------------------------------------------
@dataclass(eq=False)
class SegmentationResult:
    """Labels of one frame and what the segmentation found.

    Attributes
    ----------
    labels : (n,) ndarray of int64
        Contract part id per vertex (1..15; 0 only for vertices no labelled
        neighbour can reach).
    subpart_labels : (n,) ndarray of int64
        Subpart id per vertex (1..6 in :data:`SUBPART_NAMES` order).
    fused_regions : tuple of tuple of str
        Groups of subparts found fused (decomposed together), e.g. ``(("l_arm", "r_arm"),)``.
    part_areas : (16,) ndarray of float64
        Surface area per part id (index 0: unassigned).
    total_area : float
    n_relabelled : int
        Vertices unassigned by the filtering and relabelled from neighbours.
    n_color_changed : int
        Vertices changed by the colour refinement.
    restored_parts : tuple of str
        Parts the labelling left without a vertex, given the surface nearest
        their bone (:func:`restore_lost_parts`).
    """

    labels: np.ndarray
    subpart_labels: np.ndarray
    fused_regions: tuple
    part_areas: np.ndarray
    total_area: float
    n_relabelled: int = 0
    n_color_changed: int = 0
    restored_parts: tuple = ()

    @property
    def area_ratios(self) -> dict[str, float]:
        """Area ratio of each part (``part -> area / total``)."""
        tot = self.total_area if self.total_area > 0 else 1.0
        return {p: float(self.part_areas[i + 1] / tot) for i, p in enumerate(PART_NAMES)}

    @property
    def missing_parts(self) -> tuple[str, ...]:
        return tuple(p for i, p in enumerate(PART_NAMES) if self.part_areas[i + 1] <= 0)

    def __repr__(self) -> str:
        fused = ", ".join("+".join(g) for g in self.fused_regions) or "none"
        miss = f", MISSING {', '.join(self.missing_parts)}" if self.missing_parts else ""
        return (f"<SegmentationResult {len(self.labels)} vertices, {len(np.unique(self.labels[self.labels > 0]))} parts, "
                f"fused: {fused}, relabelled {self.n_relabelled}, colour-changed {self.n_color_changed}, "
                f"head area ratio {self.area_ratios['head']:.3f}{miss}>")


def _checked_inputs(vertices, faces, skeleton, topology, vertex_normals):
    """The validated vertices, the topology (made when not given) and the vertex normals of a segmentation."""
    if not isinstance(skeleton, Skeleton):
        raise TypeError(f"expected a Skeleton, got {type(skeleton).__name__}")
    if topology is None:
        v, f = validate_mesh(vertices, faces)
        topology = mesh_topology(v, f)
    else:
        v = np.asarray(vertices, np.float64)
        if len(v) != topology.n_vertices:
            raise InvalidMeshError(f"topology is for {topology.n_vertices} vertices, got {len(v)} vertices")
    normals = topology.vertex_normals if vertex_normals is None else \
        np.asarray(validate_per_vertex(vertex_normals, len(v), what="vertex normals", columns=3), np.float64)
    return v, topology, normals


def segment_by_skeleton(vertices, faces, skeleton: Skeleton, *, vertex_normals=None, topology: MeshTopology | None = None,
                        vertex_colors=None, color_model: ColorModel | None = None, fused_regions=None,
                        options: SegmentationOptions | None = None, **overrides) -> SegmentationResult:
    """Segment one frame into the 15 parts of the body model, given its skeleton.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    skeleton : Skeleton
        The frame's (estimated) skeleton, same unit and frame as the mesh.
    vertex_normals : (n, 3) array_like of float, optional
        Outward vertex normals (default: area-weighted normals of the faces).
    topology : MeshTopology, optional
        Precomputed :func:`mesh_topology` of the same mesh (reused across iterations).
    vertex_colors : (n, 3) or (n, 4) array_like of float in [0, 1], optional
    color_model : ColorModel, optional
        Histograms of earlier frames; with ``vertex_colors``, enables the colour refinement (4.2.4).
    fused_regions : sequence of sequence of str, optional
        Subpart groups known to be fused (e.g. found by an earlier
        segmentation of the same frame with the half-space inward test, which
        sees a hand pressed into a thigh that the narrow cone does not); they
        are decomposed together in addition to the fused regions detected here.
    options : SegmentationOptions, optional
        The switches of each step (default: ``SegmentationOptions()``).
    **overrides
        Fields of :class:`SegmentationOptions` replacing those of ``options``, for
        convenience: ``segment_by_skeleton(V, F, skel, inward_rays=False)``
        (:meth:`~meshlab_filters.options.Options.from_keywords`; an unknown name is a TypeError).

    Returns
    -------
    SegmentationResult

    References
    ----------
    .. [1] Lee 2008, section 4.2 and Figs. 4.3-4.8.
    """
    opts = SegmentationOptions.from_keywords(options, **overrides)
    v, topology, normals = _checked_inputs(vertices, faces, skeleton, topology, vertex_normals)
    n = len(v)
    uses_color = color_model is not None and vertex_colors is not None and color_model.n_frames > 0
    memo_key = None
    if not uses_color:
        given = tuple(tuple(g) for g in fused_regions or ())
        memo_key = (skeleton.joints, opts, given)
        hit = _memo_get(topology, v, normals, memo_key)
        if hit is not None:
            return hit
    pdist = part_distances(vertex_bone_distances(v, skeleton, vertex_normals=normals, inward_rays=opts.inward_rays,
                                                 inward_cosine=opts.inward_cosine, topology=topology))
    n_relabelled = 0
    fused: list[tuple[str, ...]] = []

    if opts.hierarchy:
        # level 1: subparts
        sdist, sub, groups, fused = _subparts_and_fused_regions(pdist, topology, opts, fused_regions)
        nearest_sub = sub
        if opts.filtering:
            kept = keep_largest_patches(sub, topology, groups=groups, min_patch_ratio=opts.min_patch_ratio)
            n_relabelled += int((kept == 0).sum())
            sub = relabel_from_neighbours(kept, topology, n_labels=len(SUBPART_NAMES) + 1)
            sub[sub == 0] = nearest_sub[sub == 0]
        # level 2: parts of each (possibly fused) region
        region_of_sub = groups if groups is not None else np.arange(len(SUBPART_NAMES) + 1)
        region = region_of_sub[sub]
        part_region = region_of_sub[SUBPART_OF_PART_ID]          # (16,)
        allowed = part_region[None, :] == region[:, None]          # (n, 16)
        allowed[:, 0] = False
        labels = np.where(allowed[:, 1:], pdist, np.inf).argmin(axis=1) + 1
    else:
        allowed = None
        labels = pdist.argmin(axis=1) + 1
        sub = SUBPART_OF_PART_ID[labels]

    if opts.filtering:
        # (level 2 keeps only each part's large patches: a fused region's parts are already
        # decomposed together, keeping stray patches that touch a group-mate only adds errors)
        kept = keep_largest_patches(labels, topology, min_patch_ratio=opts.min_patch_ratio)
        n_relabelled += int((kept == 0).sum())
        labels = relabel_from_neighbours(kept, topology, allowed=allowed)
        left = labels == 0
        if left.any():
            src = pdist if allowed is None else np.where(allowed[:, 1:], pdist, np.inf)
            labels[left] = src[left].argmin(axis=1) + 1

    restored: tuple[str, ...] = ()
    if opts.keep_every_part:
        labels, restored = restore_lost_parts(labels, v, skeleton, topology)

    n_color = 0
    if color_model is not None and vertex_colors is not None and color_model.n_frames > 0:
        cols = validate_per_vertex(np.asarray(vertex_colors, np.float64)[:, :3], n, what="vertex colours", columns=3)
        labels, n_color = refine_by_color(labels, cols, color_model, topology)

    areas = np.bincount(labels, weights=topology.vertex_areas, minlength=N_PARTS + 1)
    result = SegmentationResult(labels.astype(np.int64), SUBPART_OF_PART_ID[labels], tuple(fused), areas,
                                topology.total_area, n_relabelled, n_color, restored)
    if result.missing_parts:
        log.info("segmentation lost parts: %s", ", ".join(result.missing_parts))
    if memo_key is not None:
        _memo_put(topology, v, normals, memo_key, result)
    return result


def _subparts_and_fused_regions(pdist, topology: MeshTopology, opts: SegmentationOptions, fused_regions):
    """Level 1 of :func:`segment_by_skeleton`: subpart distances, nearest subparts, fused groups and regions."""
    sdist = _kernels.min_over_column_groups(pdist, np.flatnonzero(np.r_[True, np.diff(SUBPART_OF_PART_ID[1:]) != 0]))
    sub = sdist.argmin(axis=1) + 1
    groups = None
    fused: list[tuple[str, ...]] = []
    if opts.intersections:
        pairs = fused_subpart_pairs(keep_largest_patches(sub, topology) if opts.filtering else sub, topology,
                                    min_contact_edges=opts.min_contact_edges)
        for g in fused_regions or ():
            g = tuple(g)
            unknown = [x for x in g if x not in SUBPART_IDS]
            if unknown:
                raise InvalidParameterError(f"unknown subpart(s) {unknown} in fused_regions; "
                                 f"expected names of {SUBPART_NAMES}")
            pairs = list(pairs) + [(g[0], x) for x in g[1:]]
        groups = fused_groups(pairs)
        for gid in np.unique(groups[1:]):
            members = tuple(SUBPART_NAMES[i - 1] for i in np.flatnonzero(groups == gid) if i > 0)
            if len(members) > 1:
                fused.append(members)
    return sdist, sub, groups, fused


def segment_fused_regions(vertices, faces, skeleton: Skeleton, *, vertex_normals=None,
                          topology: MeshTopology | None = None, fused_regions=None,
                          options: SegmentationOptions | None = None, **overrides) -> tuple:
    """``segment_by_skeleton(...).fused_regions`` without the rest of the segmentation.

    The fused regions are found at the first level (subparts, section 4.2.3); labelling the parts,
    filtering and relabelling (the larger share of a segmentation's time) do not change them. The
    tracker needs only these of the recursion's last segmentation (the final, narrow-cone one keeps
    them), so it can skip the rest.

    Parameters
    ----------
    vertices, faces, skeleton, vertex_normals, topology, fused_regions, options, **overrides
        As for :func:`segment_by_skeleton` (colours play no part in the fused regions).

    Returns
    -------
    tuple of tuple of str
        Exactly ``segment_by_skeleton(vertices, faces, skeleton, ...).fused_regions`` for the same
        arguments.
    """
    opts = SegmentationOptions.from_keywords(options, **overrides)
    v, topology, normals = _checked_inputs(vertices, faces, skeleton, topology, vertex_normals)
    if not opts.hierarchy:
        return ()
    hit = _memo_get(topology, v, normals, (skeleton.joints, opts, tuple(tuple(g) for g in fused_regions or ())))
    if hit is not None:
        return hit.fused_regions
    pdist = part_distances(vertex_bone_distances(v, skeleton, vertex_normals=normals, inward_rays=opts.inward_rays,
                                                 inward_cosine=opts.inward_cosine, topology=topology))
    return tuple(_subparts_and_fused_regions(pdist, topology, opts, fused_regions)[3])


#: Segmentations of a frame remembered in its topology's cache (:func:`segment_by_skeleton` called
#: again with the same skeleton, options and fused regions answers from there).
SEGMENTATION_MEMO = 3


def _copy_result(r: SegmentationResult) -> SegmentationResult:
    return SegmentationResult(r.labels.copy(), r.subpart_labels.copy(), r.fused_regions, r.part_areas.copy(),
                              r.total_area, r.n_relabelled, r.n_color_changed, r.restored_parts)


def _memo_get(topology: MeshTopology, v, normals, key):
    """A copy of the remembered segmentation of this frame for ``key`` (joints, options, fused regions), or None.

    The frame's first segmentation in the tracker is the one its reference was made with, the
    sequence's reference is made with the recursion's last one: the same inputs, the same result.
    """
    entries = topology.cache.get("segmentations", same=(v, normals))
    if not entries:
        return None
    joints, opts, given = key
    for j, o, g, result in entries:
        if o == opts and g == given and j.shape == joints.shape and np.array_equal(j, joints):
            return _copy_result(result)
    return None


def _memo_put(topology: MeshTopology, v, normals, key, result: SegmentationResult) -> None:
    entries = topology.cache.get("segmentations", same=(v, normals)) or []
    joints, opts, given = key
    entries = [*entries[-(SEGMENTATION_MEMO - 1):], (np.array(joints, copy=True), opts, given, _copy_result(result))] \
        if SEGMENTATION_MEMO > 1 else [(np.array(joints, copy=True), opts, given, _copy_result(result))]
    topology.cache.put("segmentations", entries, same=(v, normals))


def nearest_bone_labels(vertices, skeleton: Skeleton) -> np.ndarray:
    """Plain nearest-bone labelling (no inward rays, no hierarchy, no filtering): the baseline.

    Returns
    -------
    (n,) ndarray of int64
        Part id of the nearest bone of every vertex.
    """
    v = np.asarray(vertices, np.float64)
    return part_distances(vertex_bone_distances(v, skeleton, inward_rays=False)).argmin(axis=1) + 1


def part_colors(labels) -> np.ndarray:
    """``(n, 4)`` RGBA colours in [0, 1] of part ids (contract colours, grey for 0)."""
    from meshlab_filters.model.body_model import part_color_table

    table = part_color_table().astype(np.float64) / 255.0
    rgb = table[np.asarray(labels, np.int64)]
    return np.hstack([rgb, np.ones((len(rgb), 1))])


__all__ = ["vertex_bone_distances", "part_distances", "keep_largest_patches",
           "relabel_from_neighbours", "fused_subpart_pairs", "restore_lost_parts", "ColorModel", "refine_by_color",
           "SegmentationOptions", "SegmentationResult", "segment_by_skeleton", "segment_fused_regions", "nearest_bone_labels", "part_colors", "SUBPART_NAMES", "SUBPART_IDS", "PART_IDS"]
