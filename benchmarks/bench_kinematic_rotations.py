"""Rotation error per part: the kinematic chain (true and tracked joints) against today's registration (issue 17).

Usage (from the repository root)::

    python benchmarks/bench_kinematic_rotations.py [--work /tmp/k1] [--motions turn360 walk]
        [--body procedural] [--frames 20] [--vertices 8000] [--markdown FILE]

For every motion, in ``WORK/MOTION`` (each step skipped when its folder exists):

1. ``meshlab-filters synth --motion MOTION --frames 20 --vertices 8000 --body BODY --out WORK/MOTION``
   (``frames/``, ``gt/skeletons/*.json`` with the true rotations);
2. ``meshlab-filters track WORK/MOTION/frames --out WORK/MOTION/tracked
   --skeleton WORK/MOTION/gt/skeletons/frame_0001.json --workers 1``;
3. a copy of ``tracked`` to ``registered`` and ``meshlab-filters register WORK/MOTION/registered``
   (defaults; it rewrites the copy's skeletons, so ``tracked`` keeps the tracked joints).

Then, per part, the angle of ``R_est @ R_true.T`` (degrees), mean over all frames
(frame 1 is the reference, error 0 by construction for every method), for
(a) :func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations` of the TRUE
joints, (b) of the TRACKED joints, (c) the rotations ``register`` writes (a part it could not
measure in a frame is left out of that frame's mean; the count is shown).
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.model.skeleton import read_skeleton
from meshlab_filters.registration.kinematic_rotations import kinematic_rotations

GROUPS = {"head": ("head",), "torso": ("chest", "body"),
          "arms": tuple(f"{s}_{p}" for s in "lr" for p in ("upper_arm", "lower_arm", "hand")),
          "legs": tuple(f"{s}_{p}" for s in "lr" for p in ("upper_leg", "lower_leg", "foot"))}


def _cli(*args):
    exe = shutil.which("meshlab-filters") or str(Path(sys.executable).with_name("meshlab-filters"))
    cmd = [exe, *map(str, args)]
    print("$ meshlab-filters", " ".join(cmd[1:]), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def prepare(work: Path, motion: str, body: str, frames: int, vertices: int) -> Path:
    d = work / motion if body == "procedural" else work / f"{motion}_{body}"
    if not (d / "gt" / "skeletons").is_dir():
        _cli("synth", "--motion", motion, "--frames", frames, "--vertices", vertices, "--body", body, "--out", d,
             "--no-progress")
    if not (d / "tracked" / "skeletons").is_dir():
        _cli("track", d / "frames", "--out", d / "tracked", "--skeleton", d / "gt" / "skeletons" / "frame_0001.json",
             "--workers", 1)
    if not (d / "registered" / "report.json").is_file():
        if (d / "registered").exists():
            shutil.rmtree(d / "registered")
        shutil.copytree(d / "tracked", d / "registered")
        _cli("register", d / "registered")
    return d


def _skeletons(folder: Path):
    return [read_skeleton(p) for p in sorted(folder.glob("frame_*.json"))]


def errors(d: Path) -> dict:
    """``{method: (n_frames, 15) degrees (NaN = not measured)}`` for one prepared sequence."""
    gt = _skeletons(d / "gt" / "skeletons")
    tracked = _skeletons(d / "tracked" / "skeletons")
    registered = _skeletons(d / "registered" / "skeletons")
    n = min(len(gt), len(tracked), len(registered))
    gt, tracked, registered = gt[:n], tracked[:n], registered[:n]
    truth = np.stack([[s.rotations[p] for p in PART_NAMES] for s in gt])
    ang = lambda R: rotation_angle_degrees(R @ np.swapaxes(truth, -1, -2))  # noqa: E731
    out = {"chain, true joints": ang(kinematic_rotations(np.stack([s.joints for s in gt]))),
           "chain, tracked joints": ang(kinematic_rotations(np.stack([s.joints for s in tracked])))}
    reg = np.full((n, len(PART_NAMES)), np.nan)
    for k, s in enumerate(registered):
        for i, p in enumerate(PART_NAMES):
            if p in s.rotations and p not in s.extra.get("unmeasured_rotations", ()):
                reg[k, i] = rotation_angle_degrees(np.asarray(s.rotations[p]) @ truth[k, i].T)
    out["register (today)"] = reg
    return out


def table(name: str, errs: dict) -> str:
    methods = list(errs)
    lines = [f"### {name}", "", "| part | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
    for i, p in enumerate(PART_NAMES):
        cells = []
        for m in methods:
            e = errs[m][:, i]
            miss = int(np.isnan(e).sum())
            cells.append("—" if miss == len(e) else f"{np.nanmean(e):.2f}°" + (f" ({miss} unmeasured)" if miss else ""))
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    for g, parts in GROUPS.items():
        idx = [PART_NAMES.index(p) for p in parts]
        lines.append(f"| *{g}* | " + " | ".join(f"{np.nanmean(np.nanmean(errs[m][:, idx], axis=0)):.2f}°"
                                                for m in methods) + " |")
    per_part = {m: np.nanmean(errs[m], axis=0) for m in methods}
    lines.append("| **all parts** | " + " | ".join(f"**{np.nanmean(per_part[m]):.2f}°**" for m in methods) + " |")
    worst = lambda e: ("none (all < 0.01°)" if np.nanmax(e) < 0.01  # noqa: E731
                       else f"{PART_NAMES[int(np.nanargmax(e))]} {np.nanmax(e):.1f}°")
    lines.append("| worst part | " + " | ".join(worst(per_part[m]) for m in methods) + " |")
    chain, today = per_part.get("chain, tracked joints"), per_part.get("register (today)")
    if chain is not None and today is not None:
        lose = [f"{PART_NAMES[i]} ({chain[i]:.2f}° vs {today[i]:.2f}°)" for i in np.flatnonzero(chain > today)]
        lines += ["", f"Chain (tracked joints) better than today's registration on {len(PART_NAMES) - len(lose)} of "
                  f"{len(PART_NAMES)} parts" + (f"; worse on {', '.join(lose)}." if lose else ".")]
    return "\n".join(lines)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/k1"))
    ap.add_argument("--motions", nargs="+", default=["turn360", "walk"])
    ap.add_argument("--body", default="procedural", choices=["procedural", "makehuman"])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--vertices", type=int, default=8000)
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    args = ap.parse_args(argv)
    texts = []
    for motion in args.motions:
        d = prepare(args.work, motion, args.body, args.frames, args.vertices)
        texts.append(table(f"{motion}, {args.body} body, {args.frames} frames, {args.vertices} vertices", errors(d)))
    text = "\n\n".join(texts)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return text


if __name__ == "__main__":
    main()
