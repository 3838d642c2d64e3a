"""The Python side of the MeshLab bridge plugin (``meshlab_plugin/``).

The C++ plugin embeds CPython inside MeshLab (the GUI, ``meshlabserver``) and
calls two functions of this module:

* :func:`describe_filters_json` once, when MeshLab loads the plugin: every
  filter of the registry with its display name (the MLX name and menu
  entry), description, MeshLab filter class and typed parameters, from which
  the plugin builds MeshLab's parameter lists;
* :func:`apply_from_meshlab` for each application: the layers of MeshLab's
  document arrive as raw little-endian buffers (``bytes``), are wrapped in an
  :class:`~meshlab_filters.meshlab.array_document.ArrayDocument`, the filter's
  wrapper runs on it unchanged, and what it changed goes back as buffers.

Nothing here imports pymeshlab (it must not be loaded in MeshLab's process);
set ``MESHLAB_FILTERS_NO_PYMESHLAB=1`` before importing ``meshlab_filters``
there. :func:`apply` is the same path for Python callers and tests.
"""
from __future__ import annotations

import json
import logging
import traceback

import numpy as np

from meshlab_filters.meshlab.array_document import ArrayDocument, ArrayMesh
from meshlab_filters.errors import MeshlabFiltersError

log = logging.getLogger(__name__)

BRIDGE_PROTOCOL = 1

# MeshLab's MeshFilterInterface::FilterClass bits (2020.09 and 2025.07 agree on these).
FILTER_CLASS_BITS = {
    "Generic": 0x00000, "Selection": 0x00001, "Cleaning": 0x00002, "Remeshing": 0x00004,
    "FaceColoring": 0x00008, "VertexColoring": 0x00010, "MeshColoring": 0x00020, "MeshCreation": 0x00040,
    "Smoothing": 0x00080, "Quality": 0x00100, "Layer": 0x00200, "RasterLayer": 0x00400, "Normal": 0x00800,
    "Sampling": 0x01000, "Texture": 0x02000, "RangeMap": 0x04000, "PointSet": 0x08000, "Measure": 0x10000,
    "Polygonal": 0x20000, "Camera": 0x40000,
}

# Registry category -> filter class, which decides the Filters submenu MeshLab
# shows a filter in (MeshLab's menu titles, 2020.09 and 2025.07 alike, except
# the aliases below). MeshLab refuses a plugin filter of class Generic.
_CATEGORY_CLASS = {
    "selection": "Selection",
    "cleaning and repairing": "Cleaning",
    "create new mesh layer": "MeshCreation",
    "remeshing, simplification and reconstruction": "Remeshing",
    "polygonal and quad mesh": "Polygonal",
    "color creation and processing": "VertexColoring",
    "smoothing, fairing and deformation": "Smoothing",
    "quality measure and computations": "Quality",
    "normals, curvatures and orientation": "Normal",
    "mesh layer": "Layer",
    "raster layer": "RasterLayer",
    "range map": "RangeMap",
    "point set": "PointSet",
    "sampling": "Sampling",
    "texture": "Texture",
    "camera": "Camera",
    # not a MeshLab menu: MeshLab 2025.07 files its own "ICP Between Meshes" and
    # "Global Align Meshes" (filter_icp) under Remeshing, so alignment goes there too
    "alignment and registration": "Remeshing",
}

#: The Filters submenu MeshLab 2020.09 (and 2025.07) shows each class in (``mainwindow_Init.cpp``).
MESHLAB_MENU = {
    "Selection": "Selection", "Cleaning": "Cleaning and Repairing", "MeshCreation": "Create New Mesh Layer",
    "Remeshing": "Remeshing, Simplification and Reconstruction", "Polygonal": "Polygonal and Quad Mesh",
    "FaceColoring": "Color Creation and Processing", "VertexColoring": "Color Creation and Processing",
    "MeshColoring": "Color Creation and Processing", "Smoothing": "Smoothing, Fairing and Deformation",
    "Quality": "Quality Measure and Computations", "Measure": "Quality Measure and Computations",
    "Normal": "Normals, Curvatures and Orientation", "Layer": "Mesh Layer", "RasterLayer": "Raster Layer",
    "RangeMap": "Range Map", "PointSet": "Point Set", "Sampling": "Sampling", "Texture": "Texture",
    "Camera": "Camera",
}
_warned_categories: set = set()


def meshlab_filter_class(category: str) -> str:
    """The MeshLab ``FilterClass`` name for a registry category (never ``Generic``).

    A category MeshLab has no menu for falls back to ``Quality`` with a warning.
    """
    key = category.strip().lower()
    if key not in _CATEGORY_CLASS:
        if key not in _warned_categories:
            _warned_categories.add(key)
            log.warning("filter category %r is not one of MeshLab's Filters menus: shown under %r", category,
                        MESHLAB_MENU["Quality"])
        return "Quality"
    return _CATEGORY_CLASS[key]


def meshlab_menu(category: str) -> str:
    """The title of the Filters submenu in which MeshLab shows a filter of this registry category."""
    return MESHLAB_MENU[meshlab_filter_class(category)]


def _param_description(p) -> dict:
    d = {"name": p.name, "type": p.type, "label": p.label, "description": p.description}
    if p.type == "distance":
        kind, v = p.default
        d["default"] = {"kind": kind, "value": float(v)}
    elif p.type == "color":
        c = tuple(int(x) for x in p.default)
        d["default"] = list(c) + ([255] if len(c) == 3 else [])
    elif p.type == "enum":
        d["default"] = list(p.choices).index(p.default)
        d["choices"] = list(p.choices)
    elif p.type == "mesh":
        d["default"] = -1 if p.default is None else int(p.default)
    elif p.type == "float":
        d["default"] = float(p.default)
    else:
        d["default"] = p.default
    return d


def describe_filters() -> list[dict]:
    """Every registry filter as a plain dict, for the plugin.

    Returns
    -------
    list of dict
        Keys ``name`` (pymeshlab grammar), ``display_name`` (MeshLab's filter
        name: menu entry and MLX ``<filter name=...>``), ``category``,
        ``filter_class`` (a :data:`FILTER_CLASS_BITS` key), ``class_bits``,
        ``description`` (with the reference), ``arity`` (``"single"`` or
        ``"variable"`` when the filter takes mesh parameters), ``params``
        (``name``, ``type``, ``label``, ``description``, ``default``,
        ``choices`` for enums; distance defaults as ``{"kind":
        "percentage"|"absolute", "value": v}``, colours as ``[r, g, b, a]``,
        enums as the default's index, mesh as -1 for the current mesh).
    """
    from meshlab_filters.meshlab.registry import filter_specs

    out = []
    for spec in filter_specs():
        cls = meshlab_filter_class(spec.category)
        description = spec.description + (f"<br><br>Reference: {spec.reference}" if spec.reference else "")
        out.append({
            "name": spec.name, "display_name": spec.display_name, "category": spec.category,
            "filter_class": cls, "class_bits": FILTER_CLASS_BITS[cls], "description": description,
            "arity": "variable" if any(p.type == "mesh" for p in spec.params) else "single",
            "params": [_param_description(p) for p in spec.params],
        })
    return out


def describe_filters_json() -> str:
    """:func:`describe_filters` as a JSON document ``{"protocol": 1, "filters": [...]}``."""
    return json.dumps({"protocol": BRIDGE_PROTOCOL, "filters": describe_filters()})


# --------------------------------------------------------------------------
# applying
def _plugin_value(p, value):
    """A parameter value as MeshLab gives it -> what :func:`registry.check_value` accepts."""
    if p.type == "distance":
        if isinstance(value, dict):
            return (value.get("kind", "absolute"), float(value["value"]))
        if isinstance(value, (list, tuple)) and len(value) == 2 and value[0] in ("percentage", "absolute"):
            return (value[0], float(value[1]))
        return ("absolute", float(value))
    if p.type == "color" and isinstance(value, list):
        return tuple(int(x) for x in value)
    if p.type == "mesh" and (value is None or (isinstance(value, int) and value < 0)):
        return None
    if p.type == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def apply(name: str, document: ArrayDocument, params: dict | None = None):
    """Apply a registry filter to an :class:`ArrayDocument` (changed in place).

    Parameters
    ----------
    name : str
        Python name or display name of the filter.
    document : ArrayDocument
    params : dict, optional
        Parameter values by name (missing ones take their defaults); distances
        as ``("percentage"|"absolute", v)``, a plain number (absolute) or
        ``{"kind": ..., "value": ...}``; enums by value or index; colours as
        ``(r, g, b[, a])``; meshes as layer ids (-1 or None: current).

    Returns
    -------
    dict or None
        The filter's results, as from ``MeshSet.<name>()``.

    Raises
    ------
    FilterParameterError
        Unknown filter or parameter, or a value of the wrong type.
    """
    from meshlab_filters.meshlab.registry import get_filter, resolve_parameters

    if not isinstance(document, ArrayDocument):
        raise TypeError(f"expected an ArrayDocument, got {type(document).__name__}")
    spec = get_filter(name)
    given = {}
    for k, v in (params or {}).items():
        given[k] = _plugin_value(spec.param(k), v)
    values, _record = resolve_parameters(spec, given, document)
    log.debug("plugin bridge: %s(%s)", spec.name, values)
    result = spec.function(document, **values)
    return result if result else None


def _buffer(data, dtype, shape):
    a = np.frombuffer(data, dtype=dtype)
    return a.reshape(shape).astype(np.float64 if dtype == "<f8" else np.int64, copy=True)


def document_from_buffers(layers: list, current: int) -> ArrayDocument:
    """Build an :class:`ArrayDocument` from the plugin's layer dicts.

    Each layer dict has ``id`` (int), ``label`` (str), ``n_vertices``,
    ``n_faces``, ``vertices`` (float64 bytes, n×3), ``faces`` (int32 bytes,
    m×3) and optionally ``edges`` (int32, k×2), ``normals`` (float64, n×3),
    ``colors`` (float64, n×4 in [0, 1]), ``quality`` (float64, n),
    ``selection`` (uint8, n), ``attributes`` (dict name -> float64 bytes, n),
    ``transform`` (float64, 16, row-major).
    """
    out = {}
    for L in layers:
        n, m = int(L["n_vertices"]), int(L["n_faces"])
        kw = {}
        if L.get("edges"):
            kw["edges"] = np.frombuffer(L["edges"], "<i4").reshape(-1, 2).astype(np.int64)
        if L.get("normals"):
            kw["vertex_normals"] = _buffer(L["normals"], "<f8", (n, 3))
        if L.get("colors"):
            kw["vertex_colors"] = _buffer(L["colors"], "<f8", (n, 4))
        if L.get("quality"):
            kw["vertex_quality"] = _buffer(L["quality"], "<f8", (n,))
        if L.get("selection"):
            kw["vertex_selection"] = np.frombuffer(L["selection"], np.uint8).astype(bool)
        if L.get("attributes"):
            kw["attributes"] = {k: _buffer(v, "<f8", (n,)) for k, v in L["attributes"].items()}
        if L.get("transform"):
            kw["transform"] = _buffer(L["transform"], "<f8", (4, 4))
        v = _buffer(L["vertices"], "<f8", (n, 3)) if n else np.zeros((0, 3))
        f = np.frombuffer(L["faces"], "<i4").reshape(m, 3).astype(np.int64) if m else np.zeros((0, 3), np.int64)
        out[int(L["id"])] = ArrayMesh(v, f, label=str(L.get("label", "")), **kw)
    return ArrayDocument(out, current=int(current) if out else None)


def _layer_out(mesh_id: int, mesh: ArrayMesh, new: bool) -> dict:
    fields = set(ArrayMesh.FIELDS) if new else set(mesh.changed)
    d = {"id": mesh_id, "new": new, "label": mesh.label(), "n_vertices": mesh.vertex_number(),
         "n_faces": mesh.face_number()}
    if "geometry" in fields:
        d["vertices"] = np.ascontiguousarray(mesh._v, "<f8").tobytes()
        d["faces"] = np.ascontiguousarray(mesh._f, "<i4").tobytes()
        d["edges"] = np.ascontiguousarray(mesh._e, "<i4").tobytes()
    if "normals" in fields and mesh._normals is not None:
        d["normals"] = np.ascontiguousarray(mesh._normals, "<f8").tobytes()
    if "colors" in fields and mesh._colors is not None:
        d["colors"] = np.ascontiguousarray(mesh._colors, "<f8").tobytes()
    if "quality" in fields and mesh._quality is not None:
        d["quality"] = np.ascontiguousarray(mesh._quality, "<f8").tobytes()
    if "selection" in fields and mesh._selection is not None:
        d["selection"] = np.ascontiguousarray(mesh._selection, np.uint8).tobytes()
    names = set(mesh._attributes) if new or "geometry" in fields else mesh.changed_attributes
    if names:
        d["attributes"] = {k: np.ascontiguousarray(mesh._attributes[k], "<f8").tobytes() for k in sorted(names)
                           if k in mesh._attributes}
    if "transform" in fields or new:
        d["transform"] = np.ascontiguousarray(mesh._T, "<f8").tobytes()
    return d


def document_changes(document: ArrayDocument) -> dict:
    """What a filter changed in ``document``, as the plugin writes it back.

    Returns
    -------
    dict
        ``layers`` (changed and new layers, see :func:`_layer_out`),
        ``deleted`` (ids), ``current`` (id of the current layer).
    """
    layers = []
    for i in document.layer_ids():
        m = document.mesh(i)
        new = i in document.added
        if new or m.changed:
            layers.append(_layer_out(i, m, new))
    return {"layers": layers, "deleted": list(document.deleted),
            "current": document.current_mesh_id() if document.mesh_number() else -1}


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return str(x)
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return repr(x)


def apply_from_meshlab(name: str, layers: list, current: int, params_json: str) -> dict:
    """Entry point of the C++ plugin's ``applyFilter``; never raises.

    Parameters
    ----------
    name : str
        Display name (MeshLab's filter name) or Python name.
    layers : list of dict
        See :func:`document_from_buffers`.
    current : int
        Id of MeshLab's current mesh.
    params_json : str
        JSON object of parameter values as MeshLab holds them (distances
        absolute, enums as indices, colours ``[r, g, b, a]``, meshes as ids).

    Returns
    -------
    dict
        On success ``{"ok": True, "result_json": str, **document_changes}``;
        on failure ``{"ok": False, "error": message}``, where the message is
        the filter's error (shown by MeshLab) and ``traceback`` has the detail.
    """
    try:
        document = document_from_buffers(layers, current)
        result = apply(name, document, json.loads(params_json) if params_json else {})
        out = document_changes(document)
        out["ok"] = True
        out["result_json"] = json.dumps(_jsonable(result)) if result else ""
        return out
    except MeshlabFiltersError as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}
    except Exception as exc:  # noqa: BLE001 - turned into MeshLab's filter error message
        log.exception("filter %s failed", name)
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


def check_environment() -> dict:
    """What the plugin's Python sees (printed by ``meshlab-filters meshlab-plugin status``)."""
    import os
    import sys

    from meshlab_filters.meshlab.registry import filter_list

    return {"python": sys.version.split()[0], "executable": sys.executable, "prefix": sys.prefix,
            "numpy": np.__version__, "pymeshlab_imported": "pymeshlab" in sys.modules,
            "no_pymeshlab": bool(os.environ.get("MESHLAB_FILTERS_NO_PYMESHLAB")), "filters": filter_list()}
