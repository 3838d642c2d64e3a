"""Install the custom filters as :class:`pymeshlab.MeshSet` methods when pymeshlab is imported.

``import meshlab_filters`` must stay cheap and must not load pymeshlab (the
MeshLab GUI plugin runs without it, and the array code never needs it), yet a
pymeshlab user's one-liner stays one line::

    import meshlab_filters, pymeshlab
    ms = pymeshlab.MeshSet()
    ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file="f.json")

:func:`install_when_pymeshlab_is_imported` (called by ``meshlab_filters/__init__.py``)
does this: if pymeshlab is imported already, it installs the filters at once;
otherwise it puts a small finder first on :data:`sys.meta_path` that, when
pymeshlab is imported, lets pymeshlab's own loader run and then calls
:func:`meshlab_filters.meshlab.registry.install_filters`. The finder removes
itself after that one import (or when the filters were installed another way),
and gives pymeshlab its own loader back, so nothing of it stays in pymeshlab's
module.

The environment variable ``MESHLAB_FILTERS_NO_PYMESHLAB`` turns all this off
(as inside MeshLab's process, where pymeshlab must never be imported).

This module never imports pymeshlab.
"""
from __future__ import annotations

import importlib.abc
import os
import sys
import threading

#: environment variable that turns the MeshSet methods off (MeshLab's process)
NO_PYMESHLAB = "MESHLAB_FILTERS_NO_PYMESHLAB"


def _install() -> None:
    from meshlab_filters.meshlab.registry import install_filters

    install_filters()


class _InstallAfterLoad(importlib.abc.Loader):
    """pymeshlab's loader, then :func:`_install` (the original loader is put back on the module)."""

    def __init__(self, loader, finder: "_PymeshlabFinder"):
        self._loader = loader
        self._finder = finder

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        spec = getattr(module, "__spec__", None)
        try:
            self._loader.exec_module(module)
        finally:
            if spec is not None and spec.loader is self:
                spec.loader = self._loader
            if getattr(module, "__loader__", None) is self:
                module.__loader__ = self._loader
            self._finder.remove()
        _install()


class _PymeshlabFinder(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps the loader another finder gives for ``pymeshlab``."""

    def __init__(self):
        self._busy = threading.local()

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "pymeshlab" or getattr(self._busy, "on", False):
            return None
        self._busy.on = True
        try:
            spec = None
            for finder in list(sys.meta_path):
                if finder is self or not hasattr(finder, "find_spec"):
                    continue
                spec = finder.find_spec(fullname, path, target)
                if spec is not None:
                    break
        finally:
            self._busy.on = False
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        spec.loader = _InstallAfterLoad(spec.loader, self)
        return spec

    def remove(self) -> None:
        try:
            sys.meta_path.remove(self)
        except ValueError:
            pass


_finder: _PymeshlabFinder | None = None


def install_when_pymeshlab_is_imported() -> None:
    """Make the custom filters MeshSet methods now (pymeshlab imported) or when pymeshlab is imported.

    Does nothing when ``MESHLAB_FILTERS_NO_PYMESHLAB`` is set, and nothing the
    second time.
    """
    global _finder
    if os.environ.get(NO_PYMESHLAB):
        return
    if "pymeshlab" in sys.modules:
        _install()
        return
    if _finder is None:
        _finder = _PymeshlabFinder()
        sys.meta_path.insert(0, _finder)


def waiting() -> bool:
    """Whether the finder still waits for pymeshlab's import."""
    return _finder is not None and _finder in sys.meta_path
