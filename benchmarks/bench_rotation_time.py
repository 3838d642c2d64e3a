"""Time per frame of ``register`` (method chain) with this round's defaults against the previous defaults, interleaved.

Usage (from the repository root)::

    python benchmarks/bench_rotation_time.py --work /tmp/rot2-bench [--sequences turn360 walk real_turn]
        [--rounds 3] [--scratch /tmp/rot-time]

``WORK/SEQ/tracked`` are the tracked folders of ``benchmarks/bench_kinematic_rotations.py``. For every round
and sequence, each variant registers a fresh copy of ``tracked`` (in ``--scratch``, never in WORK) with
:func:`~meshlab_filters.pipeline.register_folder.register_tracked_folder` (reading the meshes included,
the command's ``seconds``), the two variants one after the other:

- *before*: ``torso_smoothing=0, icp_window=None, min_limb_twist_conditioning=None``, which gives bit for bit
  the rotations of the defaults before issue 17's second round (checked on the benchmark's walk and real
  turn against a registration made at commit 168e009);
- *after*: the defaults.

Prints per sequence the median seconds per frame of each and their ratio, then the median ratio.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
from pathlib import Path

from meshlab_filters.pipeline.register_folder import register_tracked_folder

BEFORE = dict(torso_smoothing=0, icp_window=None, min_limb_twist_conditioning=None)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--sequences", nargs="+", default=["turn360", "walk", "walk_makehuman", "real_turn",
                                                       "real_walk_makehuman"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--scratch", type=Path, default=Path("/tmp/rot-time"))
    args = ap.parse_args(argv)
    times: dict = {s: {"before": [], "after": []} for s in args.sequences}
    for r in range(args.rounds):
        for seq in args.sequences:
            for variant, kw in (("before", BEFORE), ("after", {})) if r % 2 == 0 else (("after", {}), ("before", BEFORE)):
                d = args.scratch / f"{seq}_{variant}"
                if d.exists():
                    shutil.rmtree(d)
                shutil.copytree(args.work / seq / "tracked", d)
                summary = register_tracked_folder(d, progress=False, force=True, **kw)
                times[seq][variant].append(summary["seconds"] / summary["frames"])
                print(f"round {r + 1} {seq} {variant}: {times[seq][variant][-1]:.4f} s per frame", file=sys.stderr,
                      flush=True)
    lines = ["| sequence | before, s per frame (median) | after | after / before |", "|---|---:|---:|---:|"]
    ratios = []
    for seq, t in times.items():
        b, a = statistics.median(t["before"]), statistics.median(t["after"])
        ratios.append(a / b)
        lines.append(f"| {seq} | {b:.3f} | {a:.3f} | {a / b:.2f} |")
    lines.append(f"| **median** | | | **{statistics.median(ratios):.2f}** |")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
