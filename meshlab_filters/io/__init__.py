"""The files of a run: the output folder, what is read back from it, and the exports.

- :mod:`~.run_folder`: the layout of a sequence's output folder (the data
  contract), :class:`RunLayout` (paths) and :class:`RunFolder` (lock,
  ``report.json``, resume); the only module that spells a folder name;
- :mod:`~.run_data`: :func:`load_run`, a finished run as arrays;
- :mod:`~.atomic`: atomic writes (temporary file, then rename);
- :mod:`~.export_bvh`: the tracked motion as BVH;
- :mod:`~.export_meshlab_project`: MeshLab project files (``.mlp``) per frame;
- :mod:`~.export_labelled`: each input mesh with its labels, in its own format
  (the function is ``export_labelled.export_labelled``; the name here is the module);
- :mod:`~.write_report`: the HTML report (``write_report.write_report``, likewise);
- :mod:`~.render_previews`: preview pictures (numpy renderer);
- :mod:`~.read_mesh` and :mod:`~.write_mesh`: PLY/OBJ/OFF read and binary PLY
  written with numpy, giving pymeshlab's arrays and bytes (the adapter uses
  them where no MeshSet is needed, and pymeshlab for everything else).

Files and arrays: the array folders of the package, and mesh files through
:mod:`meshlab_filters.meshlab.adapter`, whose pymeshlab is imported on first
use only (importing this folder never imports pymeshlab). The names below are
read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    **dict.fromkeys(["RunLayout", "RunFolder", "list_frames", "natural_key", "record_stage", "SequenceError",
                     "RunLockedError"], "run_folder"),
    **dict.fromkeys(["load_run", "Run", "Frame", "RunFolderError"], "run_data"),
    **dict.fromkeys(["atomic_path", "atomic_write_text", "atomic_write_bytes", "atomic_save_npy"], "atomic"),
    **dict.fromkeys(["write_bvh", "export_run_bvh", "skeletons_to_bvh", "BVHMotion", "BVHExportError"],
                    "export_bvh"),
    **dict.fromkeys(["export_meshlab", "ExportError"], "export_meshlab_project"),
    "export_labelled": "export_labelled",
    **dict.fromkeys(["write_labelled_mesh", "LabelledExportError"], "export_labelled"),
    "write_report": "write_report",
    "ReportError": "write_report",
    **dict.fromkeys(["render_preview", "write_run_previews"], "render_previews"),
    **dict.fromkeys(["read_mesh_arrays", "MeshArrays"], "read_mesh"),
    **dict.fromkeys(["write_ply", "ply_bytes"], "write_mesh"),
})
