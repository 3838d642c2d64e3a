"""Markerless tracking of one frame: segmentation and realignment until they agree (thesis Fig. 4.9).

- :mod:`~.track_frame`: the per-frame recursion (4.2-4.3) and the
  :class:`SequenceTracker` that carries the skeleton from frame to frame; the
  function is ``track_frame.track_frame`` (the name here is the module);
- :mod:`~.confidence`: :func:`part_confidence`, per part a trust in [0, 1] from
  signals that need no ground truth;
- :mod:`~.find_limbs_from_extremities`, :mod:`~.reanchor_trunk`,
  :mod:`~.keep_limbs_inside`: the start of a frame checked against its surface
  (limbs found again from their extremities, the trunk put back on the body,
  the sides checked) and the tracked skeleton kept inside the body;
- :mod:`~.choose_initial_frame`: the best-defined frame of a sequence to
  initialise on (the function is ``choose_initial_frame.choose_initial_frame``);
- :mod:`~.options`: :class:`TrackingOptions` (it holds the segmentation and
  realignment options).

Arrays only: :mod:`meshlab_filters.model`, :mod:`~meshlab_filters.skeleton`
and :mod:`~meshlab_filters.segmentation`, never pymeshlab; the folder run is
:mod:`meshlab_filters.pipeline.track_folder`. The names below are read from
their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "track_frame": "track_frame",
    "choose_initial_frame": "choose_initial_frame",
    **dict.fromkeys(["InitialFrameChoice", "candidate_frames"], "choose_initial_frame"),
    "TrackingOptions": "options",
    **dict.fromkeys(["FrameTrackingResult", "SequenceTracker", "fused_extremities"], "track_frame"),
    **dict.fromkeys(["part_confidence", "PartConfidence", "ConfidenceOptions"], "confidence"),
})
