"""Reading each frame once (issue 15): ``track`` of a commit's tree beside this tree's, same frames, same run.

Each tree tracks the sequence in a fresh interpreter (start-up included), alternately, ``--repeat``
times; the loads of the input frames are counted (the adapter's loader wrapped) and the wall time is
taken. The baseline, measured in the same run, is pymeshlab loading and saving each frame once (the
issue's yardstick): the figure to read is the ratio of ``track``'s time per frame to it.

    python benchmarks/bench_track_reads.py --data DIR --ref b2e0657 [--repeat 2]

The same run also times the numpy reader and writer on the same frames (read + write each frame
once), beside pymeshlab's load + save.

A load is a read of the file's bytes by pymeshlab (``adapter.load_meshset``) or by the numpy reader
(``adapter.read_mesh_arrays``, where the tree has it).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_RUN = r'''
import collections, json, sys, tempfile, time
from pathlib import Path
t0 = time.perf_counter()
from meshlab_filters.meshlab import adapter
from meshlab_filters.pipeline.track_folder import track_folder
seq = Path(sys.argv[1])
counts = collections.Counter()
def counted(real):
    def read(p, *a, **k):
        counts[Path(p).resolve()] += 1
        return real(p, *a, **k)
    return read
# the two ways the adapter reads a file: pymeshlab (load_meshset) and, where the tree has it, numpy
adapter.load_meshset = counted(adapter.load_meshset)
if hasattr(adapter, "read_mesh_arrays"):
    adapter.read_mesh_arrays = counted(adapter.read_mesh_arrays)
frames = [f.resolve() for f in (seq / "frames").glob("*.ply")]
with tempfile.TemporaryDirectory() as t:
    s = track_folder(seq / "frames", Path(t) / "out", skeleton=seq / "gt" / "skeletons" / "frame_0001.json",
                     progress=False)
    seconds = time.perf_counter() - t0
    report = json.loads((Path(t) / "out" / "report.json").read_text())
    stages = [e["timings"] for e in report["stages"]["track"]["frames"].values() if "timings" in e]
print(json.dumps({"seconds": seconds, "frames": len(frames), "done": len(s.done),
                  "input_loads": sum(counts[f] for f in frames), "pymeshlab": "pymeshlab" in sys.modules,
                  "load": sum(x["load"] for x in stages) / len(stages), "save": sum(x["save"] for x in stages) / len(stages)}))
'''

_BASELINE = r'''
import sys, tempfile, time
from pathlib import Path
import pymeshlab
frames = sorted((Path(sys.argv[1]) / "frames").glob("*.ply"))
with tempfile.TemporaryDirectory() as t:
    t0 = time.perf_counter()
    for f in frames:
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(f))
        ms.save_current_mesh(str(Path(t) / f.name))
    print((time.perf_counter() - t0) / len(frames))
'''


#: the same loop with the numpy reader and writer ``track`` uses now (this tree only)
_NUMPY_IO = r'''
import sys, tempfile, time
from pathlib import Path
from meshlab_filters.io.read_mesh import read_mesh_arrays
from meshlab_filters.io.write_mesh import ply_bytes
frames = sorted((Path(sys.argv[1]) / "frames").glob("*.ply"))
with tempfile.TemporaryDirectory() as t:
    t0 = time.perf_counter()
    for f in frames:  # a plain write, as the pymeshlab loop's (track's saves are atomic, fsync'ed, in both trees)
        a = read_mesh_arrays(f)
        (Path(t) / f.name).write_bytes(ply_bytes(a.vertices, a.faces, vertex_colors=a.vertex_colors))
    print((time.perf_counter() - t0) / len(frames))
'''


def _python(code: str, tree: Path, *args) -> str:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(tree)
    return subprocess.run([sys.executable, "-c", code, *args], cwd=tempfile.gettempdir(), env=env,
                          capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a synthetic sequence (frames/, gt/skeletons/)")
    ap.add_argument("--ref", required=True, help="the commit to compare with (e.g. the last before this change)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    runs = {"now": [], "ref": []}
    base, numpy_io = [], []
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(wt), args.ref], check=True)
        try:
            for _ in range(args.repeat):
                base.append(float(_python(_BASELINE, REPO, args.data)))
                numpy_io.append(float(_python(_NUMPY_IO, REPO, args.data)))
                runs["ref"].append(json.loads(_python(_RUN, wt, args.data)))
                runs["now"].append(json.loads(_python(_RUN, REPO, args.data)))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=True)
    b = statistics.median(base)
    nio = statistics.median(numpy_io)
    print(f"{args.data}: pymeshlab load + save {b * 1000:.1f} ms per frame (median of {len(base)}); "
          f"numpy read + write (io/read_mesh, io/write_mesh) {nio * 1000:.1f} ms ({nio / b:.2f}×)")
    print("| tree | input loads per frame | pymeshlab imported | `load` + `save` stages per frame (report.json) "
          "| track per frame, start-up included | ÷ load + save |\n|---|---|---|---|---|---|")
    for name, label in (("ref", args.ref), ("now", "this tree")):
        r = runs[name]
        n = r[0]["frames"]
        sec = statistics.median(x["seconds"] for x in r) / n
        pm = "yes" if r[0].get("pymeshlab", True) else "no"
        load = statistics.median(x["load"] for x in r) * 1000
        save = statistics.median(x["save"] for x in r) * 1000
        print(f"| {label} | {r[0]['input_loads'] / n:.2f} | {pm} | {load:.1f} + {save:.1f} ms | {sec:.3f} s "
              f"| {sec / b:.1f}× |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
