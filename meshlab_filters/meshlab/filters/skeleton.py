"""MeshSet filters for the kinematic skeleton: automatic initialisation and drawing.

* ``generate_skeleton_by_geodesic_bands`` fits the 20-joint skeleton to the
  current mesh (thesis 4.1, after Tadano et al. 2007) and adds it as a new
  edge-mesh layer (joints as vertices, bones as edges);
* ``generate_skeleton_from_json_file`` draws a contract skeleton JSON file as
  such a layer.

Both are thin wrappers: the algorithm is
:func:`meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton`,
imported when the filter is first applied.
"""
from __future__ import annotations

import numpy as np

from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import BONES, JOINT_INDEX, JOINT_NAMES, PART_COLORS, PART_IDS
from meshlab_filters.model.mesh_data import MeshData
from meshlab_filters.meshlab.registry import Param, custom_filter
from meshlab_filters.model.skeleton import Skeleton, read_skeleton, write_skeleton, write_skeleton_ply


def _joint_colors() -> np.ndarray:
    """RGBA in [0, 1] per joint: the colour of the part whose bone ends at it (pelvis white)."""
    c = np.ones((len(JOINT_NAMES), 4))
    for part, _, child in BONES:
        c[JOINT_INDEX[child], :3] = np.array(PART_COLORS[PART_IDS[part] - 1]) / 255.0
    return c


def add_skeleton_layer(ms, skeleton: Skeleton, name: str = "skeleton") -> int:
    """Add ``skeleton`` to ``ms`` as an edge-mesh layer; return its mesh id (current layer kept).

    The skeleton is in the frame of the current mesh's vertices, so the new
    layer gets the current layer's transform (if any) and is drawn over it.
    """
    v, e = skeleton.as_edge_mesh()
    data = MeshData(v, np.zeros((0, 3), np.int64), vertex_colors=_joint_colors(), name=name)
    T = ms.current_mesh().transform_matrix() if ms.mesh_number() else np.eye(4)
    layer = adapter.add_layer(ms, data, name, edges=e)
    if not np.allclose(T, np.eye(4)):
        adapter.set_layer_transform(ms, layer, T)
    return layer


def _joints_dict(skeleton: Skeleton) -> dict:
    return {n: [float(x) for x in skeleton.joints[i]] for i, n in enumerate(JOINT_NAMES)}


@custom_filter(
    "generate_skeleton_by_geodesic_bands",
    display_name="Skeleton: Initialise from Geodesic Bands (Tadano 2007)",
    category="Create New Mesh Layer",
    description=("Fit the 20-joint kinematic skeleton to one well-defined frame (genus 0, limbs apart) with no "
                 "other input: geodesic distance from the body's central cross-section, quantised into bands "
                 "whose connected components form an unstructured (Reeb-like) skeleton graph; the five "
                 "extremities are named from the graph's structure and intrinsic proportions (no up axis, no "
                 "unit assumed), left/right from the facing direction (chest normal towards the toes), and the "
                 "joints are placed with the Vitruvian proportions. Adds the skeleton as a new edge-mesh layer "
                 "and returns the joints. A frame it cannot handle (wrong number of extremities, a loop from "
                 "touching limbs, ...) is refused with the reason; load a skeleton JSON file instead."),
    reference="N. S. Lee 2008, thesis section 4.1; R. Tadano et al., ICME 2007",
    params=[
        Param("n_bands", "int", 40, "Number of geodesic-distance bands from the seed ring to the farthest vertex"),
        Param("prune_fraction", "float", 0.1,
              "Leaf branches shorter than this fraction of the largest geodesic distance are pruned"),
        Param("loop_tolerance", "int", 3, "Loops spanning at most this many bands are noise; longer ones refuse"),
        Param("add_graph_layer", "bool", False, "Also add the unstructured skeleton graph as an edge-mesh layer"),
        Param("save_skeleton", "file_save", "", "Also write the skeleton to this JSON file (empty: do not)"),
        Param("save_skeleton_ply", "file_save", "", "Also write the skeleton as a PLY edge mesh (empty: do not)"),
    ],
)
def _generate_skeleton_by_geodesic_bands(ms, *, n_bands, prune_fraction, loop_tolerance, add_graph_layer,
                                         save_skeleton, save_skeleton_ply):
    from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

    data = adapter.current_data(ms)
    res = initialise_skeleton(data.vertices, data.faces, n_bands=n_bands, prune_fraction=prune_fraction,
                              loop_tolerance=loop_tolerance)
    layer = add_skeleton_layer(ms, res.skeleton, "skeleton")
    out = {"joints": _joints_dict(res.skeleton), "skeleton_mesh_id": int(layer),
           "extremities": dict(res.extremities), "body_height": res.body_height, "band_width": res.band_width,
           "genus": int(res.genus)}
    if add_graph_layer:
        nodes = list(res.graph.nodes)
        index = {u: i for i, u in enumerate(nodes)}
        pos = np.array([res.graph.nodes[u]["position"] for u in nodes])
        edges = np.array([(index[a], index[b]) for a, b in res.graph.edges], np.int64).reshape(-1, 2)
        out["graph_mesh_id"] = int(adapter.add_layer(ms, MeshData(pos, np.zeros((0, 3), np.int64)),
                                                     "skeleton graph", edges=edges))
    if save_skeleton:
        write_skeleton(save_skeleton, res.skeleton)
    if save_skeleton_ply:
        write_skeleton_ply(save_skeleton_ply, res.skeleton)
    return out


@custom_filter(
    "generate_skeleton_from_json_file",
    display_name="Skeleton: Load from JSON File",
    category="Create New Mesh Layer",
    description=("Read a skeleton JSON file (format tvm-skeleton, version 1) and add it as a new edge-mesh layer "
                 "(joints as vertices, bones as edges) so that it is drawn over the mesh. The file is validated: "
                 "a missing or unknown joint, NaN, a wrong type or a zero-length bone is refused with a message "
                 "naming the file and the joint."),
    reference="N. S. Lee 2008, thesis section 3.2",
    params=[Param("file_name", "file_open", "", "Skeleton JSON file to draw")],
)
def _generate_skeleton_from_json_file(ms, *, file_name):
    skel = read_skeleton(file_name)
    layer = add_skeleton_layer(ms, skel, "skeleton")
    return {"joints": _joints_dict(skel), "skeleton_mesh_id": int(layer)}
