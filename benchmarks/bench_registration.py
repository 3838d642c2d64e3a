"""Benchmark and thesis-figure reproduction for normal-weighted ICP (thesis chapter 7).

Usage (from the repository root, shared venv)::

    python benchmarks/bench_registration.py SEQ [--body procedural] [--what all|pairs|speed|temporal|figures]

``SEQ`` is a synthetic sequence folder written by
``meshlab_filters.synthetic.generate_sequence`` (``frames/*.ply``,
``gt/labels/*.npy``, ``gt/skeletons/*.json``); it is generated there
(turn360, 40 frames) when missing. Parts are cut with the ground-truth
labels, to measure the registration alone (not the segmentation).

- ``pairs``: consecutive-frame head registrations from identity: ours
  (normal-weighted, 20 % features; and other variants), Open3D point-to-plane
  ICP on the whole head segments, pymeshlab's own ICP filter
  (``compute_matrix_by_icp_between_meshes``); rotation error against ground
  truth and time per registration, side by side.
- ``speed``: one registration of a 1,500-vertex part with 20 % features,
  against Open3D on the same pairs in the same run.
- ``temporal``: accumulated head error at the last frame with t = 1 and t = 2.
- ``figures``: docs/fig7_2_feature_vs_random.png, docs/fig7_3_error_vs_features.png,
  docs/fig7_4_error_vs_window.png.

Open3D is a benchmark-only dependency (``pip install open3d``; Debian needs
``libusb-1.0-0``).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from meshlab_filters.meshlab import adapter# noqa: E402
from meshlab_filters.model.body_model import PART_IDS  # noqa: E402
from meshlab_filters.registration.curvature_features import (compute_vertex_normals, matched_feature_thresholds,  # noqa: E402
                                                smooth_vertex_normals, surface_curvature_feature)
from meshlab_filters.registration.register_parts_over_time import register_parts_over_time  # noqa: E402
from meshlab_filters.model.geometry import rotation_angle_degrees  # noqa: E402
from meshlab_filters.registration.icp import register_icp  # noqa: E402
from meshlab_filters.model.skeleton import Skeleton, read_skeleton  # noqa: E402

log = logging.getLogger("bench_registration")
#: Normal-smoothing iterations of the ICP objective's normals in the "symmetric, smoothed" variant.
OBJECTIVE_SMOOTHING = 10


# ---------------------------------------------------------------------------
def natural(p: Path):
    import re
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.stem)]


def ensure_sequence(seq: Path, body: str, frames: int = 40) -> None:
    if (seq / "frames").is_dir() and len(list((seq / "frames").glob("*.ply"))) >= frames:
        return
    from meshlab_filters.synthetic.generate_sequence import generate_sequence
    log.info("generating %s (turn360, %s body, %d frames)", seq, body, frames)
    generate_sequence(seq, motion="turn360", frames=frames, body=body, progress=False)


def load_sequence(seq: Path):
    """Frames: vertices, faces, normals (computed on the whole mesh), gt labels, gt skeletons."""
    out = []
    for p in sorted((seq / "frames").glob("*.ply"), key=natural):
        d = adapter.load_mesh(p)
        lab = np.load(seq / "gt" / "labels" / f"{p.stem}.npy")
        sk = read_skeleton(seq / "gt" / "skeletons" / f"{p.stem}.json")
        out.append(dict(v=d.vertices, f=d.faces, n=compute_vertex_normals(d.vertices, d.faces), labels=lab, skel=sk))
    return out


def part_arrays(frames, part: str, percentile: float, normal_smoothing: int = 0):
    """Per frame: (points, normals, feature mask) of one part; thresholds shared over the sequence."""
    pid = PART_IDS[part]
    C = [surface_curvature_feature(fr["v"], fr["f"], vertex_normals=fr["n"], normal_smoothing=normal_smoothing)
         for fr in frames]
    thr = matched_feature_thresholds(C, [fr["labels"] for fr in frames], percentile=percentile)[pid]
    res = []
    for fr, c in zip(frames, C):
        m = fr["labels"] == pid
        res.append((fr["v"][m], fr["n"][m], c[m] <= thr))
    return res


def gt_relative(frames, part, k):
    Ra, Rb = (np.asarray(frames[i]["skel"].rotations[part]) for i in (k, k + 1))
    return Rb @ Ra.T


def timed(fn, repeat=3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


# ---------------------------------------------------------------------------
def open3d_icp(P, N, Q, NQ, distance):
    import open3d as o3d

    src, tgt = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    src.points, src.normals = o3d.utility.Vector3dVector(P), o3d.utility.Vector3dVector(N)
    tgt.points, tgt.normals = o3d.utility.Vector3dVector(Q), o3d.utility.Vector3dVector(NQ)
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()

    def run():
        return o3d.pipelines.registration.registration_icp(src, tgt, distance, np.eye(4), est).transformation
    return run


def pymeshlab_icp(P, F_p, Q, F_q, **params):
    import pymeshlab

    def run():
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(Q, F_q), "reference")
        ms.add_mesh(pymeshlab.Mesh(P, F_p), "source")
        ms.compute_matrix_by_icp_between_meshes(referencemesh=0, sourcemesh=1, **params)
        return np.asarray(ms.mesh(1).transform_matrix())
    return run


def sub_faces(faces, mask):
    keep = mask[faces].all(axis=1)
    remap = -np.ones(len(mask), np.int64)
    remap[mask] = np.arange(mask.sum())
    return remap[faces[keep]].astype(np.int32)


def bench_pairs(frames, part="head", repeat=3):
    parts20 = part_arrays(frames, part, 20.0)
    smooth20 = part_arrays(frames, part, 20.0, normal_smoothing=20)
    smooth50 = part_arrays(frames, part, 50.0, normal_smoothing=20)
    pid = PART_IDS[part]
    diag = np.mean([np.linalg.norm(p.max(0) - p.min(0)) for p, _, _ in parts20])
    methods = {
        "ours normal-weighted, 20% features": lambda P, N, S, Q, NQ: (lambda: register_icp(P[S], N[S], Q, NQ).transformation),
        "ours normal-weighted, SVD update (thesis), 20% features": lambda P, N, S, Q, NQ: (lambda: register_icp(P[S], N[S], Q, NQ, update="svd").transformation),
        "ours point-to-plane, 20% features": lambda P, N, S, Q, NQ: (lambda: register_icp(P[S], N[S], Q, NQ, error="point_to_plane").transformation),
        "ours normal-weighted, 100%": lambda P, N, S, Q, NQ: (lambda: register_icp(P, N, Q, NQ).transformation),
        "Open3D point-to-plane, 100% (dist 10% of part diagonal)": lambda P, N, S, Q, NQ: open3d_icp(P, N, Q, NQ, 0.1 * diag),
    }
    rows = {name: ([], []) for name in methods}
    SMOOTH = "ours normal-weighted, 20% features of eq. 6.1 on normals smoothed 20x"
    PML = "pymeshlab ICP filter, 100%, default parameters"
    PML2 = "pymeshlab ICP filter, 100%, mindistabs 10% / trgdistabs 0.1% of diagonal"
    rows[PML] = ([], [])
    rows[PML2] = ([], [])
    SYM = "ours normal-weighted, symmetric step, 20% features (smoothed 20x)"
    SYM_N = f"ours normal-weighted, symmetric step, 20% features (smoothed 20x), objective normals smoothed {OBJECTIVE_SMOOTHING}x"
    FOLLOW = (f"**follow-up default**: symmetric step, 20% features (smoothed 20x), objective normals smoothed "
              f"{OBJECTIVE_SMOOTHING}x, then 1 update on the 50% features")
    FOLLOW_ALL = "the same, refinement updates on all vertices"
    O3D_N = f"Open3D point-to-plane, 100%, normals smoothed {OBJECTIVE_SMOOTHING}x"
    objective_normals = [smooth_vertex_normals(fr["v"], fr["f"], fr["n"], iterations=OBJECTIVE_SMOOTHING)[fr["labels"] == pid]
                         for fr in frames]
    for k in range(len(frames) - 1):
        P, N, S = parts20[k]
        Q, NQ, _ = parts20[k + 1]
        Rg = gt_relative(frames, part, k)
        for name, make in methods.items():
            T, dt = timed(make(P, N, S, Q, NQ), repeat)
            rows[name][0].append(rotation_angle_degrees(T[:3, :3] @ Rg.T))
            rows[name][1].append(dt)
        S2 = smooth20[k][2]
        T, dt = timed(lambda: register_icp(P[S2], N[S2], Q, NQ).transformation, repeat)
        rows.setdefault(SMOOTH, ([], []))
        rows[SMOOTH][0].append(rotation_angle_degrees(T[:3, :3] @ Rg.T))
        rows[SMOOTH][1].append(dt)
        NS, NQS = objective_normals[k], objective_normals[k + 1]
        S5 = smooth50[k][2]
        for name, fn in ((SYM, lambda: register_icp(P[S2], N[S2], Q, NQ, update="symmetric").transformation),
                         (SYM_N, lambda: register_icp(P[S2], NS[S2], Q, NQS, update="symmetric").transformation),
                         (FOLLOW, lambda: register_icp(P[S2], NS[S2], Q, NQS, refinement_points=P[S5],
                                                       refinement_normals=NS[S5]).transformation),
                         (FOLLOW_ALL, lambda: register_icp(P[S2], NS[S2], Q, NQS, refinement_points=P,
                                                           refinement_normals=NS).transformation),
                         (O3D_N, open3d_icp(P, NS, Q, NQS, 0.1 * diag))):
            T, dt = timed(fn, repeat)
            rows.setdefault(name, ([], []))
            rows[name][0].append(rotation_angle_degrees(T[:3, :3] @ Rg.T))
            rows[name][1].append(dt)
        fa, fb = frames[k], frames[k + 1]
        ma, mb = fa["labels"] == pid, fb["labels"] == pid
        for name, kw in ((PML, {}), (PML2, dict(mindistabs=0.1 * diag, trgdistabs=0.001 * diag))):
            T, dt = timed(pymeshlab_icp(fa["v"][ma], sub_faces(fa["f"], ma), fb["v"][mb], sub_faces(fb["f"], mb), **kw), 1)
            rows[name][0].append(rotation_angle_degrees(T[:3, :3] @ Rg.T))
            rows[name][1].append(dt)
    n_vertices = int(np.mean([len(p) for p, _, _ in parts20]))
    n_feat = int(np.mean([s.sum() for _, _, s in parts20]))
    return rows, n_vertices, n_feat


def print_pairs(rows, n_vertices, n_feat, title):
    base = np.median(rows["Open3D point-to-plane, 100% (dist 10% of part diagonal)"][1])
    lines = [f"### {title}", "", f"{n_vertices} vertices per part on average, {n_feat} features at 20 %.", "",
             "| method | mean rotation error per step (°) | max (°) | median time (ms) | time / Open3D |",
             "|---|---|---|---|---|"]
    for name, (err, dt) in rows.items():
        lines.append(f"| {name} | {np.mean(err):.3f} | {np.max(err):.3f} | {1e3 * np.median(dt):.2f} | {np.median(dt) / base:.2f} |")
    text = "\n".join(lines)
    print(text)
    return text


def bench_speed(frames, repeat=5):
    """Registrations of a ~1,500-vertex part (the part whose size is closest), 20 % features."""
    sizes = {p: np.mean([(fr["labels"] == PART_IDS[p]).sum() for fr in frames]) for p in PART_IDS}
    part = min(sizes, key=lambda p: abs(sizes[p] - 1500))
    arr = part_arrays(frames, part, 20.0)
    feats = part_arrays(frames, part, 20.0, normal_smoothing=20)  # the pipeline's features
    feats50 = part_arrays(frames, part, 50.0, normal_smoothing=20)  # the pipeline's refinement vertices
    smooth = [smooth_vertex_normals(fr["v"], fr["f"], fr["n"], iterations=OBJECTIVE_SMOOTHING)[fr["labels"] == PART_IDS[part]]
              for fr in frames]
    diag = np.mean([np.linalg.norm(p.max(0) - p.min(0)) for p, _, _ in arr])
    ours, o3d_t, errs_o, errs_3, iters = [], [], [], [], []
    fol, errs_f, iters_f = [], [], []
    for k in range(len(frames) - 1):
        P, N, S = arr[k]
        Q, NQ, _ = arr[k + 1]
        Rg = gt_relative(frames, part, k)
        res, dt = timed(lambda: register_icp(P[S], N[S], Q, NQ), repeat)
        ours.append(dt); iters.append(res.n_iterations); errs_o.append(rotation_angle_degrees(res.rotation @ Rg.T))
        T, dt = timed(open3d_icp(P, N, Q, NQ, 0.1 * diag), repeat)
        o3d_t.append(dt); errs_3.append(rotation_angle_degrees(T[:3, :3] @ Rg.T))
        S2, S5, NS, NQS = feats[k][2], feats50[k][2], smooth[k], smooth[k + 1]
        res, dt = timed(lambda: register_icp(P[S2], NS[S2], Q, NQS, refinement_points=P[S5], refinement_normals=NS[S5]), repeat)
        fol.append(dt); iters_f.append(res.n_iterations); errs_f.append(rotation_angle_degrees(res.rotation @ Rg.T))
    text = (f"### Speed: one registration of `{part}` ({sizes[part]:.0f} vertices on average, "
            f"{np.mean([s.sum() for _, _, s in arr]):.0f} features at 20 %), {len(ours)} consecutive pairs\n\n"
            "| method | median time (ms) | max time (ms) | mean iterations | mean rotation error (°) |\n|---|---|---|---|---|\n"
            f"| ours normal-weighted, 20 % features | {1e3 * np.median(ours):.2f} | {1e3 * np.max(ours):.2f} | {np.mean(iters):.1f} | {np.mean(errs_o):.3f} |\n"
            f"| ours follow-up default (20 % features of smoothed eq. 6.1, ICP normals smoothed {OBJECTIVE_SMOOTHING}x, + 1 update on the 50 % features) | {1e3 * np.median(fol):.2f} | {1e3 * np.max(fol):.2f} | {np.mean(iters_f):.1f} | {np.mean(errs_f):.3f} |\n"
            f"| Open3D point-to-plane, all vertices | {1e3 * np.median(o3d_t):.2f} | {1e3 * np.max(o3d_t):.2f} | – | {np.mean(errs_3):.3f} |\n\n"
            f"Time ratio ours / Open3D (medians, same pairs, same run): features only (thesis) **{np.median(ours) / np.median(o3d_t):.2f}**, "
            f"follow-up default **{np.median(fol) / np.median(o3d_t):.2f}**\n")
    print(text)
    return text


def run_temporal(frames, part, percentile, window, masks=None, **options):
    pid = PART_IDS[part]
    skels = [Skeleton(fr["skel"].joints.copy()) for fr in frames]
    kw = dict(faces=[fr["f"] for fr in frames])
    if masks is None and percentile < 100:
        kw.update(feature_percentile=percentile)
    else:
        kw.update(feature_percentile=100.0, feature_masks=masks)
    reg = register_parts_over_time([fr["v"] for fr in frames], [fr["n"] for fr in frames],
                                   [np.where(fr["labels"] == pid, pid, 0) for fr in frames], skels,
                                   window=window, parts=[part], **kw, **options)
    truth = [np.asarray(fr["skel"].rotations[part]) for fr in frames]
    actual = np.array([rotation_angle_degrees(reg.rotations[k][part] @ truth[k].T) for k in range(len(frames))])
    rel = np.array([rotation_angle_degrees((reg.rotations[k][part] @ reg.rotations[k - 1][part].T) @ (truth[k] @ truth[k - 1].T).T)
                    for k in range(1, len(frames))])
    return actual, rel


#: Options of register_parts_over_time for the method of revision 2 (features only, ICP normals unsmoothed).
REVISION2 = dict(objective_normal_smoothing=0, refinement_iterations=0)
#: The thesis' method as published: revision 2 with eq. 6.1 on unsmoothed normals.
THESIS = dict(REVISION2, normal_smoothing=0)


def bench_temporal(frames, part="head"):
    out = {}
    lines = [f"### Multi-temporal registration, {part}, 20 % features (thesis 6.3)", "",
             "| window t, variant | mean error per step (°) | mean accumulated error (°) | accumulated error at last frame (°) | seconds |",
             "|---|---|---|---|---|"]
    variants = [("thesis (eq. 6.1 unsmoothed, features only)", THESIS),
                ("revision 2 (features on normals smoothed 20x, features only)", REVISION2),
                ("**follow-up default** (+ ICP normals smoothed 10x, 1 update on the 50 % features)", {})]
    for label, opts in variants:
        out[label] = {}
        for t in (1, 2, 3):
            t0 = time.perf_counter()
            a, r = run_temporal(frames, part, 20.0, t, **opts)
            out[label][t] = (a, r)
            lines.append(f"| {t}, {label} | {r.mean():.3f} | {a.mean():.3f} | {a[-1]:.3f} | {time.perf_counter() - t0:.2f} |")
    a, r = run_temporal(frames, part, 20.0, 2, keep_skeleton_joints=True)
    lines.append(f"| 2, follow-up default, keep_skeleton_joints | {r.mean():.3f} | {a.mean():.3f} | {a[-1]:.3f} | – |")
    lines.append("")
    for label, _ in variants:
        o = out[label]
        red_last = 100 * (1 - o[2][0][-1] / o[1][0][-1])
        red_mean = 100 * (1 - o[2][0].mean() / o[1][0].mean())
        lines.append(f"t = 2 against t = 1, {label}: accumulated error at the last frame {o[1][0][-1]:.2f}° → "
                     f"{o[2][0][-1]:.2f}° ({red_last:.0f} % lower), mean accumulated {o[1][0].mean():.2f}° → "
                     f"{o[2][0].mean():.2f}° ({red_mean:.0f} % lower; negative = t = 2 worse; thesis: 29 %).")
    text = "\n".join(lines)
    print(text)
    return text


def run_parts(frames, parts, window=2, **options):
    """All ``parts`` registered together (parents first); per part: per-step and accumulated errors (°)."""
    present = {PART_IDS[p] for p in parts}
    skels = [Skeleton(fr["skel"].joints.copy()) for fr in frames]
    reg = register_parts_over_time([fr["v"] for fr in frames], [fr["n"] for fr in frames],
                                   [np.where(np.isin(fr["labels"], list(present)), fr["labels"], 0) for fr in frames],
                                   skels, faces=[fr["f"] for fr in frames], window=window, parts=parts, **options)
    out = {}
    for part in parts:
        truth = [np.asarray(fr["skel"].rotations[part]) for fr in frames]
        est = [reg.rotations[k].get(part) for k in range(len(frames))]
        actual = np.array([rotation_angle_degrees(e @ g.T) if e is not None else np.nan for e, g in zip(est, truth)])
        rel = np.array([rotation_angle_degrees((est[k] @ est[k - 1].T) @ (truth[k] @ truth[k - 1].T).T)
                        if est[k] is not None and est[k - 1] is not None else np.nan for k in range(1, len(frames))])
        true_step = np.array([rotation_angle_degrees(truth[k] @ truth[k - 1].T) for k in range(1, len(frames))])
        out[part] = dict(step=np.nanmean(rel), acc=np.nanmean(actual), last=actual[-1], true_step=true_step.mean(),
                         unmeasured=int(np.isnan(actual).sum()))
    return out, reg


#: Parts of the multi-motion table (left side; parents included so that every part starts from its parent's step).
MOTION_PARTS = ("body", "chest", "head", "l_upper_arm", "l_lower_arm", "l_hand", "l_upper_leg", "l_lower_leg", "l_foot")


def bench_parts(frames, name, parts=MOTION_PARTS, window=2):
    lines = [f"### {name}: {len(frames)} frames, t = {window}, 20 % features, per part", "",
             "| part | true rotation per step (°) | per step, revision 2 / follow-up (°) | mean accumulated, revision 2 / follow-up (°) | at last frame, revision 2 / follow-up (°) |",
             "|---|---|---|---|---|"]
    t0 = time.perf_counter()
    old, _ = run_parts(frames, list(parts), window, **REVISION2)
    t1 = time.perf_counter()
    new, _ = run_parts(frames, list(parts), window)
    t2 = time.perf_counter()
    for p in parts:
        o, n = old[p], new[p]
        miss = "" if not (o["unmeasured"] or n["unmeasured"]) else f" ({o['unmeasured']} / {n['unmeasured']} frames unmeasured)"
        lines.append(f"| {p}{miss} | {n['true_step']:.2f} | {o['step']:.2f} / {n['step']:.2f} | {o['acc']:.2f} / {n['acc']:.2f} | "
                     f"{o['last']:.2f} / {n['last']:.2f} |")
    lines.append(f"\n({t1 - t0:.0f} s revision 2, {t2 - t1:.0f} s follow-up, {len(parts)} parts.)")
    text = "\n".join(lines)
    print(text, flush=True)
    return text


def figures(frames, docs: Path, part="head", body="procedural"):
    """Figs. 7.2-7.4 with the pipeline defaults (features of eq. 6.1 on normals smoothed 20x)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    docs.mkdir(parents=True, exist_ok=True)
    pid = PART_IDS[part]
    summary = {}
    # Fig. 7.2: curvature features vs random selection of the same size (t = 1)
    rng = np.random.default_rng(0)
    pcts = [5, 10, 20]
    feat, rand = [], []
    for p in pcts:
        arr = part_arrays(frames, part, p, normal_smoothing=20)
        a, r = run_temporal(frames, part, p, 1, **REVISION2)
        feat.append((r.mean(), a.mean()))
        masks = []
        for fr, (_, _, s) in zip(frames, arr):
            m = np.zeros(len(fr["v"]), bool)
            idx = np.flatnonzero(fr["labels"] == pid)
            m[rng.choice(idx, size=int(s.sum()), replace=False)] = True
            masks.append(m)
        a, r = run_temporal(frames, part, 100, 1, masks=masks, **REVISION2)
        rand.append((r.mean(), a.mean()))
    summary["fig7_2"] = {"percent": pcts, "features": feat, "random": rand}
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    x = np.arange(len(pcts))
    for i, what in enumerate(("relative (per step)", "actual (from frame 1)")):
        ax[i].bar(x - 0.2, [f[i] for f in feat], 0.4, label="curvature features (eq. 6.1, normals smoothed 20x)")
        ax[i].bar(x + 0.2, [r[i] for r in rand], 0.4, label="random, same size")
        ax[i].set_xticks(x, [f"{p}%" for p in pcts])
        ax[i].set_ylabel("mean angle error (°)")
        ax[i].set_title(what)
    ax[0].legend(fontsize=8)
    fig.suptitle(f"Fig. 7.2 reproduced: features vs random selection ({body}, head, turn360, t=1, features only)")
    fig.tight_layout()
    fig.savefig(docs / "fig7_2_feature_vs_random.png", dpi=110)
    plt.close(fig)
    # Fig. 7.3: error vs percentage of features (t = 1)
    pcts = [5, 10, 20, 30, 40, 50, 100]
    res = [run_temporal(frames, part, p, 1, **REVISION2) for p in pcts]
    summary["fig7_3"] = {"percent": pcts, "relative": [r.mean() for a, r in res], "actual": [a.mean() for a, r in res],
                         "actual_last": [a[-1] for a, r in res]}
    # the follow-up default: the same feature stage, then 1 update on the 50 % features (all vertices at 100 %)
    res = [run_temporal(frames, part, p, 1) for p in pcts]
    summary["fig7_3_followup"] = {"percent": pcts, "relative": [r.mean() for a, r in res],
                                  "actual": [a.mean() for a, r in res], "actual_last": [a[-1] for a, r in res]}
    fig, ax = plt.subplots(figsize=(6, 3.8))
    ax.plot(pcts, summary["fig7_3"]["relative"], "o--", color="C0", label="relative (per step), features only (thesis)")
    ax.plot(pcts, summary["fig7_3"]["actual"], "o-", color="C0", label="actual (mean over frames), features only")
    ax.plot(pcts, summary["fig7_3_followup"]["relative"], "s--", color="C3", label="relative, + refinement (follow-up default)")
    ax.plot(pcts, summary["fig7_3_followup"]["actual"], "s-", color="C3", label="actual, + refinement")
    ax.set_xlabel("features used (% of the part's vertices)")
    ax.set_ylabel("mean angle error (°)")
    ax.set_title(f"Fig. 7.3 reproduced: error vs feature percentage ({body}, head, t=1)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(docs / "fig7_3_error_vs_features.png", dpi=110)
    plt.close(fig)
    # Fig. 7.4: error vs window t = 1..10 for 100, 20, 10, 5 %
    windows = list(range(1, 11))
    fig, ax = plt.subplots(figsize=(7, 4.2))
    summary["fig7_4"] = {}
    for p, c in zip((100, 20, 10, 5), ("k", "C0", "C1", "C2")):
        rr = [run_temporal(frames, part, p, t, **REVISION2) for t in windows]
        summary["fig7_4"][p] = {"relative": [r.mean() for a, r in rr], "actual": [a.mean() for a, r in rr]}
        ax.plot(windows, summary["fig7_4"][p]["relative"], "--", color=c, marker=".")
        ax.plot(windows, summary["fig7_4"][p]["actual"], "-", color=c, marker="o", label=f"{p}% features")
    rr = [run_temporal(frames, part, 20, t) for t in windows]
    summary["fig7_4"]["20, follow-up default"] = {"relative": [r.mean() for a, r in rr], "actual": [a.mean() for a, r in rr]}
    ax.plot(windows, summary["fig7_4"]["20, follow-up default"]["relative"], "--", color="C3", marker=".")
    ax.plot(windows, summary["fig7_4"]["20, follow-up default"]["actual"], "-", color="C3", marker="s",
            label="20% features + refinement (follow-up default)")
    ax.set_xlabel("window t (frames on each side, eq. 6.4)")
    ax.set_ylabel("mean angle error (°)")
    ax.set_title(f"Fig. 7.4 reproduced ({body}, head, turn360): solid = actual, dashed = relative", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(docs / "fig7_4_error_vs_window.png", dpi=110)
    plt.close(fig)
    print(json.dumps(summary, default=float, indent=1))
    return summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq", type=Path, help="synthetic sequence folder (generated when missing)")
    ap.add_argument("--body", default="procedural")
    ap.add_argument("--what", default="all", choices=("all", "pairs", "speed", "temporal", "figures", "parts"))
    ap.add_argument("--docs", type=Path, default=ROOT / "docs")
    ap.add_argument("--parts", default="head", help="comma-separated parts for --what temporal (default: head)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ensure_sequence(args.seq, args.body)
    frames = load_sequence(args.seq)
    if args.what in ("all", "pairs"):
        print_pairs(*bench_pairs(frames), title=f"Consecutive-frame head registration from identity, {args.body} turn360")
    if args.what in ("all", "speed"):
        bench_speed(frames)
    if args.what in ("all", "temporal"):
        for part in args.parts.split(","):
            bench_temporal(frames, part.strip())
    if args.what == "parts":
        bench_parts(frames, f"{args.seq.name} ({args.body})",
                    parts=MOTION_PARTS if args.parts == "head" else [p.strip() for p in args.parts.split(",")])
    if args.what in ("all", "figures"):
        figures(frames, args.docs, body=args.body)


if __name__ == "__main__":
    main()
