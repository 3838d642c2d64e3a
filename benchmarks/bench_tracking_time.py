"""Time per frame of the tracker with the issue-18 recovery on and off, interleaved in one run.

Usage::

    python benchmarks/bench_tracking_time.py --data DIR [--only spin,turn] [--frames 20] [--rounds 2] [--cpu]

``DIR`` holds the real-motion sequences of ``bench_real_motion.py``. Each round tracks the first
``--frames`` frames of every sequence with the defaults, then with ``recover_limbs``, ``reanchor_trunk``,
``correct_sides``, ``keep_better_start``, ``reinitialise``, ``keep_limbs_inside`` and ``pull_tips_inside`` off
(the tracker before issue 18), from the
true first skeleton; the median over rounds of the seconds per frame is printed with their ratio.
Loading is not timed.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from bench_real_motion import SEQUENCES
from bench_recovery import OFF
from bench_segmentation import load_sequence
from meshlab_filters.tracking.track_frame import SequenceTracker


def seconds_per_frame(frames, options, clock=time.perf_counter) -> float:
    tr = SequenceTracker(**options)
    t0 = clock()
    for i, fr in enumerate(frames):
        tr.track(fr["v"], fr["f"], initial_skeleton=fr["s"] if i == 0 else None)
    return (clock() - t0) / len(frames)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--only", default="")
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--cpu", action="store_true",
                    help="CPU time of the process instead of the wall clock (steadier on a shared machine)")
    a = ap.parse_args(argv)
    clock = time.process_time if a.cpu else time.perf_counter
    only = set(filter(None, a.only.split(",")))
    print("| sequence | body | s/frame, recovery on | s/frame, off | ratio |\n|---|---|---|---|---|")
    ratios = []
    for seq in SEQUENCES:
        name, body = seq[0], seq[4]
        d = a.data / f"real_{name}_{body}"
        if (only and name not in only) or not d.is_dir():
            continue
        frames = list(load_sequence(d, limit=a.frames))
        on, off = [], []
        for _ in range(a.rounds):
            on.append(seconds_per_frame(frames, {}, clock))
            off.append(seconds_per_frame(frames, OFF, clock))
        t_on, t_off = statistics.median(on), statistics.median(off)
        ratios.append(t_on / t_off)
        print(f"| {name} | {body} | {t_on:.3f} | {t_off:.3f} | {t_on / t_off:.2f} |", flush=True)
    if ratios:
        print(f"\nmedian ratio {statistics.median(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
