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


# ---------------------------------------------------------------------------
# issue 18 item 4: every frame of the real-motion and contact sequences, before/after initialisation through
# contact, and the frame the chooser picks
def _point_to_polyline(p, pts) -> float:
    best = np.inf
    for a, b in zip(pts, pts[1:]):
        ab = b - a
        t = np.clip((p - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def torso_as_one_errors(est, gt, height) -> np.ndarray:
    """Per-joint error / height, the chest joint scored as one torso with the body.

    Where the chest/body boundary sits along the spine is a convention (it is
    drawn differently by every rig), so the chest joint's error is its distance
    to the true spine (pelvis -> chest -> neck polyline); every other joint is
    compared with its true place.
    """
    err = np.linalg.norm(est - gt, axis=1)
    c = JOINT_INDEX["chest"]
    err[c] = _point_to_polyline(est[c], [gt[JOINT_INDEX[n]] for n in ("pelvis", "chest", "neck")])
    return err / height


def _lr_errors(est, gt) -> int:
    lr = 0
    for j in PAIRED:
        for s, o in (("l", "r"), ("r", "l")):
            e = est[JOINT_INDEX[f"{s}_{j}"]]
            lr += np.linalg.norm(e - gt[JOINT_INDEX[f"{s}_{j}"]]) >= np.linalg.norm(e - gt[JOINT_INDEX[f"{o}_{j}"]])
    return int(lr)


def contact_sequences(bodies):
    """(name, clip, start, frames, body, scale, up): every real-motion window on each body, then ``touch``."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_real_motion import SEQUENCES

    out, seen = [], set()
    for name, clip, start, n, _body, scale, up, _ in SEQUENCES:
        for body in bodies:
            if (name, body) not in seen:
                seen.add((name, body))
                out.append((name, clip, start, n, body, scale, up))
    return out + [("touch", None, 0.0, 40, body, 1.0, "y") for body in bodies]


def _frame_loader(seq, mocap: Path, cache: Path | None, vertices: int):
    name, clip, start, n, body, scale, up = seq

    def load(k):  # 0-based
        path = cache / f"{name}_{body}" / f"{k + 1:04d}.npz" if cache else None
        if path is not None and path.exists():
            z = np.load(path)
            return z["v"], z["f"], z["j"], float(z["h"])
        kw = dict(motion="touch") if clip is None else dict(motion="bvh", bvh=mocap / f"{clip}.bvh", start=start)
        fr = generate_frame(k + 1, frames=n, body=body, vertices=vertices, scale=scale, up=up, **kw)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez(path, v=fr.vertices, f=fr.faces, j=fr.skeleton.joints, h=fr.height, genus=fr.genus)
        return fr.vertices, fr.faces, fr.skeleton.joints, float(fr.height)
    return load


def _initialiser_at(rev: str):
    """``initialise_skeleton`` as it was at git revision ``rev`` (the "before" of a comparison)."""
    import subprocess
    import types

    path = "meshlab_filters/skeleton/initialise_from_geodesic_bands.py"
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True, capture_output=True,
                         text=True).stdout
    mod = types.ModuleType(f"initialise_from_geodesic_bands_at_{rev}")
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(src, f"{rev}:{path}", "exec"), mod.__dict__)  # noqa: S102 - our own file at another revision
    return mod.initialise_skeleton


def contact(bodies, vertices, mocap: Path, cache: Path | None, json_out: Path | None,
            before_rev: str | None = None) -> list[str]:
    """Every frame: plain initialisation (before) and through contact (after); the chooser's pick.

    "before" is the plain method of this checkout, or of git revision ``before_rev``.
    """
    from meshlab_filters.tracking.choose_initial_frame import choose_initial_frame

    before = _initialiser_at(before_rev) if before_rev else initialise_skeleton

    rows = ["| sequence | body | frames | before: frame 1 (MPJPE % / worst %) | before: answered | before: within limits "
            "| after: answered | "
            "after: within limits | after: through contact (within limits) | after: MPJPE % mean / worst frame "
            "| after: L/R errors | chooser: frame (score) | chooser: MPJPE % / worst joint % | chooser: s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    records = []
    tot = dict(n=0, b_ok=0, b_good=0, a_ok=0, a_good=0)
    for seq in contact_sequences(bodies):
        name, clip, start, n, body, scale, up = seq
        load = _frame_loader(seq, mocap, cache, vertices)
        per = []
        for k in range(n):
            v, f, gt, h = load(k)
            rec = {"frame": k + 1}
            for tag, fn, kw in (("before", before, {}), ("after", initialise_skeleton, {"through_contact": True})):
                t = time.perf_counter()
                try:
                    res = fn(v, f, **kw)
                except SkeletonInitialisationError as exc:
                    rec[tag] = {"ok": False, "reason": exc.reason, "seconds": time.perf_counter() - t}
                    continue
                err = torso_as_one_errors(res.skeleton.joints, gt, h)
                lr = _lr_errors(res.skeleton.joints, gt)
                rec[tag] = {"ok": True, "mpjpe": float(err.mean()), "worst": float(err.max()),
                            "worst_joint": JOINT_NAMES[int(err.argmax())], "lr_errors": lr,
                            "score": getattr(res, "score", None), "cuts": len(getattr(res, "cuts", ())),
                            "seconds": time.perf_counter() - t, "actions": getattr(res, "actions", []),
                            "contact": bool(getattr(res, "cuts", ())) or any("along the body" in a for a in
                                                                              getattr(res, "actions", [])),
                            "good": bool(err.mean() <= 0.04 and err.max() <= 0.10 and lr == 0)}
            per.append(rec)
        t = time.perf_counter()
        try:
            ch = choose_initial_frame(lambda k: load(k)[:2], n)
            _, _, gt, h = load(ch.index)
            err = torso_as_one_errors(ch.skeleton.joints, gt, h)
            chooser = (f"{ch.index + 1} ({ch.score:.2f}{', contact' if ch.through_contact else ''}; "
                       f"{len(ch.candidates)} tried)",
                       f"{100 * err.mean():.1f} / {100 * err.max():.1f}")
            ch_rec = {"frame": ch.index + 1, "score": ch.score, "mpjpe": float(err.mean()), "worst": float(err.max()),
                      "lr_errors": _lr_errors(ch.skeleton.joints, gt), "through_contact": ch.through_contact}
        except SkeletonInitialisationError as exc:
            chooser, ch_rec = ("refused", "–"), {"refused": str(exc)}
        t_ch = time.perf_counter() - t
        b_ok = sum(r["before"]["ok"] for r in per)
        b_good = sum(r["before"].get("good", False) for r in per)
        a_ok = sum(r["after"]["ok"] for r in per)
        a_good = sum(r["after"].get("good", False) for r in per)
        contact_n = sum(r["after"].get("contact", False) for r in per)
        contact_good = sum(r["after"].get("contact", False) and r["after"]["good"] for r in per)
        answered = [r["after"] for r in per if r["after"]["ok"]]
        mp = (f"{100 * np.mean([a['mpjpe'] for a in answered]):.1f} / {100 * max(a['mpjpe'] for a in answered):.1f}"
              if answered else "–")
        lr = sum(a["lr_errors"] > 0 for a in answered)
        what = f"{clip} {start:g} s" if clip else "touch"
        f1 = per[0]["before"]
        first = (f"{100 * f1['mpjpe']:.1f} / {100 * f1['worst']:.1f}{'' if f1['good'] else ' (wrong)'}" if f1["ok"]
                 else f"refused: `{f1['reason']}`")
        rows.append(f"| {name} ({what}{', z up mm' if up == 'z' else ''}) | {body} | {n} | {first} | {b_ok} | {b_good} | {a_ok} "
                    f"| {a_good} | {contact_n} ({contact_good}) | {mp} | {lr} | {chooser[0]} | {chooser[1]} "
                    f"| {t_ch:.1f} |")
        print(rows[-1], file=sys.stderr, flush=True)
        for key, val in (("n", n), ("b_ok", b_ok), ("b_good", b_good), ("a_ok", a_ok), ("a_good", a_good)):
            tot[key] += val
        records.append({"sequence": name, "clip": clip, "start": start, "body": body, "scale": scale, "up": up,
                        "frames": per, "chooser": ch_rec, "chooser_seconds": t_ch})
    rows += ["", f"All sequences: {tot['n']} frames; before: {tot['b_ok']} answered, {tot['b_good']} within limits; "
             f"after: {tot['a_ok']} answered, {tot['a_good']} within limits (mean ≤ 4 %, worst joint ≤ 10 % of the "
             "height, no left/right error)."]
    if json_out is not None:
        from meshlab_filters.io.atomic import atomic_write_text
        import json

        atomic_write_text(json_out, json.dumps(records, indent=1, default=float) + "\n")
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
    ap.add_argument("--what", choices=("all", "accuracy", "speed", "robustness", "contact"), default="all",
                    help="contact: every frame of the real-motion (../shared/mocap) and touch sequences, plain "
                         "initialisation vs through contact, and the frame choose_initial_frame picks (not in all)")
    ap.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"), help="CMU BVH clips (contact)")
    ap.add_argument("--cache", default=None, help="folder caching the generated frames as .npz (contact; never the repo)")
    ap.add_argument("--json", default=None, help="per-frame numbers of contact as JSON")
    ap.add_argument("--before-rev", default=None,
                    help="contact: git revision whose initialise_skeleton is the 'before' (default: this checkout's plain method)")
    args = ap.parse_args(argv)
    bodies = [b for b in args.bodies.split(",") if b]
    out = []
    if args.what == "contact":
        out += ["### Initialisation through contact, every frame", ""] + contact(
            bodies, args.vertices, Path(args.mocap), Path(args.cache) if args.cache else None,
            Path(args.json) if args.json else None, args.before_rev) + [""]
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
