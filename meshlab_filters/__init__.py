"""meshlab_filters: structure and motion from Time-Varying Meshes, with custom pymeshlab filters.

The package is layered; a module's folder says what it may touch:

================== ======================================================== ======================================
folder             what (thesis sections)                                   may touch
================== ======================================================== ======================================
``model/``         body model, skeleton, mesh data, geometry, validation    arrays only
``skeleton/``      initialise 4.1, realign 4.3, fused limbs 4.3.1, predict  arrays only
``segmentation/``  skeleton-based segmentation 4.2 and its kernels          arrays only
``tracking/``      per-frame recursion of 4.2-4.3 (Fig. 4.9)                arrays only
``registration/``  curvature features 6.1, ICP 6.2, temporal 6.3            arrays only
``preprocessing/`` frame checks, decimation                                 arrays only
``io/``            run folder, BVH, MeshLab projects, report, previews      files; meshes through meshlab/, lazily
``meshlab/``       adapter, array document, registry, MLX, plugin, filters/ the only folder importing pymeshlab
``pipeline/``      folder runs, presets on sequences, batch, demo           everything but cli/
``cli/``           the ``meshlab-filters`` command, a module a command      everything
``synthetic/``     sequences with exact ground truth                        arrays; PLY files through meshlab/
================== ======================================================== ======================================

"arrays only" means: numpy, scipy and the other array folders (and
:mod:`meshlab_filters.io.atomic` to write a file atomically), never pymeshlab;
``tests/test_pymeshlab_fence.py`` imports every module outside ``meshlab/``
with pymeshlab blocked.

Importing the package is cheap and never imports pymeshlab. When pymeshlab is
imported (before or after), every custom filter becomes a method of
:class:`pymeshlab.MeshSet` (:mod:`meshlab_filters.meshlab.pymeshlab_hook`),
so the one-liner stays one line::

    import meshlab_filters, pymeshlab
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh("frame.ply")
    ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file="frame.json")

Set the environment variable ``MESHLAB_FILTERS_NO_PYMESHLAB`` to turn the
MeshSet methods off (as inside the MeshLab GUI process, where pymeshlab must not
be imported). The names below are read from their submodules on first use.
"""
from __future__ import annotations

import importlib
import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

#: public name -> module it is read from on first access (``meshlab_filters.load_run(OUT)``), so that
#: ``import meshlab_filters`` imports no more than it needs.
_LAZY = {
    "load_run": "meshlab_filters.io.run_data", "Run": "meshlab_filters.io.run_data",
    "Frame": "meshlab_filters.io.run_data",
    "filter_list": "meshlab_filters.meshlab.registry", "print_filter_list": "meshlab_filters.meshlab.registry",
    "print_filter_parameter_list": "meshlab_filters.meshlab.registry",
    "install_filters": "meshlab_filters.meshlab.registry",
    "run_preset": "meshlab_filters.meshlab.mlx", "save_filter_script": "meshlab_filters.meshlab.mlx",
    "read_preset": "meshlab_filters.meshlab.mlx", "write_preset": "meshlab_filters.meshlab.mlx",
}
_SUBPACKAGES = ("cli", "io", "meshlab", "model", "pipeline", "preprocessing", "registration", "segmentation",
                "skeleton", "synthetic", "tracking")

__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_SUBPACKAGES))


from meshlab_filters.meshlab.pymeshlab_hook import install_when_pymeshlab_is_imported  # noqa: E402

install_when_pymeshlab_is_imported()
del install_when_pymeshlab_is_imported
