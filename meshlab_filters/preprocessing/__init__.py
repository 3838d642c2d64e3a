"""Frames before they are processed: checks and repairs, decimation.

- :mod:`~.check_frame`: refuse what cannot work, repair what can, say which
  (the function is ``check_frame.check_frame``; the name here is the module);
- :mod:`~.decimate_with_fast_simplification`: quadric decimation that carries
  per-vertex data along.

Arrays only: numpy, scipy and the array folders of the package, never
pymeshlab. The names below are read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "check_frame": "check_frame",
    **dict.fromkeys(["FrameCheck", "FrameRefused", "check_sequence", "check_skeleton_fits"], "check_frame"),
    **dict.fromkeys(["decimate_mesh", "DecimationResult"], "decimate_with_fast_simplification"),
})
