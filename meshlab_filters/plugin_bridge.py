"""The entry point of MeshLab bridge plugins built before the package had subpackages.

A plugin's C++ side imports its Python side by name; plugins built from this
source import :mod:`meshlab_filters.meshlab.plugin_bridge`, older builds (still
installed in MeshLab's plugin folder) import ``meshlab_filters.plugin_bridge``.
This name is that module itself, so both keep working; rebuild with
``meshlab-filters meshlab-plugin install`` and this file can go. Never imports
pymeshlab.
"""
import sys

from meshlab_filters.meshlab import plugin_bridge as _plugin_bridge

sys.modules[__name__] = _plugin_bridge
