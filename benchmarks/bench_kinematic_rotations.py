"""Rotation error per part: register's default (the chain + ICP twists) against the chain alone and the thesis's method (issue 17).

Usage (from the repository root)::

    python benchmarks/bench_kinematic_rotations.py [--work /tmp/k2] [--sequences turn360 walk ...]
        [--vertices 8000] [--markdown FILE]

Sequences (:data:`SEQUENCES`): ``turn360`` (40 frames), ``walk`` and ``dance`` (20 frames) on both bodies, and
two real captured motions (CMU clips through ``synth --motion bvh``): ``real_walk_makehuman`` (07_06, a
straight walk, z up, millimetres, 35 frames) and ``real_turn`` (09_12 from 2.5 s, a walk with a 210° turn,
40 frames). For each, in ``WORK/NAME`` (each step skipped when its folder exists):

1. ``meshlab-filters synth ... --vertices 8000 --out WORK/NAME`` (``frames/``, ``gt/skeletons/*.json``);
2. ``meshlab-filters track WORK/NAME/frames --out WORK/NAME/tracked
   --skeleton WORK/NAME/gt/skeletons/frame_0001.json --workers 1``;
3. copies of ``tracked`` to ``registered_chain`` and ``registered_thesis``, then
   ``meshlab-filters register WORK/NAME/registered_chain --method chain --json`` (the default) and
   ``meshlab-filters register WORK/NAME/registered_thesis --method thesis --json`` (the method until issue
   17, "today"), one after the other in the same run; their ``seconds`` (reading the meshes included) over
   the frames is the time per frame.

With ``--before NAME`` the folder ``WORK/SEQ/NAME`` (a copy of ``registered_chain`` made by an earlier run of
this script at another commit, e.g. ``registered_before``) is read as one more column, "register before",
with its time per frame from its ``report.json``: the before/after of a change on the same tracked input.

Then, per part, the angle of ``R_est @ R_true.T`` (degrees), mean over all frames (frame 1 is the
reference: 0 for every method), for (a) :func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations`
of the TRUE joints (what joints can see at best), (b) of the TRACKED joints (the baseline), (c) ``register
--method chain``, (d) ``register --method thesis`` (a part it could not measure in a frame is left out of
that frame's mean; the count is shown). For the head also the per-step error (the angle between the
estimated and the true rotation from one frame to the next, mean over steps) and the accumulated error at
frame 40 (or the last frame).
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.model.skeleton import read_skeleton
from meshlab_filters.registration.kinematic_rotations import kinematic_rotations

GROUPS = {"head": ("head",), "torso": ("chest", "body"),
          "arms": tuple(f"{s}_{p}" for s in "lr" for p in ("upper_arm", "lower_arm", "hand")),
          "legs": tuple(f"{s}_{p}" for s in "lr" for p in ("upper_leg", "lower_leg", "foot"))}
MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
#: name -> synth arguments (``--vertices`` and ``--out`` added)
SEQUENCES = {
    "turn360": ["--motion", "turn360", "--frames", 40],
    "walk": ["--motion", "walk", "--frames", 20],
    "dance": ["--motion", "dance", "--frames", 20],
    "turn360_makehuman": ["--motion", "turn360", "--frames", 40, "--body", "makehuman"],
    "walk_makehuman": ["--motion", "walk", "--frames", 20, "--body", "makehuman"],
    "dance_makehuman": ["--motion", "dance", "--frames", 20, "--body", "makehuman"],
    "real_walk_makehuman": ["--motion", "bvh", "--bvh", "{mocap}/07_06.bvh", "--frames", 35, "--body", "makehuman",
                            "--scale", 1000, "--up", "z"],
    "real_turn": ["--motion", "bvh", "--bvh", "{mocap}/09_12.bvh", "--start", 2.5, "--frames", 40],
}
#: Label of the ``--before`` column.
BEFORE = "register before"
METHODS = {"chain, true joints": None, "chain, tracked joints": None, "register (new default)": "chain",
           "register --method thesis (today)": "thesis"}


def _cli(*args, capture=False):
    exe = shutil.which("meshlab-filters") or str(Path(sys.executable).with_name("meshlab-filters"))
    cmd = [exe, "--no-progress", *map(str, args)]
    print("$ meshlab-filters", " ".join(cmd[2:]), file=sys.stderr, flush=True)
    out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE if capture else subprocess.DEVNULL, text=True)
    return out.stdout if capture else None


def prepare(work: Path, name: str, vertices: int, mocap: Path) -> tuple[Path, dict]:
    """Synthesise, track and register (both methods) one sequence; ``(folder, {method: seconds per frame})``."""
    d = work / name
    args = [str(a).format(mocap=mocap) for a in SEQUENCES[name]]
    if not (d / "gt" / "skeletons").is_dir():
        _cli("synth", *args, "--vertices", vertices, "--out", d)
    if not (d / "tracked" / "report.json").is_file():
        _cli("track", d / "frames", "--out", d / "tracked", "--skeleton", d / "gt" / "skeletons" / "frame_0001.json",
             "--workers", 1)
    per_frame = {}
    for method in ("chain", "thesis"):
        r = d / f"registered_{method}"
        if r.exists():
            shutil.rmtree(r)
        shutil.copytree(d / "tracked", r)
        summary = json.loads(_cli("register", r, "--method", method, "--json", capture=True).strip().splitlines()[-1])
        per_frame[method] = summary["seconds"] / summary["frames"]
    return d, per_frame


def _skeletons(folder: Path):
    return [read_skeleton(p) for p in sorted(folder.glob("*.json"))]


def _registered(folder: Path, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(errors (n, 15) with NaN where not measured, rotations (n, 15, 3, 3) with NaN likewise)``."""
    sk = _skeletons(folder)[:len(truth)]
    E = np.full(truth.shape[:2], np.nan)
    R = np.full(truth.shape, np.nan)
    for k, s in enumerate(sk):
        for i, p in enumerate(PART_NAMES):
            if p in s.rotations and p not in s.extra.get("unmeasured_rotations", ()):
                R[k, i] = np.asarray(s.rotations[p])
                E[k, i] = rotation_angle_degrees(R[k, i] @ truth[k, i].T)
    return E, R


def _before_seconds(folder: Path) -> float | None:
    """Seconds per frame of the ``register`` stage recorded in ``folder/report.json`` (None when absent)."""
    try:
        summary = json.loads((folder / "report.json").read_text())["stages"]["register"]["summary"]
        return summary["seconds"] / summary["frames"]
    except (OSError, KeyError, ValueError, ZeroDivisionError):
        return None


def errors(d: Path, before: str | None = None) -> tuple[dict, dict]:
    """``({method: (n_frames, 15) degrees (NaN = not measured)}, {method: head (per step, accumulated, frame)})``."""
    gt = _skeletons(d / "gt" / "skeletons")
    tracked = _skeletons(d / "tracked" / "skeletons")
    n = min(len(gt), len(tracked))
    gt, tracked = gt[:n], tracked[:n]
    truth = np.stack([[s.rotations[p] for p in PART_NAMES] for s in gt])
    ang = lambda R: rotation_angle_degrees(R @ np.swapaxes(truth, -1, -2))  # noqa: E731
    rots = {"chain, true joints": kinematic_rotations(np.stack([s.joints for s in gt])),
            "chain, tracked joints": kinematic_rotations(np.stack([s.joints for s in tracked]))}
    out = {m: ang(R) for m, R in rots.items()}
    for label, method in METHODS.items():
        if method is not None:
            out[label], rots[label] = _registered(d / f"registered_{method}" / "skeletons", truth)
    if before is not None:
        out[BEFORE], rots[BEFORE] = _registered(d / before / "skeletons", truth)
    h = PART_NAMES.index("head")
    head = {}
    last = min(n, 40) - 1
    for m, R in rots.items():
        steps = [rotation_angle_degrees((R[k, h] @ R[k - 1, h].T) @ (truth[k, h] @ truth[k - 1, h].T).T)
                 for k in range(1, last + 1) if np.isfinite(R[k, h]).all() and np.isfinite(R[k - 1, h]).all()]
        acc = rotation_angle_degrees(R[last, h] @ truth[last, h].T) if np.isfinite(R[last, h]).all() else np.nan
        head[m] = (float(np.mean(steps)) if steps else np.nan, float(acc), last + 1)
    return out, head


def table(name: str, errs: dict, head: dict, per_frame: dict) -> tuple[str, dict]:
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
    f = next(iter(head.values()))[2]
    lines.append("| head per step | " + " | ".join(f"{head[m][0]:.2f}°" for m in methods) + " |")
    lines.append(f"| head accumulated at frame {f} | " + " | ".join(f"{head[m][1]:.2f}°" for m in methods) + " |")
    lines.append("| register time per frame | — | — | " + f"{per_frame['chain']:.3f} s ({per_frame['chain'] / per_frame['thesis']:.2f}× today) | "
                 f"{per_frame['thesis']:.3f} s |" + ("" if BEFORE not in errs else
                                                    " — |" if per_frame.get("before") is None else
                                                    f" {per_frame['before']:.3f} s (an earlier run) |"))
    chain, new = per_part["chain, tracked joints"], per_part["register (new default)"]
    lose = [f"{PART_NAMES[i]} ({new[i]:.2f}° vs {chain[i]:.2f}°)" for i in np.flatnonzero(new > chain + 0.005)]
    lines += ["", f"New default no worse than the chain (tracked joints) on {len(PART_NAMES) - len(lose)} of "
              f"{len(PART_NAMES)} parts" + (f"; worse on {', '.join(lose)}." if lose else ".")]
    row = {"chain": float(np.nanmean(chain)), "new": float(np.nanmean(new)),
           "thesis": float(np.nanmean(per_part["register --method thesis (today)"])),
           "worst_new": worst(new), "no_worse": len(PART_NAMES) - len(lose),
           "head_step": head["register (new default)"][0], "head_acc": head["register (new default)"][1],
           "head_step_thesis": head["register --method thesis (today)"][0],
           "head_acc_thesis": head["register --method thesis (today)"][1], "head_frame": f,
           "time_ratio": per_frame["chain"] / per_frame["thesis"]}
    if BEFORE in per_part:
        b = per_part[BEFORE]
        row["before"] = float(np.nanmean(b))
        row["worst_before"] = worst(b)
        row["no_worse_before"] = len(PART_NAMES) - int(np.sum(b > chain + 0.005))
        row["head_step_before"], row["head_acc_before"] = head[BEFORE][0], head[BEFORE][1]
        lost = [f"{PART_NAMES[i]} ({new[i]:.2f}° vs {b[i]:.2f}°)" for i in np.flatnonzero(new > b + 0.05)]
        lines += [f"Against before: worse by more than 0.05° on {len(lost)} of {len(PART_NAMES)} parts"
                  + (f" ({', '.join(lost)})." if lost else ".")]
    return "\n".join(lines), row


def summary_before(rows: dict) -> str:
    """Before/after table (rows with a ``--before`` column only)."""
    lines = ["| sequence | chain (tracked joints) | before | **after** | worst part, before → after | parts no worse "
             "than chain, before → after | head per step, before → after | head accumulated, before → after |",
             "|---|---:|---:|---:|---|---:|---:|---:|"]
    for name, r in rows.items():
        if "before" not in r:
            continue
        lines.append(f"| {name} | {r['chain']:.2f}° | {r['before']:.2f}° | **{r['new']:.2f}°** | {r['worst_before']} → "
                     f"{r['worst_new']} | {r['no_worse_before']} → {r['no_worse']} | {r['head_step_before']:.2f}° → "
                     f"{r['head_step']:.2f}° | {r['head_acc_before']:.2f}° → {r['head_acc']:.2f}° at frame "
                     f"{r['head_frame']} |")
    return "\n".join(lines)


def summary(rows: dict) -> str:
    lines = ["| sequence | all parts: chain (tracked joints) | new default | thesis (today) | worst part, new | "
             "parts no worse than chain | head per step, new (today) | head accumulated, new (today) | "
             "register time per frame, new / today |", "|---|---:|---:|---:|---|---:|---:|---:|---:|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['chain']:.2f}° | **{r['new']:.2f}°** | {r['thesis']:.2f}° | {r['worst_new']} | "
                     f"{r['no_worse']} of 15 | {r['head_step']:.2f}° ({r['head_step_thesis']:.2f}°) | "
                     f"{r['head_acc']:.2f}° ({r['head_acc_thesis']:.2f}°) at frame {r['head_frame']} | "
                     f"{r['time_ratio']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/k2"))
    ap.add_argument("--sequences", nargs="+", default=list(SEQUENCES), choices=list(SEQUENCES))
    ap.add_argument("--vertices", type=int, default=8000)
    ap.add_argument("--mocap", type=Path, default=MOCAP)
    ap.add_argument("--markdown", type=Path, help="also write the tables to this file")
    ap.add_argument("--before", metavar="NAME", help="also read WORK/SEQ/NAME (an earlier run's registered_chain) "
                                                     "as the column 'register before'")
    args = ap.parse_args(argv)
    texts, rows = [], {}
    for name in args.sequences:
        d, per_frame = prepare(args.work, name, args.vertices, args.mocap)
        before = args.before if args.before and (d / args.before / "skeletons").is_dir() else None
        if before:
            per_frame["before"] = _before_seconds(d / before)
        errs, head = errors(d, before)
        n = len(errs["chain, true joints"])
        text, rows[name] = table(f"{name}, {n} frames, {args.vertices} vertices", errs, head, per_frame)
        texts.append(text)
    text = summary(rows) + "\n\n" + ((summary_before(rows) + "\n\n") if args.before else "") + "\n\n".join(texts)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    return text


if __name__ == "__main__":
    main()
