"""MeshSet filters for thesis chapter 6: curvature features and normal-weighted ICP.

Thin wrappers: the algorithms are :mod:`meshlab_filters.registration.curvature_features`
and :mod:`meshlab_filters.registration.icp`, imported when a filter is first applied
(the ICP brings scipy.spatial), so that declaring the filters stays cheap.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import N_PARTS
from meshlab_filters.errors import FilterParameterError, InvalidMeshError
from meshlab_filters.meshlab.registry import Param, custom_filter

log = logging.getLogger(__name__)

#: Name of the custom per-vertex attribute holding part ids, when present.
PART_ATTRIBUTE = "part"
#: Name of the custom attribute the curvature filter writes.
CURVATURE_ATTRIBUTE = "curvature_feature"
#: :data:`meshlab_filters.registration.icp.ERRORS` and ``UPDATES``, spelled out here so that declaring the
#: filter does not import the ICP (tests/meshlab/test_lazy_filters.py checks they are the same)
ERRORS = ("normal_weighted", "point_to_point", "point_to_plane")
UPDATES = ("svd", "point_to_plane", "symmetric")


def _part_labels(data) -> np.ndarray | None:
    """Part ids of a layer: the ``part`` attribute, else an integer 0..15 vertex quality (contract meshes)."""
    if PART_ATTRIBUTE in data.vertex_attributes:
        return np.rint(np.asarray(data.vertex_attributes[PART_ATTRIBUTE])).astype(np.int64)
    q = data.vertex_quality
    if q is not None and len(q) and np.all(np.mod(q, 1) == 0) and q.min() >= 0 and q.max() <= N_PARTS:
        return q.astype(np.int64)
    return None


def _normals(data) -> np.ndarray:
    from meshlab_filters.registration.curvature_features import compute_vertex_normals

    if data.n_faces:
        return compute_vertex_normals(data.vertices, data.faces)
    n = data.vertex_normals
    if n is None or not np.any(np.linalg.norm(n, axis=1) > 0):
        raise InvalidMeshError(f"layer {data.name!r}: a point cloud without normals; compute normals first")
    return n


@custom_filter(
    "compute_scalar_by_surface_curvature_feature_per_vertex",
    display_name="Surface Curvature Feature (thesis eq. 6.1)",
    category="Quality Measure and Computations",
    description=("Per vertex, the mean over its 1-ring of the dot product of its normal with its neighbours' normals "
                 "(1 = flat, low = ridge or cone tip). The value is written to vertex quality and to the custom "
                 "attribute 'curvature_feature', and the lowest percentile of vertices is selected as matching "
                 "features, per body part when the layer has part ids (custom attribute 'part', or an integer "
                 "vertex quality 0..15 as in the tracked meshes of a sequence run)."),
    reference="N. S. Lee 2008, thesis section 6.1, eq. 6.1",
    params=[
        Param("percentile", "float", 20.0, "Lowest percentage of vertices selected as features, in (0, 100]"),
        Param("per_part", "bool", True, "Take the percentile per body part (when part ids are present)"),
        Param("normal_smoothing", "int", 0, "Smooth normals over the 1-ring this many times first (0 = eq. 6.1 as published)"),
    ],
)
def _curvature_feature_filter(ms, *, percentile, per_part, normal_smoothing):
    from meshlab_filters.registration.curvature_features import (compute_curvature_features, compute_vertex_normals,
                                                                  smooth_vertex_normals)

    data = adapter.current_data(ms, attributes=(PART_ATTRIBUTE,))
    if data.n_faces == 0:
        raise InvalidMeshError(f"layer {data.name!r}: the curvature feature needs a triangle mesh (1-rings), found no faces")
    labels = _part_labels(data) if per_part else None
    normals = compute_vertex_normals(data.vertices, data.faces)
    if normal_smoothing:
        normals = smooth_vertex_normals(data.vertices, data.faces, normals, iterations=normal_smoothing)
    fs = compute_curvature_features(data.vertices, data.faces, vertex_normals=normals, labels=labels,
                                    percentile=percentile, per_part=labels is not None)
    adapter.write_vertex_results(ms, quality=fs.curvature, attributes={CURVATURE_ATTRIBUTE: fs.curvature},
                                 selection=fs.selected)
    return {"selected_vertex_count": fs.n_selected, "vertex_count": int(len(fs.curvature)),
            "thresholds": {str(k): v for k, v in fs.thresholds.items()},
            "min": float(fs.curvature.min()), "max": float(fs.curvature.max())}


@custom_filter(
    "compute_matrix_by_normal_weighted_icp",
    display_name="Align: Normal-Weighted ICP (thesis eq. 6.3)",
    category="Alignment and Registration",
    description=("Rigid ICP of the source layer onto the reference layer, as MeshLab's own ICP filter: the result "
                 "is written as the source layer's transform (not frozen; the current transforms of both layers "
                 "are the starting alignment) and returned. Correspondences by KD-tree in position and normal, "
                 "rigid update by the linearised (symmetric) point-to-plane step or by SVD (Besl-McKay), error of eq. 6.3: sum (1 - n_i.n_j) |p_i - p_j|; eq. 6.2 "
                 "(point to point) and point to plane are options. The source uses its lowest-curvature "
                 "feature vertices (eq. 6.1) when feature_percentile < 100, or its selection when "
                 "use_selection is set."),
    reference="P. J. Besl and N. D. McKay 1992; N. S. Lee 2008, thesis section 6.2",
    params=[
        Param("reference_mesh", "mesh", None, "Fixed layer (default: the current one)"),
        Param("source_mesh", "mesh", None, "Layer to move (its transform is set)"),
        Param("error", "enum", "normal_weighted", "Error (disparity) evaluated and reported", choices=ERRORS),
        Param("update", "enum", "default", "Rigid step: SVD (Besl-McKay), linearised point-to-plane or symmetric point-to-plane (Rusinkiewicz)",
              choices=("default",) + UPDATES),
        Param("feature_percentile", "float", 20.0, "Source feature vertices: lowest percentage of eq. 6.1 (100 = all)"),
        Param("use_selection", "bool", False, "Use the source layer's selected vertices instead of the features"),
        Param("max_iterations", "int", 50, "Maximum number of rigid updates"),
        Param("relative_error_change", "float", 1e-3, "Stop when the error changes by less than this fraction"),
        Param("max_correspondence_distance", "distance", ("absolute", 0.0),
              "Pairs farther than this are ignored (0 = no limit)"),
        Param("normal_scale", "float", -1.0,
              "Weight of normals in the correspondence search, relative to the source size (-1 = default of the error)"),
        Param("refinement_iterations", "int", 0,
              "After convergence on the features (or selection), at most this many updates with all source "
              "vertices (0 = features only, as the thesis)"),
    ],
)
def _normal_weighted_icp_filter(ms, *, reference_mesh, source_mesh, error, update, feature_percentile, use_selection,
                                max_iterations, relative_error_change, max_correspondence_distance, normal_scale,
                                refinement_iterations=0):
    from meshlab_filters.registration.curvature_features import compute_curvature_features
    from meshlab_filters.registration.icp import ICPCriteria, apply_transform, register_icp

    if reference_mesh == source_mesh:
        raise InvalidMeshError(f"reference_mesh and source_mesh are the same layer ({source_mesh}); expected two layers")
    ref_mesh, src_mesh = ms.mesh(reference_mesh), ms.mesh(source_mesh)
    ref = adapter.mesh_to_data(ref_mesh)
    src = adapter.mesh_to_data(src_mesh, attributes=(PART_ATTRIBUTE,))
    M_ref = np.asarray(ref_mesh.transform_matrix(), np.float64)
    M_src = np.asarray(src_mesh.transform_matrix(), np.float64)
    n_src, n_ref = _normals(src), _normals(ref)
    if use_selection:
        sel = src.vertex_selection if src.vertex_selection is not None else np.zeros(src.n_vertices, bool)
        if sel.sum() < 3:
            raise InvalidMeshError(f"layer {src.name!r}: use_selection is set but only {int(sel.sum())} vertices are selected")
    elif feature_percentile < 100:
        if src.n_faces == 0:
            raise InvalidMeshError(f"layer {src.name!r}: curvature features need faces; set feature_percentile=100")
        sel = compute_curvature_features(src.vertices, src.faces, vertex_normals=n_src,
                                         percentile=feature_percentile, per_part=False).selected
    else:
        sel = np.ones(src.n_vertices, bool)
    P = apply_transform(M_src, src.vertices[sel])
    N = n_src[sel] @ M_src[:3, :3].T
    Q = apply_transform(M_ref, ref.vertices)
    NQ = n_ref @ M_ref[:3, :3].T
    refine = {}
    if refinement_iterations > 0 and not sel.all():
        refine = dict(refinement_points=apply_transform(M_src, src.vertices), refinement_normals=n_src @ M_src[:3, :3].T,
                      refinement_iterations=int(refinement_iterations))
    elif refinement_iterations < 0:
        raise FilterParameterError(f"refinement_iterations: expected an integer >= 0, got {refinement_iterations}")
    res = register_icp(P, N, Q, NQ, error=error, **refine,
                       criteria=ICPCriteria(max_iterations=max_iterations, relative_error_change=relative_error_change),
                       max_correspondence_distance=max_correspondence_distance if max_correspondence_distance > 0 else math.inf,
                       normal_scale=None if normal_scale < 0 else normal_scale,
                       update=None if update == "default" else update)
    new = res.transformation @ M_src
    adapter.set_layer_transform(ms, source_mesh, new)
    out = res.to_dict()
    out["layer_transformation"] = new.tolist()
    out["source_vertex_count"] = int(sel.sum())
    out["rotation_angle_degrees"] = res.rotation_angle
    return out
