"""Part-wise registration of a tracked sequence (thesis chapter 6).

- :mod:`~.curvature_features`: the surface curvature feature (6.1) and the
  selection of feature vertices;
- :mod:`~.icp`: normal-weighted ICP (6.2), :class:`ICPCriteria`,
  :class:`RegistrationResult`;
- :mod:`~.register_parts_over_time`: multi-temporal registration of each part
  (6.3); the function is ``register_parts_over_time.register_parts_over_time``
  (the name here is the module);
- :mod:`~.kinematic_rotations`: every part's rotation from the joints alone
  (torso frames from joint triads, swing from the bones, twist inherited down
  the kinematic chain), the baseline registration is measured against (the
  function is ``kinematic_rotations.kinematic_rotations``);
- :mod:`~.twist_fusion`: how well a part's features constrain its twist about
  the bone, and the fusion of pairwise twists with the chain over time (the
  default method of ``register_parts_over_time``, issue 17);
- :mod:`~.options`: :class:`TemporalRegistrationOptions` (it holds an
  :class:`ICPCriteria`).

Arrays only: :mod:`meshlab_filters.model`, never pymeshlab; the folder run is
:mod:`meshlab_filters.pipeline.register_folder`. The names below are read from
their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["compute_curvature_features", "surface_curvature_feature", "select_features",
                     "FeatureSelection"], "curvature_features"),
    **dict.fromkeys(["ICPCriteria", "RegistrationResult", "register_icp", "register_twist", "make_transform",
                     "apply_transform"], "icp"),
    "register_parts_over_time": "register_parts_over_time",
    **dict.fromkeys(["TemporalRegistration", "temporal_weights"], "register_parts_over_time"),
    **dict.fromkeys(["TemporalRegistrationOptions", "METHODS"], "options"),
    **dict.fromkeys(["twist_conditioning", "signed_twist_angle", "fuse_twists", "TwistFusion"], "twist_fusion"),
    **dict.fromkeys(["kinematic_rotations", "torso_frames", "frame_from_axes", "TORSO_TRIADS", "TWIST_INHERITED",
                     "twist_inherited"], "kinematic_rotations"),
})
