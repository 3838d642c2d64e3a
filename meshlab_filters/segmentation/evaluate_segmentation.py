"""Scoring a segmentation and a skeleton against ground truth (issue 5's acceptance).

Boundaries between parts are conventions, the core of a part is not, so a
labelling is scored two ways, both area-weighted and both excluding ground
truth label 0 (phantom visual-hull volume):

* *core accuracy*: on vertices farther than 2% of body height (Euclidean) from
  a ground-truth boundary between two parts;
* *strict accuracy*: on all vertices.

Joint error is the per-joint Euclidean distance as a fraction of body height.
A frame has *fused limbs* when two ground-truth subparts that are not joined
in the kinematic tree share mesh edges (the crotch, upper leg against upper
leg, does not count).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 5.1 (area ratios).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from meshlab_filters.model.body_model import PART_NAMES, UNASSIGNED
from meshlab_filters.segmentation.segment_by_skeleton import (SUBPART_ADJACENCY, SUBPART_OF_PART_ID, MeshTopology, mesh_topology)
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex


@dataclass(frozen=True)
class SegmentationScore:
    """Accuracy of one labelling against ground truth.

    Attributes
    ----------
    core_accuracy : float
        Area-weighted accuracy on vertices farther than ``core_margin`` (fraction
        of body height) from a ground-truth part boundary.
    strict_accuracy : float
        Area-weighted accuracy on all scored vertices.
    core_fraction : float
        Share of the scored area that is core.
    parts_present : int
        Parts (of the 15) present in the predicted labels.
    parts_missing : tuple of str
        Parts present in the ground truth but absent from the prediction.
    fused : bool
        Ground truth has non-adjacent subparts touching (fused limbs).
    per_part_strict : dict of str to float
        Strict accuracy (recall) per ground-truth part.
    """

    core_accuracy: float
    strict_accuracy: float
    core_fraction: float
    parts_present: int
    parts_missing: tuple
    fused: bool
    per_part_strict: dict

    def __repr__(self) -> str:
        miss = f", missing {', '.join(self.parts_missing)}" if self.parts_missing else ""
        return (f"<SegmentationScore core {self.core_accuracy:.2%}, strict {self.strict_accuracy:.2%}, "
                f"{self.parts_present}/15 parts{miss}{', fused limbs' if self.fused else ''}>")


def ground_truth_boundary_points(vertices, faces, labels, *, topology: MeshTopology | None = None) -> np.ndarray:
    """Midpoints of mesh edges whose ends carry different non-zero ground-truth labels, ``(k, 3)``."""
    v, f = validate_mesh(vertices, faces)
    topo = topology or mesh_topology(v, f)
    e = topo.edges
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    m = (la != lb) & (la != UNASSIGNED) & (lb != UNASSIGNED)
    return 0.5 * (v[e[m, 0]] + v[e[m, 1]])


def has_fused_limbs(faces, labels, *, topology: MeshTopology | None = None, vertices=None,
                    min_contact_edges: int = 3) -> bool:
    """Whether ground-truth subparts not joined in the kinematic tree share mesh edges.

    The crotch (left upper leg against right upper leg) does not count: it
    touches in nearly every visual hull of a standing body.
    """
    from meshlab_filters.model.body_model import PART_IDS

    if topology is None:
        topology = mesh_topology(vertices, faces)
    e = topology.edges
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    sa, sb = SUBPART_OF_PART_ID[la], SUBPART_OF_PART_ID[lb]
    crotch = np.isin(la, [PART_IDS["l_upper_leg"], PART_IDS["r_upper_leg"]]) & \
        np.isin(lb, [PART_IDS["l_upper_leg"], PART_IDS["r_upper_leg"]])
    m = (sa > 0) & (sb > 0) & ~crotch
    return int((~SUBPART_ADJACENCY[sa[m], sb[m]]).sum()) >= min_contact_edges


def score_segmentation(vertices, faces, labels, ground_truth, ground_truth_skeleton: Skeleton, *,
                       core_margin: float = 0.02, topology: MeshTopology | None = None) -> SegmentationScore:
    """Core and strict accuracy of ``labels`` against ``ground_truth`` (area-weighted).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    labels : (n,) array_like of int
        Predicted part ids.
    ground_truth : (n,) array_like of int
        True part ids (0 = phantom volume, excluded).
    ground_truth_skeleton : Skeleton
        Gives the body height for the core margin.
    core_margin : float
        Core = farther than this fraction of body height from a true boundary.

    Returns
    -------
    SegmentationScore
    """
    v, f = validate_mesh(vertices, faces)
    lab = np.asarray(validate_per_vertex(labels, len(v), what="labels"), np.int64)
    gt = np.asarray(validate_per_vertex(ground_truth, len(v), what="ground-truth labels"), np.int64)
    topo = topology or mesh_topology(v, f)
    w = topo.vertex_areas
    scored = gt != UNASSIGNED
    correct = (lab == gt) & scored
    strict = float(w[correct].sum() / max(w[scored].sum(), 1e-300))
    bpts = ground_truth_boundary_points(v, f, gt, topology=topo)
    margin = core_margin * ground_truth_skeleton.height()
    if len(bpts):
        dist, _ = cKDTree(bpts).query(v, distance_upper_bound=margin)
        core = scored & (dist > margin)
    else:
        core = scored
    core_acc = float(w[correct & core].sum() / max(w[core].sum(), 1e-300))
    present = np.unique(lab[lab > 0])
    gt_parts = np.unique(gt[gt > 0])
    missing = tuple(PART_NAMES[p - 1] for p in gt_parts if p not in present)
    per_part = {}
    for p in gt_parts:
        m = gt == p
        per_part[PART_NAMES[p - 1]] = float(w[m & correct].sum() / w[m].sum())
    return SegmentationScore(core_acc, strict, float(w[core].sum() / max(w[scored].sum(), 1e-300)), int(len(present)),
                             missing, has_fused_limbs(f, gt, topology=topo), per_part)


@dataclass(frozen=True)
class JointError:
    """Joint error of one skeleton against ground truth, as fractions of body height."""

    per_joint: np.ndarray
    height: float

    @property
    def mean(self) -> float:
        return float(self.per_joint.mean())

    @property
    def max(self) -> float:
        return float(self.per_joint.max())

    def __repr__(self) -> str:
        return f"<JointError mean {self.mean:.2%}, max {self.max:.2%} of height {self.height:.4g}>"


def joint_error(skeleton: Skeleton, ground_truth: Skeleton) -> JointError:
    """Per-joint distance between ``skeleton`` and ``ground_truth`` over the true body height."""
    h = ground_truth.height()
    return JointError(np.linalg.norm(skeleton.joints - ground_truth.joints, axis=1) / h, h)


def area_ratio_variation(area_ratios) -> float:
    """Coefficient of variation (std / mean) of a part's area ratio over a sequence."""
    a = np.asarray(area_ratios, np.float64)
    return float(a.std() / a.mean()) if a.mean() > 0 else float("inf")


__all__ = ["SegmentationScore", "score_segmentation", "ground_truth_boundary_points", "has_fused_limbs",
           "JointError", "joint_error", "area_ratio_variation"]
