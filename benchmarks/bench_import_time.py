"""Import cost of the package: what a core import pulls in, before and after the redesign (issue 14).

Each import runs in a fresh interpreter (``python -X importtime -c "import M"``), several times; the
figure is the median of the top-level cumulative time, beside ``import numpy`` and ``import
scipy.spatial`` measured in the same run (the floor any array algorithm pays). ``--ref COMMIT``
measures a past commit's tree too (a temporary git worktree), so the two layouts are timed side by
side on the same, equally loaded machine.

    python benchmarks/bench_import_time.py --ref 0cd2e13 --repeat 7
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

#: (label, module now, module in the flat layout before the redesign)
IMPORTS = (
    ("package", "meshlab_filters", "meshlab_filters"),
    ("ICP (registration)", "meshlab_filters.registration.icp", "meshlab_filters.registration"),
    ("segmentation", "meshlab_filters.segmentation.segment_by_skeleton", "meshlab_filters.segment_by_skeleton"),
    ("skeleton type", "meshlab_filters.model.skeleton", "meshlab_filters.skeleton"),
    ("command line", "meshlab_filters.cli", "meshlab_filters.cli"),
)
BASELINES = ("numpy", "scipy.spatial", "pymeshlab")


def import_seconds(module: str, tree: Path | None, repeat: int) -> tuple[float, bool, int]:
    """Median seconds of ``import module``; whether pymeshlab got loaded; how many package modules."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    code = (f"import sys, json; import {module}; "
            "print(json.dumps(['pymeshlab' in sys.modules, "
            "len([m for m in sys.modules if m.startswith('meshlab_filters')])]))")
    times, info = [], (False, 0)
    for _ in range(repeat):
        p = subprocess.run([sys.executable, "-X", "importtime", "-c", code], cwd=tempfile.gettempdir(), env=env,
                           capture_output=True, text=True, check=True)
        # the total is the sum of the cumulative times of the top-level imports (no indentation in the name
        # column), which includes site's own imports only as much as every interpreter start pays them
        lines = [ln.split("|") for ln in p.stderr.splitlines() if ln.startswith("import time:") and "|" in ln]
        cumulative = sum(int(c) for _, c, name in (ln for ln in lines if ln[1].strip().isdigit())
                         if len(name) - len(name.lstrip(" ")) == 1)
        times.append(cumulative / 1e6)
        info = tuple(json.loads(p.stdout.strip().splitlines()[-1]))
    return statistics.median(times), bool(info[0]), int(info[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", help="also measure this commit's tree (e.g. the last commit before the redesign)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    rows = {}
    for b in BASELINES:
        rows[b] = import_seconds(b, None, args.repeat)
    now = {label: import_seconds(mod, REPO, args.repeat) for label, mod, _ in IMPORTS}
    before = {}
    if args.ref:
        with tempfile.TemporaryDirectory() as tmp:
            wt = Path(tmp) / "ref"
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(wt), args.ref], check=True)
            try:
                before = {label: import_seconds(old, wt, args.repeat) for label, _, old in IMPORTS}
            finally:
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], check=True)
    print("| import | now: seconds (pymeshlab loaded, package modules) |"
          + (f" {args.ref}: seconds (pymeshlab, modules) | ratio now/before |" if before else ""))
    print("|---|---|" + ("---|---|" if before else ""))
    for label, mod, old in IMPORTS:
        s, pm, n = now[label]
        cells = f"| `{mod}` | {s:.3f} s ({'yes' if pm else 'no'}, {n}) |"
        if before:
            s0, pm0, n0 = before[label]
            cells += f" `{old}`: {s0:.3f} s ({'yes' if pm0 else 'no'}, {n0}) | {s / s0:.2f} |"
        print(cells)
    for b in BASELINES:
        print(f"| baseline `{b}` | {rows[b][0]:.3f} s | " + ("| |" if before else ""))
    if args.json:
        Path(args.json).write_text(json.dumps({"now": now, "before": before, "baselines": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
