"""Benchmark: batch throughput with 1 and 2 workers, and peak memory against sequence length.

Usage::

    python benchmarks/bench_batch.py [--sequences 4] [--frames 8] [--vertices 15000]
    python benchmarks/bench_batch.py --memory [--short 10] [--long 200] [--vertices 10000]

Throughput: the same sequences run by ``meshlab-filters batch`` with one worker
and with two, in the same run; the figure that matters is the ratio.
Memory: peak resident memory of one ``meshlab-filters track`` process on a
sequence of ``--short`` frames and one of ``--long`` frames (frames are
streamed: the peak must not grow with the length).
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


def _make(root: Path, name: str, motion: str, frames: int, vertices: int) -> Path:
    from meshlab_filters.synthetic import generate_sequence

    seq = generate_sequence(root / name, motion=motion, frames=frames, vertices=vertices, cameras=8, seed=11, progress=False)
    shutil.copy(seq / "gt" / "skeletons" / "frame_0001.json", seq / "init_skeleton.json")
    return seq


def throughput(args) -> dict:
    from meshlab_filters.pipeline.run_batch import run_batch

    work = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    motions = ["arm_swing", "walk", "run", "dance", "turn360", "touch"]
    for k in range(args.sequences):
        _make(work / "seqs", f"s{k}_{motions[k % len(motions)]}", motions[k % len(motions)], args.frames, args.vertices)
    out = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        s = run_batch(work / "seqs", work / f"out{workers}", workers=workers, progress=False)
        dt = time.perf_counter() - t0
        n = args.sequences * args.frames
        out[workers] = {"seconds": round(dt, 2), "frames": n, "frames_per_second": round(n / dt, 3),
                        "ok": s.ok}
    out["speedup_2_vs_1"] = round(out[2]["frames_per_second"] / out[1]["frames_per_second"], 3)
    shutil.rmtree(work, ignore_errors=True)
    return out


def _peak_rss_mb(cmd) -> tuple:
    """Peak resident memory (MB) of ``cmd``, measured by a fresh wrapper process."""
    probe = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, "
             "stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", probe, *cmd], capture_output=True, text=True, check=True)
    return int(out.stdout.strip()) / 1024.0, time.perf_counter() - t0


def memory(args) -> dict:
    work = Path(tempfile.mkdtemp(prefix="bench_mem_"))
    res = {}
    for n in (args.short, args.long):
        seq = _make(work, f"len{n}", "dance", n, args.vertices)
        cmd = [sys.executable, "-m", "meshlab_filters.cli.main", "track", str(seq / "frames"), "--out", str(work / f"out{n}"),
               "--skeleton", str(seq / "init_skeleton.json")]
        mb, dt = _peak_rss_mb(cmd)
        res[n] = {"peak_rss_mb": round(mb, 1), "seconds": round(dt, 1), "seconds_per_frame": round(dt / n, 3)}
    res["peak_ratio_long_vs_short"] = round(res[args.long]["peak_rss_mb"] / res[args.short]["peak_rss_mb"], 3)
    shutil.rmtree(work, ignore_errors=True)
    return res


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sequences", type=int, default=4)
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--vertices", type=int, default=15000)
    p.add_argument("--memory", action="store_true")
    p.add_argument("--short", type=int, default=10)
    p.add_argument("--long", type=int, default=200)
    args = p.parse_args()
    print(json.dumps(memory(args) if args.memory else throughput(args), indent=1))


if __name__ == "__main__":
    main()
