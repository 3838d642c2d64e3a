"""Benchmark: the cost of running our filters through the MeshLab bridge plugin.

Usage::

    python benchmarks/bench_meshlab_plugin.py [--vertices 30000] [--repeat 3]

One synthetic frame, the segmentation filter (with the frame's true skeleton
file, so the work is the same everywhere) and the mixed preset
``cleanup_then_segment.mlx``, timed in the same run:

* ``registry``: ``MeshSet.compute_segmentation_by_skeleton_per_vertex`` (the
  pure-Python registry on a pymeshlab MeshSet) - the baseline;
* ``array_document``: :func:`meshlab_filters.plugin_bridge.apply` on an
  ArrayDocument (what the plugin runs, without MeshLab);
* ``pymeshlab_plugin``: ``MeshSet.apply_filter`` of the C++ bridge loaded with
  ``pymeshlab.load_plugin`` (in a child process; the load itself is timed apart);
* ``meshlabserver``: the whole ``meshlabserver`` process (MeshLab 2020.09,
  plugin start-up and Python start-up included) running the preset, against
  ``run_preset`` in this process.

Figures are ratios to the baseline measured in the same run. Needs the plugin
built and installed (``meshlab-filters meshlab-plugin install`` and
``... build --target pymeshlab``); missing targets are reported as skipped.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import pymeshlab
from meshlab_filters.meshlab import plugin_build as mpc
mpc.load_pymeshlab_plugin(sys.argv[1])
load = time.perf_counter() - t0
times = []
for _ in range(int(sys.argv[4])):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sys.argv[2])
    t = time.perf_counter()
    ms.apply_filter("compute_segmentation_by_skeleton_per_vertex", skeleton_file=sys.argv[3])
    times.append(time.perf_counter() - t)
print(json.dumps({"load": load, "times": times}))
"""


def _best(f, repeat):
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out.append(time.perf_counter() - t)
    return min(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vertices", type=int, default=30000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    import pymeshlab

    import meshlab_filters
    from meshlab_filters.meshlab import adapter, plugin_bridge
    from meshlab_filters.meshlab import plugin_build as mpc
    from meshlab_filters.meshlab.array_document import ArrayDocument, ArrayMesh
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import write_skeleton
    from meshlab_filters.synthetic import generate_frame
    from meshlab_filters.meshlab.mlx import shipped_preset_path

    work = Path(tempfile.mkdtemp(prefix="bench_plugin_"))
    fr = generate_frame(5, motion="walk", frames=20, vertices=args.vertices)
    frame = work / "frame.ply"
    adapter.save_mesh(frame, MeshData(fr.vertices, fr.faces))
    skel = work / "skeleton.json"
    write_skeleton(skel, fr.skeleton)
    res = {"vertices": len(fr.vertices), "faces": len(fr.faces), "repeat": args.repeat}

    def registry():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(frame))
        ms.compute_segmentation_by_skeleton_per_vertex(skeleton_file=str(skel))

    def array_document():
        ms = pymeshlab.MeshSet()  # same loading work as the baseline
        ms.load_new_mesh(str(frame))
        m = ms.current_mesh()
        doc = ArrayDocument({0: ArrayMesh(m.vertex_matrix(), m.face_matrix())})
        plugin_bridge.apply("compute_segmentation_by_skeleton_per_vertex", doc, {"skeleton_file": str(skel)})

    base = _best(registry, args.repeat)
    res["registry_s"] = base
    res["array_document_ratio"] = _best(array_document, args.repeat) / base

    try:
        plugin = mpc.built_pymeshlab_plugin()
        proc = subprocess.run([sys.executable, "-c", _CHILD, str(plugin), str(frame), str(skel), str(args.repeat)],
                              capture_output=True, text=True, timeout=1200, check=True)
        child = json.loads(proc.stdout.strip().splitlines()[-1])
        res["pymeshlab_plugin_load_s"] = child["load"]
        res["pymeshlab_plugin_filter_ratio"] = min(child["times"]) / base
    except mpc.PrerequisiteError as exc:
        res["pymeshlab_plugin"] = f"skipped: {exc}"

    preset = shipped_preset_path("cleanup_then_segment")

    def run_preset():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(frame))
        with adapter.quiet_stdout():
            meshlab_filters.run_preset(ms, str(preset))
        ms.save_current_mesh(str(work / "py.ply"))

    res["run_preset_s"] = preset_base = _best(run_preset, args.repeat)
    if shutil.which("meshlabserver") and (mpc.DEBIAN_PLUGIN_DIR / mpc.PLUGIN_FILE).is_file():
        script = work / "script_2020.mlx"
        script.write_text(mpc.preset_for_meshlab_2020(preset.read_text(encoding="utf-8")), encoding="utf-8")

        def server():
            mpc.run_meshlabserver(["-i", str(frame), "-o", str(work / "ml.ply"), "-m", "vc", "vq", "-s", str(script)])

        res["meshlabserver_process_ratio"] = _best(server, args.repeat) / preset_base
    else:
        res["meshlabserver"] = "skipped: meshlabserver or the installed plugin missing"
    print(json.dumps(res, indent=1))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
