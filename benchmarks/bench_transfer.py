"""Motion transfer (thesis 5.3): time per frame, and how faithfully the replay follows a tracked run.

Usage (from the repository root)::

    python benchmarks/bench_transfer.py --run /tmp/transfer-demo/run [--work /tmp/bt] [--bodies procedural makehuman]
        [--real] [--mp4] [--repeat 3] [--pictures DIR]

``--run`` is a run folder, e.g. the demo's (``meshlab-filters demo --out /tmp/transfer-demo``: 20 frames,
tracked and registered, the procedural body turning 360°). With ``--real``, a second run is made from a
real captured clip (the shipped CMU walk 07_06 on the MakeHuman body, 20 frames at 10 fps, 30,000
vertices, in millimetres with +z up, as in docs/benchmarks/real_motion.md: ``synth --motion bvh``,
``track`` with the true first skeleton, ``register``), each step skipped when its folder exists.

For every run and body: ``transfer_motion(RUN, WORK/...)`` from scratch, ``--repeat`` times (GIF; MP4
once); the time per frame (median of the frames' own times, and the wall time of the whole call /
frames, which includes building the body, the animation and the BVH), against a baseline measured
before each repeat: reading and writing each run mesh with pymeshlab (``adapter.load_mesh`` +
``adapter.save_mesh``, the floor of any stage that writes a mesh per frame); medians over the repeats. Then the faithfulness, measured on the written files:

- joints: each part's rigid motion fitted (Kabsch) to the replayed mesh's vertices skinned to that part
  alone, applied to the body's rest joints; distance to the run's joints (% of the body height), for the
  15 joints with a child part (placed on the run's) and the 5 end joints (the body's bone lengths);
- BVH: ``motion.bvh`` read with the ``bvh`` package (an independent parser), each joint's world
  rotation composed from its channels; angle to the rotation the body was posed with (the pelvis and
  neck, joints of several bones, get the export's least-squares fit of those bones: they differ from the
  torso's joint-triad frames by as much as the tracked torso is not rigid);
- the torso against the kinematic chain's triad frames, and how far the run's own rotations were from
  those the body was posed with (the correction onto the tracked bones; for the torso, all of it).
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "pipeline")]


def _cli(*args):
    exe = shutil.which("meshlab-filters") or str(Path(sys.executable).with_name("meshlab-filters"))
    cmd = [exe, "--no-progress", *map(str, args)]
    print("$ meshlab-filters", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def real_run(work: Path) -> Path:
    from meshlab_filters.synthetic.read_bvh import shipped_clip

    d = work / "real_walk_mh"
    if not (d / "gt" / "skeletons").is_dir():
        _cli("synth", "--motion", "bvh", "--bvh", shipped_clip("walk"), "--frames", 20, "--body", "makehuman",
             "--vertices", 30000, "--scale", 1000, "--up", "z", "--out", d)
    if not (d / "run" / "skeletons").is_dir():
        _cli("track", d / "frames", "--out", d / "run", "--skeleton", d / "gt" / "skeletons" / "frame_0001.json",
             "--workers", 1)
        _cli("register", d / "run")
    return d / "run"


def baseline_io(run) -> float:
    """Median seconds to read and write one run mesh (pymeshlab)."""
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.meshlab import adapter
    import tempfile

    r = load_run(run)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for f in r.frames:
            t0 = time.perf_counter()
            m = adapter.load_mesh(f.mesh_path)
            adapter.save_mesh(Path(tmp) / f"{f.stem}.ply", m)
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def faithfulness(run, summary, body) -> dict:
    from test_transfer_motion import _mesh_joints, _parse_bvh_globals  # the tests' own measurements

    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.model.body_model import BONES, JOINT_INDEX, MAIN_BONE, PART_IDS
    from meshlab_filters.synthetic.generate_sequence import get_body
    from conftest import precise_rotation_angle_deg

    r = load_run(run)
    J = np.stack([r.skeletons[s].joints for s in summary.stems])
    height = get_body(body).height * summary.scale
    measured = _mesh_joints(summary, body)
    ends = [JOINT_INDEX[b] for _, a, b in BONES if b not in {x for _, x, _ in BONES}]
    pivots = [i for i in range(20) if i not in ends]
    err = np.linalg.norm(measured - J, axis=2) / height * 100
    from conftest import precise_angle_deg
    from meshlab_filters.registration.kinematic_rotations import kinematic_rotations

    end_dir = max(precise_angle_deg(measured[k, b] - measured[k, a], J[k, b] - J[k, a])
                  for k in range(len(J)) for a, b in ((JOINT_INDEX[x], JOINT_INDEX[y]) for _, x, y in BONES)
                  if b in ends)
    worst_end = max(ends, key=lambda i: err[:, i].max())
    _, G, _ = _parse_bvh_globals(summary.bvh)
    part_of = {a: p for p, (a, b) in MAIN_BONE.items()}
    part_of.update(neck="chest", head="head")
    bvh_err = {j: max(precise_rotation_angle_deg(G[k][j] @ G[0][j].T @ summary.rotations[k, PART_IDS[part_of[j]] - 1].T)
                      for k in range(len(summary.stems))) for j in G[0]}
    kabsch = ("pelvis", "neck")   # joints with several bones: the export's least-squares fit of them
    chain = kinematic_rotations(J)
    torso_vs_triads = max(precise_rotation_angle_deg(summary.rotations[k, PART_IDS[p] - 1] @ chain[k, PART_IDS[p] - 1].T)
                          for k in range(len(J)) for p in ("body", "chest"))
    dis = summary.run_disagreement
    worst_dis = max(dis, key=dis.get) if dis else None
    from meshlab_filters.model.body_model import JOINT_NAMES

    return {"pivot_joint_err_max_pct": float(err[:, pivots].max()),
            "end_joint_err_max_pct": f"{err[:, ends].max():.3g} ({JOINT_NAMES[worst_end]})",
            "end_bone_direction_err_max_deg": float(end_dir),
            "bvh_angle_err_max_deg_14_one_bone_joints": max(v for j, v in bvh_err.items() if j not in kabsch),
            "bvh_angle_err_max_deg_pelvis_neck": max(bvh_err[j] for j in kabsch),
            "torso_vs_chain_triads_max_deg": float(torso_vs_triads),
            "run_rotation_disagreement_max_deg": f"{dis[worst_dis]:.3g} ({worst_dis})" if dis else "-",
            "limb_rotations_from_chain": f"{int((~summary.from_run).sum()) - 2 * len(J)} of {13 * len(J)}",
            "bone_mismatch_pct": 100 * summary.bone_mismatch}


def strip(summary, path, picks=(0.0, 0.25, 0.5, 0.75)) -> None:
    """Four frames of the side-by-side animation in a row."""
    from PIL import Image

    n = len(summary.stems)
    ims = [Image.open(summary.dest / "animation" / f"{summary.stems[int(round(p * (n - 1)))]}.png") for p in picks]
    out = Image.new("RGB", (sum(i.width for i in ims) + 8 * (len(ims) - 1), ims[0].height), (255, 255, 255))
    x = 0
    for im in ims:
        out.paste(im, (x, 0))
        x += im.width + 8
    path.parent.mkdir(parents=True, exist_ok=True)
    out.save(path, optimize=True)
    print(f"   wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, type=Path)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_transfer"))
    ap.add_argument("--bodies", nargs="+", default=["procedural", "makehuman"])
    ap.add_argument("--real", action="store_true")
    ap.add_argument("--mp4", action="store_true", help="also time the MP4 animation (needs imageio-ffmpeg)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of each GIF transfer (medians reported)")
    ap.add_argument("--pictures", type=Path, help="write a strip of 4 animation frames per run and body here "
                                                  "(transfer_<run>_<body>.png, as in docs/TRANSFER.md)")
    args = ap.parse_args(argv)

    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    runs = {"demo": args.run}
    if args.real:
        runs["real walk"] = real_run(args.work)
    for name, run in runs.items():
        for body in args.bodies:
            for anim in (["gif", "mp4"] if args.mp4 else ["gif"]):
                dest = args.work / f"{name.replace(' ', '_')}_{body}_{anim}"
                pers, walls, bases = [], [], []
                for _ in range(args.repeat if anim == "gif" else 1):   # baseline and transfer interleaved
                    bases.append(baseline_io(run))
                    shutil.rmtree(dest, ignore_errors=True)
                    t0 = time.perf_counter()
                    s = transfer_motion(run, dest, body=body, animation=anim, progress=False)
                    walls.append(time.perf_counter() - t0)
                    pers.append(statistics.median(s.frame_seconds.values()))
                n = len(s.stems)
                ratios = [p / b for p, b in zip(pers, bases)]
                per, wall, base, ratio = (statistics.median(x) for x in (pers, walls, bases, ratios))
                print(f"{name} ({n} frames), {body}, {anim}: {per:.3f} s/frame median (range {min(pers):.3f}-"
                      f"{max(pers):.3f} over {len(pers)} runs; whole call {wall / n:.3f} s/frame); baseline "
                      f"load+save {base:.4f} s/frame; ratio {ratio:.1f}x (range {min(ratios):.1f}-{max(ratios):.1f})")
                if anim == "gif" and args.pictures:
                    strip(s, args.pictures / f"transfer_{name.replace(' ', '_')}_{body}.png")
                if anim == "gif":
                    f = faithfulness(run, s, body)
                    print("   " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in f.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
