"""meshlab_filters: structure and motion from Time-Varying Meshes as pymeshlab filters.

Importing the package makes every custom filter a method of
:class:`pymeshlab.MeshSet` (unless the environment variable
``MESHLAB_FILTERS_NO_PYMESHLAB`` is set, as inside the MeshLab GUI process where
pymeshlab must not be imported). The algorithm modules work on numpy arrays only.
"""
from __future__ import annotations

import logging
import os

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

#: Names read from a submodule on first access (``meshlab_filters.load_run(OUT)``), so that
#: ``import meshlab_filters`` imports no more than it needs.
_LAZY = {"load_run": "run_data", "Run": "run_data", "Frame": "run_data"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

if not os.environ.get("MESHLAB_FILTERS_NO_PYMESHLAB"):
    from .registry import (filter_list, print_filter_list, print_filter_parameter_list,  # noqa: F401
                           install_filters)
    from .mlx import run_preset, save_filter_script, read_preset, write_preset  # noqa: F401

    install_filters()
