"""Benchmark of the automatic skeleton initialisation (issue 4, thesis 4.1).

Usage (from the repository root, shared venv)::

    python benchmarks/bench_skeleton_init.py [--vertices 30000] [--repeats 7] [--bodies procedural,makehuman]

Frames are made in memory with ``meshlab_filters.synthetic.generate_frame``
(40-frame sequences, 12 cameras, seed 7) and scored against their exact
ground-truth joints:

- ``accuracy``: the first frame of every motion, both bodies, plus
  ``--scale``/``--up`` variants: mean and worst joint error as a fraction of
  the body height, head/hands/feet swaps, left/right errors; and fused-limb
  frames of ``touch``, which must be refused with a reason;
- ``robustness``: frames 10 and 25 of the other motions (beyond the
  acceptance, which promises only well-defined first frames): answered right,
  refused, or wrong;
- ``speed``: median wall time of ``initialise_skeleton`` on the first
  ``turn360`` frame, beside two baselines measured in the same run on the same
  mesh: one scipy Dijkstra over the vertex graph, and skeletor's wavefront
  skeleton (``skeletor.skeletonize.by_wavefront(mesh, waves=1, step_size=1)``)
  when ``pip install skeletor`` worked. skeletor is GPL: it is imported here
  only, never by the package.

Prints markdown tables (pasted into docs/benchmarks/skeleton_init.md).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MESHLAB_FILTERS_NO_PYMESHLAB", "1")  # core only: no MeshSet needed

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES  # noqa: E402
from meshlab_filters.errors import SkeletonInitialisationError  # noqa: E402
from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton  # noqa: E402
from meshlab_filters.synthetic import MOTIONS, generate_frame  # noqa: E402

TIPS = ("head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe")
PAIRED = ("shoulder", "elbow", "wrist", "hand_tip", "hip", "knee", "ankle", "toe")


def score(res, fr) -> dict:
    est, gt = res.skeleton.joints, fr.skeleton.joints
    err = np.linalg.norm(est - gt, axis=1) / fr.height
    swaps = 0
    for name in TIPS:
        d = {o: np.linalg.norm(est[JOINT_INDEX[name]] - gt[JOINT_INDEX[o]]) for o in TIPS}
        swaps += min(d, key=d.get) != name
    lr = 0
    for j in PAIRED:
        for s, o in (("l", "r"), ("r", "l")):
            e = est[JOINT_INDEX[f"{s}_{j}"]]
            lr += np.linalg.norm(e - gt[JOINT_INDEX[f"{s}_{j}"]]) >= np.linalg.norm(e - gt[JOINT_INDEX[f"{o}_{j}"]])
    return {"mean": float(err.mean()), "max": float(err.max()), "worst": JOINT_NAMES[int(err.argmax())],
            "swaps": int(swaps), "lr_errors": int(lr)}


def accuracy(bodies, vertices) -> list[str]:
    rows = ["| body | motion | frame | scale | up | vertices | genus | mean err / H | worst joint | swaps | L/R errors | result |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    cases = [(b, m, 1, 1.0, "y") for b in bodies for m in MOTIONS]
    cases += [(b, "turn360", 1, 1000.0, "z") for b in bodies] + [(b, "walk", 1, 0.01, "x") for b in bodies]
    cases += [(b, "touch", i, 1.0, "y") for b in bodies for i in (12, 20, 30)]
    worst_mean = worst_max = 0.0
    for body, motion, index, scale, up in cases:
        fr = generate_frame(index, motion=motion, frames=40, body=body, vertices=vertices, scale=scale, up=up)
        try:
            res = initialise_skeleton(fr.vertices, fr.faces)
        except SkeletonInitialisationError as exc:
            rows.append(f"| {body} | {motion} | {index} | {scale:g} | {up} | {len(fr.vertices)} | {fr.genus} | – | – | – | – "
                        f"| refused: `{exc.reason}` |")
            continue
        s = score(res, fr)
        ok = s["mean"] <= 0.04 and s["max"] <= 0.10 and s["swaps"] == 0 and s["lr_errors"] == 0
        if index == 1:
            worst_mean, worst_max = max(worst_mean, s["mean"]), max(worst_max, s["max"])
        rows.append(f"| {body} | {motion} | {index} | {scale:g} | {up} | {len(fr.vertices)} | {fr.genus} | {100 * s['mean']:.1f} % "
                    f"| {s['worst']} {100 * s['max']:.1f} % | {s['swaps']} | {s['lr_errors']} | {'ok' if ok else '**FAIL**'} |")
    rows.append("")
    rows.append(f"First frames: worst mean error {100 * worst_mean:.1f} % of the height, worst single joint {100 * worst_max:.1f} %.")
    return rows


def robustness(bodies, vertices) -> list[str]:
    """Later frames (not required to work: only frame 1 is promised well-defined)."""
    rows = ["| body | motion | frame | genus | components | outcome |", "|---|---|---|---|---|---|"]
    tally = {"ok": 0, "refused": 0, "wrong": 0}
    for body in bodies:
        for motion in MOTIONS:
            if motion == "touch":
                continue
            for index in (10, 25):
                fr = generate_frame(index, motion=motion, frames=40, body=body, vertices=vertices)
                try:
                    res = initialise_skeleton(fr.vertices, fr.faces)
                except SkeletonInitialisationError as exc:
                    tally["refused"] += 1
                    rows.append(f"| {body} | {motion} | {index} | {fr.genus} | {fr.n_components} | refused: `{exc.reason}` |")
                    continue
                s = score(res, fr)
                ok = s["mean"] <= 0.04 and s["max"] <= 0.10 and s["swaps"] == 0 and s["lr_errors"] == 0
                tally["ok" if ok else "wrong"] += 1
                rows.append(f"| {body} | {motion} | {index} | {fr.genus} | {fr.n_components} | "
                            f"{'ok' if ok else '**WRONG**'}: mean {100 * s['mean']:.1f} %, {s['worst']} {100 * s['max']:.1f} % |")
    rows += ["", f"{tally['ok']} answered within the acceptance limits, {tally['refused']} refused, {tally['wrong']} wrong."]
    return rows


def _median_time(fn, repeats) -> float:
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def speed(bodies, vertices, repeats) -> list[str]:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    rows = ["| body | vertices | ours: initialise_skeleton (median) | one scipy Dijkstra (median) | ours / one Dijkstra "
            "| skeletor wavefront (median) | ours / skeletor |",
            "|---|---|---|---|---|---|---|"]
    try:
        import skeletor
        import trimesh
    except ImportError:
        skeletor = None
    for body in bodies:
        fr = generate_frame(1, motion="turn360", frames=40, body=body, vertices=vertices)
        v, f = fr.vertices, fr.faces
        initialise_skeleton(v, f)  # warm up
        ours = _median_time(lambda: initialise_skeleton(v, f), repeats)
        e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
        w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
        A = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(v), len(v))).tocsr()
        one = _median_time(lambda: dijkstra(A, directed=False, indices=0), repeats)
        if skeletor is not None:
            mesh = trimesh.Trimesh(v, f, process=False)
            wave = _median_time(lambda: skeletor.skeletonize.by_wavefront(mesh, waves=1, step_size=1, progress=False),
                                max(3, repeats // 2))
            sk_txt, ratio = f"{wave:.3f} s", f"{ours / wave:.2f}"
        else:
            sk_txt, ratio = "not installed", "–"
        rows.append(f"| {body} | {len(v)} | {ours:.3f} s | {one:.4f} s | {ours / one:.1f} | {sk_txt} | {ratio} |")
    rows.append("")
    rows.append(f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared), Python {platform.python_version()}; "
                f"medians of {repeats} runs.")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=30000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--bodies", default="procedural,makehuman")
    ap.add_argument("--what", choices=("all", "accuracy", "speed", "robustness"), default="all")
    args = ap.parse_args(argv)
    bodies = [b for b in args.bodies.split(",") if b]
    out = []
    if args.what in ("all", "speed"):
        out += ["### Speed", ""] + speed(bodies, args.vertices, args.repeats) + [""]
    if args.what in ("all", "accuracy"):
        out += ["### Accuracy against ground truth", ""] + accuracy(bodies, args.vertices) + [""]
    if args.what in ("all", "robustness"):
        out += ["### Later frames (frames 10 and 25 of 40)", ""] + robustness(bodies, args.vertices) + [""]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
