"""Our default normal-weighted ICP against Open3D's point-to-plane ICP, part by part (issue 15).

Usage (from the repository root, with ``pip install open3d`` in the venv)::

    python benchmarks/bench_icp_open3d.py SEQ [SEQ ...] [--parts head,chest,body,l_upper_leg,l_upper_arm]
        [--pairs 20] [--repeat 7] [--init centroid|identity] [--baseline REV] [--out FILE.md]

``SEQ`` are sequence folders of ``meshlab-filters synth`` (``frames/*.ply``,
``gt/labels/*.npy``, ``gt/skeletons/*.json``), e.g. a turn of both bodies and a
real motion-capture clip::

    meshlab-filters synth --motion turn360 --frames 21 --body procedural --out turn360_procedural
    meshlab-filters synth --motion turn360 --frames 21 --body makehuman --out turn360_makehuman
    meshlab-filters synth --motion bvh --bvh /work/shared/mocap/09_12.bvh --start 3.0 --frames 21 \\
        --body makehuman --out bvh0912_makehuman

For every part and every consecutive pair (the first ``--pairs``), cut with
the ground-truth labels (the registration alone, not the segmentation), from
the same start for every method (``--init``: ``centroid``, the default, moves
the source's centroid onto the target's, which is what a tracker's prediction
gives at least, so that a walking body's 10 cm per frame does not leave the
parts outside Open3D's correspondence distance; ``identity`` as in
``bench_registration.py``):

- **ours**: :func:`register_icp` with the inputs of the pipeline's default
  (``register_parts_over_time``): the lowest 20 % of eq. 6.1 on normals
  smoothed 20× as the source, ICP normals smoothed 10×, then one refinement
  update on the lowest 50 %; the whole part as the target;
- **baseline** (``--baseline REV``): the same call into ``icp.py`` as it was
  at git revision ``REV`` (loaded from ``git show``), to show before / after
  in the same run;
- **Open3D** point-to-plane ICP (``registration_icp``, default criteria, max
  correspondence distance 10 % of the part's diagonal) on all the part's
  vertices, given the **same smoothed normals** as ours (the fair comparison),
  and given the raw vertex normals.

Timing: the methods run interleaved (one call of each, in turn, ``--repeat``
rounds) and each pair's time is the median of its rounds; the table gives the
median over the pairs and the **ratio ours / Open3D** (median of the per-pair
ratios), all from the same run, in wall-clock time and in CPU time of the
process (``time.process_time``, which counts all of Open3D's threads and is
less disturbed by other jobs on a shared machine). Rotation errors are against the ground-truth
rotation of the part between the two frames.

Open3D is a benchmark-only dependency (``pip install open3d``; Debian needs
``libusb-1.0-0``).
"""
from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_registration import gt_relative, load_sequence, part_arrays  # noqa: E402
from meshlab_filters.model.body_model import PART_IDS  # noqa: E402
from meshlab_filters.model.geometry import rotation_angle_degrees  # noqa: E402
from meshlab_filters.registration import icp as icp_now  # noqa: E402
from meshlab_filters.registration.curvature_features import smooth_vertex_normals  # noqa: E402

#: Parts of the table: the head, the torso (chest and body), a leg and an arm.
PARTS = ("head", "chest", "body", "l_upper_leg", "l_upper_arm")
#: Pipeline defaults (``TemporalRegistrationOptions``): feature and refinement percentiles, normal smoothing.
FEATURES, REFINEMENT, FEATURE_SMOOTHING, OBJECTIVE_SMOOTHING = 20.0, 50.0, 20, 10


def load_baseline(rev: str):
    """``meshlab_filters/registration/icp.py`` at git revision ``rev``, imported as a separate module."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:meshlab_filters/registration/icp.py"],
                          check=True, capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="icp_baseline_")) / "icp_baseline.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("icp_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["icp_baseline"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def part_pairs(frames, part: str, n_pairs: int, init: str = "centroid"):
    """Per consecutive pair: the arrays of both calls and the true relative rotation."""
    pid = PART_IDS[part]
    feats = part_arrays(frames, part, FEATURES, normal_smoothing=FEATURE_SMOOTHING)
    fine = part_arrays(frames, part, REFINEMENT, normal_smoothing=FEATURE_SMOOTHING)
    smooth = [smooth_vertex_normals(fr["v"], fr["f"], fr["n"], iterations=OBJECTIVE_SMOOTHING)[fr["labels"] == pid]
              for fr in frames]
    out = []
    for k in range(min(n_pairs, len(frames) - 1)):
        P, N, S = feats[k]
        Q, NQ, _ = feats[k + 1]
        S5 = fine[k][2]
        if S.sum() < 3 or len(Q) < 3:
            continue
        T0 = np.eye(4)
        if init == "centroid":
            T0[:3, 3] = Q.mean(axis=0) - P.mean(axis=0)
        out.append(dict(P=P, N=N, S=S, S5=S5, NS=smooth[k], Q=Q, NQ=NQ, NQS=smooth[k + 1], T0=T0,
                        R=gt_relative(frames, part, k)))
    return out


def ours_call(module, a):
    def run():
        return module.register_icp(a["P"][a["S"]], a["NS"][a["S"]], a["Q"], a["NQS"], init=a["T0"],
                                   refinement_points=a["P"][a["S5"]], refinement_normals=a["NS"][a["S5"]])
    return run


def open3d_call(P, N, Q, NQ, distance, init):
    import open3d as o3d

    src, tgt = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    src.points, src.normals = o3d.utility.Vector3dVector(P), o3d.utility.Vector3dVector(N)
    tgt.points, tgt.normals = o3d.utility.Vector3dVector(Q), o3d.utility.Vector3dVector(NQ)
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()

    def run():
        return o3d.pipelines.registration.registration_icp(src, tgt, distance, init, est).transformation
    return run


def bench_part(frames, part, n_pairs, repeat, baseline=None, init="centroid"):
    pairs = part_pairs(frames, part, n_pairs, init)
    diag = np.mean([np.linalg.norm(a["Q"].max(0) - a["Q"].min(0)) for a in pairs])
    names = ["ours"] + (["baseline"] if baseline is not None else []) + ["o3d_same", "o3d_raw"]
    times = {n: [] for n in names}
    cpu = {n: [] for n in names}
    errors = {n: [] for n in names}
    iters = {n: [] for n in ("ours", "baseline")}
    same = []
    for a in pairs:
        fns = {"ours": ours_call(icp_now, a)}
        if baseline is not None:
            fns["baseline"] = ours_call(baseline, a)
        fns["o3d_same"] = open3d_call(a["P"], a["NS"], a["Q"], a["NQS"], 0.1 * diag, a["T0"])
        fns["o3d_raw"] = open3d_call(a["P"], a["N"], a["Q"], a["NQ"], 0.1 * diag, a["T0"])
        rounds = {n: [] for n in names}
        crounds = {n: [] for n in names}
        results = {}
        for _ in range(repeat):
            for n in names:
                t0, c0 = time.perf_counter(), time.process_time()
                results[n] = fns[n]()
                rounds[n].append(time.perf_counter() - t0)
                crounds[n].append(time.process_time() - c0)
        for n in names:
            times[n].append(float(np.median(rounds[n])))
            cpu[n].append(float(np.median(crounds[n])))
            r = results[n]
            T = r.transformation if hasattr(r, "transformation") else np.asarray(r)
            errors[n].append(rotation_angle_degrees(T[:3, :3] @ a["R"].T))
            if n in iters:
                iters[n].append(r.n_iterations)
        if baseline is not None:
            same.append(rotation_angle_degrees(results["ours"].rotation @ results["baseline"].rotation.T))
    t = {n: np.asarray(v) for n, v in times.items()}
    c = {n: np.asarray(v) for n, v in cpu.items()}
    return dict(part=part, n_pairs=len(pairs), n_vertices=int(np.mean([len(a["Q"]) for a in pairs])),
                n_features=int(np.mean([a["S"].sum() for a in pairs])), n_fine=int(np.mean([a["S5"].sum() for a in pairs])),
                time={n: float(np.median(v)) for n, v in t.items()},
                ratio={n: float(np.median(t[n] / t["o3d_same"])) for n in names},
                cpu_ratio={n: float(np.median(c[n] / c["o3d_same"])) for n in names},
                vs_before=float(np.median(c["ours"] / c["baseline"])) if baseline is not None else None,
                error={n: float(np.mean(v)) for n, v in errors.items()},
                max_error={n: float(np.max(v)) for n, v in errors.items()},
                iterations={n: float(np.mean(v)) for n, v in iters.items() if v},
                baseline_difference=float(np.max(same)) if same else None)


def table(rows, title, baseline_rev=None):
    b = baseline_rev is not None
    head = ("| part | vertices / features / refinement | ours ms" + (f" | before ({baseline_rev}) ms" if b else "")
            + " | Open3D ms | **ours / Open3D** (wall)" + (" | before / Open3D" if b else "")
            + " | ours / Open3D (CPU)" + (" | before / Open3D (CPU)" if b else "")
            + " | ours error (°)" + (" | before error (°)" if b else "")
            + " | Open3D same normals (°) | Open3D raw normals (°) | ours / Open3D (error) | ours iterations"
            + (" | ours / before (CPU) | max angle ours vs before (°)" if b else "") + " |")
    lines = [f"### {title}", "", head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        t, q, e = r["time"], r["ratio"], r["error"]
        cells = [r["part"], f"{r['n_vertices']} / {r['n_features']} / {r['n_fine']}", f"{1e3 * t['ours']:.2f}"]
        if b:
            cells.append(f"{1e3 * t['baseline']:.2f}")
        cells += [f"{1e3 * t['o3d_same']:.2f}", f"**{q['ours']:.2f}**"]
        if b:
            cells.append(f"{q['baseline']:.2f}")
        cells.append(f"{r['cpu_ratio']['ours']:.2f}")
        if b:
            cells.append(f"{r['cpu_ratio']['baseline']:.2f}")
        cells.append(f"{e['ours']:.3f}")
        if b:
            cells.append(f"{e['baseline']:.3f}")
        cells += [f"{e['o3d_same']:.3f}", f"{e['o3d_raw']:.3f}", f"{e['ours'] / e['o3d_same']:.2f}",
                  f"{r['iterations']['ours']:.1f}"]
        if b:
            cells += [f"{r['vs_before']:.2f}", f"{r['baseline_difference']:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seq", type=Path, nargs="+", help="sequence folders of `meshlab-filters synth`")
    ap.add_argument("--parts", default=",".join(PARTS))
    ap.add_argument("--pairs", type=int, default=20, help="consecutive pairs per sequence (default 20)")
    ap.add_argument("--repeat", type=int, default=7, help="interleaved rounds per pair (default 7)")
    ap.add_argument("--init", default="centroid", choices=("centroid", "identity"),
                    help="start of every method: centroids aligned (default) or identity")
    ap.add_argument("--baseline", default=None, help="git revision of icp.py to time and compare in the same run")
    ap.add_argument("--out", type=Path, default=None, help="also write the tables (markdown) there")
    args = ap.parse_args(argv)
    baseline = load_baseline(args.baseline) if args.baseline else None
    parts = [p.strip() for p in args.parts.split(",")]
    texts, all_rows = [], []
    t0 = time.perf_counter()
    for seq in args.seq:
        frames = load_sequence(seq)[: args.pairs + 1]
        rows = [bench_part(frames, p, args.pairs, args.repeat, baseline, args.init) for p in parts]
        all_rows += rows
        start = "centroids aligned" if args.init == "centroid" else "identity"
        text = table(rows, f"{seq.name}: {rows[0]['n_pairs']} consecutive pairs, start: {start}", args.baseline)
        print(text + "\n", flush=True)
        texts.append(text)
    ours = np.array([r["ratio"]["ours"] for r in all_rows])
    ours_cpu = np.array([r["cpu_ratio"]["ours"] for r in all_rows])
    err = np.array([r["error"]["ours"] / r["error"]["o3d_same"] for r in all_rows])
    summary = (f"Over all {len(all_rows)} part × sequence cells: time ours / Open3D median {np.median(ours):.2f} "
               f"(range {ours.min():.2f}–{ours.max():.2f}), in CPU time {np.median(ours_cpu):.2f} (range {ours_cpu.min():.2f}–{ours_cpu.max():.2f}); mean rotation error ours / Open3D (same normals) "
               f"median {np.median(err):.2f} (range {err.min():.2f}–{err.max():.2f}), ours lower in "
               f"{int((err < 1).sum())} of {len(err)}")
    if baseline is not None:
        before = np.array([r["ratio"]["baseline"] for r in all_rows])
        berr = np.array([r["error"]["baseline"] / r["error"]["o3d_same"] for r in all_rows])
        vs = np.array([r["vs_before"] for r in all_rows])
        summary += (f"; before ({args.baseline}): time / Open3D median {np.median(before):.2f} "
                    f"(range {before.min():.2f}–{before.max():.2f}), error / Open3D median {np.median(berr):.2f}; "
                    f"CPU time ours / before median {np.median(vs):.2f} (range {vs.min():.2f}–{vs.max():.2f})")
    summary += f". ({time.perf_counter() - t0:.0f} s)"
    print(summary)
    if args.out:
        from meshlab_filters.io.atomic import atomic_write_text
        atomic_write_text(args.out, "\n\n".join(texts) + "\n\n" + summary + "\n")


if __name__ == "__main__":
    main()
