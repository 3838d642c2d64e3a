"""A plain container of mesh arrays, the currency between the adapter and the core."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.model.validation import validate_mesh, validate_per_vertex


@dataclass(eq=False)
class MeshData:
    """Arrays of one triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    vertex_normals : (n, 3) ndarray of float64 or None
    vertex_colors : (n, 4) ndarray of float64 in [0, 1] (RGBA) or None
    vertex_quality : (n,) ndarray of float64 or None
    vertex_selection : (n,) ndarray of bool or None
    vertex_attributes : dict of str to (n,) or (n, 3) ndarray
        Named custom per-vertex attributes (MeshLab "custom attributes").
    name : str or None
        File name or layer label, used in messages.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    vertex_quality: np.ndarray | None = None
    vertex_selection: np.ndarray | None = None
    vertex_attributes: dict = field(default_factory=dict)
    name: str | None = None

    def __post_init__(self):
        self.vertices, self.faces = validate_mesh(self.vertices, self.faces, name=self.name, allow_empty_faces=True)
        n = len(self.vertices)
        if self.vertex_normals is not None:
            self.vertex_normals = np.asarray(validate_per_vertex(self.vertex_normals, n, what="vertex normals", columns=3, name=self.name), np.float64)
        if self.vertex_colors is not None:
            c = np.asarray(self.vertex_colors, np.float64)
            if c.ndim == 2 and c.shape[1] == 3:
                c = np.hstack([c, np.ones((len(c), 1))])
            self.vertex_colors = validate_per_vertex(c, n, what="vertex colours (RGBA in [0, 1])", columns=4, name=self.name)
        if self.vertex_quality is not None:
            self.vertex_quality = np.asarray(validate_per_vertex(self.vertex_quality, n, what="vertex quality", name=self.name), np.float64)
        if self.vertex_selection is not None:
            self.vertex_selection = np.asarray(validate_per_vertex(self.vertex_selection, n, what="vertex selection", name=self.name), bool)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def __repr__(self) -> str:
        extras = [k for k in ("vertex_normals", "vertex_colors", "vertex_quality", "vertex_selection") if getattr(self, k) is not None]
        extras += [f"attr:{k}" for k in self.vertex_attributes]
        return f"<MeshData {self.name or ''} {self.n_vertices} vertices, {self.n_faces} faces{', ' if extras else ''}{', '.join(extras)}>"
