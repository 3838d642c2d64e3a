"""The registry: turns core functions into :class:`pymeshlab.MeshSet` filters.

A filter is declared once, with :func:`custom_filter`, by a thin wrapper that
reads arrays out of the MeshSet (:mod:`meshlab_filters.meshlab.adapter`), calls
a core function, and writes the results back (the wrappers are the modules of
:mod:`meshlab_filters.meshlab.filters`). :func:`install_filters` (run when
``meshlab_filters`` and pymeshlab are both imported, see
:mod:`~meshlab_filters.meshlab.pymeshlab_hook`) makes every declared filter a
method of ``pymeshlab.MeshSet`` named in pymeshlab's grammar
(``compute_<what>_by_<how>_per_vertex``, ``apply_``, ``meshing_``,
``generate_``, ``get_``), refusing any name that collides with a built-in.

Parameters are typed like MeshLab's own (bool, int, float, str, enum, file
paths, colour, mesh layer, and a distance given either absolutely or as a
percentage of the bounding-box diagonal, as pymeshlab's ``PureValue`` and
``PercentageValue``). A wrong name or type raises the same kind of error
pymeshlab gives. Every application is recorded, in order beside pymeshlab's
own record of built-in filters (one :class:`MeshSetRecord` per MeshSet), so
:func:`meshlab_filters.save_filter_script` can write a preset that replays the
whole chain.

A renamed filter keeps its old name as a deprecated alias (as pymeshlab did in
2022.2): :func:`deprecated_alias` maps the old name to the new one; calling it
warns with a :class:`DeprecationWarning` naming the new name. Display names
(the names MLX presets use) do not change with a rename.

This module imports pymeshlab only in :func:`install_filters`.
"""
from __future__ import annotations

import importlib
import logging
import numbers
import os
import pkgutil
import re
import tempfile
import threading
import warnings
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable

from meshlab_filters.errors import FilterParameterError, InvalidParameterError

log = logging.getLogger(__name__)

PARAM_TYPES = ("bool", "int", "float", "str", "enum", "file_open", "file_save", "color", "mesh", "distance")
_NAME_GRAMMAR = re.compile(r"^(compute|apply|meshing|generate|get)_[a-z0-9]+(_[a-z0-9]+)*$")


@dataclass(frozen=True)
class Param:
    """One typed parameter of a custom filter.

    Parameters
    ----------
    name : str
        Python keyword name, spelled out in full (``max_distance``).
    type : str
        One of :data:`PARAM_TYPES`.
    default : object
        Default value. For ``"distance"``: ``("percentage", p)`` (p % of the
        bounding-box diagonal of the current mesh) or ``("absolute", d)``.
        For ``"color"``: ``(r, g, b, a)`` in 0..255. For ``"mesh"``: ``None``
        means the current mesh.
    description : str
        One line, shown by :func:`print_filter_parameter_list` and as MLX
        tooltip.
    choices : tuple of str
        For ``"enum"``.
    display_name : str, optional
        Short label (MLX ``description`` attribute); defaults to the name.
    """

    name: str
    type: str
    default: Any
    description: str = ""
    choices: tuple = ()
    display_name: str | None = None

    def __post_init__(self):
        if self.type not in PARAM_TYPES:
            raise ValueError(f"parameter {self.name!r}: expected a type in {PARAM_TYPES}, got {self.type!r}")
        if self.type == "enum" and self.default not in self.choices:
            raise ValueError(f"parameter {self.name!r}: default {self.default!r} is not one of {self.choices}")
        object.__setattr__(self, "choices", tuple(self.choices))

    @property
    def label(self) -> str:
        return self.display_name or self.name.replace("_", " ").capitalize()


@dataclass(frozen=True)
class FilterSpec:
    """A declared custom filter (see :func:`custom_filter`)."""

    name: str
    display_name: str
    category: str
    description: str
    reference: str
    params: tuple[Param, ...]
    function: Callable = field(repr=False, compare=False)

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise FilterParameterError(f"Parameter {name} not found for filter {self.name}. Please check the documentation.")

    def __repr__(self) -> str:
        return f"<FilterSpec {self.name} ({self.display_name!r}), {len(self.params)} parameters>"


_REGISTRY: dict[str, FilterSpec] = {}
_BY_DISPLAY: dict[str, FilterSpec] = {}
#: deprecated filter name -> current name (see :func:`deprecated_alias`)
_ALIASES: dict[str, str] = {}


def custom_filter(name: str, *, display_name: str, category: str, description: str,
                  reference: str = "", params=()):
    """Declare a custom filter; decorate its wrapper ``function(ms, **params)``.

    The wrapper receives the MeshSet and every parameter already type-checked,
    defaults filled in, distances converted to mesh units, enums as their
    string, colours as ``(r, g, b, a)`` ints and mesh parameters as layer ids.
    It returns a dict of results or None.
    """
    if not _NAME_GRAMMAR.match(name):
        raise ValueError(f"filter name {name!r} does not follow pymeshlab's grammar "
                         "(compute_/apply_/meshing_/generate_/get_ + lowercase words)")
    if name in _REGISTRY:
        raise ValueError(f"filter {name!r} is declared twice")
    if display_name in _BY_DISPLAY:
        raise ValueError(f"display name {display_name!r} is used by {_BY_DISPLAY[display_name].name} already")

    def deco(function):
        spec = FilterSpec(name, display_name, category, description, reference, tuple(params), function)
        _REGISTRY[name] = spec
        _BY_DISPLAY[display_name] = spec
        return function

    return deco


def deprecated_alias(old: str, new: str) -> None:
    """Keep ``old`` as a deprecated name of the filter ``new`` (declared with :func:`custom_filter`).

    ``ms.<old>(...)`` and :func:`apply_custom_filter` with ``old`` still work,
    warn with a :class:`DeprecationWarning` naming ``new``, and record the step
    under ``new``. :func:`filter_list` lists only current names.
    """
    if not _NAME_GRAMMAR.match(old):
        raise ValueError(f"deprecated filter name {old!r} does not follow pymeshlab's grammar")
    if old in _REGISTRY or old in _ALIASES:
        raise ValueError(f"filter {old!r} is declared twice")
    _ALIASES[old] = new


def _current_name(name: str) -> str:
    """``name``, or the current name of a deprecated one (with a :class:`DeprecationWarning`)."""
    new = _ALIASES.get(name)
    if new is None:
        return name
    warnings.warn(f"filter {name} is deprecated: it is now called {new}", DeprecationWarning, stacklevel=4)
    return new


_FILTERS_PACKAGE = "meshlab_filters.meshlab.filters"
_loaded = False


def _load_filter_modules() -> None:
    """Import every module of :mod:`meshlab_filters.meshlab.filters` (they declare the filters)."""
    global _loaded
    if _loaded:
        return
    package = importlib.import_module(_FILTERS_PACKAGE)
    for info in pkgutil.iter_modules(package.__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{_FILTERS_PACKAGE}.{info.name}")
    _loaded = True


def get_filter(name: str) -> FilterSpec:
    """The :class:`FilterSpec` of a custom filter, by Python name, deprecated name or display name."""
    _load_filter_modules()
    spec = _REGISTRY.get(name) or _BY_DISPLAY.get(name) or _REGISTRY.get(_ALIASES.get(name, ""))
    if spec is None:
        raise FilterParameterError(f"no custom filter named {name!r}; see meshlab_filters.filter_list()")
    return spec


def deprecated_names() -> dict[str, str]:
    """Deprecated filter names and the names they now have."""
    _load_filter_modules()
    return dict(_ALIASES)


def find_by_display_name(display_name: str) -> FilterSpec | None:
    _load_filter_modules()
    return _BY_DISPLAY.get(display_name)


def filter_list() -> list[str]:
    """Names of all custom filters (like :func:`pymeshlab.filter_list`)."""
    _load_filter_modules()
    return list(_REGISTRY)


def filter_specs() -> list[FilterSpec]:
    _load_filter_modules()
    return list(_REGISTRY.values())


def print_filter_list() -> None:
    """Print every custom filter with its display name (like pymeshlab's)."""
    for spec in filter_specs():
        print(f"{spec.name}  [{spec.display_name}]")


def _format_default(p: Param) -> str:
    if p.type == "distance":
        kind, v = p.default
        return f"{v}%" if kind == "percentage" else f"{v}"
    return repr(p.default)


def _pretty_type(p: Param) -> str:
    return {"distance": "PercentageValue | PureValue | float", "enum": "str", "file_open": "str", "file_save": "str",
            "color": "pymeshlab.Color | (r, g, b[, a])", "mesh": "int"}.get(p.type, p.type)


def print_filter_parameter_list(name: str) -> None:
    """Print the parameters of a custom filter with their defaults (like pymeshlab's)."""
    spec = get_filter(name)
    print(f"{spec.name} filter - list of parameter names:")
    for p in spec.params:
        extra = f" (one of {', '.join(p.choices)})" if p.choices else ""
        print(f"\t{p.name} : {_pretty_type(p)} = {_format_default(p)}{extra}  -- {p.description}")


# --------------------------------------------------------------------------
# parameter checking
def _type_error(spec: FilterSpec, p: Param, expected: str, value) -> FilterParameterError:
    return FilterParameterError(f"Parameter {p.name} of filter {spec.name}: expected {expected}, got {type(value).__name__} ({value!r:.60})")


def _diagonal(ms) -> float:
    if ms.mesh_number() == 0:
        return 0.0
    return float(ms.current_mesh().bounding_box().diagonal())


def check_value(spec: FilterSpec, p: Param, value, ms):
    """Convert and check one parameter value; returns ``(value_for_function, value_for_record)``.

    The record keeps how a distance was given (percentage or absolute).
    """
    import numpy as np

    t = p.type
    if t == "bool":
        if isinstance(value, (bool, np.bool_)):
            return bool(value), bool(value)
        raise _type_error(spec, p, "bool", value)
    if t == "int":
        if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
            return int(value), int(value)
        raise _type_error(spec, p, "int", value)
    if t == "float":
        if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
            v = float(value)
            if not np.isfinite(v):
                raise _type_error(spec, p, "a finite float", value)
            return v, v
        raise _type_error(spec, p, "float", value)
    if t == "str":
        if isinstance(value, str):
            return value, value
        raise _type_error(spec, p, "str", value)
    if t == "enum":
        if isinstance(value, str) and value in p.choices:
            return value, value
        if isinstance(value, numbers.Integral) and not isinstance(value, bool) and 0 <= value < len(p.choices):
            return p.choices[int(value)], p.choices[int(value)]
        raise FilterParameterError(f"Parameter {p.name} of filter {spec.name}: expected one of {list(p.choices)}, got {value!r}")
    if t in ("file_open", "file_save"):
        if isinstance(value, (str, os.PathLike)):
            return os.fspath(value), os.fspath(value)
        raise _type_error(spec, p, "str (a file path)", value)
    if t == "color":
        if hasattr(value, "to_array4"):
            value = tuple(int(x) for x in value.to_array4())
        if isinstance(value, (tuple, list)) and len(value) in (3, 4) and all(isinstance(x, numbers.Integral) and 0 <= x <= 255 for x in value):
            v = tuple(int(x) for x in value) + ((255,) if len(value) == 3 else ())
            return v, v
        raise _type_error(spec, p, "pymeshlab.Color or (r, g, b[, a]) in 0..255", value)
    if t == "mesh":
        if value is None:
            return ms.current_mesh_id(), None
        if isinstance(value, numbers.Integral) and not isinstance(value, bool):
            if not ms.mesh_id_exists(int(value)):
                raise FilterParameterError(f"Parameter {p.name} of filter {spec.name}: no mesh with id {value} in the MeshSet")
            return int(value), int(value)
        raise _type_error(spec, p, "int (a mesh id)", value)
    if t == "distance":
        if isinstance(value, tuple) and len(value) == 2 and value[0] in ("percentage", "absolute"):
            kind, v = value
        elif type(value).__name__ == "PercentageValue":
            kind, v = "percentage", float(value.value())
        elif type(value).__name__ == "PureValue":
            kind, v = "absolute", float(value.value())
        elif isinstance(value, numbers.Real) and not isinstance(value, bool):
            kind, v = "absolute", float(value)
        else:
            raise _type_error(spec, p, "PercentageValue, PureValue or float", value)
        if not np.isfinite(v) or v < 0:
            raise FilterParameterError(f"Parameter {p.name} of filter {spec.name}: expected a distance ≥ 0, got {v}")
        absolute = v / 100.0 * _diagonal(ms) if kind == "percentage" else v
        return absolute, (kind, v, absolute)
    raise AssertionError(t)


def resolve_parameters(spec: FilterSpec, kwargs: dict, ms) -> tuple[dict, dict]:
    """Fill defaults and check types; return ``(function_kwargs, record_kwargs)``."""
    known = {p.name for p in spec.params}
    for k in kwargs:
        if k not in known:
            raise FilterParameterError(f"Parameter {k} not found for filter {spec.name}. Please check the documentation.")
    values, record = {}, {}
    for p in spec.params:
        v = kwargs.get(p.name, p.default)
        values[p.name], record[p.name] = check_value(spec, p, v, ms)
    return values, record


# --------------------------------------------------------------------------
# recording beside pymeshlab's own filter script
@dataclass
class RecordedStep:
    """A custom filter application, placed after ``builtin_index`` built-in steps."""

    builtin_index: int
    name: str
    params: dict


@dataclass
class MeshSetRecord:
    """What this package remembers about one MeshSet, beside pymeshlab's own filter script.

    Attributes
    ----------
    steps : list of RecordedStep
        Custom filter applications, in order.
    annotations : dict
        Relative distances of built-in steps run from MLX presets,
        ``{built-in step index: {param: percentage}}`` (pymeshlab's record
        keeps only absolute values); see :func:`meshlab_filters.meshlab.mlx.run_preset`.
    """

    steps: list = field(default_factory=list)
    annotations: dict = field(default_factory=dict)


#: one record per MeshSet, dropped with it
_records: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_depth = threading.local()


def meshset_record(ms) -> MeshSetRecord:
    """The :class:`MeshSetRecord` of ``ms`` (created empty on first use, dropped with ``ms``)."""
    record = _records.get(ms)
    if record is None:
        record = _records[ms] = MeshSetRecord()
    return record


def builtin_script_length(ms) -> int:
    """How many built-in filters pymeshlab has recorded for ``ms`` so far."""
    from meshlab_filters.meshlab.adapter import kept_working_directory

    fd, path = tempfile.mkstemp(suffix=".mlx")
    os.close(fd)
    try:
        with kept_working_directory():
            ms.save_filter_script(path)
        with open(path, encoding="utf-8") as fh:
            return fh.read().count("<filter ")
    finally:
        os.unlink(path)


def recorded_steps(ms) -> list[RecordedStep]:
    """The custom filter applications recorded for ``ms``, in order."""
    return meshset_record(ms).steps


def clear_recorded_steps(ms) -> None:
    """Forget the custom filter applications recorded for ``ms``."""
    meshset_record(ms).steps.clear()


def apply_custom_filter(ms, name: str, **kwargs):
    """Apply a custom filter to ``ms`` (what ``ms.<name>(**kwargs)`` calls).

    Returns
    -------
    dict or None
        The filter's results; None when it has none (like pymeshlab).
    """
    spec = get_filter(_current_name(name))
    values, record = resolve_parameters(spec, kwargs, ms)
    depth = getattr(_depth, "n", 0)
    top = depth == 0
    index = builtin_script_length(ms) if top else None
    _depth.n = depth + 1
    try:
        result = spec.function(ms, **values)
    except FilterParameterError:
        raise
    except InvalidParameterError as exc:  # a core option out of range: the filter layer's error, as before
        raise FilterParameterError(f"{spec.name}: {exc}") from exc
    finally:
        _depth.n = depth
    if top:  # nested custom calls are part of their caller's step
        recorded_steps(ms).append(RecordedStep(index, spec.name, record))
    log.debug("applied %s(%s)", spec.name, values)
    return result if result else None


def _bind(name: str):
    def filter_function(self, **kwargs):
        return apply_custom_filter(self, name, **kwargs)

    spec = _REGISTRY[_ALIASES.get(name, name)]
    filter_function.__name__ = name
    filter_function.__qualname__ = f"MeshSet.{name}"
    if name in _ALIASES:
        filter_function.__doc__ = f"Deprecated name of :meth:`MeshSet.{spec.name}` (it warns).\n\n{spec.description}"
        return filter_function
    lines = [spec.description, "", f"MeshLab name: {spec.display_name!r}.", "", "Parameters", "----------"]
    for p in spec.params:
        lines += [f"{p.name} : {_pretty_type(p)}, default {_format_default(p)}", f"    {p.description}"]
    if spec.reference:
        lines += ["", "References", "----------", f".. [1] {spec.reference}"]
    filter_function.__doc__ = "\n".join(lines)
    return filter_function


_installed = False


def install_filters() -> None:
    """Make every declared custom filter a method of :class:`pymeshlab.MeshSet`.

    Raises
    ------
    RuntimeError
        A custom filter's name collides with a built-in pymeshlab filter.
    """
    global _installed
    import pymeshlab

    _load_filter_modules()
    names = list(_REGISTRY) + [old for old, new in _ALIASES.items() if new in _REGISTRY]
    builtins = set(pymeshlab.filter_list())
    for name in names:
        if name in builtins:
            raise RuntimeError(f"custom filter {name!r} collides with pymeshlab's built-in filter of the same name")
        existing = getattr(pymeshlab.MeshSet, name, None)
        if existing is not None and getattr(existing, "__qualname__", "") != f"MeshSet.{name}":
            raise RuntimeError(f"custom filter {name!r} collides with MeshSet.{name}")
    for name in names:
        setattr(pymeshlab.MeshSet, name, _bind(name))
    _installed = True
