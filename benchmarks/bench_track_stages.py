"""Where ``track``'s time goes, stage by stage (issue 15): a commit's tree beside this tree's, same run.

Each tree tracks the sequence in a fresh interpreter (``track_folder``, as ``meshlab-filters track``
does), alternately, ``--repeat`` times. The stages are the library's functions, wrapped with a wall-clock
timer (inclusive: a stage's time contains the stages it calls; a function called inside itself is
timed once, at its outermost call). No profiler runs, so Python-heavy code is not penalised. The
baseline measured in the same run is pymeshlab loading and saving each frame once (the issue's
yardstick): the last line gives ``track``'s time per frame (start-up included) as a ratio to it.

    python benchmarks/bench_track_stages.py --data DIR --ref 168e009 [--repeat 3] [--markdown] [--cpu]

``--cpu`` times with the process's CPU time (all its threads) instead of the wall clock: on a machine
shared with other jobs the wall clock of the same code varies by 30 % and more between runs, the CPU
time much less (it still includes the effects of a shared cache).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
from pathlib import Path

from bench_track_reads import _python  # one fresh interpreter per run, with a tree on its path

REPO = Path(__file__).resolve().parents[1]

#: (module, attribute path, label): the stages timed. Names looked up at call time (module globals,
#: imports inside functions, methods) see the wrapper.
STAGES = [
    ("meshlab_filters.pipeline.track_folder", "track_folder", "track_folder (all)"),
    ("meshlab_filters.pipeline.track_folder", "_reference_diagonal", "  reference diagonal (reads 5 frames)"),
    ("meshlab_filters.meshlab.adapter", "load_frame", "  load_frame"),
    ("meshlab_filters.meshlab.adapter", "load_mesh", "  load_mesh (frame 1 written, read back)"),
    ("meshlab_filters.pipeline.track_folder", "check_frame", "  check_frame"),
    ("meshlab_filters.meshlab.adapter", "save_mesh", "  save_mesh"),
    ("meshlab_filters.tracking.track_frame", "SequenceTracker.track", "  SequenceTracker.track"),
    ("meshlab_filters.tracking.track_frame", "mesh_topology", "    mesh_topology"),
    ("meshlab_filters.tracking.track_frame", "SequenceTracker.set_reference", "    set_reference"),
    ("meshlab_filters.tracking.find_limbs_from_extremities", "calibrated_band_distances", "      calibrated_band_distances"),
    ("meshlab_filters.tracking.track_frame", "SequenceTracker._recover", "    _recover"),
    ("meshlab_filters.tracking.reanchor_trunk", "reanchor_trunk", "      reanchor_trunk"),
    ("meshlab_filters.tracking.find_limbs_from_extremities", "recover_limbs", "      recover_limbs"),
    ("meshlab_filters.tracking.find_limbs_from_extremities", "find_extremities", "        find_extremities"),
    ("meshlab_filters.tracking.find_limbs_from_extremities", "limb_hypotheses", "        limb_hypotheses"),
    ("meshlab_filters.tracking.find_limbs_from_extremities", "explained_distance", "        explained_distance"),
    ("meshlab_filters.tracking.track_frame", "track_frame", "    track_frame"),
    ("meshlab_filters.tracking.track_frame", "segment_by_skeleton", "      segment_by_skeleton"),
    ("meshlab_filters.segmentation.segment_by_skeleton", "vertex_bone_distances", "        vertex_bone_distances"),
    ("meshlab_filters.segmentation._kernels", "bone_distance_terms", "          bone_distance_terms"),
    ("meshlab_filters.segmentation.segment_by_skeleton", "keep_largest_patches", "        keep_largest_patches"),
    ("meshlab_filters.segmentation.segment_by_skeleton", "relabel_from_neighbours", "        relabel_from_neighbours"),
    ("meshlab_filters.segmentation.segment_by_skeleton", "restore_lost_parts", "        restore_lost_parts"),
    ("meshlab_filters.tracking.track_frame", "realign_skeleton", "      realign_skeleton"),
    ("meshlab_filters.skeleton.realign_to_segmentation", "trimmed_icp", "        trimmed_icp"),
    ("meshlab_filters.tracking.confidence", "part_confidence", "    part_confidence"),
    ("meshlab_filters.tracking.confidence", "inside_surface", "      inside_surface"),
    ("meshlab_filters.tracking.track_frame", "SequenceTracker._reinitialise", "    _reinitialise"),
    ("meshlab_filters.skeleton.initialise_from_geodesic_bands", "initialise_skeleton", "      initialise_skeleton"),
]

_RUN = r'''
import functools, importlib, json, sys, tempfile, time
from pathlib import Path
clock = time.process_time if sys.argv[3] == "cpu" else time.perf_counter
t0 = clock()
stages = json.loads(sys.argv[2])
acc = {}
def wrap(fn, label):
    depth = [0]
    @functools.wraps(fn)
    def timed(*a, **k):
        if depth[0]:
            return fn(*a, **k)
        depth[0] += 1
        s = clock()
        try:
            return fn(*a, **k)
        finally:
            depth[0] -= 1
            c, t = acc.get(label, (0, 0.0))
            acc[label] = (c + 1, t + clock() - s)
    return timed
from meshlab_filters.pipeline.track_folder import track_folder as _tf   # noqa: F401 (imports counted in "start-up")
t_import = clock() - t0
for mod, attr, label in stages:
    try:
        m = importlib.import_module(mod)
    except ImportError:
        continue
    owner, name = m, attr
    if "." in attr:
        cls, name = attr.split(".")
        owner = getattr(m, cls, None)
    fn = getattr(owner, name, None) if owner is not None else None
    if fn is None:
        continue
    setattr(owner, name, wrap(fn, label))
    # the same function imported by name into other modules of the package
    if owner is m:
        for other in list(sys.modules.values()):
            if other is not m and getattr(other, "__name__", "").startswith("meshlab_filters") and \
                    getattr(other, name, None) is fn:
                setattr(other, name, getattr(m, name))
import meshlab_filters.pipeline.track_folder as tfm
seq = Path(sys.argv[1])
frames = sorted((seq / "frames").glob("*.ply"))
with tempfile.TemporaryDirectory() as t:
    s = tfm.track_folder(seq / "frames", Path(t) / "out", skeleton=seq / "gt" / "skeletons" / "frame_0001.json",
                         progress=False)
print(json.dumps({"seconds": clock() - t0, "imports": t_import, "frames": len(frames),
                  "done": len(s.done), "stages": acc}))
'''

_BASELINE = r'''
import sys, tempfile, time
from pathlib import Path
import pymeshlab
clock = time.process_time if sys.argv[2] == "cpu" else time.perf_counter
frames = sorted((Path(sys.argv[1]) / "frames").glob("*.ply"))
with tempfile.TemporaryDirectory() as t:
    t0 = clock()
    for f in frames:
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(f))
        ms.save_current_mesh(str(Path(t) / f.name))
    print((clock() - t0) / len(frames))
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a synthetic sequence (frames/, gt/skeletons/)")
    ap.add_argument("--ref", required=True, help="the commit to compare with (e.g. the last before this change)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--cpu", action="store_true",
                    help="time with the process's CPU time instead of the wall clock (steadier on a shared machine; "
                         "the baseline too)")
    args = ap.parse_args(argv)
    stages = json.dumps(STAGES)
    runs = {"ref": [], "now": []}
    base = []
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(wt), args.ref], check=True)
        try:
            for _ in range(args.repeat):
                clock = "cpu" if args.cpu else "wall"
                base.append(float(_python(_BASELINE, REPO, args.data, clock)))
                runs["ref"].append(json.loads(_python(_RUN, wt, args.data, stages, clock)))
                runs["now"].append(json.loads(_python(_RUN, REPO, args.data, stages, clock)))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=False)
    n = runs["now"][0]["frames"]
    b = statistics.median(base)

    def med(tree, label, k):
        vals = [r["stages"].get(label, (0, 0.0))[k] for r in runs[tree]]
        return statistics.median(vals)

    rows = [("start-up (imports)", [statistics.median(r["imports"] for r in runs[t]) for t in ("ref", "now")], None)]
    for _, _, label in STAGES:
        rows.append((label, [med(t, label, 1) for t in ("ref", "now")], [med(t, label, 0) for t in ("ref", "now")]))
    total = [statistics.median(r["seconds"] for r in runs[t]) for t in ("ref", "now")]
    rows.append(("whole run (start-up included)", total, None))
    head = ["stage", f"{args.ref} s", "calls", "now s", "calls", "now/ref"]
    if args.markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
    else:
        print(f"{'stage':44s} {args.ref:>9s} {'calls':>6s} {'now':>9s} {'calls':>6s} {'now/ref':>8s}")
    for label, (r, w), calls in rows:
        c = calls or ["", ""]
        ratio = f"{w / r:.2f}" if r > 0 else "-"
        if args.markdown:
            lab = label.strip().replace("|", "/")
            indent = "· " * ((len(label) - len(label.lstrip())) // 2)     # one dot per level of nesting
            print(f"| {indent}{lab} | {r:.3f} | {c[0]} | {w:.3f} | {c[1]} | {ratio} |")
        else:
            print(f"{label:44s} {r:9.3f} {str(c[0]):>6s} {w:9.3f} {str(c[1]):>6s} {ratio:>8s}")
    print(f"frames {n}; pymeshlab load+save {1000 * b:.1f} ms/frame; track per frame: "
          f"{args.ref} {1000 * total[0] / n:.0f} ms = {total[0] / n / b:.1f}x, "
          f"now {1000 * total[1] / n:.0f} ms = {total[1] / n / b:.1f}x (medians of {args.repeat} alternate runs, "
          f"{'CPU' if args.cpu else 'wall'} time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
