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

if not os.environ.get("MESHLAB_FILTERS_NO_PYMESHLAB"):
    from .registry import (filter_list, print_filter_list, print_filter_parameter_list,  # noqa: F401
                           install_filters)
    from .mlx import run_preset, save_filter_script, read_preset, write_preset  # noqa: F401

    install_filters()
