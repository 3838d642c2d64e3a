"""MeshLab glue: the only folder that imports pymeshlab.

- :mod:`~.adapter`: :class:`pymeshlab.MeshSet` <-> arrays, mesh files (pymeshlab
  is imported on first use, so the GUI plugin can run without it);
- :mod:`~.array_document`: :class:`ArrayDocument`, a MeshSet made of arrays, for
  the MeshLab GUI process (never pymeshlab);
- :mod:`~.registry`: declared custom filters (typed parameters, pymeshlab's name
  grammar, deprecated names, one record per MeshSet);
- :mod:`~.filters`: the filters themselves, thin wrappers of the array code;
- :mod:`~.mlx`: MLX presets (read, check, run, record);
- :mod:`~.pymeshlab_hook`: the MeshSet methods, installed when pymeshlab is imported;
- :mod:`~.plugin_bridge` and :mod:`~.plugin_build`: the MeshLab bridge plugin
  (Python side; build and installation);
- :mod:`~.docs_tables`: the README's filter table.

May touch everything in the package; importing it imports no pymeshlab (every
module imports it lazily). The names below are read from their modules on
first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["Param", "FilterSpec", "custom_filter", "deprecated_alias", "get_filter", "filter_list",
                     "filter_specs", "print_filter_list", "print_filter_parameter_list", "install_filters",
                     "apply_custom_filter", "MeshSetRecord", "meshset_record"], "registry"),
    **dict.fromkeys(["Preset", "PresetStep", "PresetParam", "read_preset", "write_preset", "check_preset",
                     "run_preset", "save_filter_script", "recorded_preset", "shipped_presets",
                     "shipped_preset_path"], "mlx"),
    **dict.fromkeys(["load_mesh", "save_mesh", "load_meshset", "mesh_to_data", "data_to_mesh", "current_data",
                     "write_vertex_results", "add_layer", "replace_current_mesh", "set_layer_transform"],
                    "adapter"),
    **dict.fromkeys(["ArrayDocument", "ArrayMesh"], "array_document"),
    **dict.fromkeys(["build_plugin", "install_plugin", "load_pymeshlab_plugin", "PrerequisiteError"],
                    "plugin_build"),
})
