"""The public API is written down: ``__all__`` of every subpackage, read lazily from its modules."""
from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys
import types

import pytest

import meshlab_filters

SUBPACKAGES = sorted(info.name for info in pkgutil.iter_modules(meshlab_filters.__path__) if info.ispkg)
#: subpackages that import their names at once (a public function named like its module, cheap to import)
EAGER = {"cli", "synthetic"}


def test_the_subpackages_are_the_folders_of_the_architecture():
    assert SUBPACKAGES == ["cli", "io", "meshlab", "model", "pipeline", "preprocessing", "registration",
                           "segmentation", "skeleton", "synthetic", "tracking"]


@pytest.mark.parametrize("name", SUBPACKAGES)
def test_every_name_in_all_resolves(name):
    package = importlib.import_module(f"meshlab_filters.{name}")
    assert package.__doc__ and len(package.__doc__.splitlines()) > 3, "a docstring saying what the folder holds"
    assert package.__all__ and len(set(package.__all__)) == len(package.__all__)
    submodules = {info.name for info in pkgutil.iter_modules(package.__path__)}
    for public in package.__all__:
        value = getattr(package, public)
        assert not public.startswith("_"), public
        if public in submodules and name not in EAGER:  # a function named like its module: the module
            assert value is sys.modules[f"{package.__name__}.{public}"], public
            continue
        assert not isinstance(value, types.ModuleType), f"{name}.{public} is a module"
        home = sys.modules[value.__module__] if hasattr(value, "__module__") and value.__module__ in sys.modules \
            else None
        declared = getattr(home, "__all__", None) if home is not None else None
        if declared is not None and home.__name__.startswith(package.__name__ + "."):
            assert public in declared, f"{public} is exported by {name} but not in {home.__name__}.__all__"
    assert set(dir(package)) >= set(package.__all__)


def test_the_top_level_names_resolve():
    for public in meshlab_filters.__all__:
        assert getattr(meshlab_filters, public) is not None, public
    for name in SUBPACKAGES:
        assert getattr(meshlab_filters, name) is importlib.import_module(f"meshlab_filters.{name}")
    with pytest.raises(AttributeError, match="no attribute 'bogus'"):
        meshlab_filters.bogus  # noqa: B018


def test_importing_a_subpackage_imports_none_of_its_modules():
    code = ("import importlib, json, sys\n"
            "import meshlab_filters\n"
            "out = {}\n"
            f"for name in {sorted(set(SUBPACKAGES) - EAGER)!r}:\n"
            "    before = set(sys.modules)\n"
            "    importlib.import_module('meshlab_filters.' + name)\n"
            "    out[name] = sorted(m for m in set(sys.modules) - before if m.startswith('meshlab_filters.'))\n"
            "print(json.dumps(out))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, modules in loaded.items():
        assert modules in ([f"meshlab_filters.{name}"], []), (name, modules)
