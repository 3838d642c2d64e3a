"""Benchmark of segmentation and tracking on real captured human motion (issue 16).

CMU motion-capture clips (``../shared/mocap``, MotionBuilder-style BVH) drive
the synthetic generator (``synth --motion bvh``) on both bodies, one sequence
in z-up millimetres; the tracker is started from the true first skeleton,
as in ``bench_segmentation.py accuracy``, whose scoring this reuses
(:func:`bench_segmentation.track_and_score`, :func:`bench_segmentation.oracle_scores`).

Usage::

    python benchmarks/bench_real_motion.py --data DIR [--mocap ../shared/mocap] [--vertices 30000]
        [--only spin,wash] [--pictures docs/real_motion_worst_frames.png]
        [--failure-picture docs/real_motion_spin_failure.png] [--json OUT.json]

``DIR/real_<name>_<body>/`` holds each sequence (made when missing: 40
frames at 10 fps, 35 for the 3.5 s walk). Markdown goes to stdout (copied
into ``docs/benchmarks/real_motion.md``): a summary table, then per frame
core and strict accuracy, MPJPE and the worst joint.

Scores: *core* and *strict* accuracy as in ``bench_segmentation.py``
(area-weighted, phantom volume excluded; core = farther than 2 % of the body
height from a true part boundary); *oracle* = nearest bone with the TRUE
joints; *MPJPE* = mean distance of the 20 tracked joints to the true ones, in
% of the body height and in mm (procedural body: 1.75 m; MakeHuman: 1.666 m);
*worst joint* = the joint farthest from its true place in that frame.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

from bench_segmentation import _mean, _pct, load_sequence, oracle_scores, track_and_score

#: name, CMU clip, start (s), frames, body, scale, up, what the window shows
SEQUENCES = (
    ("spin", "05_02", 3.5, 40, "procedural", 1.0, "y",
     "modern dance: arms together, then a full pirouette (about 5-7 s)"),
    ("wash", "02_10", 9.5, 40, "makehuman", 1.0, "y", "wash self: hands on the chest and arms for seconds"),
    ("wash", "02_10", 9.5, 40, "procedural", 1.0, "y", "the same window on the procedural body"),
    ("crouch", "02_06", 0.3, 40, "procedural", 1.0, "y", "two deep knee bends to pick up from the floor"),
    ("walk", "07_06", 0.0, 35, "makehuman", 1000.0, "z", "straight walk, 1.2 m/s (z up, millimetres)"),
    ("turn", "09_12", 2.5, 40, "procedural", 1.0, "y", "walk with a 210 deg turn"),
    ("jump", "02_04", 0.0, 40, "makehuman", 1.0, "y", "crouch, vertical jump (0.5 s in the air), landing"),
)
#: Clips never used to choose a threshold of issue 18 (the held-out check of its mechanisms), ``--held-out``.
HELD_OUT = (
    ("punch", "02_05", 2.0, 40, "procedural", 1.0, "y", "right-arm strikes, standing"),
    ("arabesque", "05_04", 4.0, 40, "makehuman", 1.0, "y", "modern dance: turning steps, arms folding"),
    ("hopturn", "01_01", 8.5, 40, "procedural", 1000.0, "z", "two-footed hops and a 180 deg turn (z up, mm)"),
    ("jog", "02_03", 0.0, 14, "makehuman", 1.0, "y", "a straight jog, 2.6 m/s (the clip's 1.4 s)"),
)
HEIGHT_M = {"procedural": 1.75, "makehuman": 1.666}


def sequence_dir(data: Path, seq, mocap: Path, vertices: int) -> Path:
    name, clip, start, n, body, scale, up, _ = seq
    d = data / f"real_{name}_{body}"
    if not (d / "gt" / "meta.json").exists() or len(list((d / "frames").glob("*.ply"))) < n:
        from meshlab_filters.synthetic import generate_sequence

        print(f"generating {d} ({clip} from {start} s, {n} frames)...", file=sys.stderr, flush=True)
        generate_sequence(d, motion="bvh", bvh=mocap / f"{clip}.bvh", start=start, frames=n, body=body,
                          vertices=vertices, scale=scale, up=up, progress=False)
    return d


def evaluate(d: Path, *, predictor: str = "bezier", **options) -> dict:
    frames = list(load_sequence(d))
    rows = track_and_score(frames, init="gt", keep=True, predictor=predictor, **options)
    orc = oracle_scores(frames)
    scale = json.loads((d / "gt" / "meta.json").read_text())["parameters"]["scale"]
    for fr, r in zip(frames, rows):
        r["height"] = fr["s"].height()
        r["mm_per_unit"] = 1000.0 / scale
        # issue 18's last target: how far the farthest tracked joint is outside the mesh's bounding box
        j = r["skeleton"].joints
        r["outside_box"] = float(np.maximum(np.maximum(fr["v"].min(0) - j, j - fr["v"].max(0)), 0).max() / r["height"])
    return dict(frames=frames, rows=rows, oracle=orc)


def summary_row(seq, res) -> str:
    name, clip, start, n, body, scale, up, _ = seq
    rows, orc = res["rows"], res["oracle"]
    mm = [r["jmean"] * r["height"] * r["mm_per_unit"] for r in rows]
    worst = int(np.argmax([r["jmean"] for r in rows]))
    wj = int(np.argmax([r["jmax"] for r in rows]))
    bad = [i for i, r in enumerate(rows) if r["jmean"] > 0.10]
    unit = "mm, z up" if up == "z" else "y up"
    return (f"| {name} | {clip} {start:g}-{start + (n - 1) / 10:g} s | {body} ({unit}) | {len(rows)} "
            f"({sum(r['fused'] for r in rows)}) | {_pct(_mean(r['core'] for r in rows))} | "
            f"{_pct(_mean(r['strict'] for r in rows))} | {_pct(_mean(o['core'] for o in orc))} / "
            f"{_pct(_mean(o['strict'] for o in orc))} | {_pct(_mean(r['jmean'] for r in rows))} "
            f"({statistics.mean(mm):.0f}) | {_pct(rows[worst]['jmean'])} (frame {worst + 1}) | "
            f"{_pct(rows[wj]['jmax'])} ({rows[wj]['worst_joint']}, frame {wj + 1}) | "
            f"{bad[0] + 1 if bad else '–'} | {sum(r['jmax'] > 0.10 for r in rows)} | "
            f"{sum(r['outside_box'] > 0 for r in rows)} ({_pct(max(r['outside_box'] for r in rows))}) | "
            f"{sum(bool(r['lost']) for r in rows)} | {statistics.median(r['seconds'] for r in rows):.2f} |")


SUMMARY_HEADER = ("| sequence | clip window | body | frames (fused) | core % | strict % | oracle core / strict % "
                  "| MPJPE % of height (mm) | worst frame MPJPE % | worst joint % | first frame MPJPE > 10 % "
                  "| frames with a joint > 10 % | frames with a joint outside the box (farthest %) "
                  "| frames with a part lost | s/frame |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def frame_table(seq, res) -> str:
    out = [f"| frame | core % | strict % | oracle core % | MPJPE % (mm) | worst joint | its error % | parts lost |",
           "|---|---|---|---|---|---|---|---|"]
    for i, (r, o) in enumerate(zip(res["rows"], res["oracle"])):
        mm = r["jmean"] * r["height"] * r["mm_per_unit"]
        out.append(f"| {i + 1} | {_pct(r['core'])} | {_pct(r['strict'])} | {_pct(o['core'])} | "
                   f"{_pct(r['jmean'])} ({mm:.0f}) | {r['worst_joint']} | {_pct(r['jmax'])} | "
                   f"{', '.join(r['lost']) or '–'} |")
    return "\n".join(out)


def _panels(seq, res, k, image_height):
    """Renders of frame ``k`` (0-based): ground-truth labels, tracked labels."""
    from meshlab_filters.synthetic import up_rotation
    from meshlab_filters.synthetic.preview import label_colors, render

    fr, r = res["frames"][k], res["rows"][k]
    u = up_rotation(seq[6])[:, 1]
    V = fr["v"]
    span = V - V.mean(0)
    hh = float((V @ u).max() - (V @ u).min()) / 2 * 1.08
    hw = max(hh * 0.55, float(np.abs(span - np.outer(span @ u, u)).max()) * 1.05)
    c = (V.min(0) + V.max(0)) / 2
    return [render(V, fr["f"], label_colors(lab), up=u, view_azimuth=20.0, image_height=image_height,
                   bounds=(c, hh, hw)) for lab in (fr["l"], r["labels"])]


def worst_frames_picture(path: Path, results, *, image_height: int = 230) -> None:
    """Ground truth (top) and tracked labels (bottom) of every sequence's worst frame (largest MPJPE)."""
    cols = []
    for seq, res in results:
        k = int(np.argmax([r["jmean"] for r in res["rows"]]))
        cols.append((f"{seq[0]} / {seq[4]}\nframe {k + 1}, MPJPE {100 * res['rows'][k]['jmean']:.0f} %",
                     _panels(seq, res, k, image_height)))
    _save_grid(path, cols, image_height)


def failure_picture(path: Path, results, *, count: int = 8, image_height: int = 200) -> None:
    """The sequence with the largest mean MPJPE, around its first frame with MPJPE > 10 %."""
    seq, res = max(results, key=lambda sr: np.mean([r["jmean"] for r in sr[1]["rows"]]))
    rows = res["rows"]
    bad = [i for i, r in enumerate(rows) if r["jmean"] > 0.10] or [int(np.argmax([r["jmean"] for r in rows]))]
    first = max(0, min(bad[0] - count // 2, len(rows) - count))
    cols = [(f"{seq[0]} / {seq[4]} frame {k + 1}\nMPJPE {100 * rows[k]['jmean']:.0f} %",
             _panels(seq, res, k, image_height)) for k in range(first, first + count)]
    _save_grid(path, cols, image_height)


def _save_grid(path, cols, image_height) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(cols), figsize=(sum(c[1][0].shape[1] for c in cols) / 100 + 0.3 * len(cols),
                                                    2 * image_height / 100 + 0.9), dpi=100, squeeze=False)
    for j, (title, imgs) in enumerate(cols):
        for i, img in enumerate(imgs):
            axes[i, j].imshow(img)
            axes[i, j].set_axis_off()
        axes[0, j].set_title(title, fontsize=7)
    axes[0, 0].text(-0.05, 0.5, "ground truth", rotation=90, transform=axes[0, 0].transAxes, ha="right",
                    va="center", fontsize=8)
    axes[1, 0].text(-0.05, 0.5, "tracked", rotation=90, transform=axes[1, 0].transAxes, ha="right",
                    va="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    try:   # a palette PNG: a third of the size, the label colours are few
        from PIL import Image

        with Image.open(path) as im:
            small = im.convert("RGB").quantize(colors=96, dither=Image.Dither.NONE)
        small.save(path, optimize=True)
    except ImportError:  # pragma: no cover - pillow comes with matplotlib
        pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="folder of the sequences (made when missing); never the repo")
    ap.add_argument("--mocap", default=str(Path(__file__).resolve().parents[2] / "shared" / "mocap"),
                    help="folder of the CMU BVH clips (default: ../shared/mocap beside the checkout)")
    ap.add_argument("--vertices", type=int, default=30000)
    ap.add_argument("--predictor", default="bezier")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=JSON",
                    help="a TrackingOptions field, e.g. recover_limbs=false (repeatable): the ablation of issue 18")
    ap.add_argument("--only", default=None, help="comma-separated sequence names (spin, wash, ...)")
    ap.add_argument("--held-out", action="store_true", help="the clips of HELD_OUT instead (issue 18's held-out check)")
    ap.add_argument("--pictures", default=None, metavar="PNG", help="write the worst frames picture here")
    ap.add_argument("--failure-picture", default=None, metavar="PNG",
                    help="write frames around the first failure (MPJPE > 10 %%) of the worst sequence here")
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the per-frame numbers as JSON")
    args = ap.parse_args(argv)
    options = {}
    for o in args.option:
        name, _, value = o.partition("=")
        options[name] = json.loads(value)
    mocap = Path(args.mocap)
    if not mocap.is_dir():
        print(f"bench_real_motion: no mocap folder {mocap} (needs ../shared/mocap)", file=sys.stderr)
        return 2
    seqs = [s for s in (HELD_OUT if args.held_out else SEQUENCES) if args.only is None or s[0] in args.only.split(",")]
    results = []
    print(SUMMARY_HEADER, flush=True)
    for seq in seqs:
        d = sequence_dir(Path(args.data), seq, mocap, args.vertices)
        res = evaluate(d, predictor=args.predictor, **options)
        results.append((seq, res))
        print(summary_row(seq, res), flush=True)
    for seq, res in results:
        print(f"\n#### {seq[0]}, {seq[4]} body: CMU {seq[1]} from {seq[2]:g} s ({seq[7]})\n")
        print(frame_table(seq, res), flush=True)
    if args.pictures:
        worst_frames_picture(Path(args.pictures), results)
    if args.failure_picture:
        failure_picture(Path(args.failure_picture), results)
    if args.json:
        keep = ("stem", "core", "strict", "fused", "jmean", "jmax", "worst_joint", "lost", "seconds", "height", "outside_box",
                "mm_per_unit")
        from meshlab_filters.io.atomic import atomic_write_text

        atomic_write_text(args.json, json.dumps(
            [{"sequence": s[0], "clip": s[1], "start": s[2], "body": s[4], "scale": s[5], "up": s[6],
              "frames": [{k: r[k] for k in keep} for r in res["rows"]], "oracle": res["oracle"]}
             for s, res in results], indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
