"""Benchmark of thesis 4.3.1: fused-limb skeletons from geodesic bands.

    python benchmarks/bench_fused_limb_skeletons.py [--frames 16,20,24,30] [--bodies procedural,makehuman]

For fused ``touch`` frames (hands on the thighs), ground-truth labels, and a start whose four limb
chains are turned 25 degrees about their roots: joint error of the limb joints before and after
re-extraction (% of height), and the time of one call against pymeshlab loading and saving the same
frame (the same run, so the ratio is what to read).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="16,20,24,30")
    ap.add_argument("--bodies", default="procedural,makehuman")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    import pymeshlab

    from meshlab_filters.meshlab import adapter
    from meshlab_filters.skeleton.extract_fused_limb_skeletons import LIMB_CHAINS, fused_limb_skeletons
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.segmentation.segment_by_skeleton import mesh_topology
    from meshlab_filters.synthetic import generate_frame
    from test_fused_limb_skeletons import _limbs_turned

    print("| body | frame | vertices | limbs re-extracted | limb joints before, mean / worst % | after, mean / worst % "
          "| one call ms | pymeshlab load+save ms | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for body in args.bodies.split(","):
        for k in (int(x) for x in args.frames.split(",")):
            fr = generate_frame(k, motion="touch", frames=40, vertices=30000, body=body)
            truth = fr.skeleton
            h = truth.height()
            wrong = _limbs_turned(truth, 25)
            topo = mesh_topology(fr.vertices, fr.faces)

            def call():
                return fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, wrong, topology=topo,
                                            lengths=truth.bone_lengths())

            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "frame.ply"
                adapter.save_mesh(path, MeshData(fr.vertices, fr.faces))

                def load_save():
                    ms = pymeshlab.MeshSet()
                    ms.load_new_mesh(str(path))
                    ms.save_current_mesh(str(Path(tmp) / "copy.ply"))

                t_call, t_io = [], []
                for _ in range(args.repeats):
                    t = time.perf_counter(); res = call(); t_call.append(time.perf_counter() - t)
                    t = time.perf_counter(); load_save(); t_io.append(time.perf_counter() - t)
            joints = [j for g in res.limbs for j in LIMB_CHAINS[g][1]]
            if not joints:
                print(f"| {body} | {k} | {len(fr.vertices)} | none (no limb touches another) | | | | | |")
                continue
            before = [100 * np.linalg.norm(wrong[j] - truth[j]) / h for j in joints]
            after = [100 * np.linalg.norm(res.skeleton[j] - truth[j]) / h for j in joints]
            mc, mi = statistics.median(t_call), statistics.median(t_io)
            print(f"| {body} | {k} | {len(fr.vertices)} | {', '.join(res.limbs)} | {np.mean(before):.1f} / {max(before):.1f} "
                  f"| {np.mean(after):.1f} / {max(after):.1f} | {1000 * mc:.0f} | {1000 * mi:.0f} | {mc / mi:.1f}× |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
