"""The body model and the small types every stage uses (thesis 3.2).

Arrays only: numpy and scipy, never pymeshlab, and no other folder of the
package but :mod:`meshlab_filters.io.atomic` (to write files atomically).

- :mod:`~.body_model`: the 15 parts, 20 joints and 19 bones, part colours;
- :mod:`~.skeleton`: :class:`Skeleton` and its JSON file (format ``tvm-skeleton``);
- :mod:`~.mesh_data`: :class:`MeshData`, a mesh as arrays;
- :mod:`~.geometry`: areas, normals, distances, rotations, the one Kabsch, the
  generalised winding number (inside/outside a closed surface);
- :mod:`~.topology`: :class:`MeshTopology` of a frame (edges, adjacency, areas,
  normals) and its :class:`TopologyCache`; the one "unique edges";
- :mod:`~.geodesic`: geodesic (edge-graph) distances, :class:`GeodesicSolver`,
  and the band graph of a distance field;
- :mod:`~.validation`: the array validators of every public function.

The names below are read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["PART_NAMES", "PART_IDS", "N_PARTS", "JOINT_NAMES", "JOINT_INDEX", "N_JOINTS", "BONES",
                     "PART_COLORS", "part_color_table", "PART_PARENT", "PART_ORDER"], "body_model"),
    **dict.fromkeys(["Skeleton", "read_skeleton", "write_skeleton", "write_skeleton_ply", "skeleton_distance"],
                    "skeleton"),
    "MeshData": "mesh_data",
    **dict.fromkeys(["face_areas", "vertex_areas", "vertex_normals", "point_segment_distance", "rotation_between",
                     "rotation_angle_degrees", "best_rotation", "best_rigid_transform", "winding_number"], "geometry"),
    **dict.fromkeys(["MeshTopology", "TopologyCache", "mesh_topology", "unique_edges"], "topology"),
    **dict.fromkeys(["GeodesicSolver", "geodesic_distance", "geodesic_band_graph"], "geodesic"),
    "validate_mesh": "validation",
})
