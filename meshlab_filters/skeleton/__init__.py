"""The kinematic skeleton of a frame: initialise, realign, re-extract fused limbs, predict.

- :mod:`~.initialise_from_geodesic_bands`: automatic initialisation from one
  well-defined frame (thesis 4.1, after Tadano et al. 2007);
- :mod:`~.realign_to_segmentation`: realign a skeleton to a segmentation (4.3);
- :mod:`~.extract_fused_limb_skeletons`: re-extract the skeleton of limbs fused
  with other parts from geodesic bands (4.3.1);
- :mod:`~.predict_motion`: the next frame's starting pose from the previous ones;
- :mod:`~.options`: :class:`RealignmentOptions`, :class:`InitialisationOptions`.

Arrays only: :mod:`meshlab_filters.model` and :mod:`meshlab_filters.segmentation`,
never pymeshlab. The names below are read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["initialise_skeleton", "InitialisationResult", "EXTREMITY_NAMES"],
                    "initialise_from_geodesic_bands"),
    **dict.fromkeys(["realign_skeleton", "RealignmentResult", "RealignmentReference", "realignment_reference"],
                    "realign_to_segmentation"),
    **dict.fromkeys(["RealignmentOptions", "InitialisationOptions"], "options"),
    **dict.fromkeys(["fused_limb_skeletons", "FusedLimbSkeletons", "LimbPath", "LIMB_CHAINS"],
                    "extract_fused_limb_skeletons"),
    **dict.fromkeys(["predict_skeleton", "predict_joints", "PREDICTORS"], "predict_motion"),
})
