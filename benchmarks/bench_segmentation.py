"""Benchmark of segmentation and markerless tracking (issue 5): accuracy, ablation, speed.

Usage::

    python benchmarks/bench_segmentation.py accuracy --data DIR [--motions all] [--bodies procedural]
        [--real-motion ../shared/mocap]
    python benchmarks/bench_segmentation.py ablation --data DIR [--motions touch,walk,dance] [--frames 20]
    python benchmarks/bench_segmentation.py speed --data DIR [--motion turn360] [--reference-code DIR]

``DIR/<motion>_<body>/`` holds a synthetic sequence (``frames/``, ``gt/``); a
missing one is generated (40 frames, 100 for ``dance``, 30,000 vertices).
``--real-motion`` adds the CMU motion-capture sequences of ``bench_real_motion.py``
(``DIR/real_<name>_<body>/``, issue 16), rows in the same table.
Tables are printed as markdown (copied into ``docs/benchmarks/segmentation.md``).

Scores (issue 5): *core accuracy* on vertices farther than 2% of body height
from a true part boundary, *strict accuracy* on all vertices, both
area-weighted with phantom volume (ground truth 0) excluded; joint error as a
fraction of body height; head area-ratio coefficient of variation, ours and the ground truth's over the
same surface (the whole mesh, as the thesis's area ratio; and the non-phantom part only).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import JOINT_NAMES, PART_IDS
from meshlab_filters.segmentation.evaluate_segmentation import area_ratio_variation, joint_error, score_segmentation
from meshlab_filters.segmentation.segment_by_skeleton import ColorModel, mesh_topology, nearest_bone_labels, segment_by_skeleton
from meshlab_filters.model.skeleton import read_skeleton
from meshlab_filters.tracking.track_frame import SequenceTracker

MOTIONS = ("arm_swing", "walk", "run", "turn360", "touch", "dance")


def sequence_dir(data: Path, motion: str, body: str) -> Path:
    d = data / f"{motion}_{body}"
    n = 100 if motion == "dance" else 40
    meta = d / "gt" / "meta.json"
    if not meta.exists() or len(list((d / "frames").glob("*.ply"))) < n:
        from meshlab_filters.synthetic import generate_sequence

        print(f"generating {d} ({n} frames)...", file=sys.stderr, flush=True)
        generate_sequence(d, motion=motion, frames=n, body=body, vertices=30000, progress=False)
    return d


def load_sequence(d: Path, limit: int | None = None, step: int = 1):
    from meshlab_filters.meshlab import adapter

    frames = sorted((d / "frames").glob("*.ply"))[:limit][::step]
    for p in frames:
        m = adapter.load_mesh(p)
        yield dict(stem=p.stem, v=m.vertices, f=m.faces, c=m.vertex_colors,
                   l=np.load(d / "gt" / "labels" / f"{p.stem}.npy"),
                   s=read_skeleton(d / "gt" / "skeletons" / f"{p.stem}.json"))


def track_and_score(frames, *, init: str = "gt", keep: bool = False, **tracker_options) -> list[dict]:
    """Track ``frames`` (dicts of :func:`load_sequence`) and score every frame; ``keep``: also return the
    tracked labels and skeleton of each frame (``labels``, ``skeleton``)."""
    tracker = SequenceTracker(**tracker_options)
    rows = []
    for k, fr in enumerate(frames):
        start = None
        if k == 0:
            if init == "gt":
                start = fr["s"]
            else:
                from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton

                start = initialise_skeleton(fr["v"], fr["f"]).skeleton
        t = time.perf_counter()
        r = tracker.track(fr["v"], fr["f"], initial_skeleton=start, vertex_colors=fr["c"])
        dt = time.perf_counter() - t
        topo = mesh_topology(fr["v"], fr["f"])
        sc = score_segmentation(fr["v"], fr["f"], r.segmentation.labels, fr["l"], fr["s"], topology=topo)
        je = joint_error(r.skeleton, fr["s"])
        gt_parts = set(np.unique(fr["l"][fr["l"] > 0]))
        lost = [p for p in r.segmentation.missing_parts if PART_IDS[p] in gt_parts]
        w = topo.vertex_areas
        gt_head = float(w[fr["l"] == PART_IDS["head"]].sum() / w[fr["l"] > 0].sum())
        # the same ratios over the whole surface, as ours (phantom volume included: its share varies)
        scored = fr["l"] > 0
        head = r.segmentation.labels == PART_IDS["head"]
        rows.append(dict(stem=fr["stem"], core=sc.core_accuracy, strict=sc.strict_accuracy, fused=sc.fused,
                         jmean=je.mean, jmax=je.max, head=r.segmentation.area_ratios["head"], lost=lost,
                         seconds=dt, n=len(fr["v"]), gt_head=gt_head,
                         gt_head_total=float(w[fr["l"] == PART_IDS["head"]].sum() / w.sum()),
                         head_scored=float(w[head & scored].sum() / w[scored].sum()),
                         worst_joint=JOINT_NAMES[int(np.argmax(je.per_joint))]))
        if keep:
            rows[-1].update(labels=r.segmentation.labels, skeleton=r.skeleton)
    return rows


def oracle_scores(frames) -> list[dict]:
    out = []
    for fr in frames:
        topo = mesh_topology(fr["v"], fr["f"])
        sc = score_segmentation(fr["v"], fr["f"], nearest_bone_labels(fr["v"], fr["s"]), fr["l"], fr["s"], topology=topo)
        out.append(dict(core=sc.core_accuracy, strict=sc.strict_accuracy, fused=sc.fused))
    return out


def _mean(xs):
    xs = list(xs)
    return float(np.mean(xs)) if xs else float("nan")


def _pct(x):
    return "–" if x != x else f"{100 * x:.1f}"


def cmd_accuracy(args) -> None:
    motions = MOTIONS if args.motions == "all" else () if args.motions == "none" else tuple(args.motions.split(","))
    jobs = [(body, motion, None) for body in args.bodies.split(",") for motion in motions]
    if args.real_motion:   # real captured motion (issue 16): the sequences of bench_real_motion.py
        from bench_real_motion import SEQUENCES
        from bench_real_motion import sequence_dir as real_dir

        jobs += [(seq[4] + (" (z up, mm)" if seq[6] == "z" else ""), f"real: {seq[0]} ({seq[1]} from {seq[2]:g} s)",
                  real_dir(Path(args.data), seq, Path(args.real_motion), 30000)) for seq in SEQUENCES]
    print("| body | motion | frames (fused) | core, limbs apart % | core, fused % | strict % | oracle core / strict % "
          "| joint err mean % | worst frame % | worst joint % | frames with a part lost | head area CV % (ground truth's) "
          "| head CV on the non-phantom surface % (ground truth's) | s/frame |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for body, motion, d in jobs:
        if d is None:
            d = sequence_dir(Path(args.data), motion, body)
        frames = list(load_sequence(d))
        rows = track_and_score(frames, init=args.init, predictor=args.predictor)
        orc = oracle_scores(frames)
        apart = [r["core"] for r in rows if not r["fused"]]
        fused = [r["core"] for r in rows if r["fused"]]
        print(f"| {body} | {motion} | {len(rows)} ({len(fused)}) | {_pct(_mean(apart))} | {_pct(_mean(fused))} | "
              f"{_pct(_mean(r['strict'] for r in rows))} | {_pct(_mean(o['core'] for o in orc))} / "
              f"{_pct(_mean(o['strict'] for o in orc))} | {_pct(_mean(r['jmean'] for r in rows))} | "
              f"{_pct(max(r['jmean'] for r in rows))} | {_pct(max(r['jmax'] for r in rows))} | "
              f"{sum(bool(r['lost']) for r in rows)} | {100 * area_ratio_variation([r['head'] for r in rows]):.2f} "
              f"({100 * area_ratio_variation([r['gt_head_total'] for r in rows]):.2f}) | "
              f"{100 * area_ratio_variation([r['head_scored'] for r in rows]):.2f} "
              f"({100 * area_ratio_variation([r['gt_head'] for r in rows]):.2f}) | "
              f"{statistics.median(r['seconds'] for r in rows):.2f} |", flush=True)
        if args.verbose:
            for r in rows:
                print(f"<!-- {r['stem']} core {r['core']:.4f} strict {r['strict']:.4f} fused {r['fused']} "
                      f"jmean {r['jmean']:.4f} jmax {r['jmax']:.4f} head {r['head']:.4f} lost {r['lost']} "
                      f"worst joint {r['worst_joint']} -->")


SEGMENTATION_STEPS = (
    ("nearest bone (plain)", dict(inward_rays=False, hierarchy=False, filtering=False, intersections=False)),
    ("+ inward rays", dict(inward_rays=True, hierarchy=False, filtering=False, intersections=False)),
    ("+ hierarchy", dict(inward_rays=True, hierarchy=True, filtering=False, intersections=False)),
    ("+ filtering", dict(inward_rays=True, hierarchy=True, filtering=True, intersections=False)),
    ("+ intersection handling", dict(inward_rays=True, hierarchy=True, filtering=True, intersections=True)),
)


def cmd_ablation(args) -> None:
    motions = tuple(args.motions.split(","))
    seqs = {m: list(load_sequence(sequence_dir(Path(args.data), m, args.body), limit=args.frames)) for m in motions}
    # block 1: segmentation steps with the TRUE skeleton of every frame (isolates labelling)
    print(f"\nBlock 1 — labelling with the true joints ({args.body}; {', '.join(motions)}; first {args.frames} frames "
          "each; mean over frames; core apart / core fused / strict, %)\n")
    print("| step | core, limbs apart | core, fused | strict |")
    print("|---|---|---|---|")
    no_hierarchy = ("full, without hierarchy (filtering and fused regions on the 15 parts directly)",
                    dict(SEGMENTATION_STEPS[-1][1], hierarchy=False))
    for name, kw in list(SEGMENTATION_STEPS) + [("+ colour refinement", dict(colour=True)), no_hierarchy]:
        res = []
        for m, frames in seqs.items():
            model = ColorModel()
            for fr in frames:
                topo = mesh_topology(fr["v"], fr["f"])
                opts = dict(SEGMENTATION_STEPS[-1][1]) if "colour" in kw else kw
                seg = segment_by_skeleton(fr["v"], fr["f"], fr["s"], topology=topo, vertex_colors=fr["c"],
                                          color_model=model if "colour" in kw else None, **opts)
                if "colour" in kw:
                    model.update(fr["c"], seg.labels, topo.vertex_areas)
                res.append(score_segmentation(fr["v"], fr["f"], seg.labels, fr["l"], fr["s"], topology=topo))
        print(f"| {name} | {_pct(_mean(s.core_accuracy for s in res if not s.fused))} | "
              f"{_pct(_mean(s.core_accuracy for s in res if s.fused))} | {_pct(_mean(s.strict_accuracy for s in res))} |",
              flush=True)
    # block 2: the whole tracker with joints it estimates itself (frame 1 from the true skeleton)
    print("\nBlock 2 — tracking with estimated joints (same frames; joint error as % of height)\n")
    print("| pipeline | core, limbs apart | core, fused | strict | joint err mean | worst frame | frames with a part lost |")
    print("|---|---|---|---|---|---|---|")
    rows_cfg = [("plain nearest bone, no realignment", dict(realign=False, **SEGMENTATION_STEPS[0][1]))]
    rows_cfg += [(f"{n}, + realignment" if i == 0 else f"{n}", dict(realign=True, **kw))
                 for i, (n, kw) in enumerate(SEGMENTATION_STEPS)]
    full = dict(realign=True, **SEGMENTATION_STEPS[-1][1])
    rows_cfg.append(("full, realignment by centres of mass only (no ring aims, rigid head, wrist/ankle ranges)",
                     dict(full, aim_at_rings=False, rigid_head=False, anatomical_limits=False)))
    rows_cfg.append((no_hierarchy[0], dict(realign=True, **no_hierarchy[1])))
    rows_cfg.append(("full + fused-limb skeletons from geodesic bands (4.3.1)",
                     dict(full, fused_limb_skeletons=True)))
    rows_cfg.insert(len(rows_cfg), ("full segmentation, NO realignment", dict(realign=False, **SEGMENTATION_STEPS[-1][1])))
    rows_cfg.append(("+ colour refinement (full pipeline + colour)", dict(realign=True, color=True, **SEGMENTATION_STEPS[-1][1])))
    for name, kw in rows_cfg:
        rows = []
        for m, frames in seqs.items():
            rows += track_and_score(frames, init="gt", predictor=args.predictor, **kw)
        print(f"| {name} | {_pct(_mean(r['core'] for r in rows if not r['fused']))} | "
              f"{_pct(_mean(r['core'] for r in rows if r['fused']))} | {_pct(_mean(r['strict'] for r in rows))} | "
              f"{_pct(_mean(r['jmean'] for r in rows))} | {_pct(max(r['jmean'] for r in rows))} | "
              f"{sum(bool(r['lost']) for r in rows)} |", flush=True)
    orc = [o for frames in seqs.values() for o in oracle_scores(frames)]
    print(f"| oracle: nearest bone with the TRUE joints | {_pct(_mean(o['core'] for o in orc if not o['fused']))} | "
          f"{_pct(_mean(o['core'] for o in orc if o['fused']))} | {_pct(_mean(o['strict'] for o in orc))} | 0 | 0 | – |")


def _reference_code(path: str):
    """Import a copy of the package (a folder, e.g. HEAD's ``meshlab_filters`` exported under another name)."""
    import importlib

    folder = Path(path).resolve()
    sys.path.insert(0, str(folder.parent))
    mods = {m: importlib.import_module(f"{folder.name}.{m}")
            for m in ("segment_by_skeleton", "realign_skeleton", "track_sequence", "skeleton")}
    return mods


def cmd_speed(args) -> None:
    import pymeshlab

    from meshlab_filters.skeleton.realign_to_segmentation import realignment_reference
    from meshlab_filters.pipeline.track_folder import track_folder
    from meshlab_filters.tracking.track_frame import track_frame

    d = sequence_dir(Path(args.data), args.motion, args.body)
    paths = sorted((d / "frames").glob("*.ply"))
    frames = list(load_sequence(d, limit=2))
    f1, f2 = frames
    topo1 = mesh_topology(f1["v"], f1["f"])
    seg1 = segment_by_skeleton(f1["v"], f1["f"], f1["s"], topology=topo1)
    ref = realignment_reference(f1["v"], seg1.labels, f1["s"], vertex_areas=topo1.vertex_areas)
    tmp = Path(tempfile.mkdtemp())

    def load_save():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(paths[1]))
        ms.save_current_mesh(str(tmp / "x.ply"), binary=True)

    def recursion():
        topo = mesh_topology(f2["v"], f2["f"])
        return track_frame(f2["v"], f2["f"], f1["s"], reference=ref, previous=f1["s"], topology=topo,
                           max_iterations=3, tolerance=0.0)

    def segmentation_only():
        segment_by_skeleton(f2["v"], f2["f"], f1["s"])

    timed = {"load_save": load_save, "recursion": recursion, "segmentation": segmentation_only}
    if args.reference_code:
        # the same two measurements with another copy of the code (e.g. before a speed-up), in the same run
        m = _reference_code(args.reference_code)
        S, R, T, K = m["segment_by_skeleton"], m["realign_skeleton"], m["track_sequence"], m["skeleton"]
        s1 = K.Skeleton(f1["s"].joints.copy(), dict(f1["s"].markers), dict(f1["s"].rotations), dict(f1["s"].extra))
        rtopo1 = S.mesh_topology(f1["v"], f1["f"])
        rref = R.realignment_reference(f1["v"], S.segment_by_skeleton(f1["v"], f1["f"], s1, topology=rtopo1).labels, s1,
                                       vertex_areas=rtopo1.vertex_areas)

        def ref_recursion():
            topo = S.mesh_topology(f2["v"], f2["f"])
            return T.track_frame(f2["v"], f2["f"], s1, reference=rref, previous=s1, topology=topo,
                                 max_iterations=3, tolerance=0.0)

        def ref_segmentation():
            S.segment_by_skeleton(f2["v"], f2["f"], s1)

        a, b = recursion(), ref_recursion()
        same = np.array_equal(a.segmentation.labels, b.segmentation.labels)
        joint_diff = float(np.abs(a.skeleton.joints - b.skeleton.joints).max())
        timed.update(ref_recursion=ref_recursion, ref_segmentation=ref_segmentation)

    for fn in timed.values():                     # warm-up
        fn()
    # interleaved rounds: a burst of load on the shared machine hits every measurement alike; every
    # call builds its frame's topology, whose cache (distance terms, patches, k-d tree) starts empty,
    # so that no measurement reuses what the previous one computed on the same frame
    times = {k: [] for k in timed}
    for _ in range(args.repeats):
        for k, fn in timed.items():
            t = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in times.items()}
    base, rec, seg = med["load_save"], med["recursion"], med["segmentation"]
    nframes = min(args.track_frames, len(paths))
    fdir = tmp / "frames"
    fdir.mkdir()
    for p in paths[:nframes]:
        os.symlink(p, fdir / p.name)
    init = d / "gt" / "skeletons" / f"{paths[0].stem}.json"
    runs = [(None, track_folder), ("cleanup_then_segment", track_folder)]
    if args.reference_code:
        runs.insert(1, ("reference", m["track_sequence"].track_folder))
    wdir = tmp / "warm"
    wdir.mkdir()
    for p in paths[:2]:
        os.symlink(p, wdir / p.name)
    for preset, run in runs:                      # warm-up (imports, preset loading) on 2 frames
        run(wdir, tmp / f"warm_{preset}", skeleton=init, preset=None if preset == "reference" else preset,
            progress=False)
    per_frame = {preset: [] for preset, _ in runs}
    for k in range(args.track_rounds):            # interleaved rounds, median per frame
        for preset, run in runs:
            out = tmp / f"out_{preset}" if k == 0 else tmp / f"out_{preset}_{k}"
            t = time.perf_counter()
            s = run(fdir, out, skeleton=init, preset=None if preset == "reference" else preset, progress=False)
            per_frame[preset].append((time.perf_counter() - t) / nframes)
            assert s.ok, s.failed
    results = {preset: statistics.median(v) for preset, v in per_frame.items()}
    if args.reference_code:
        # the two `track` runs must have written the same labels for every frame
        same_track = all(np.array_equal(np.load(tmp / "out_None" / "labels" / f"{p.stem}.npy"),
                                        np.load(tmp / "out_reference" / "labels" / f"{p.stem}.npy"))
                         for p in paths[:nframes])
    print(f"\nSpeed ({args.motion}, {args.body}, {len(f2['v'])} vertices, median of {args.repeats} interleaved rounds; "
          "same run)\n")
    print("| measurement | seconds | ratio to pymeshlab load+save |")
    print("|---|---|---|")
    print(f"| pymeshlab load + save of one frame (baseline) | {base:.4f} | 1.0 |")
    print(f"| segmentation alone (one pass, topology included) | {seg:.4f} | {seg / base:.1f} |")
    print(f"| segmentation with 3 realignment iterations (4 segmentations + 3 realignments) | {rec:.4f} | {rec / base:.1f} |")
    if args.reference_code:
        rs, rr = med["ref_segmentation"], med["ref_recursion"]
        print(f"| reference code: segmentation alone | {rs:.4f} | {rs / base:.1f} |")
        print(f"| reference code: segmentation with 3 realignment iterations | {rr:.4f} | {rr / base:.1f} |")
    print(f"| whole `track` run per frame, no preset ({nframes} frames, median of {args.track_rounds} runs) | "
          f"{results[None]:.4f} | {results[None] / base:.1f} |")
    if args.reference_code:
        print(f"| reference code: whole `track` run per frame, no preset | {results['reference']:.4f} | "
              f"{results['reference'] / base:.1f} |")
    print(f"| whole `track` run per frame, `--preset cleanup_then_segment` | {results['cleanup_then_segment']:.4f} | "
          f"{results['cleanup_then_segment'] / base:.1f} |")
    if args.reference_code:
        print(f"\nAgainst the reference code ({args.reference_code}): segmentation {rs / seg:.2f}x faster, "
              f"segmentation with 3 realignments {rr / rec:.2f}x faster, whole `track` "
              f"{results['reference'] / results[None]:.2f}x faster; labels "
              f"{'identical' if same else 'DIFFERENT'}, largest joint difference {joint_diff:.3g}; `track` labels of "
              f"the {nframes} frames {'identical' if same_track else 'DIFFERENT'}.")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    for name in ("accuracy", "ablation", "speed"):
        p = sub.add_parser(name)
        p.add_argument("--data", required=True, help="folder of <motion>_<body> sequences (made when missing)")
        p.add_argument("--predictor", default="bezier")
    a = sub.choices["accuracy"]
    a.add_argument("--motions", default="all", help="presets, comma-separated; 'all' or 'none'")
    a.add_argument("--real-motion", default=None, metavar="MOCAP_DIR",
                   help="also the real-motion sequences of bench_real_motion.py, from the CMU clips in MOCAP_DIR "
                        "(../shared/mocap); per-frame MPJPE, worst joints and pictures: bench_real_motion.py")
    a.add_argument("--bodies", default="procedural")
    a.add_argument("--init", choices=("gt", "auto"), default="gt")
    a.add_argument("--verbose", action="store_true")
    b = sub.choices["ablation"]
    b.add_argument("--motions", default="touch,walk,dance")
    b.add_argument("--body", default="procedural")
    b.add_argument("--frames", type=int, default=20)
    c = sub.choices["speed"]
    c.add_argument("--motion", default="turn360")
    c.add_argument("--body", default="procedural")
    c.add_argument("--repeats", type=int, default=7)
    c.add_argument("--track-frames", type=int, default=10)
    c.add_argument("--track-rounds", type=int, default=1, help="interleaved `track` runs (median per frame)")
    c.add_argument("--reference-code", default=None, metavar="DIR",
                   help="also time this copy of the package (a folder importable under its own name, e.g. "
                        "`git archive HEAD meshlab_filters | tar -x -C /tmp/ref && mv /tmp/ref/meshlab_filters "
                        "/tmp/ref/meshlab_filters_ref`) in the same run, and compare its labels")
    args = ap.parse_args(argv)
    {"accuracy": cmd_accuracy, "ablation": cmd_ablation, "speed": cmd_speed}[args.cmd](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
