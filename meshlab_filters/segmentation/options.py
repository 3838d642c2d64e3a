"""The knobs of the skeleton-based segmentation (thesis 4.2): :class:`SegmentationOptions`.

Kept apart from :mod:`meshlab_filters.segmentation.segment_by_skeleton` (which
re-exports it) so that the command line can declare its options without
importing the algorithm and scipy.
"""
from __future__ import annotations

from dataclasses import dataclass

from meshlab_filters.options import Options, check_bool, check_int, check_number

__all__ = ["SegmentationOptions"]


@dataclass(frozen=True, repr=False)
class SegmentationOptions(Options):
    """How :func:`~meshlab_filters.segmentation.segment_by_skeleton.segment_by_skeleton` labels a frame (4.2).

    The switches of each step of the thesis's segmentation, and its thresholds.

    Parameters
    ----------
    inward_rays : bool
        Ignore bones on the outer side of a vertex normal (4.2.1).
    inward_cosine : float
        Only bones within the inward cone of this cosine count, in [-1, 1] (0 =
        the thesis's half-space; see
        :func:`~meshlab_filters.segmentation.segment_by_skeleton.vertex_bone_distances`).
        A narrow cone keeps a limb lying against the torso from claiming the torso's surface.
    hierarchy : bool
        Label into the 6 subparts first, then decompose each (4.2.2).
    filtering : bool
        Keep the largest patch per label and relabel the rest from neighbours (4.2.2).
    intersections : bool
        Detect fused subparts and decompose them together (4.2.3).
    min_contact_edges : int
        Mesh edges between two non-adjacent subparts needed to call them fused.
    min_patch_ratio : float
        Filtering keeps, besides a label's largest patch, patches at least this
        fraction of it, in (0, 1] (1.0 = the thesis's rule; see
        :func:`~meshlab_filters.segmentation.segment_by_skeleton.keep_largest_patches`).
    keep_every_part : bool
        A part left without any vertex gets the surface nearest its bone, so that
        no segment is lost (:func:`~meshlab_filters.segmentation.segment_by_skeleton.restore_lost_parts`).

    Examples
    --------
    >>> SegmentationOptions(inward_rays=False)
    SegmentationOptions(inward_rays=False)
    """

    inward_rays: bool = True
    inward_cosine: float = 0.65
    hierarchy: bool = True
    filtering: bool = True
    intersections: bool = True
    min_contact_edges: int = 3
    min_patch_ratio: float = 0.2
    keep_every_part: bool = True

    def __post_init__(self):
        for name in ("inward_rays", "hierarchy", "filtering", "intersections", "keep_every_part"):
            object.__setattr__(self, name, check_bool(self, name, getattr(self, name)))
        object.__setattr__(self, "inward_cosine", check_number(self, "inward_cosine", self.inward_cosine, -1.0, 1.0))
        object.__setattr__(self, "min_contact_edges", check_int(self, "min_contact_edges", self.min_contact_edges, 1))
        object.__setattr__(self, "min_patch_ratio",
                           check_number(self, "min_patch_ratio", self.min_patch_ratio, 0.0, 1.0, include_low=False))
