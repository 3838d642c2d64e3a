"""Picture of section 4.3.1: limb skeletons re-extracted from geodesic bands in a fused frame.

    python benchmarks/figure_fused_limb_skeletons.py --out docs/fig4_12_fused_limb_skeletons.png

A MakeHuman ``touch`` frame (hands on the thighs) with its ground-truth labels; every limb chain of
the true skeleton is turned 25 degrees about its root, then re-extracted. Front view.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/fig4_12_fused_limb_skeletons.png")
    ap.add_argument("--body", default="makehuman")
    ap.add_argument("--frame", type=int, default=20)
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from meshlab_filters.model.body_model import part_color_table
    from meshlab_filters.skeleton.extract_fused_limb_skeletons import LIMB_CHAINS, fused_limb_skeletons
    from meshlab_filters.model.skeleton import Skeleton
    from meshlab_filters.synthetic import generate_frame
    from test_fused_limb_skeletons import _limbs_turned

    fr = generate_frame(args.frame, motion="touch", frames=40, vertices=30000, body=args.body)
    truth: Skeleton = fr.skeleton
    wrong = _limbs_turned(truth, 25)
    res = fused_limb_skeletons(fr.vertices, fr.faces, fr.labels, wrong, lengths=truth.bone_lengths())
    h = truth.height()
    fig, axes = plt.subplots(1, 2, figsize=(11, 8))
    colours = part_color_table()[fr.labels] / 255.0
    views = ((0, 1), (2, 1))  # front (x, y) and side (z, y)
    for ax, (i, j), title in zip(axes, views, ("front: band-centre paths (unstructured skeleton)",
                                               "side: fixed-length chains fitted to the paths")):
        ax.scatter(fr.vertices[:, i], fr.vertices[:, j], s=0.4, c=colours, alpha=0.5, linewidths=0)
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_axis_off()
    for g, path in res.paths.items():
        axes[0].plot(path.points[:, 0], path.points[:, 1], "k.-", lw=1, ms=3)
    for g, (root, chain) in LIMB_CHAINS.items():
        names = (root,) + chain
        for sk, style, label in ((truth, "g-", "true"), (wrong, "r--", "start (25° off)"), (res.skeleton, "b-", "re-extracted")):
            p = np.array([sk[n] for n in names])
            axes[1].plot(p[:, 2], p[:, 1], style, lw=2, marker="o", ms=3, label=label if g == "l_arm" else None)
    errs = [100 * np.linalg.norm(res.skeleton[j] - truth[j]) / h for g in res.limbs for j in LIMB_CHAINS[g][1]]
    before = [100 * np.linalg.norm(wrong[j] - truth[j]) / h for g in res.limbs for j in LIMB_CHAINS[g][1]]
    axes[1].legend(loc="upper right")
    fig.suptitle(f"Thesis 4.3.1 on a fused {args.body} `touch` frame {args.frame}: limbs {', '.join(res.limbs)}; "
                 f"joint error {np.mean(before):.1f}% → {np.mean(errs):.1f}% of height (mean)")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"{args.out}: {res!r}; mean joint error {np.mean(before):.2f}% -> {np.mean(errs):.2f}%, "
          f"worst {max(errs):.2f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
