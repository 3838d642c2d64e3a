"""A report a person can read: plots of a tracked run, against ground truth when there is one.

``write_report(OUT)`` reads a run's output folder (contract layout:
``skeletons/``, ``labels/``, ``areas.csv``, ``report.json``) and writes
``OUT/report/index.html``, self-contained (every image embedded), plus each
figure as a PNG beside it:

- per-part surface-area ratio per frame (thesis Fig. 5.1) and the head's area
  over time (Fig. 5.2), the stability measure of the thesis;
- joint trajectories, each part's rotation angle relative to frame 1;
- per-frame timing of every stage;
- with a ground-truth folder (``gt/labels``, ``gt/skeletons``): label accuracy
  per part and frame, joint error over time and rotation error, as tables and
  plots.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 5.2.
"""
from __future__ import annotations

import base64
import csv
import html
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._atomic import atomic_write_bytes, atomic_write_text
from .body_model import JOINT_NAMES, PART_COLORS, PART_IDS, PART_NAMES
from .errors import MeshlabFiltersError
from .sequence import natural_key
from .skeleton import read_skeleton

log = logging.getLogger(__name__)


class ReportError(MeshlabFiltersError):
    """A run folder cannot be reported on."""


@dataclass
class RunData:
    """What a tracked run's output folder holds, frame by frame (natural order)."""

    path: Path
    stems: list
    skeletons: dict = field(default_factory=dict)
    areas: dict = field(default_factory=dict)       # stem -> {"total_area": a, part: ratio}
    timings: dict = field(default_factory=dict)     # stage -> {stem: seconds}
    failed: dict = field(default_factory=dict)      # stage -> {stem: error}
    parameters: dict = field(default_factory=dict)  # stage -> parameters

    def __repr__(self) -> str:
        return (f"<RunData {self.path} {len(self.stems)} frames, {len(self.skeletons)} skeletons, "
                f"{len(self.areas)} area rows, stages {sorted(self.timings)}>")


def load_run(out_dir) -> RunData:
    """Read a run's output folder.

    Raises
    ------
    ReportError
        The folder holds neither skeletons nor ``areas.csv``.
    """
    out = Path(out_dir)
    if not out.is_dir():
        raise ReportError(f"{out}: not a run output folder")
    skel_files = sorted((out / "skeletons").glob("*.json"), key=lambda p: natural_key(p.name)) if (out / "skeletons").is_dir() else []
    areas = {}
    if (out / "areas.csv").is_file():
        with open(out / "areas.csv", newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                areas[row["frame"]] = {k: float(v) for k, v in row.items() if k != "frame"}
    if not skel_files and not areas:
        raise ReportError(f"{out}: no skeletons/*.json and no areas.csv: is this the output folder of a 'track' run?")
    stems = sorted({p.stem for p in skel_files} | set(areas), key=natural_key)
    skeletons = {}
    for p in skel_files:
        try:
            skeletons[p.stem] = read_skeleton(p)
        except MeshlabFiltersError as exc:
            log.warning("skipping %s", exc)
    run = RunData(out, stems, skeletons, areas)
    rep = out / "report.json"
    if rep.is_file():
        try:
            data = json.loads(rep.read_text(encoding="utf-8"))
            for stage, st in data.get("stages", {}).items():
                run.timings[stage] = {s: e.get("seconds") for s, e in st.get("frames", {}).items() if e.get("seconds") is not None}
                run.failed[stage] = {s: e.get("error") for s, e in st.get("frames", {}).items() if e.get("status") == "failed"}
                run.parameters[stage] = st.get("parameters", {})
        except (OSError, json.JSONDecodeError) as exc:
            log.warning("%s unreadable: %s", rep, exc)
    return run


# ---------------------------------------------------------------------------
# measures (plain functions on arrays)
def rotation_angle_degrees(R) -> float:
    """Angle of a rotation matrix, in degrees."""
    R = np.asarray(R, float)
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def label_accuracy_per_part(labels, truth) -> dict:
    """Per-part recall (share of each true part's vertices given that label) and overall accuracy.

    Vertices whose true label is 0 (phantom volume) are left out.
    """
    labels, truth = np.asarray(labels), np.asarray(truth)
    if labels.shape != truth.shape:
        raise ReportError(f"labels have {labels.shape[0]} vertices, ground truth {truth.shape[0]}")
    keep = truth > 0
    out = {"overall": float(np.mean(labels[keep] == truth[keep])) if keep.any() else float("nan")}
    for name, pid in PART_IDS.items():
        m = truth == pid
        out[name] = float(np.mean(labels[m] == pid)) if m.any() else float("nan")
    return out


# ---------------------------------------------------------------------------
def _fig_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _color(part: str):
    return tuple(c / 255 for c in PART_COLORS[PART_IDS[part] - 1])


def _frames_axis(ax, stems):
    ax.set_xlabel("frame")
    if len(stems) <= 12:
        ax.set_xticks(range(len(stems)))
        ax.set_xticklabels(stems, rotation=45, ha="right", fontsize=7)
    else:  # frame numbers from 1, as the files are counted
        from matplotlib.ticker import FuncFormatter, MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{int(x) + 1}"))


def make_figures(run: RunData, gt: dict | None = None) -> dict:
    """Build every figure; returns ``{name: (title, png bytes)}`` in display order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs = {}
    stems = run.stems
    x = np.arange(len(stems))
    if run.areas:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        rows = [run.areas.get(s) for s in stems]
        bottom = np.zeros(len(stems))
        for part in PART_NAMES:
            vals = np.array([r.get(part, 0.0) if r else np.nan for r in rows])
            ax.bar(x, vals, bottom=bottom, color=_color(part), label=part, width=0.9)
            bottom = bottom + np.nan_to_num(vals)
        ax.set_ylabel("share of surface area")
        ax.set_ylim(0, 1)
        ax.legend(ncol=5, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18))
        _frames_axis(ax, stems)
        ax.set_title("Surface area per part and frame (thesis Fig. 5.1)")
        figs["area_ratios"] = ("Per-part surface-area ratio per frame", _fig_png(fig))

        fig, ax = plt.subplots(figsize=(9, 3.5))
        head = np.array([r["head"] * r["total_area"] if r else np.nan for r in rows])
        ax.plot(x, head, "o-", color=_color("head"))
        mean = np.nanmean(head)
        cv = np.nanstd(head) / mean if mean else float("nan")
        ax.axhline(mean, color="grey", lw=0.8, ls="--")
        ax.set_ylabel("head area (mesh units²)")
        ax.set_title(f"Head surface area over time (thesis Fig. 5.2): coefficient of variation {cv:.1%}")
        _frames_axis(ax, stems)
        figs["head_area"] = ("Head area over time", _fig_png(fig))

    if run.skeletons:
        sk = [run.skeletons.get(s) for s in stems]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharex=True)
        for joint in ("head_top", "pelvis", "l_wrist", "r_wrist", "l_ankle", "r_ankle"):
            j = JOINT_NAMES.index(joint)
            P = np.array([s.joints[j] if s is not None else [np.nan] * 3 for s in sk])
            for k, ax in enumerate(axes):
                ax.plot(x, P[:, k], label=joint)
        for k, ax in enumerate(axes):
            ax.set_title("xyz"[k])
            _frames_axis(ax, stems)
        axes[0].legend(fontsize=7)
        fig.suptitle("Joint trajectories (mesh units)")
        figs["joint_trajectories"] = ("Joint trajectories", _fig_png(fig))

        if any(s is not None and s.rotations for s in sk):
            fig, ax = plt.subplots(figsize=(9, 4))
            for part in PART_NAMES:
                a = np.array([rotation_angle_degrees(s.rotations[part]) if s is not None and part in s.rotations else np.nan for s in sk])
                if np.isfinite(a).any():
                    ax.plot(x, a, color=_color(part), label=part)
            ax.set_ylabel("rotation angle relative to frame 1 (°)")
            ax.legend(ncol=5, fontsize=7)
            _frames_axis(ax, stems)
            ax.set_title("Rotation of each part (from registration)")
            figs["rotations"] = ("Rotation angle per part", _fig_png(fig))

    if run.timings:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for stage, t in run.timings.items():
            ax.plot(x, [t.get(s, np.nan) for s in stems], "o-", label=stage, ms=3)
        ax.set_ylabel("seconds")
        ax.set_title("Time per frame and stage")
        ax.legend(fontsize=8)
        _frames_axis(ax, stems)
        figs["timings"] = ("Per-frame timing", _fig_png(fig))

    if gt:
        if gt.get("accuracy"):
            acc = gt["accuracy"]
            M = np.array([[acc[s].get(p, np.nan) if s in acc else np.nan for s in stems] for p in PART_NAMES])
            fig, ax = plt.subplots(figsize=(9, 4.5))
            im = ax.imshow(M, aspect="auto", vmin=0.5, vmax=1.0, cmap="viridis")
            ax.set_yticks(range(len(PART_NAMES)))
            ax.set_yticklabels(PART_NAMES, fontsize=8)
            fig.colorbar(im, ax=ax, label="share of the true part's vertices labelled right")
            _frames_axis(ax, stems)
            ax.set_title("Label accuracy per part and frame (vs ground truth)")
            figs["gt_label_accuracy"] = ("Label accuracy per part and frame", _fig_png(fig))
        if gt.get("joint_error"):
            je = gt["joint_error"]
            fig, ax = plt.subplots(figsize=(9, 3.5))
            ax.plot(x, [je[s]["mean"] * 100 if s in je else np.nan for s in stems], "o-", label="mean")
            ax.plot(x, [je[s]["max"] * 100 if s in je else np.nan for s in stems], "o-", label="worst joint")
            ax.set_ylabel("% of body height")
            ax.set_title("Joint error over time (vs ground truth)")
            ax.legend()
            _frames_axis(ax, stems)
            figs["gt_joint_error"] = ("Joint error over time", _fig_png(fig))
        if gt.get("rotation_error"):
            re_ = gt["rotation_error"]
            fig, ax = plt.subplots(figsize=(9, 3.5))
            for part in PART_NAMES:
                v = [re_[s].get(part, np.nan) if s in re_ else np.nan for s in stems]
                if np.isfinite(v).any():
                    ax.plot(x, v, color=_color(part), label=part)
            ax.set_ylabel("rotation error (°)")
            ax.set_title("Rotation error per part (vs ground truth)")
            ax.legend(ncol=5, fontsize=7)
            _frames_axis(ax, stems)
            figs["gt_rotation_error"] = ("Rotation error per part", _fig_png(fig))
    return figs


def compare_with_ground_truth(run: RunData, gt_dir) -> dict:
    """Label accuracy, joint error (share of body height) and rotation error (°) per frame."""
    gt_dir = Path(gt_dir)
    if not gt_dir.is_dir():
        raise ReportError(f"{gt_dir}: no such ground-truth folder (expected labels/ and skeletons/ inside)")
    out = {"accuracy": {}, "joint_error": {}, "rotation_error": {}}
    for s in run.stems:
        lp, gp = run.path / "labels" / f"{s}.npy", gt_dir / "labels" / f"{s}.npy"
        if lp.is_file() and gp.is_file():
            try:
                out["accuracy"][s] = label_accuracy_per_part(np.load(lp), np.load(gp))
            except ReportError as exc:
                log.warning("%s: %s", s, exc)
        gs = gt_dir / "skeletons" / f"{s}.json"
        if s in run.skeletons and gs.is_file():
            g = read_skeleton(gs)
            e = np.linalg.norm(run.skeletons[s].joints - g.joints, axis=1) / g.height()
            out["joint_error"][s] = {"mean": float(e.mean()), "max": float(e.max()),
                                     "worst_joint": JOINT_NAMES[int(e.argmax())]}
            est = run.skeletons[s].rotations
            if est and g.rotations:
                out["rotation_error"][s] = {p: rotation_angle_degrees(np.asarray(est[p]).T @ np.asarray(g.rotations[p]))
                                            for p in est if p in g.rotations}
    return out


def _summary_rows(run: RunData, gt: dict | None) -> list:
    rows = [("frames", str(len(run.stems)))]
    for stage, f in run.failed.items():
        rows.append((f"{stage}: failed frames", ", ".join(f"{k} ({v})" for k, v in f.items()) or "none"))
    for stage, t in run.timings.items():
        if t:
            rows.append((f"{stage}: median time per frame", f"{np.median(list(t.values())):.3f} s"))
    if run.areas:
        head = np.array([r["head"] * r["total_area"] for r in run.areas.values()])
        rows.append(("head area coefficient of variation", f"{head.std() / head.mean():.2%}"))
    if gt:
        if gt["accuracy"]:
            rows.append(("label accuracy (vertex-weighted, mean over frames)",
                         f"{np.mean([a['overall'] for a in gt['accuracy'].values()]):.2%}"))
        if gt["joint_error"]:
            je = gt["joint_error"]
            rows.append(("joint error: mean / worst frame (share of height)",
                         f"{np.mean([e['mean'] for e in je.values()]):.2%} / {max(e['mean'] for e in je.values()):.2%}"))
        if gt["rotation_error"]:
            allr = [v for d in gt["rotation_error"].values() for v in d.values()]
            rows.append(("rotation error: mean over parts and frames", f"{np.mean(allr):.2f}°"))
    return rows


def _per_part_table(gt: dict) -> str:
    acc = gt.get("accuracy") or {}
    if not acc:
        return ""
    head = "<tr><th>part</th><th>mean accuracy</th><th>worst frame</th></tr>"
    body = []
    for p in PART_NAMES:
        v = {s: a[p] for s, a in acc.items() if np.isfinite(a[p])}
        if v:
            worst = min(v, key=v.get)
            body.append(f"<tr><td>{p}</td><td>{np.mean(list(v.values())):.2%}</td><td>{html.escape(worst)} ({v[worst]:.2%})</td></tr>")
    return f"<h2>Label accuracy per part</h2><table>{head}{''.join(body)}</table>"


def write_report(out_dir, *, gt_dir=None, output_dir=None) -> Path:
    """Write ``report/index.html`` (self-contained) and one PNG per figure; return the HTML path.

    Parameters
    ----------
    out_dir : path
        A run's output folder (read only, except for the ``report/`` folder).
    gt_dir : path, optional
        Ground truth (``labels/``, ``skeletons/``), e.g. a synthetic sequence's ``gt/``.
    output_dir : path, optional
        Where to write (default ``out_dir/report``).
    """
    run = load_run(out_dir)
    gt = compare_with_ground_truth(run, gt_dir) if gt_dir is not None else None
    figs = make_figures(run, gt)
    dest = Path(output_dir) if output_dir is not None else run.path / "report"
    dest.mkdir(parents=True, exist_ok=True)
    parts = []
    for name, (title, png) in figs.items():
        atomic_write_bytes(dest / f"{name}.png", png)
        b64 = base64.b64encode(png).decode()
        parts.append(f'<figure id="{name}"><img alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
                     f"<figcaption>{html.escape(title)}</figcaption></figure>")
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in _summary_rows(run, gt))
    table = _per_part_table(gt) if gt else ""
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>meshlab_filters report: {html.escape(run.path.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}}
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:left}}
figure{{margin:1.5em 0}}img{{max-width:100%}}figcaption{{color:#555}}</style></head>
<body><h1>Run report: {html.escape(str(run.path))}</h1>
<table>{rows}</table>{table}
{''.join(parts)}
</body></html>
"""
    path = dest / "index.html"
    atomic_write_text(path, page)
    if gt is not None:
        atomic_write_text(dest / "ground_truth.json", json.dumps(gt, indent=1, default=float) + "\n")
    log.info("report written: %s (%d figures)", path, len(figs))
    return path
