"""Folder runs: a sequence's frames in, a run folder out (resumable, atomic, parallel).

- :mod:`~.track_folder`: segment and track every frame of a sequence
  (``track_folder.track_folder``; the name here is the module);
- :mod:`~.register_folder`: register the parts of a tracked run over time;
- :mod:`~.run_frames`: the frame runner (resume, process pool, per-frame failures);
- :mod:`~.run_preset_on_sequence`: an MLX preset on every frame;
- :mod:`~.run_batch`: many sequences (process pool or Dask);
- :mod:`~.demo`: the main job on synthetic data, every stage;
- :mod:`~.transfer_motion`: the tracked motion replayed on a synthetic body (thesis 5.3).

May touch every folder but :mod:`meshlab_filters.cli` (the library never calls
the command line); meshes are read and written through
:mod:`meshlab_filters.meshlab.adapter`, whose pymeshlab is imported on first use.
The names below are read from their modules on first use.
"""
from meshlab_filters._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(__name__, {
    "track_folder": "track_folder",
    "register_tracked_folder": "register_folder",
    "run_frames": "run_frames",
    **dict.fromkeys(["RunSummary", "run_frames_parallel"], "run_frames"),
    "run_preset_on_sequence": "run_preset_on_sequence",
    "run_batch": "run_batch",
    **dict.fromkeys(["find_sequences", "process_sequence", "BatchSummary", "BatchError"], "run_batch"),
    **dict.fromkeys(["run_demo", "DemoError"], "demo"),
    **dict.fromkeys(["transfer_motion", "TransferError", "TransferSummary"], "transfer_motion"),
})
