"""Skeleton-based segmentation into the 15 body parts (thesis 4.2), and its evaluation.

- :mod:`~.segment_by_skeleton`: inward-ray distances to the bones, hierarchical
  labelling (6 subparts, then parts), largest-patch filtering, fused limbs; the
  function is ``segment_by_skeleton.segment_by_skeleton`` (the name here is the
  module, see :mod:`meshlab_filters._lazy`);
- :mod:`~.options`: :class:`SegmentationOptions`, its knobs and their defaults;
- :mod:`~._kernels`: the vectorised kernels behind it (private);
- :mod:`~.evaluate_segmentation`: scores against ground truth.

Arrays only: :mod:`meshlab_filters.model`, never pymeshlab. The names below are
read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "segment_by_skeleton": "segment_by_skeleton",
    "SegmentationOptions": "options",
    **dict.fromkeys(["SegmentationResult", "nearest_bone_labels", "part_colors"], "segment_by_skeleton"),
    **dict.fromkeys(["score_segmentation", "SegmentationScore", "joint_error", "JointError",
                     "area_ratio_variation"], "evaluate_segmentation"),
})
