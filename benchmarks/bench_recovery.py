"""Benchmark of tracking recovery (issue 18): corrupt one frame's skeleton, watch the next three frames.

For each real-motion sequence of ``bench_real_motion.py`` (made there, reused here read-only), the
tracker (true first skeleton) tracks frames 1..K; then the skeleton of frame K in its history is
replaced by a wrong one, and frames K+1..K+3 are tracked from it:

* ``arms_swapped``: the left and right arm joints exchanged;
* ``leg_90``: the left knee, ankle and toe turned 90 degrees about the hip line;
* ``shift_20``: every joint moved by 20 % of the body height.

The table gives the worst joint error (% of height) in each of the three frames, with the recovery
mechanisms on (the defaults) and off (``recover_limbs``, ``reanchor_trunk``, ``correct_sides``,
``keep_better_start``, ``reinitialise``, ``keep_limbs_inside``, ``pull_tips_inside`` all False: the tracker before
issue 18). Target: back under 10 % within 3 frames.
A second table gives the seconds per frame of the first K frames, on and off, in the same run.

Usage::

    python benchmarks/bench_recovery.py --data DIR [--frame 10] [--only spin,walk]
"""
from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

from bench_real_motion import SEQUENCES
from bench_segmentation import load_sequence
from meshlab_filters.model.body_model import JOINT_INDEX
from meshlab_filters.tracking.track_frame import SequenceTracker

OFF = dict(recover_limbs=False, reanchor_trunk=False, correct_sides=False, keep_better_start=False,
           reinitialise=False, keep_limbs_inside=False, pull_tips_inside=False)


def swap_arms(s):
    out = s.copy()
    for n in ("shoulder", "elbow", "wrist", "hand_tip"):
        a, b = JOINT_INDEX["l_" + n], JOINT_INDEX["r_" + n]
        out.joints[[a, b]] = s.joints[[b, a]]
    return out


def leg_90(s):
    out = s.copy()
    up = s["neck"] - s["pelvis"]
    up /= np.linalg.norm(up)
    side = s["l_hip"] - s["r_hip"]
    side -= (side @ up) * up
    k = side / np.linalg.norm(side)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + K + K @ K
    for j in ("l_knee", "l_ankle", "l_toe"):
        out.joints[JOINT_INDEX[j]] = s["l_hip"] + R @ (s[j] - s["l_hip"])
    return out


def shift_20(s):
    out = s.copy()
    d = np.array([1.0, 0.0, 0.3])
    out.joints = out.joints + 0.2 * s.height() * d / np.linalg.norm(d)
    return out


CORRUPTIONS = {"arms_swapped": swap_arms, "leg_90": leg_90, "shift_20": shift_20}


def worst(skel, truth) -> float:
    return float(np.linalg.norm(skel.joints - truth.joints, axis=1).max() / truth.height())


def run(frames, k: int, options: dict) -> tuple[dict, float]:
    """The worst joint errors after each corruption, and the seconds per frame of the first ``k`` frames."""
    tr = SequenceTracker(**options)
    t0 = time.perf_counter()
    for i, fr in enumerate(frames[:k]):
        tr.track(fr["v"], fr["f"], initial_skeleton=fr["s"] if i == 0 else None)
    seconds = (time.perf_counter() - t0) / k
    out = {}
    for name, corrupt in CORRUPTIONS.items():
        t = copy.deepcopy(tr)
        t.history[-1] = corrupt(t.history[-1])
        out[name] = [worst(t.track(fr["v"], fr["f"]).skeleton, fr["s"]) for fr in frames[k:k + 3]]
    return out, seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, type=Path)
    ap.add_argument("--frame", type=int, default=10, help="frame whose skeleton is corrupted (default 10)")
    ap.add_argument("--only", default="", help="comma-separated sequence names")
    a = ap.parse_args(argv)
    only = set(filter(None, a.only.split(",")))
    timing = []
    print("| sequence | body | corruption | worst joint % (frames K+1, K+2, K+3), recovery on | recovered "
          "within 3 frames | same, recovery off |")
    print("|---|---|---|---|---|---|")
    for seq in SEQUENCES:
        name, body = seq[0], seq[4]
        if only and name not in only:
            continue
        d = a.data / f"real_{name}_{body}"
        if not d.is_dir():
            print(f"skipping {d}: not made (run bench_real_motion.py --data {a.data} first)", file=sys.stderr)
            continue
        frames = list(load_sequence(d, limit=a.frame + 3))
        (on, t_on), (off, t_off) = run(frames, a.frame, {}), run(frames, a.frame, OFF)
        timing.append((name, body, t_on, t_off))
        for c in CORRUPTIONS:
            fmt = lambda xs: ", ".join(f"{100 * x:.1f}" for x in xs)
            print(f"| {name} | {body} | {c} | {fmt(on[c])} | {'yes' if on[c][-1] < 0.10 else 'no'} | {fmt(off[c])} |",
                  flush=True)
    print("\n| sequence | body | s/frame, recovery on | s/frame, off | ratio |\n|---|---|---|---|---|")
    for name, body, t_on, t_off in timing:
        print(f"| {name} | {body} | {t_on:.2f} | {t_off:.2f} | {t_on / t_off:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
