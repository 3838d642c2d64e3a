"""``track --follow`` on a live capture (issue 15): frames dropped into a folder at the capture rate.

A writer thread copies the frames of a sequence into an empty folder at ``--fps`` (each in 4 chunks,
so that a frame is visible half-written for a while), while :func:`track_folder` follows the folder.
For every frame: the latency from its last byte written to its outputs recorded, and how many frames
were waiting at that moment. The same frames tracked by a plain ``track`` in the same run give the
baseline per-frame time (the follow loop cannot do better than that on average: when the tracker is
slower than the capture, the latency grows by the difference at every frame).

    python benchmarks/bench_track_follow.py --data DIR [--fps 10] [--frames 12]
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a synthetic sequence (frames/ and gt/skeletons/)")
    ap.add_argument("--fps", type=float, default=10.0)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--settle", type=float, default=0.2)
    args = ap.parse_args(argv)

    import meshlab_filters.pipeline.track_folder as tf

    data = Path(args.data)
    frames = sorted((data / "frames").glob("*.ply"), key=lambda p: tf.natural_key(p.name))[:args.frames]
    init = data / "gt" / "skeletons" / f"{frames[0].stem}.json"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        plain_in = tmp / "plain_in"
        plain_in.mkdir()
        for f in frames:
            shutil.copy(f, plain_in / f.name)
        t0 = time.perf_counter()
        tf.track_folder(plain_in, tmp / "plain_out", skeleton=init, progress=False)
        plain = (time.perf_counter() - t0) / len(frames)

        watched = tmp / "watched"
        watched.mkdir()
        written, tracked = {}, {}
        real = tf._TrackingRun.process

        def process(self, frame, stem):
            out = real(self, frame, stem)
            tracked[stem] = time.perf_counter()
            return out

        tf._TrackingRun.process = process

        def writer():
            time.sleep(1.0)
            for f in frames:
                t = time.perf_counter()
                blob = f.read_bytes()
                with open(watched / f.name, "wb") as fh:
                    for k in range(4):
                        fh.write(blob[k * len(blob) // 4:(k + 1) * len(blob) // 4])
                        fh.flush()
                        time.sleep(0.1 / args.fps)
                written[f.stem] = time.perf_counter()
                time.sleep(max(0.0, 1.0 / args.fps - (time.perf_counter() - t)))

        th = threading.Thread(target=writer)
        t0 = time.perf_counter()
        th.start()
        summary = tf.track_folder(watched, tmp / "follow_out", skeleton=init, follow=True, idle=3.0,
                                  settle=args.settle)
        th.join()
        tf._TrackingRun.process = real
    stems = [f.stem for f in frames]
    lat = [tracked[s] - written[s] for s in stems]
    # frames completely written but not yet tracked when each frame's outputs were recorded
    backlog = [sum(1 for t in stems[i + 1:] if written[t] <= tracked[s]) for i, s in enumerate(stems)]
    span = tracked[stems[-1]] - written[stems[0]]
    print(f"frames: {len(frames)} ({frames[0].name} ...), capture at {args.fps:g} fps, settle {args.settle:g} s")
    print(f"followed: {len(summary.done)} tracked, {len(summary.failed)} failed")
    print("| what | value |\n|---|---|")
    print(f"| plain `track`, per frame (same run, start-up included) | {plain:.3f} s |")
    print(f"| follow: frames tracked per second (first written to last tracked) | {len(frames) / span:.2f} |")
    print(f"| follow: latency, frame written to its outputs recorded: first / median / last | "
          f"{lat[0]:.3f} / {statistics.median(lat):.3f} / {lat[-1]:.3f} s |")
    print(f"| follow: frames waiting when one was done, median / max | {statistics.median(backlog):g} / {max(backlog)} |")
    print(f"| capture period | {1.0 / args.fps:.3f} s |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
