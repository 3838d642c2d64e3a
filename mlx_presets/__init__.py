"""MeshLab filter-script presets shipped with meshlab_filters (installed as ``meshlab_filters.presets``)."""
