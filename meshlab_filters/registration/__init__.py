"""Part-wise registration of a tracked sequence (thesis chapter 6).

- :mod:`~.curvature_features`: the surface curvature feature (6.1) and the
  selection of feature vertices;
- :mod:`~.icp`: normal-weighted ICP (6.2), :class:`ICPCriteria`,
  :class:`RegistrationResult`;
- :mod:`~.register_parts_over_time`: multi-temporal registration of each part
  (6.3); the function is ``register_parts_over_time.register_parts_over_time``
  (the name here is the module);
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
    "TemporalRegistrationOptions": "options",
})
