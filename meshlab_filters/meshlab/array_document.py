"""An array-based stand-in for :class:`pymeshlab.MeshSet`, for running filters outside pymeshlab.

Inside the MeshLab GUI (or ``meshlabserver``) the bridge plugin
(``meshlab_plugin/``) hands the layers of MeshLab's document to Python as
arrays; pymeshlab must not be imported in that process (its bundled MeshLab
libraries clash with the host's). :class:`ArrayDocument` offers the small part
of the MeshSet interface the filter wrappers use (``current_mesh()``,
``mesh(id)``, ``set_current_mesh``, ``mesh_id_exists``, ``mesh_number``,
``compute_normal_per_vertex``), and :mod:`meshlab_filters.meshlab.adapter` dispatches
its writing functions (``write_vertex_results``, ``add_layer``,
``replace_current_mesh``, ``set_layer_transform``) to the methods here when it
is given an :class:`ArrayDocument`. Every layer remembers what a filter
changed, so the plugin writes back only that.

This module imports numpy only.
"""
from __future__ import annotations

import contextlib

import numpy as np

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.model.geometry import vertex_normals  # noqa: F401  (also importable from here)
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex


class _BoundingBox:
    def __init__(self, vertices: np.ndarray):
        self._v = vertices

    def diagonal(self) -> float:
        if len(self._v) == 0:
            return 0.0
        return float(np.linalg.norm(self._v.max(axis=0) - self._v.min(axis=0)))

    def min(self):
        return self._v.min(axis=0)

    def max(self):
        return self._v.max(axis=0)


class ArrayMesh:
    """One layer of an :class:`ArrayDocument` (the reading side of :class:`pymeshlab.Mesh`).

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    label : str
    edges : (k, 2) array_like of int, optional
    vertex_normals : (n, 3) array_like of float, optional
    vertex_colors : (n, 4) array_like of float in [0, 1], optional
    vertex_quality : (n,) array_like of float, optional
    vertex_selection : (n,) array_like of bool, optional
    attributes : dict of str to (n,) array_like of float, optional
        Custom per-vertex scalar attributes.
    transform : (4, 4) array_like of float, optional
        The layer transform (identity by default).
    """

    FIELDS = ("geometry", "normals", "colors", "quality", "selection", "attributes", "transform", "label")

    def __init__(self, vertices, faces, *, label: str = "", edges=None, vertex_normals=None, vertex_colors=None,
                 vertex_quality=None, vertex_selection=None, attributes=None, transform=None):
        v, f = validate_mesh(vertices, faces, name=label or None, allow_empty_faces=True)
        n = len(v)
        self._v, self._f = v, f
        self._e = np.zeros((0, 2), np.int64) if edges is None else np.asarray(edges, np.int64).reshape(-1, 2)
        if len(self._e) and (self._e.min() < 0 or self._e.max() >= n):
            raise InvalidMeshError(f"layer {label!r}: edge indices must be in [0, {n}), found "
                                   f"[{self._e.min()}, {self._e.max()}]")
        self._label = str(label)
        self._normals = None if vertex_normals is None else np.asarray(
            validate_per_vertex(vertex_normals, n, what="vertex normals", columns=3, name=label), np.float64)
        self._colors = None
        if vertex_colors is not None:
            c = np.asarray(vertex_colors, np.float64)
            if c.ndim == 2 and c.shape[1] == 3:
                c = np.hstack([c, np.ones((len(c), 1))])
            self._colors = np.asarray(validate_per_vertex(c, n, what="vertex colours", columns=4, name=label), np.float64)
        self._quality = None if vertex_quality is None else np.asarray(
            validate_per_vertex(vertex_quality, n, what="vertex quality", name=label), np.float64)
        self._selection = None if vertex_selection is None else np.asarray(
            validate_per_vertex(vertex_selection, n, what="vertex selection", name=label), bool)
        self._attributes = {}
        for k, a in (attributes or {}).items():
            self._attributes[str(k)] = np.asarray(validate_per_vertex(a, n, what=f"attribute {k!r}", name=label),
                                                  np.float64)
        T = np.eye(4) if transform is None else np.asarray(transform, np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidMeshError(f"layer {label!r}: expected a finite 4x4 transform, got shape {T.shape}")
        self._T = T
        self.changed: set[str] = set()
        self.changed_attributes: set[str] = set()

    def __repr__(self) -> str:
        extras = [k for k, a in (("normals", self._normals), ("colors", self._colors), ("quality", self._quality),
                                 ("selection", self._selection)) if a is not None] + list(self._attributes)
        return (f"<ArrayMesh {self._label!r} {len(self._v)} vertices, {len(self._f)} faces, {len(self._e)} edges"
                f"{', ' if extras else ''}{', '.join(extras)}{'; changed ' + ', '.join(sorted(self.changed)) if self.changed else ''}>")

    # --- reading, as pymeshlab.Mesh
    def vertex_matrix(self) -> np.ndarray:
        return self._v.copy()

    def face_matrix(self) -> np.ndarray:
        return self._f.copy()

    def edge_matrix(self) -> np.ndarray:
        return self._e.copy()

    def vertex_number(self) -> int:
        return len(self._v)

    def face_number(self) -> int:
        return len(self._f)

    def edge_number(self) -> int:
        return len(self._e)

    def label(self) -> str:
        return self._label

    def has_vertex_normal(self) -> bool:
        return self._normals is not None

    def vertex_normal_matrix(self) -> np.ndarray:
        if self._normals is None:
            self._normals = vertex_normals(self._v, self._f)
        return self._normals.copy()

    def has_vertex_color(self) -> bool:
        return self._colors is not None

    def vertex_color_matrix(self) -> np.ndarray:
        if self._colors is None:
            return np.tile([0.75, 0.75, 0.75, 1.0], (len(self._v), 1))
        return self._colors.copy()

    def has_vertex_scalar(self) -> bool:
        return self._quality is not None

    def vertex_scalar_array(self) -> np.ndarray:
        return np.zeros(len(self._v)) if self._quality is None else self._quality.copy()

    def selected_vertex_number(self) -> int:
        return 0 if self._selection is None else int(self._selection.sum())

    def vertex_selection_array(self) -> np.ndarray:
        return np.zeros(len(self._v), bool) if self._selection is None else self._selection.copy()

    def has_vertex_custom_scalar_attribute(self, name: str) -> bool:
        return name in self._attributes

    def vertex_custom_scalar_attribute_array(self, name: str) -> np.ndarray:
        if name not in self._attributes:
            raise KeyError(f"layer {self._label!r} has no custom per-vertex attribute {name!r}")
        return self._attributes[name].copy()

    def custom_attribute_names(self) -> list[str]:
        return list(self._attributes)

    def transform_matrix(self) -> np.ndarray:
        return self._T.copy()

    def bounding_box(self) -> _BoundingBox:
        return _BoundingBox(self._v)

    # --- writing (used by the adapter's ArrayDocument path)
    def _per_vertex(self, values, what: str, columns=None) -> np.ndarray:
        a = np.asarray(values, np.float64)
        n = len(self._v)
        want = (n,) if columns is None else (n, columns)
        if a.shape != want and not (columns == 4 and a.shape == (n, 3)):
            raise InvalidMeshError(f"{what}: expected shape {want} for layer '{self._label}', got {a.shape}")
        return a

    def set_quality(self, quality) -> None:
        self._quality = self._per_vertex(quality, "vertex quality").copy()
        self.changed.add("quality")

    def set_colors(self, colors) -> None:
        c = self._per_vertex(colors, "vertex colours", 4)
        if c.shape[1] == 3:
            c = np.hstack([c, np.ones((len(c), 1))])
        self._colors = np.clip(c, 0.0, 1.0)
        self.changed.add("colors")

    def set_selection(self, selection) -> None:
        self._selection = self._per_vertex(selection, "vertex selection").astype(bool)
        self.changed.add("selection")

    def set_attribute(self, name: str, values) -> None:
        self._attributes[str(name)] = self._per_vertex(values, f"attribute {name!r}").copy()
        self.changed.add("attributes")
        self.changed_attributes.add(str(name))

    def set_normals(self, normals) -> None:
        self._normals = self._per_vertex(normals, "vertex normals", 3).copy()
        self.changed.add("normals")

    def set_transform(self, matrix) -> None:
        T = np.asarray(matrix, np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InvalidMeshError(f"layer {self._label!r}: expected a finite 4x4 transform, got shape {T.shape}")
        self._T = T.copy()
        self.changed.add("transform")

    def replace_geometry(self, data) -> None:
        """Replace vertices and faces (and everything per-vertex) by a :class:`MeshData`."""
        self._v, self._f = np.asarray(data.vertices, np.float64), np.asarray(data.faces, np.int64)
        self._e = np.zeros((0, 2), np.int64)
        n = len(self._v)
        self._normals = None if data.vertex_normals is None else np.asarray(data.vertex_normals, np.float64)
        self._colors = None if data.vertex_colors is None else np.asarray(data.vertex_colors, np.float64)
        self._quality = None if data.vertex_quality is None else np.asarray(data.vertex_quality, np.float64)
        self._selection = None if data.vertex_selection is None else np.asarray(data.vertex_selection, bool)
        self._attributes = {k: np.asarray(a, np.float64).reshape(n) for k, a in data.vertex_attributes.items()
                            if np.asarray(a).ndim == 1}
        self.changed |= {"geometry", "normals", "colors", "quality", "selection", "attributes"}
        self.changed_attributes |= set(self._attributes)


class ArrayDocument:
    """Layers of arrays with a current layer: what the filter wrappers need of a MeshSet.

    Parameters
    ----------
    layers : dict of int to ArrayMesh, optional
        Layers by id (MeshLab's mesh ids when built by the plugin).
    current : int, optional
        Id of the current layer (default: the first).

    Examples
    --------
    >>> doc = ArrayDocument()
    >>> doc.add_mesh(ArrayMesh(vertices, faces, label="frame"))  # doctest: +SKIP
    0
    """

    _is_array_document = True

    def __init__(self, layers: dict | None = None, current: int | None = None):
        self._layers: dict[int, ArrayMesh] = dict(layers or {})
        self._current = current if current is not None else (min(self._layers) if self._layers else -1)
        if self._layers and self._current not in self._layers:
            raise InvalidMeshError(f"current layer {self._current} is not one of the layers {sorted(self._layers)}")
        self.deleted: list[int] = []
        self.added: list[int] = []

    def __repr__(self) -> str:
        return f"<ArrayDocument {len(self._layers)} layers, current {self._current}: {list(self._layers.values())}>"

    # --- MeshSet interface
    def mesh_number(self) -> int:
        return len(self._layers)

    def mesh_id_exists(self, mesh_id: int) -> bool:
        return int(mesh_id) in self._layers

    def current_mesh_id(self) -> int:
        if not self._layers:
            raise InvalidMeshError("expected a document with a current mesh, found an empty document")
        return self._current

    def current_mesh(self) -> ArrayMesh:
        return self._layers[self.current_mesh_id()]

    def mesh(self, mesh_id: int) -> ArrayMesh:
        if int(mesh_id) not in self._layers:
            raise InvalidMeshError(f"no mesh with id {mesh_id} in the document (ids: {sorted(self._layers)})")
        return self._layers[int(mesh_id)]

    def set_current_mesh(self, mesh_id: int) -> None:
        self.mesh(mesh_id)
        self._current = int(mesh_id)

    def layer_ids(self) -> list[int]:
        return sorted(self._layers)

    def add_mesh(self, mesh: ArrayMesh, set_as_current: bool = True) -> int:
        new = max(list(self._layers) + self.deleted + [-1]) + 1
        self._layers[new] = mesh
        self.added.append(new)
        if set_as_current or self._current not in self._layers:
            self._current = new
        return new

    def delete_mesh(self, mesh_id: int) -> None:
        self.mesh(mesh_id)
        del self._layers[int(mesh_id)]
        if int(mesh_id) in self.added:
            self.added.remove(int(mesh_id))
        else:
            self.deleted.append(int(mesh_id))
        if self._current == int(mesh_id):
            self._current = min(self._layers) if self._layers else -1

    def compute_normal_per_vertex(self, **_ignored) -> None:
        """Recompute the current layer's vertex normals (area weighted)."""
        m = self.current_mesh()
        m.set_normals(vertex_normals(m._v, m._f))

    def save_filter_script(self, path) -> None:  # the registry counts built-in steps; there are none here
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("<!DOCTYPE FilterScript>\n<FilterScript>\n</FilterScript>\n")

    def clear_filter_script(self) -> None:
        pass

    def load_filter_script(self, path) -> None:
        pass


# --------------------------------------------------------------------------
# the adapter's functions, for an ArrayDocument
def write_vertex_results(doc: ArrayDocument, *, mesh_id=None, quality=None, colors=None, selection=None,
                         attributes=None) -> None:
    m = doc.current_mesh() if mesh_id is None else doc.mesh(mesh_id)
    checked = {name: m._per_vertex(v, f"attribute {name!r}") for name, v in (attributes or {}).items()}
    if quality is not None:
        m.set_quality(quality)
    if colors is not None:
        m.set_colors(colors)
    if selection is not None:
        m.set_selection(selection)
    for name, v in checked.items():
        m.set_attribute(name, v)


def add_layer(doc: ArrayDocument, data, name: str, *, edges=None, set_as_current: bool = False) -> int:
    mesh = ArrayMesh(data.vertices, data.faces, label=name, edges=edges, vertex_colors=data.vertex_colors,
                     vertex_quality=data.vertex_quality)
    return doc.add_mesh(mesh, set_as_current=set_as_current)


def replace_current_mesh(doc: ArrayDocument, data) -> int:
    """Replace the current layer's geometry in place; its id, label and transform are kept."""
    doc.current_mesh().replace_geometry(data)
    return doc.current_mesh_id()


def set_layer_transform(doc: ArrayDocument, mesh_id: int, matrix) -> None:
    doc.mesh(mesh_id).set_transform(matrix)


@contextlib.contextmanager
def preserved_filter_script(doc: ArrayDocument):
    yield


def is_array_document(ms) -> bool:
    return getattr(ms, "_is_array_document", False) is True
