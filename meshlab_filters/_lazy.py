"""Public names of a package, read from its submodules on first use (PEP 562).

A subpackage's ``__init__.py`` lists its public API as ``{name: submodule}``
and calls :func:`lazy_exports`; importing the subpackage then imports none of
its submodules, and ``meshlab_filters.registration.ICPCriteria`` imports
``registration/icp.py`` when it is first used (as scikit-image's
``lazy_loader``, without the dependency).

A name that is also the name of a submodule (``track_frame`` in
``tracking/track_frame.py``) is the submodule, as Python's import system makes
it whatever the import order (``from meshlab_filters.tracking import
track_frame`` is the module; its function is ``track_frame.track_frame``).
"""
from __future__ import annotations

import importlib
import sys


def lazy_exports(package: str, exports: dict):
    """``(__getattr__, __dir__, __all__)`` of ``package`` whose public names live in its submodules.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : dict
        Public name -> submodule (relative to ``package``) that defines it; a
        name equal to its submodule's name is the submodule itself.

    Returns
    -------
    tuple
        A module ``__getattr__`` and ``__dir__`` for the package, and its
        ``__all__`` (the names, sorted).
    """
    exports = dict(exports)

    def __getattr__(name: str):
        submodule = exports.get(name)
        if submodule is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(f"{package}.{submodule}")
        value = module if name == submodule else getattr(module, name)
        setattr(sys.modules[package], name, value)  # read once
        return value

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__, sorted(exports)
