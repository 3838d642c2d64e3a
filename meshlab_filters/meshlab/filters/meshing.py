"""MeshSet filters for remeshing: decimation with fast-simplification.

The algorithm (and scipy.spatial) is imported when the filter is first applied, so that installing the
filters when pymeshlab is imported costs no more than declaring them.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.meshlab import adapter
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.meshlab.registry import Param, custom_filter


@custom_filter(
    "meshing_decimation_fast_simplification",
    display_name="Simplification: Fast Quadric Edge Collapse (fast-simplification)",
    category="Remeshing, Simplification and Reconstruction",
    description=("Decimate the current mesh with fast-simplification's quadric edge collapse to a target number "
                 "of faces (or a ratio of the current faces). Vertex colours, quality and the named custom "
                 "attributes are carried to each new vertex from its nearest original vertex. The layer keeps "
                 "its label and transform but gets a new mesh id (pymeshlab cannot change a layer's topology "
                 "in place from Python)."),
    reference="M. Garland and P. S. Heckbert, Surface simplification using quadric error metrics, SIGGRAPH 1997.",
    params=[
        Param("target_face_count", "int", 30000, "Target number of faces (used when target_ratio is 0)"),
        Param("target_ratio", "float", 0.0, "Target fraction of the current faces, in (0, 1]; 0 = use target_face_count"),
        Param("aggressiveness", "float", 7.0, "Collapse aggressiveness: higher is faster and coarser"),
        Param("carry_attributes", "str", "", "Comma-separated names of custom per-vertex attributes to carry over"),
    ],
)
def _meshing_decimation_fast_simplification(ms, *, target_face_count, target_ratio, aggressiveness, carry_attributes):
    from meshlab_filters.preprocessing.decimate_with_fast_simplification import decimate_mesh

    names = tuple(a.strip() for a in carry_attributes.split(",") if a.strip())
    data = adapter.current_data(ms, attributes=names)
    before = data.n_faces
    if target_ratio > 0:
        res = decimate_mesh(data.vertices, data.faces, target_ratio=target_ratio, aggressiveness=aggressiveness)
    else:
        res = decimate_mesh(data.vertices, data.faces, target_face_count=target_face_count, aggressiveness=aggressiveness)
    s = res.source_vertex
    out = MeshData(
        res.vertices, res.faces,
        vertex_colors=None if data.vertex_colors is None else data.vertex_colors[s],
        vertex_quality=None if data.vertex_quality is None else data.vertex_quality[s],
        vertex_attributes={k: np.asarray(a)[s] for k, a in data.vertex_attributes.items()},
        name=data.name)
    new_id = adapter.replace_current_mesh(ms, out)
    with adapter.preserved_filter_script(ms):
        ms.compute_normal_per_vertex()
    return {"face_count_before": before, "face_count": int(len(res.faces)), "vertex_count": int(len(res.vertices)),
            "mesh_id": int(new_id)}
