"""The C++ sources and CMake files of the MeshLab bridge plugin.

Installed as the package data ``meshlab_filters.meshlab_plugin_sources`` (so that
``pip install .`` or a wheel is enough to build the plugin);
:func:`meshlab_filters.meshlab.plugin_build.plugin_source_dir` finds them with
``importlib.resources``. Nothing here is Python code to import.
"""
