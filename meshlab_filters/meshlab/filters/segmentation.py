"""MeshSet filters for skeleton-based segmentation and skeleton realignment (thesis 4.2-4.3).

Thin wrappers: they read the current mesh and a skeleton (a skeleton JSON
file, or a skeleton layer of the MeshSet: an edge mesh whose 20 vertices are
the joints in contract order), call the array functions of
:mod:`meshlab_filters.segmentation.segment_by_skeleton`, :mod:`meshlab_filters.skeleton.realign_to_segmentation`
and :mod:`meshlab_filters.tracking.track_frame`, and write the results where MeshLab
users look: vertex quality = part id, vertex colour = part colour, a custom
per-vertex attribute ``part``, and the realigned skeleton as a new layer.

The algorithms (scipy.sparse, scipy.spatial) are imported when a filter is
first applied: declaring the filters needs only their options' defaults.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import BONE_JOINT_INDICES, JOINT_NAMES, N_JOINTS
from meshlab_filters.errors import FilterParameterError
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.meshlab.registry import Param, custom_filter, deprecated_alias
from meshlab_filters.model.skeleton import Skeleton, read_skeleton, write_skeleton
from meshlab_filters.segmentation.options import SegmentationOptions
from meshlab_filters.tracking.options import TrackingOptions

#: The defaults of the filters' parameters are those of the options dataclasses.
_SEGMENTATION, _TRACKING = SegmentationOptions(), TrackingOptions()

_SKELETON_PARAMS = [
    Param("skeleton_file", "file_open", "", "Skeleton JSON file of this frame (contract format); empty: use skeleton_layer"),
    Param("skeleton_layer", "int", -1, "Id of a skeleton layer (edge mesh with the 20 joints as vertices); "
          "-1 with no skeleton_file: automatic initialisation from geodesic bands (well-defined frames only)"),
]


def _skeleton_from(ms, skeleton_file: str, skeleton_layer: int) -> Skeleton:
    if skeleton_file:
        return read_skeleton(skeleton_file)
    if skeleton_layer >= 0:
        if not ms.mesh_id_exists(skeleton_layer):
            raise FilterParameterError(f"skeleton_layer: no mesh with id {skeleton_layer} in the MeshSet")
        cur = ms.current_mesh_id()
        ms.set_current_mesh(skeleton_layer)
        joints = ms.current_mesh().vertex_matrix().copy()
        ms.set_current_mesh(cur)
        if joints.shape != (N_JOINTS, 3):
            raise FilterParameterError(f"skeleton_layer {skeleton_layer}: expected a skeleton layer with {N_JOINTS} "
                                       f"vertices (the joints), found {len(joints)} vertices")
        return Skeleton(joints)
    from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

    data = adapter.current_data(ms)
    return initialise_skeleton(data.vertices, data.faces).skeleton


def _write_labels(ms, labels) -> None:
    from meshlab_filters.segmentation.segment_by_skeleton import part_colors

    labels = np.asarray(labels)
    adapter.write_vertex_results(ms, quality=labels.astype(np.float64), colors=part_colors(labels),
                                 attributes={"part": labels.astype(np.float64)})


def _add_skeleton_layer(ms, skeleton: Skeleton, name: str) -> int:
    return adapter.add_layer(ms, MeshData(skeleton.joints, np.zeros((0, 3), np.int64), name=name), name,
                             edges=np.array(BONE_JOINT_INDICES, np.int64))


def _labels_of_current(ms, n: int) -> np.ndarray:
    data = adapter.current_data(ms, attributes=("part",))
    if "part" in data.vertex_attributes:
        return np.rint(data.vertex_attributes["part"]).astype(np.int64)
    if data.vertex_quality is not None:
        return np.rint(data.vertex_quality).astype(np.int64)
    raise FilterParameterError("expected a segmented mesh (custom attribute 'part' or vertex quality = part id); "
                               "run the segmentation filter first")


@custom_filter(
    "compute_segmentation_by_skeleton_per_vertex",
    display_name="Segmentation: Hierarchical Skeleton-based (thesis 4.2)",
    category="Quality Measure and Computations",
    description=("Label every vertex of the current mesh with one of the 15 body parts, given the frame's "
                 "skeleton: inward-ray distances from vertices to bones, hierarchical labelling (6 subparts, "
                 "then parts), largest-patch filtering with relabelling from neighbours, and detection of fused "
                 "limbs (decomposed together so no part is lost). Writes vertex quality = part id, vertex colour "
                 "= part colour and a custom per-vertex attribute 'part'."),
    reference="N. S. Lee 2008, thesis section 4.2",
    params=_SKELETON_PARAMS + [
        Param("inward_rays", "bool", _SEGMENTATION.inward_rays, "Ignore bones on the outer side of the vertex normal"),
        Param("hierarchy", "bool", _SEGMENTATION.hierarchy, "Label the 6 subparts first, then decompose each"),
        Param("filtering", "bool", _SEGMENTATION.filtering,
              "Keep the largest patch per part, relabel the rest from neighbours"),
        Param("intersections", "bool", _SEGMENTATION.intersections, "Detect fused subparts and decompose them together"),
    ],
)
def _segmentation_filter(ms, *, skeleton_file, skeleton_layer, inward_rays, hierarchy, filtering, intersections):
    from meshlab_filters.segmentation.segment_by_skeleton import segment_by_skeleton

    skel = _skeleton_from(ms, skeleton_file, skeleton_layer)
    data = adapter.current_data(ms)
    res = segment_by_skeleton(data.vertices, data.faces, skel, inward_rays=inward_rays, hierarchy=hierarchy,
                              filtering=filtering, intersections=intersections)
    _write_labels(ms, res.labels)
    return {"area_ratios": res.area_ratios, "total_area": res.total_area,
            "fused_regions": ["+".join(g) for g in res.fused_regions], "missing_parts": list(res.missing_parts)}


@custom_filter(
    "generate_skeleton_by_segmentation_realignment",
    display_name="Skeleton: Realign to Segmentation (thesis 4.3)",
    category="Quality Measure and Computations",
    description=("Realign a skeleton to the current mesh's segmentation (custom attribute 'part', or vertex "
                 "quality = part id): chest and body are fitted rigidly to the mesh, every other bone aims at "
                 "the centre of mass of its segment, bone lengths stay fixed. Adds the realigned skeleton as a "
                 "new layer and optionally saves it as skeleton JSON."),
    reference="N. S. Lee 2008, thesis section 4.3",
    params=_SKELETON_PARAMS + [
        Param("output_file", "file_save", "", "Save the realigned skeleton to this JSON file (empty: do not save)"),
    ],
)
def _realign_filter(ms, *, skeleton_file, skeleton_layer, output_file):
    from meshlab_filters.model.topology import mesh_topology
    from meshlab_filters.skeleton.realign_to_segmentation import realign_skeleton

    skel = _skeleton_from(ms, skeleton_file, skeleton_layer)
    data = adapter.current_data(ms)
    labels = _labels_of_current(ms, data.n_vertices)
    topo = mesh_topology(data.vertices, data.faces)
    res = realign_skeleton(data.vertices, labels, skel, vertex_areas=topo.vertex_areas)
    layer = _add_skeleton_layer(ms, res.skeleton, "realigned_skeleton")
    if output_file:
        write_skeleton(output_file, res.skeleton)
    return {"joints": {n: [float(x) for x in res.skeleton.joints[i]] for i, n in enumerate(JOINT_NAMES)},
            "max_joint_move": res.max_displacement, "skeleton_layer": int(layer)}


# the names until issue 14: these filters add a layer, so generate_ in pymeshlab's grammar
deprecated_alias("compute_skeleton_by_segmentation_realignment", "generate_skeleton_by_segmentation_realignment")


@custom_filter(
    "generate_skeleton_by_geodesic_bands_in_fused_regions",
    display_name="Skeleton: Re-extract Fused Limbs from Geodesic Bands (thesis 4.3.1)",
    category="Quality Measure and Computations",
    description=("For every limb of the current mesh's segmentation (custom attribute 'part', or vertex quality "
                 "= part id) that touches a limb it is not joined to (a hand on a thigh, clasped hands), "
                 "re-extract its skeleton separately: geodesic distance from its attachment ring over the fused "
                 "region, quantised into bands; the band-patch centres followed outwards in the limb's own "
                 "direction; the limb's fixed bone lengths fitted along that path. A new chain replaces the old "
                 "one only when it explains the fused surface better. Adds the skeleton (and optionally the "
                 "band-centre paths) as new layers."),
    reference="N. S. Lee 2008, thesis section 4.3.1; R. Tadano et al., ICME 2007",
    params=_SKELETON_PARAMS + [
        Param("band_width", "float", 0.02, "Width of a geodesic band, as a fraction of the skeleton's height"),
        Param("keep_better_fit", "bool", True, "Replace a chain only when it explains the fused surface better"),
        Param("add_path_layer", "bool", False, "Also add the followed band-centre paths as an edge-mesh layer"),
        Param("output_file", "file_save", "", "Save the skeleton to this JSON file (empty: do not save)"),
    ],
)
def _fused_limbs_filter(ms, *, skeleton_file, skeleton_layer, band_width, keep_better_fit, add_path_layer,
                        output_file):
    from meshlab_filters.skeleton.extract_fused_limb_skeletons import fused_limb_skeletons

    skel = _skeleton_from(ms, skeleton_file, skeleton_layer)
    data = adapter.current_data(ms)
    labels = _labels_of_current(ms, data.n_vertices)
    res = fused_limb_skeletons(data.vertices, data.faces, labels, skel, band_width=band_width,
                               keep_better_fit=keep_better_fit)
    out = {"joints": {n: [float(x) for x in res.skeleton.joints[i]] for i, n in enumerate(JOINT_NAMES)},
           "limbs": list(res.limbs), "skipped": dict(res.skipped),
           "skeleton_layer": int(_add_skeleton_layer(ms, res.skeleton, "fused_limb_skeleton"))}
    if add_path_layer and res.paths:
        pts = np.concatenate([p.points for p in res.paths.values()])
        starts = np.cumsum([0] + [len(p.points) for p in res.paths.values()])[:-1]
        edges = np.concatenate([np.stack([np.arange(a, a + len(p.points) - 1), np.arange(a + 1, a + len(p.points))], 1)
                                for a, p in zip(starts, res.paths.values())]).astype(np.int64)
        out["path_layer"] = int(adapter.add_layer(ms, MeshData(pts, np.zeros((0, 3), np.int64), name="band paths"),
                                                  "band paths", edges=edges))
    if output_file:
        write_skeleton(output_file, res.skeleton)
    return out


deprecated_alias("compute_skeleton_by_geodesic_bands_in_fused_regions",
                 "generate_skeleton_by_geodesic_bands_in_fused_regions")


@custom_filter(
    "compute_segmentation_by_skeleton_recursion_per_vertex",
    display_name="Tracking: Segmentation and Skeleton Realignment (thesis 4.2-4.3)",
    category="Quality Measure and Computations",
    description=("The per-frame recursion of markerless tracking: segment the current mesh with the skeleton, "
                 "realign the skeleton to the segments, and repeat until the skeleton moves less than the "
                 "tolerance (fraction of body height) or max_iterations realignments ran. Writes the labels "
                 "(vertex quality, colour, attribute 'part'), adds the final skeleton as a layer, and optionally "
                 "saves it as skeleton JSON."),
    reference="N. S. Lee 2008, thesis sections 4.2-4.3, Fig. 4.9",
    params=_SKELETON_PARAMS + [
        Param("max_iterations", "int", _TRACKING.max_iterations, "Largest number of realignments"),
        Param("tolerance", "float", _TRACKING.tolerance, "Stop when no joint moves more than this fraction of body height"),
        Param("output_file", "file_save", "", "Save the final skeleton to this JSON file (empty: do not save)"),
    ],
)
def _recursion_filter(ms, *, skeleton_file, skeleton_layer, max_iterations, tolerance, output_file):
    if max_iterations < 0:
        raise FilterParameterError(f"max_iterations: expected >= 0, got {max_iterations}")
    from meshlab_filters.tracking.track_frame import track_frame

    skel = _skeleton_from(ms, skeleton_file, skeleton_layer)
    data = adapter.current_data(ms)
    res = track_frame(data.vertices, data.faces, skel, max_iterations=max_iterations, tolerance=tolerance)
    _write_labels(ms, res.segmentation.labels)
    layer = _add_skeleton_layer(ms, res.skeleton, "tracked_skeleton")
    if output_file:
        write_skeleton(output_file, res.skeleton)
    return {"joints": {n: [float(x) for x in res.skeleton.joints[i]] for i, n in enumerate(JOINT_NAMES)},
            "realignments": res.iterations, "converged": res.converged,
            "area_ratios": res.segmentation.area_ratios, "skeleton_layer": int(layer),
            "fused_regions": ["+".join(g) for g in res.segmentation.fused_regions]}
