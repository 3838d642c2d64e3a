"""Benchmark: a 2-million-vertex frame inside an ordinary sequence.

Usage::

    python benchmarks/bench_large_frame.py [--subdivisions 3]

Makes a 3-frame synthetic ``walk`` sequence (30k vertices), replaces frame 2
by its own midpoint subdivision (about 2 million vertices, same shape), and
runs ``meshlab-filters track`` on it, measuring the peak resident memory and
time of the process against the same run on the unmodified sequence. Checks
that every input vertex of the big frame got a label.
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

import numpy as np


def _peak(cmd):
    probe = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, "
             "stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, r.returncode)")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", probe, *cmd], capture_output=True, text=True, check=True).stdout.split()
    return int(out[0]) / 1024.0, int(out[1]), time.perf_counter() - t0


def main():
    import pymeshlab

    from meshlab_filters.synthetic import generate_sequence

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--subdivisions", type=int, default=3)
    args = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_large_"))
    seq = generate_sequence(work / "seq", motion="walk", frames=3, vertices=30000, seed=4, progress=False)
    init = seq / "gt" / "skeletons" / "frame_0001.json"
    big = work / "big"
    shutil.copytree(seq / "frames", big)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(big / "frame_0002.ply"))
    import meshlab_filters

    meshlab_filters.run_preset(ms, "cleanup")  # subdivision needs a manifold
    ms.meshing_surface_subdivision_midpoint(iterations=args.subdivisions, threshold=pymeshlab.PercentageValue(0))
    n_big = ms.current_mesh().vertex_number()
    ms.save_current_mesh(str(big / "frame_0002.ply"), save_vertex_color=True)
    res = {"big_frame_vertices": n_big, "big_frame_faces": ms.current_mesh().face_number()}
    del ms
    for name, frames in (("normal", seq / "frames"), ("with_big_frame", big)):
        out = work / f"out_{name}"
        mb, code, dt = _peak([sys.executable, "-m", "meshlab_filters.cli.main", "track", str(frames), "--out", str(out),
                              "--skeleton", str(init)])
        res[name] = {"peak_rss_mb": round(mb, 1), "seconds": round(dt, 2), "exit": code}
    lab = np.load(work / "out_with_big_frame" / "labels" / "frame_0002.npy")
    rep = json.loads((work / "out_with_big_frame" / "report.json").read_text())["stages"]["track"]["frames"]["frame_0002"]
    res["big_frame_labels"] = int(len(lab))
    res["big_frame_labelled_share"] = round(float(np.mean(lab > 0)), 4)
    res["big_frame_repairs"] = rep.get("repairs")
    res["peak_ratio"] = round(res["with_big_frame"]["peak_rss_mb"] / res["normal"]["peak_rss_mb"], 2)
    res["time_ratio"] = round(res["with_big_frame"]["seconds"] / res["normal"]["seconds"], 2)
    print(json.dumps(res, indent=1))
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
