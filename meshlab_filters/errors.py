"""Exceptions raised at the public boundaries of meshlab_filters.

Every message says what was expected and what was found, and names the file
(and line or joint) when there is one.
"""
from __future__ import annotations


class MeshlabFiltersError(Exception):
    """Base class of every error this package raises on purpose."""


class InvalidMeshError(MeshlabFiltersError, ValueError):
    """A mesh (arrays or file) is not usable: wrong shapes, NaN, no faces, ..."""


class InvalidSkeletonError(MeshlabFiltersError, ValueError):
    """A skeleton (JSON or arrays) breaks the contract."""


class PresetError(MeshlabFiltersError, ValueError):
    """A MeshLab filter script (MLX) cannot be read or run."""


class InvalidParameterError(MeshlabFiltersError, ValueError):
    """An option of an algorithm is out of its range or of the wrong kind (core functions, options classes)."""


class FilterParameterError(InvalidParameterError):
    """A custom filter was called with an unknown parameter or a wrong type (the MeshSet filter layer)."""


class SkeletonInitialisationError(MeshlabFiltersError, RuntimeError):
    """Automatic skeleton initialisation refused a frame (the reason is given)."""


class InvalidMotionError(MeshlabFiltersError, ValueError):
    """A motion-capture file (BVH), its joint mapping or the window asked of it is not usable."""
