"""Import cost of the package: what a core import pulls in, before and after the redesign (issue 14),
and the start-up of ``track`` (issue 15).

Each import runs in a fresh interpreter (``python -X importtime -c "import M"``), several times; the
figure is the median of the top-level cumulative time, beside ``import numpy`` and ``import
scipy.spatial`` measured in the same run (the floor any array algorithm pays). ``--ref COMMIT``
measures a past commit's tree too (a temporary git worktree), so the two layouts are timed side by
side on the same, equally loaded machine (a module that the past tree does not have under its old
name is imported under its present one).

The start-up rows time what ``track`` imports up to four moments: ``track --help`` printed; the
command ready to read frame 1 (the CLI and ``pipeline.track_folder``); frame 1 read as ``track`` reads
it (a tiny PLY through ``adapter.load_frame``: numpy where the tree has the numpy reader, pymeshlab
before); frame 1 trackable (the tracker). A fifth row is a pymeshlab user's import, with the custom
filters installed by the import hook (compare with the baseline ``import pymeshlab``). Each row also
gives the wall time of the whole interpreter run (without ``-X importtime``), and whether pymeshlab and
scipy.spatial were loaded.

    python benchmarks/bench_import_time.py --ref 0cd2e13 --repeat 7
    python benchmarks/bench_import_time.py --ref b2e0657 --repeat 7 --startup-only
    python benchmarks/bench_import_time.py --ref 168e009 --repeat 7 --startup-only
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (label, module now, module in the flat layout before the redesign)
IMPORTS = (
    ("package", "meshlab_filters", "meshlab_filters"),
    ("ICP (registration)", "meshlab_filters.registration.icp", "meshlab_filters.registration"),
    ("segmentation", "meshlab_filters.segmentation.segment_by_skeleton", "meshlab_filters.segment_by_skeleton"),
    ("skeleton type", "meshlab_filters.model.skeleton", "meshlab_filters.skeleton"),
    ("command line", "meshlab_filters.cli", "meshlab_filters.cli"),
)
BASELINES = ("numpy", "scipy.spatial", "pymeshlab")

_CLI = "import meshlab_filters.cli.main, meshlab_filters.cli.track, meshlab_filters.pipeline.track_folder"
#: Frame 1 read as ``track`` reads it (without a preset): ``load_frame(..., meshset=False)`` where the tree has
#: it (numpy reader, pymeshlab only as the fallback), ``load_frame`` (pymeshlab) in trees before; the frame is a
#: tiny PLY written by the probe, so the row is the imports, not the read.
_READ = ("\nimport os, tempfile\nfrom meshlab_filters.meshlab import adapter\n"
         "_p = os.path.join(tempfile.mkdtemp(), 'f1.ply')\n"
         "open(_p, 'wb').write(b'ply\\nformat ascii 1.0\\nelement vertex 3\\nproperty double x\\nproperty double y\\n"
         "property double z\\nelement face 1\\nproperty list uchar int vertex_indices\\nend_header\\n"
         "0 0 0\\n1 0 0\\n0 1 0\\n3 0 1 2\\n')\n"
         "try:\n    adapter.load_frame(_p, meshset=False)\nexcept TypeError:\n    adapter.load_frame(_p)")
#: (label, code) of the start-up of ``track`` (issue 15): what is imported up to each moment
STARTUP = (
    ("`meshlab-filters track --help`",
     "import contextlib, io\nfrom meshlab_filters.cli.main import main\n"
     "with contextlib.redirect_stdout(io.StringIO()):\n    try:\n        main(['track', '--help'])\n"
     "    except SystemExit:\n        pass"),
    ("`track`, ready to read frame 1", _CLI),
    ("`track`, frame 1 read (as `track` reads it)", _CLI + _READ),
    ("`track`, frame 1 trackable (+ the tracker)", _CLI + _READ + "\nimport meshlab_filters.tracking.track_frame"),
    ("`import meshlab_filters, pymeshlab` (custom filters installed)", "import meshlab_filters, pymeshlab"),
)


def import_seconds(module: str, tree: Path | None, repeat: int, *, code: str | None = None,
                   wall: bool = False) -> tuple:
    """Median seconds of ``import module`` (or of running ``code``); whether pymeshlab got loaded; how many
    package modules; with ``wall``, also whether scipy.spatial got loaded and the median wall time of the
    whole interpreter run without ``-X importtime``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    body = code if code is not None else f"import {module}"
    probe = (f"{body}\nimport sys, json\n"
             "print(json.dumps(['pymeshlab' in sys.modules, "
             "len([m for m in sys.modules if m.startswith('meshlab_filters')]), 'scipy.spatial' in sys.modules]))")
    times, walls, info = [], [], (False, 0, False)
    for _ in range(repeat):
        p = subprocess.run([sys.executable, "-X", "importtime", "-c", probe], cwd=tempfile.gettempdir(), env=env,
                           capture_output=True, text=True, check=True)
        # the total is the sum of the cumulative times of the top-level imports (no indentation in the name
        # column), which includes site's own imports only as much as every interpreter start pays them
        lines = [ln.split("|") for ln in p.stderr.splitlines() if ln.startswith("import time:") and "|" in ln]
        cumulative = sum(int(c) for _, c, name in (ln for ln in lines if ln[1].strip().isdigit())
                         if len(name) - len(name.lstrip(" ")) == 1)
        times.append(cumulative / 1e6)
        info = tuple(json.loads(p.stdout.strip().splitlines()[-1]))
        if wall:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", probe], cwd=tempfile.gettempdir(), env=env,
                           capture_output=True, check=True)
            walls.append(time.perf_counter() - t0)
    if wall:
        return statistics.median(times), bool(info[0]), int(info[1]), bool(info[2]), statistics.median(walls)
    return statistics.median(times), bool(info[0]), int(info[1])


def _importable(module: str, tree: Path) -> bool:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(tree)
    return subprocess.run([sys.executable, "-c", f"import {module}"], cwd=tempfile.gettempdir(), env=env,
                          capture_output=True).returncode == 0


def _startup_table(now: dict, before: dict, ref: str | None, numpy_wall: float) -> None:
    print()
    print("| `track` start-up | imports now (pymeshlab, scipy.spatial) | wall now | "
          + (f"imports at {ref} (pymeshlab, scipy.spatial) | wall at {ref} | imports now/before |" if before else ""))
    print("|---|---|---|" + ("---|---|---|" if before else ""))
    yn = lambda b: "yes" if b else "no"  # noqa: E731
    for label, _ in STARTUP:
        s, pm, _, sp, w = now[label]
        cells = f"| {label} | {s:.3f} s ({yn(pm)}, {yn(sp)}) | {w:.3f} s |"
        if before:
            s0, pm0, _, sp0, w0 = before[label]
            cells += f" {s0:.3f} s ({yn(pm0)}, {yn(sp0)}) | {w0:.3f} s | {s / s0:.2f} |"
        print(cells)
    print(f"| baseline `python -c 'import numpy'` | | {numpy_wall:.3f} s |" + (" | | |" if before else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", help="also measure this commit's tree (e.g. the last commit before the redesign)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--startup-only", action="store_true", help="only the start-up rows of track (issue 15)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    rows = {}
    for b in BASELINES:
        rows[b] = import_seconds(b, None, args.repeat)
    numpy_wall = import_seconds("numpy", None, args.repeat, wall=True)[4]
    imports = () if args.startup_only else IMPORTS
    now = {label: import_seconds(mod, REPO, args.repeat) for label, mod, _ in imports}
    start_now = {label: import_seconds("", REPO, args.repeat, code=code, wall=True) for label, code in STARTUP}
    before, start_before = {}, {}
    if args.ref:
        with tempfile.TemporaryDirectory() as tmp:
            wt = Path(tmp) / "ref"
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(wt), args.ref], check=True)
            try:
                before = {label: import_seconds(old if _importable(old, wt) else mod, wt, args.repeat)
                          for label, mod, old in imports}
                start_before = {label: import_seconds("", wt, args.repeat, code=code, wall=True)
                                for label, code in STARTUP}
            finally:
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=True)
    if imports:
        print("| import | now: seconds (pymeshlab loaded, package modules) |"
              + (f" {args.ref}: seconds (pymeshlab, modules) | ratio now/before |" if before else ""))
        print("|---|---|" + ("---|---|" if before else ""))
        for label, mod, old in imports:
            s, pm, n = now[label]
            cells = f"| `{mod}` | {s:.3f} s ({'yes' if pm else 'no'}, {n}) |"
            if before:
                s0, pm0, n0 = before[label]
                cells += f" `{old}`: {s0:.3f} s ({'yes' if pm0 else 'no'}, {n0}) | {s / s0:.2f} |"
            print(cells)
        for b in BASELINES:
            print(f"| baseline `{b}` | {rows[b][0]:.3f} s | " + ("| |" if before else ""))
    else:
        print("| baseline | imports |\n|---|---|")
        for b in BASELINES:
            print(f"| `import {b}` | {rows[b][0]:.3f} s |")
    _startup_table(start_now, start_before, args.ref, numpy_wall)
    if args.json:
        Path(args.json).write_text(json.dumps({"now": now, "before": before, "baselines": rows,
                                               "startup_now": start_now, "startup_before": start_before,
                                               "numpy_wall": numpy_wall}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
