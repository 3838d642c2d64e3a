"""Benchmark: time to make one synthetic TVM frame (target: 30,000 vertices in <= 2 s on 2 cores).

For each body, frames spread over a ``turn360`` sequence are generated in
memory (``generate_frame``) after one warm-up frame (the rig build is cached
per process and reported separately).  Reported: median wall time, median CPU
time of this process, the median of every stage, and, as a same-run baseline,
the same frames with the naive single-level visual-hull carving (every voxel
of the full grid projected into every camera).

Run::

    python benchmarks/bench_synthetic.py [--frames 7] [--bodies procedural makehuman] [--vertices 30000]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time


def _frames(n: int, total: int = 40) -> list[int]:
    return sorted({1 + round(k * (total - 1) / max(n - 1, 1)) for k in range(n)})


def run_body(body: str, *, frames: int, vertices: int, motion: str, baseline: bool) -> dict:
    from meshlab_filters.synthetic import generate_frame, get_body
    import meshlab_filters.synthetic.reconstruct_visual_hull as rv

    t0 = time.perf_counter()
    get_body(body)
    build = time.perf_counter() - t0
    generate_frame(1, motion=motion, body=body, vertices=vertices)   # warm-up
    idx = _frames(frames)

    def measure():
        wall, cpu, stages, counts = [], [], {}, []
        for i in idx:
            w0, c0 = time.perf_counter(), time.process_time()
            fr = generate_frame(i, motion=motion, body=body, vertices=vertices)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
            counts.append(len(fr.vertices))
            for k, v in fr.timings.items():
                stages.setdefault(k, []).append(v)
        return {"wall_median": statistics.median(wall), "wall_max": max(wall), "cpu_median": statistics.median(cpu),
                "stages_median": {k: statistics.median(v) for k, v in stages.items()},
                "vertices_median": statistics.median(counts)}

    out = {"body": body, "build_seconds": build, "frames": idx, "load_before": os.getloadavg()[0]}
    out["optimised"] = measure()
    if baseline:
        original = rv.carve_visual_hull

        def naive(*a, **k):
            k["coarse_to_fine"] = False
            return original(*a, **k)

        rv.carve_visual_hull = naive
        try:
            out["naive_carving"] = measure()
        finally:
            rv.carve_visual_hull = original
        out["speedup_wall"] = out["naive_carving"]["wall_median"] / out["optimised"]["wall_median"]
        out["speedup_carving"] = (out["naive_carving"]["stages_median"]["carving"]
                                  / out["optimised"]["stages_median"]["carving"])
    out["load_after"] = os.getloadavg()[0]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=7)
    ap.add_argument("--bodies", nargs="*", default=["procedural", "makehuman"])
    ap.add_argument("--vertices", type=int, default=30000)
    ap.add_argument("--motion", default="turn360")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--json", help="also write the raw results here")
    args = ap.parse_args(argv)
    results = []
    for b in args.bodies:
        try:
            results.append(run_body(b, frames=args.frames, vertices=args.vertices, motion=args.motion,
                                    baseline=not args.no_baseline))
        except ImportError as exc:
            print(f"skipping {b}: {exc}")
    for r in results:
        o = r["optimised"]
        print(f"\n## {r['body']} body: {args.motion}, {args.vertices} target vertices, frames {r['frames']}")
        print(f"load average {r['load_before']:.2f} -> {r['load_after']:.2f}; rig build (once per process) "
              f"{r['build_seconds']:.2f} s")
        print(f"median wall {o['wall_median']:.3f} s (max {o['wall_max']:.3f}), median CPU {o['cpu_median']:.3f} s, "
              f"median vertices {o['vertices_median']:.0f}")
        print("| stage | median s |\n|---|---|")
        for k, v in o["stages_median"].items():
            print(f"| {k} | {v:.3f} |")
        if "naive_carving" in r:
            n = r["naive_carving"]
            print(f"baseline (naive full-grid carving, same run): median wall {n['wall_median']:.3f} s, carving "
                  f"{n['stages_median']['carving']:.3f} s -> speed-up x{r['speedup_wall']:.2f} per frame, "
                  f"x{r['speedup_carving']:.2f} on carving")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
