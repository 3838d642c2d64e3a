"""The custom MeshSet filters, one module per task, declared with :func:`~meshlab_filters.meshlab.registry.custom_filter`.

- :mod:`~.meshing`: fast quadric decimation;
- :mod:`~.registration`: curvature feature (thesis eq. 6.1), normal-weighted ICP (6.2);
- :mod:`~.segmentation`: segmentation (4.2), realignment (4.3), fused limbs
  (4.3.1), the tracking recursion (Fig. 4.9);
- :mod:`~.skeleton`: automatic initialisation (4.1), a skeleton file as a layer.

Thin wrappers: they read arrays out of the MeshSet (:mod:`~meshlab_filters.meshlab.adapter`),
call the array code and write the results back. The registry imports every
module here when a filter is first looked up (:func:`~meshlab_filters.meshlab.registry.filter_list`,
:func:`~meshlab_filters.meshlab.registry.install_filters`, ...); the library
itself never needs them.
"""
