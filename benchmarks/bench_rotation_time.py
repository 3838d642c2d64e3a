"""Time per frame of ``register`` (default method) at this tree against a baseline commit, interleaved on the same input.

Usage (from the repository root)::

    python benchmarks/bench_rotation_time.py --work /tmp/rot2-bench --baseline 168e009
        [--sequences turn360 walk ...] [--rounds 3] [--scratch /tmp/rot-time]

``WORK/SEQ/tracked`` are the tracked folders of ``benchmarks/bench_kinematic_rotations.py``. The baseline
commit's package is exported once (``git archive``) into ``SCRATCH/src_<ref>``. For every round and
sequence, each side registers a fresh copy of ``tracked`` (in ``--scratch``, never in WORK) in its own
interpreter (``PYTHONPATH`` = the exported tree, or this one) with
:func:`~meshlab_filters.pipeline.register_folder.register_tracked_folder` and its defaults; the time is its
``seconds`` (reading the meshes included, not the interpreter's start). The two sides alternate which goes
first from round to round.

Prints per sequence the median seconds per frame of each side and their ratio, then the median ratio.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_CHILD = ("import json, sys; from meshlab_filters.pipeline.register_folder import register_tracked_folder; "
          "s = register_tracked_folder(sys.argv[1], progress=False, force=True); print(json.dumps(s))")


def export(ref: str, scratch: Path) -> Path:
    """The package of commit ``ref`` in ``scratch/src_<ref>`` (made once)."""
    dest = scratch / f"src_{ref}"
    if not (dest / "meshlab_filters").is_dir():
        dest.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "meshlab_filters"], check=True,
                                 stdout=subprocess.PIPE).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def register_seconds(src: Path, tracked: Path, dest: Path) -> float:
    """Seconds per frame of one ``register_tracked_folder`` run of the package in ``src`` on a copy of ``tracked``."""
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(tracked, dest)
    env = dict(os.environ, PYTHONPATH=str(src), PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-c", _CHILD, str(dest)], check=True, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True).stdout
    summary = json.loads(out.strip().splitlines()[-1])
    return summary["seconds"] / summary["frames"]


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--baseline", required=True, help="commit to compare with (e.g. 168e009)")
    ap.add_argument("--sequences", nargs="+", default=["turn360", "walk", "walk_makehuman", "real_turn",
                                                       "real_walk_makehuman"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--scratch", type=Path, default=Path("/tmp/rot-time"))
    args = ap.parse_args(argv)
    sides = {"baseline": export(args.baseline, args.scratch), "this tree": ROOT}
    times: dict = {s: {side: [] for side in sides} for s in args.sequences}
    for r in range(args.rounds):
        for seq in args.sequences:
            order = list(sides) if r % 2 == 0 else list(sides)[::-1]
            for side in order:
                t = register_seconds(sides[side], args.work / seq / "tracked", args.scratch / f"{seq}_{side.split()[0]}")
                times[seq][side].append(t)
                print(f"round {r + 1} {seq} {side}: {t:.4f} s per frame", file=sys.stderr, flush=True)
    lines = [f"| sequence | baseline {args.baseline}, s per frame (median of {args.rounds}) | this tree | ratio |",
             "|---|---:|---:|---:|"]
    ratios = []
    for seq, t in times.items():
        b, a = statistics.median(t["baseline"]), statistics.median(t["this tree"])
        ratios.append(a / b)
        lines.append(f"| {seq} | {b:.3f} | {a:.3f} | {a / b:.2f} |")
    lines.append(f"| **median** | | | **{statistics.median(ratios):.2f}** |")
    text = "\n".join(lines)
    print(text)
    return text


if __name__ == "__main__":
    main()
