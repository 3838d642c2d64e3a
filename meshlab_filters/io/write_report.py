"""A report a person can read: what a tracked run did and where it went wrong, against ground truth when there is one.

``write_report(OUT)`` reads a run's output folder (contract layout:
``skeletons/``, ``labels/``, ``meshes/``, ``areas.csv``, ``report.json``) and
writes ``OUT/report/index.html``, self-contained (every image embedded), plus
each figure and picture as a PNG beside it. The page has one section per
question, each figure with a caption saying what to look at:

- *What to look at*: the findings first (failed frames, frames whose tracking
  did not converge, the worst frame and part, rotations not measured);
- *Segmentation*: front and side pictures of the worst-scoring frames (and the
  first), the per-part surface-area ratio per frame (thesis Fig. 5.1), the
  head's area over time (Fig. 5.2, the stability measure of the thesis) and,
  with ground truth, label accuracy per part and frame;
- *Skeleton tracking*: the segmentation ⇄ realignment recursion per frame
  (which frames hit the iteration budget), joint trajectories and, with
  ground truth, joint error;
- *Part rotations*: each part's rotation angle relative to frame 1 with the
  frames where it was not measured marked, and, with ground truth, the
  rotation error per part and frame;
- *Time*: every stage recorded in ``report.json`` and the per-frame steps;
- *Stages*: the parameters and software versions of every stage.

With a ground-truth folder (``gt/labels``, ``gt/skeletons``) the measures
are also written to ``ground_truth.json``. The report itself is recorded in
``report.json`` as stage ``report``.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 5.2.
"""
from __future__ import annotations

import base64
import html
import io
import json
import logging
import time
from pathlib import Path

import numpy as np

from meshlab_filters.io.atomic import atomic_write_bytes, atomic_write_text
from meshlab_filters.model.body_model import JOINT_NAMES, PART_COLORS, PART_IDS, PART_NAMES, UNASSIGNED_COLOR
from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.io.run_data import RunData, load_run
from meshlab_filters.io.run_folder import RunLayout
from meshlab_filters.model.skeleton import read_skeleton

log = logging.getLogger(__name__)

__all__ = ["ReportError", "RunData", "load_run", "label_accuracy_per_part",
           "compare_with_ground_truth", "summarise_rotations", "stage_seconds", "worst_frames", "make_figures",
           "write_report", "SECTIONS", "ROTATION_ERROR_THRESHOLD"]

#: The page's sections, ``id -> heading``, in order.
SECTIONS = {
    "findings": "What to look at",
    "segmentation": "Segmentation",
    "tracking": "Skeleton tracking",
    "rotations": "Part rotations",
    "time": "Time",
    "stages": "Stages run on this folder",
}

#: A part's rotation error (degrees) above which its frame is called out.
ROTATION_ERROR_THRESHOLD = 30.0

#: Skeleton key that ``register`` writes with the parts whose rotation it could not measure (``--method thesis``).
UNMEASURED_KEY = "unmeasured_rotations"
#: Skeleton keys that ``register --method chain`` writes: the parts whose twist about their bone is the
#: kinematic chain's, and each part's rotation confidence in [0, 1].
TWIST_FROM_CHAIN_KEY = "twist_from_chain"
ROTATION_CONFIDENCE_KEY = "rotation_confidence"
#: A part whose rotation confidence is below this is flagged uncertain in its frame.
UNCERTAIN_BELOW = 0.5


class ReportError(MeshlabFiltersError):
    """A run folder cannot be reported on."""


# ---------------------------------------------------------------------------
# measures (plain functions on arrays)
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


def compare_with_ground_truth(run: RunData, gt_dir) -> dict:
    """Label accuracy, joint error (share of body height) and rotation error (°) per frame.

    Returns
    -------
    dict
        ``accuracy``: stem -> per-part accuracy and ``overall``;
        ``joint_error``: stem -> ``mean``, ``max``, ``worst_joint``;
        ``rotation_error``: stem -> part -> degrees (measured parts only);
        ``true_rotation_angle``: stem -> part -> angle of the true rotation
        relative to frame 1 (degrees); ``rotation_unmeasured``: stem -> parts
        with a true rotation but no estimate.
    """
    gt_dir = Path(gt_dir)
    # the ground truth (a synthetic sequence's gt/) has the run's skeletons/ and labels/ layout
    truth_layout, layout = RunLayout(gt_dir), RunLayout(run.path)
    if not gt_dir.is_dir():
        raise ReportError(f"{gt_dir}: no such ground-truth folder (expected labels/ and skeletons/ inside)")
    out = {"accuracy": {}, "joint_error": {}, "rotation_error": {}, "true_rotation_angle": {}, "rotation_unmeasured": {}}
    for s in run.stems:
        lp, gp = layout.labels_path(s), truth_layout.labels_path(s)
        if lp.is_file() and gp.is_file():
            try:
                out["accuracy"][s] = label_accuracy_per_part(np.load(lp), np.load(gp))
            except ReportError as exc:
                log.warning("%s: %s", s, exc)
        gs = truth_layout.skeleton_path(s)
        if not gs.is_file():
            continue
        g = read_skeleton(gs)
        if g.rotations:
            out["true_rotation_angle"][s] = {p: rotation_angle_degrees(R) for p, R in g.rotations.items()}
        if s in run.skeletons:
            e = np.linalg.norm(run.skeletons[s].joints - g.joints, axis=1) / g.height()
            out["joint_error"][s] = {"mean": float(e.mean()), "max": float(e.max()),
                                     "worst_joint": JOINT_NAMES[int(e.argmax())]}
            est = run.skeletons[s].rotations
            if est and g.rotations:
                out["rotation_error"][s] = {p: rotation_angle_degrees(np.asarray(est[p]).T @ np.asarray(g.rotations[p]))
                                            for p in est if p in g.rotations}
                out["rotation_unmeasured"][s] = [p for p in PART_NAMES if p in g.rotations and p not in est]
    return out


# ---------------------------------------------------------------------------
# what report.json and the skeletons say
def _report_json(run: RunData) -> dict:
    rep = getattr(run, "report", None)
    if isinstance(rep, dict) and rep:
        return rep
    p = RunLayout(run.path).report_json
    if p.is_file():
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
            return data if isinstance(data, dict) else {}
        except (OSError, ValueError) as exc:
            log.warning("%s unreadable: %s", p, exc)
    return {}


def _stages(report: dict) -> dict:
    st = report.get("stages", {})
    return {k: v for k, v in st.items() if isinstance(v, dict)} if isinstance(st, dict) else {}


def _track_frames(report: dict) -> dict:
    """stem -> record of the per-frame stage (``track``, else ``run-preset``)."""
    st = _stages(report)
    for name in ("track", "run-preset"):
        if name in st and isinstance(st[name].get("frames"), dict):
            return st[name]["frames"]
    return {}


def stage_seconds(report: dict) -> dict:
    """Wall time of every stage recorded in ``report.json``: ``stage -> seconds`` (None when not recorded).

    A per-frame stage (``track``, ``run-preset``) counts the time of its frames.
    """
    out = {}
    for name, st in _stages(report).items():
        sec = st.get("seconds")
        if sec is None and isinstance(st.get("frames"), dict):
            per = [e.get("seconds") for e in st["frames"].values() if isinstance(e, dict) and e.get("seconds") is not None]
            sec = float(sum(per)) if per else None
        out[name] = None if sec is None else float(sec)
    return out


def _registered(run: RunData) -> bool:
    return any(sk.rotations or UNMEASURED_KEY in sk.extra for sk in run.skeletons.values())


def _chain_outputs(run: RunData, out: dict) -> str:
    """``twist_from_chain``, ``confidence`` and ``uncertain`` of :func:`summarise_rotations`; the headline's clause."""
    stems = [s for s in run.stems if s in run.skeletons]
    from_chain, conf = {}, {}
    for s in stems:
        ex = run.skeletons[s].extra
        for p in ex.get(TWIST_FROM_CHAIN_KEY) or ():
            if p in PART_IDS:
                from_chain.setdefault(p, []).append(s)
        c = ex.get(ROTATION_CONFIDENCE_KEY)
        if isinstance(c, dict):
            for p, v in c.items():
                if p in PART_IDS and isinstance(v, (int, float)) and np.isfinite(v):
                    conf.setdefault(p, {})[s] = float(v)
    out["twist_from_chain"] = {p: from_chain[p] for p in PART_NAMES if p in from_chain}
    out["confidence"] = {}
    out["uncertain"] = {}
    for p in PART_NAMES:
        if p not in conf:
            continue
        v = conf[p]
        f = min(v, key=v.get)
        out["confidence"][p] = {"median": float(np.median(list(v.values()))), "min": v[f], "frame": f}
        low = [s for s in stems if v.get(s, 1.0) < UNCERTAIN_BELOW]
        if low:
            out["uncertain"][p] = low
    out["frames_uncertain"] = [s for s in stems if any(s in v for v in out["uncertain"].values())]
    if not conf and not from_chain:
        return ""
    k = sum(len(v) for v in out["twist_from_chain"].values())
    text = f"; twist from the chain in {k} part-frames" if k else "; every twist measured"
    u = out["frames_uncertain"]
    if u:
        worst = sorted(out["uncertain"].items(), key=lambda kv: (-len(kv[1]), PART_NAMES.index(kv[0])))
        text += (f"; uncertain (confidence < {UNCERTAIN_BELOW:g}) in {_count(len(u), 'frame')} ({_ranges(u, run.stems)}: "
                 + ", ".join(f"{p} in {len(v)}" for p, v in worst[:3]) + (", ..." if len(worst) > 3 else "") + ")")
    elif conf:
        text += "; no frame uncertain"
    return text


def summarise_rotations(run: RunData, gt: dict | None = None, *, threshold: float = ROTATION_ERROR_THRESHOLD) -> dict:
    """What the part rotations of a run say, and the headline sentence of the report.

    A part's rotation is *unmeasured* in a frame when ``register`` wrote no
    rotation for it in that frame's skeleton; frames without a skeleton (they
    failed) are counted apart.

    Parameters
    ----------
    run : RunData
    gt : dict, optional
        :func:`compare_with_ground_truth` of the run.
    threshold : float
        Rotation error (degrees) above which a frame is counted for its part.

    Returns
    -------
    dict
        ``registered`` (bool), ``unmeasured`` (part -> stems),
        ``unmeasured_part_frames``, ``frames_with_unmeasured`` (stems),
        ``no_skeleton`` (stems),
        ``headline`` (str); after ``register --method chain``,
        ``twist_from_chain`` (part -> stems), ``confidence`` (part ->
        ``median``, ``min``, ``frame``), ``uncertain`` (part -> stems whose
        confidence is below :data:`UNCERTAIN_BELOW`) and ``frames_uncertain``;
        and, with ground truth, ``median_error``,
        ``worst_part``, ``worst_part_median``, ``worst_error``,
        ``worst_frame``, ``over_threshold`` (part -> stems) and
        ``per_part`` (part -> ``median``, ``max``, ``frame``).
    """
    n = len(run.stems)
    out = {"registered": _registered(run), "unmeasured": {}, "unmeasured_part_frames": 0, "frames_with_unmeasured": [],
           "no_skeleton": [s for s in run.stems if s not in run.skeletons]}
    if not out["registered"]:
        out["headline"] = "part rotations: none in the skeletons (run 'meshlab-filters register OUT' to measure them)"
        return out
    for p in PART_NAMES:
        miss = [s for s in run.stems if s in run.skeletons and p not in run.skeletons[s].rotations]
        if miss:
            out["unmeasured"][p] = miss
    out["unmeasured_part_frames"] = sum(len(v) for v in out["unmeasured"].values())
    out["frames_with_unmeasured"] = [s for s in run.stems if any(s in v for v in out["unmeasured"].values())]
    worst_unmeasured = sorted(out["unmeasured"].items(), key=lambda kv: (-len(kv[1]), PART_NAMES.index(kv[0])))
    if out["unmeasured_part_frames"]:
        parts = ", ".join(f"{p} in {len(v)}" for p, v in worst_unmeasured[:4]) + (", ..." if len(worst_unmeasured) > 4 else "")
        unmeasured = (f"not measured: {out['unmeasured_part_frames']} part-frames, in {len(out['frames_with_unmeasured'])} "
                      f"of {n} frames ({parts})")
    else:
        unmeasured = "every part measured in every frame" + (" with a skeleton" if out["no_skeleton"] else "")
    chain_text = _chain_outputs(run, out)
    if chain_text and not out["unmeasured_part_frames"]:
        # register --method chain: every part has a rotation; "measured" is for the twists, said next
        unmeasured = "no gaps"
    unmeasured += chain_text
    if out["no_skeleton"]:
        k = len(out["no_skeleton"])
        unmeasured += (f"; {k} frame{' has' if k == 1 else 's have'} no skeleton ({'it' if k == 1 else 'they'} failed): "
                       f"{_ranges(out['no_skeleton'], run.stems)}")
    re_ = (gt or {}).get("rotation_error") or {}
    values = {p: {s: d[p] for s, d in re_.items() if p in d and np.isfinite(d[p])} for p in PART_NAMES}
    values = {p: v for p, v in values.items() if v}
    if values:
        allv = np.array([x for v in values.values() for x in v.values()])
        per_part = {}
        for p, v in values.items():
            f = max(v, key=v.get)
            per_part[p] = {"median": float(np.median(list(v.values()))), "max": float(v[f]), "frame": f}
        worst = max(per_part, key=lambda p: (per_part[p]["median"], per_part[p]["max"]))
        over = {p: [s for s in run.stems if values[p].get(s, 0.0) > threshold] for p in values}
        over = {p: v for p, v in over.items() if v}
        out.update(median_error=float(np.median(allv)), worst_part=worst, worst_part_median=per_part[worst]["median"],
                   worst_error=per_part[worst]["max"], worst_frame=per_part[worst]["frame"], over_threshold=over,
                   per_part=per_part)
        w = per_part[worst]
        over_w = over.get(worst, [])
        out["headline"] = (f"rotation error vs ground truth: median {out['median_error']:.1f}° over {allv.size} measured "
                           f"part-frames; worst part {worst}: median {w['median']:.1f}°, up to {w['max']:.1f}° "
                           f"({w['frame']})" + (f", over {threshold:.0f}° in {_count(len(over_w), 'frame')} ({_ranges(over_w, run.stems)})"
                                                if over_w else "") + f"; {unmeasured}")
    else:
        total = (n - len(out["no_skeleton"])) * len(PART_NAMES)
        verb = "with a rotation" if chain_text else "measured"
        out["headline"] = f"part rotations: {total - out['unmeasured_part_frames']} of {total} part-frames {verb}; {unmeasured}"
    return out


def worst_frames(run: RunData, gt: dict | None = None, *, count: int = 3) -> list:
    """The frames to look at first: the first frame and the ``count`` worst-scoring ones (in frame order).

    With ground truth the worst are those of lowest label accuracy; without,
    frames whose tracking did not converge (largest last move first), then
    frames with a part missing, then those with most uncertain parts; with none, the middle and last frames.
    Only frames with a skeleton are picked (a picture needs one).
    """
    layout = RunLayout(run.path)
    have = [s for s in run.stems if s in run.skeletons and layout.mesh_path(s).is_file()]
    if not have:
        return []
    acc = (gt or {}).get("accuracy") or {}
    if acc:
        ranked = sorted((s for s in have if s in acc and np.isfinite(acc[s]["overall"])), key=lambda s: acc[s]["overall"])
    else:
        frames = _track_frames(_report_json(run))

        def badness(s):
            e = frames.get(s) or {}
            moves = e.get("moves") or [0.0]
            return (e.get("converged") is False, len(e.get("missing_parts") or ()), len(e.get("uncertain_parts") or ()),
                    float(moves[-1]))

        ranked = sorted((s for s in have if badness(s)[:3] != (False, 0, 0)), key=badness, reverse=True)
        if not ranked:
            ranked = [have[len(have) // 2], have[-1]]
    pick = [have[0]] + [s for s in ranked if s != have[0]][:count]
    return sorted(set(pick), key=run.stems.index)


def _count(k: int, noun: str) -> str:
    """``1 frame``, ``3 frames``."""
    return f"{k} {noun}" + ("" if k == 1 else "s")


def _ranges(stems, order) -> str:
    """``frame_0008-frame_0015, frame_0018``: consecutive frames (in ``order``) joined."""
    idx = sorted(order.index(s) for s in stems)
    if not idx:
        return ""
    runs, start, prev = [], idx[0], idx[0]
    for i in idx[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        runs.append(order[start] if start == prev else f"{order[start]}–{order[prev]}")
        if i is not None:
            start = prev = i
    return ", ".join(runs)


# ---------------------------------------------------------------------------
# figures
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
    ax.set_xlim(-0.6, len(stems) - 0.4)
    if len(stems) <= 12:
        ax.set_xticks(range(len(stems)))
        ax.set_xticklabels(stems, rotation=45, ha="right", fontsize=7)
    else:  # frame numbers from 1, as the files are counted
        from matplotlib.ticker import FuncFormatter, MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{int(x) + 1}"))


def _legend_outside(ax, **kw):
    """A legend to the right of the axes, never over the curves."""
    kw.setdefault("fontsize", 7)
    if not ax.get_legend_handles_labels()[0]:
        return None
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False, **kw)


def _mark_frames(ax, x, stems, *, color, label):
    """Shade the frames ``x`` (indices) of an axes, one span per run of consecutive frames; one legend entry."""
    runs = []
    for i in sorted(x):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    for k, (a, b) in enumerate(runs):
        ax.axvspan(a - 0.5, b + 0.5, color=color, alpha=0.25, lw=0, label=label if k == 0 else None)


def _tracking_marks(run: RunData, report: dict):
    frames = _track_frames(report)
    stems = run.stems
    failed = [i for i, s in enumerate(stems) if (frames.get(s) or {}).get("status") == "failed"]
    not_conv = [i for i, s in enumerate(stems) if (frames.get(s) or {}).get("converged") is False]
    return failed, not_conv


def make_figures(run: RunData, gt: dict | None = None, *, report: dict | None = None,
                 report_started: float | None = None) -> dict:
    """Build every figure; returns ``{name: (section, title, caption, png bytes)}`` in display order.

    Parameters
    ----------
    run : RunData
    gt : dict, optional
        :func:`compare_with_ground_truth` of the run.
    report : dict, optional
        ``report.json`` (default: read from the run folder).
    report_started : float, optional
        ``time.perf_counter()`` when the report being written was started: the
        time figure (made last) shows the time spent on it so far as stage ``report``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report = _report_json(run) if report is None else report
    figs = {}
    stems = run.stems
    x = np.arange(len(stems))
    failed, not_conv = _tracking_marks(run, report)

    # -- segmentation ----------------------------------------------------
    if run.areas:
        fig, ax = plt.subplots(figsize=(10, 4.5))
        rows = [run.areas.get(s) for s in stems]
        bottom = np.zeros(len(stems))
        for part in PART_NAMES:
            vals = np.array([r.get(part, 0.0) if r else np.nan for r in rows])
            ax.bar(x, vals, bottom=bottom, color=_color(part), label=part, width=0.9)
            bottom = bottom + np.nan_to_num(vals)
        ax.set_ylabel("share of surface area")
        ax.set_ylim(0, 1)
        _legend_outside(ax, reverse=True)
        _frames_axis(ax, stems)
        ax.set_title("Surface area per part and frame (thesis Fig. 5.1)")
        figs["area_ratios"] = ("segmentation", "Per-part surface-area ratio per frame",
                               "Each band is one part's share of the body's surface. A well-tracked sequence gives "
                               "bars that look alike from frame to frame: a band that thins, thickens or vanishes in "
                               "some frames is a part that lost vertices to a neighbour (or took them) there. A frame "
                               "with no bar has no segmentation (it failed).", _fig_png(fig))

        fig, ax = plt.subplots(figsize=(10, 3.5))
        head = np.array([r["head"] * r["total_area"] if r else np.nan for r in rows])
        ax.plot(x, head, "o-", color=_color("head"), label="head area")
        mean = np.nanmean(head)
        cv = np.nanstd(head) / mean if mean else float("nan")
        ax.axhline(mean, color="grey", lw=0.8, ls="--", label="mean")
        ax.set_ylabel("head area (mesh units²)")
        ax.set_title(f"Head surface area over time (thesis Fig. 5.2): coefficient of variation {cv:.1%}")
        _legend_outside(ax)
        _frames_axis(ax, stems)
        figs["head_area"] = ("segmentation", "Head area over time",
                             "The head is rigid, so its segmented area should stay constant (the thesis's measure of "
                             "stability): a jump marks a frame where the neck boundary moved, the first place to "
                             "look for a segmentation that went wrong.", _fig_png(fig))

    if gt and gt.get("accuracy"):
        acc = gt["accuracy"]
        M = np.array([[acc[s].get(p, np.nan) if s in acc else np.nan for s in stems] for p in PART_NAMES])
        fig, ax = plt.subplots(figsize=(10, 4.5))
        im = ax.imshow(M, aspect="auto", vmin=0.5, vmax=1.0, cmap="viridis", interpolation="nearest")
        ax.set_yticks(range(len(PART_NAMES)))
        ax.set_yticklabels(PART_NAMES, fontsize=8)
        fig.colorbar(im, ax=ax, label="share of the true part's vertices labelled right", extend="min")
        _frames_axis(ax, stems)
        ax.set_title("Label accuracy per part and frame (vs ground truth)")
        figs["gt_label_accuracy"] = ("segmentation", "Label accuracy per part and frame",
                                     "Yellow is right, dark is wrong (below 50% the colour stays darkest). A dark row is "
                                     "a part that is mislabelled throughout (its boundary is in the wrong place); a dark "
                                     "column is a frame where tracking lost the pose; blank cells have no labels.",
                                     _fig_png(fig))

    # -- tracking -----------------------------------------------------------
    frames = _track_frames(report)
    if any("realignments" in (frames.get(s) or {}) for s in stems):
        params = _stages(report).get("track", {}).get("parameters", {})
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 4.6), sharex=True, gridspec_kw={"height_ratios": [1, 1]})
        it = np.array([(frames.get(s) or {}).get("realignments", np.nan) for s in stems], float)
        last = np.array([((frames.get(s) or {}).get("moves") or [np.nan])[-1] for s in stems], float) * 100
        conv = np.array([(frames.get(s) or {}).get("converged") is not False for s in stems])
        a1.bar(x[conv], it[conv], color="#4c72b0", width=0.8, label="converged")
        a1.bar(x[~conv], it[~conv], color="#dd8452", width=0.8, label="did not converge")
        if params.get("max_iterations"):
            a1.axhline(params["max_iterations"], color="black", ls="--", lw=0.8, label="budget (max_iterations)")
        a1.set_ylabel("realignments")
        _legend_outside(a1)
        a2.semilogy(x, np.where(last > 0, last, np.nan), "o-", color="#4c72b0", ms=3, label="last move")
        a2.plot(x[~conv], np.where(last[~conv] > 0, last[~conv], np.nan), "o", color="#dd8452", ms=5,
                label="did not converge")
        if params.get("tolerance"):
            a2.axhline(params["tolerance"] * 100, color="black", ls="--", lw=0.8, label="tolerance")
        a2.set_ylabel("largest joint move\n(% of height)")
        _legend_outside(a2)
        _frames_axis(a2, stems)
        a1.set_title("Segmentation ⇄ realignment recursion per frame")
        figs["tracking_recursion"] = ("tracking", "Tracking recursion per frame",
                                      "Per frame, the realignments run and the largest joint move of the last one. A "
                                      "frame converges when that move falls below the tolerance; orange frames used "
                                      "their whole budget with the skeleton still moving (or were cut short because "
                                      "limbs touched): check their pictures and joint error first.", _fig_png(fig))

    if any((frames.get(s) or {}).get("confidence") for s in stems):
        C = np.array([[((frames.get(s) or {}).get("confidence") or {}).get(p, np.nan) for s in stems] for p in PART_NAMES],
                     float)
        fig, ax = plt.subplots(figsize=(10, 4.5))
        im = ax.imshow(C, aspect="auto", vmin=0.0, vmax=1.0, cmap="RdYlGn", interpolation="nearest")
        ax.set_yticks(range(len(PART_NAMES)))
        ax.set_yticklabels(PART_NAMES, fontsize=8)
        fig.colorbar(im, ax=ax, label="confidence (weakest signal)")
        rec = [i for i, s in enumerate(stems) if (frames.get(s) or {}).get("recovery")]
        if rec:
            ax.plot(rec, np.full(len(rec), -0.9), "v", color="black", ms=4, clip_on=False)
        _frames_axis(ax, stems)
        ax.set_title("Tracking confidence per part and frame (no ground truth needed)")
        figs["tracking_confidence"] = ("tracking", "Tracking confidence per part and frame",
                                       "Green is trusted, red is not: each cell is the weakest of the part's signals "
                                       "(bones inside the surface, segment explained by its bone, distance to it, area "
                                       "against its history, speed, trunk twist). A red column is a frame to look at; "
                                       "black marks above are frames whose start the tracker corrected from the surface "
                                       "(limbs found again, trunk moved back, sides exchanged): see the table of frames "
                                       "where tracking recovered.", _fig_png(fig))

    if run.skeletons:
        sk = [run.skeletons.get(s) for s in stems]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharex=True)
        for joint in ("head_top", "pelvis", "l_wrist", "r_wrist", "l_ankle", "r_ankle"):
            j = JOINT_NAMES.index(joint)
            P = np.array([s.joints[j] if s is not None else [np.nan] * 3 for s in sk])
            for k, ax in enumerate(axes):
                ax.plot(x, P[:, k], label=joint)
        for k, ax in enumerate(axes):
            _mark_frames(ax, not_conv, stems, color="#dd8452", label="did not converge")
            _mark_frames(ax, failed, stems, color="#c44e52", label="failed")
            ax.set_title("xyz"[k])
            _frames_axis(ax, stems)
        _legend_outside(axes[-1])
        fig.suptitle("Joint trajectories (mesh units)")
        figs["joint_trajectories"] = ("tracking", "Joint trajectories",
                                      "Coordinates of six joints over time. Motion is smooth: a spike or a step marks a "
                                      "frame where a joint jumped to the wrong limb or surface (shaded frames did not "
                                      "converge or failed).", _fig_png(fig))

    if gt and gt.get("joint_error"):
        je = gt["joint_error"]
        fig, ax = plt.subplots(figsize=(10, 3.5))
        ax.plot(x, [je[s]["mean"] * 100 if s in je else np.nan for s in stems], "o-", label="mean over joints")
        ax.plot(x, [je[s]["max"] * 100 if s in je else np.nan for s in stems], "o-", label="worst joint")
        _mark_frames(ax, not_conv, stems, color="#dd8452", label="did not converge")
        _mark_frames(ax, failed, stems, color="#c44e52", label="failed")
        ax.set_ylabel("% of body height")
        ax.set_ylim(bottom=0)
        ax.set_title("Joint error over time (vs ground truth)")
        _legend_outside(ax)
        _frames_axis(ax, stems)
        figs["gt_joint_error"] = ("tracking", "Joint error over time",
                                  "Distance of the tracked joints from the true ones, as a share of body height. The "
                                  "worst joint's curve shows where one limb went astray; the table above names the "
                                  "joint.", _fig_png(fig))

    # -- rotations ----------------------------------------------------------
    rot = summarise_rotations(run, gt)
    if rot["registered"]:
        sk = [run.skeletons.get(s) for s in stems]
        truth = (gt or {}).get("true_rotation_angle") or {}
        fig, axes = plt.subplots(3, 5, figsize=(13, 6.6), sharex=True, sharey=True)
        for ax, part in zip(axes.ravel(), PART_NAMES):
            a = np.array([rotation_angle_degrees(s.rotations[part]) if s is not None and part in s.rotations else np.nan
                          for s in sk])
            if truth:
                ax.plot(x, [truth.get(s, {}).get(part, np.nan) for s in stems], "--", color="black", lw=0.9,
                        label="ground truth")
            ax.plot(x, a, "o-", color=_color(part), ms=2.5, lw=1.6, label="measured")
            miss = [i for i, s in enumerate(stems) if s in rot["unmeasured"].get(part, ())]
            _mark_frames(ax, miss, stems, color="#999999", label="not measured")
            unsure = [i for i, s in enumerate(stems) if s in (rot.get("uncertain") or {}).get(part, ())]
            _mark_frames(ax, unsure, stems, color="#dd8452", label="uncertain")
            _mark_frames(ax, failed, stems, color="#c44e52", label="no skeleton (failed)")
            if miss:
                ax.plot(miss, np.zeros(len(miss)), "x", color="#555555", ms=4)
            bad = (rot.get("over_threshold") or {}).get(part, [])
            ax.set_title(f"{part}" + (f" · {len(miss)} not measured" if miss else "")
                         + (f" · {len(unsure)} uncertain" if unsure else "")
                         + (f" · {len(bad)} >{ROTATION_ERROR_THRESHOLD:.0f}° off" if bad else ""), fontsize=8,
                         color="#b00000" if (miss or bad or unsure) else "black")
            ax.set_ylim(-5, 185)
            _frames_axis(ax, stems)
            ax.label_outer()
        handles, labels = [], []
        for ax in axes.ravel():
            for h, lab in zip(*ax.get_legend_handles_labels()):
                if lab not in labels:
                    handles.append(h)
                    labels.append(lab)
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), frameon=False, fontsize=8,
                   bbox_to_anchor=(0.5, -0.02))
        fig.supylabel("rotation angle relative to frame 1 (°)", fontsize=9)
        fig.suptitle("Rotation of each part relative to frame 1 (from registration)")
        fig.subplots_adjust(left=0.06, right=0.99, bottom=0.1, top=0.91, hspace=0.3, wspace=0.08)
        figs["rotations"] = ("rotations", "Rotation angle per part",
                             "One panel per part: the angle of its rotation since frame 1" +
                             (" (dashed: the true angle)" if truth else "") +
                             ". Grey frames with × are frames where the rotation was not measured: the curve has a gap "
                             "there, it does not mean the part stood still; orange frames are uncertain (confidence "
                             f"below {UNCERTAIN_BELOW:g}). A panel title in red names what went "
                             "wrong." + (" The angle alone can match while the axis is wrong: the error map below "
                                         "shows the full difference." if truth else ""), _fig_png(fig))

    if gt and gt.get("rotation_error"):
        re_ = gt["rotation_error"]
        M = np.array([[re_[s].get(p, np.nan) if s in re_ else np.nan for s in stems] for p in PART_NAMES])
        fig, ax = plt.subplots(figsize=(10, 4.8))
        im = ax.imshow(M, aspect="auto", vmin=0, vmax=45, cmap="magma_r", interpolation="nearest")
        for i, p in enumerate(PART_NAMES):
            for j, s in enumerate(stems):
                if s in rot["unmeasured"].get(p, ()):
                    ax.add_patch(matplotlib.patches.Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="#dddddd",
                                                              edgecolor="#999999", hatch="xx", lw=0))
                elif np.isfinite(M[i, j]) and M[i, j] >= 10 and len(stems) <= 40:
                    ax.text(j, i, f"{M[i, j]:.0f}", ha="center", va="center", fontsize=6,
                            color="white" if M[i, j] > 25 else "black")
        ax.set_yticks(range(len(PART_NAMES)))
        ax.set_yticklabels(PART_NAMES, fontsize=8)
        fig.colorbar(im, ax=ax, label="rotation error (°)", extend="max")
        _frames_axis(ax, stems)
        ax.set_title("Rotation error per part and frame (vs ground truth); hatched: not measured")
        figs["gt_rotation_error"] = ("rotations", "Rotation error per part and frame",
                                     "Angle of the difference between the measured and the true rotation. Pale is "
                                     "right; dark cells (numbers: degrees, from 10° on) are wrong. A dark run along a "
                                     "row is a part whose registration locked onto a wrong pose and stayed there; "
                                     "hatched cells were not measured at all, blank columns are frames without a "
                                     "skeleton.", _fig_png(fig))

    # -- time ---------------------------------------------------------------
    secs = stage_seconds(report)
    if report_started is not None:
        secs["report"] = time.perf_counter() - report_started
    if secs or run.timings:
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 3.8), gridspec_kw={"width_ratios": [1, 2]})
        names = list(secs)
        vals = [secs[k] if secs[k] is not None else 0.0 for k in names]
        a1.barh(range(len(names)), vals, color="#4c72b0")
        a1.set_yticks(range(len(names)))
        a1.set_yticklabels([f"{k} (this page, so far)" if k == "report" and report_started is not None else k
                            for k in names], fontsize=8)
        a1.invert_yaxis()
        for i, v in enumerate(vals):
            a1.text(v, i, f" {v:.1f} s" if secs[names[i]] is not None else " not recorded", va="center", fontsize=7)
        a1.set_xlim(0, max(vals + [1e-3]) * 1.35)
        a1.set_xlabel("seconds (whole stage)")
        a1.set_title("Time per stage")
        steps = {}
        for s in stems:
            for k, v in ((frames.get(s) or {}).get("timings") or {}).items():
                steps.setdefault(k, {})[s] = v
        if steps:
            bottom = np.zeros(len(stems))
            for k, d in steps.items():
                v = np.array([d.get(s, 0.0) for s in stems], float)
                a2.bar(x, v, bottom=bottom, width=0.85, label=k)
                bottom += v
            a2.set_title("Time per frame, by step")
        else:
            for stage, t in run.timings.items():
                if t:
                    a2.plot(x, [t.get(s, np.nan) for s in stems], "o-", label=stage, ms=3)
            a2.set_title("Time per frame")
        a2.set_ylabel("seconds")
        _legend_outside(a2)
        _frames_axis(a2, stems)
        figs["timings"] = ("time", "Time per stage and frame",
                           "Left: every stage recorded in report.json, whole-stage wall time. Right: per-frame steps of "
                           "tracking; a frame much slower than the others usually ran its full recursion budget or "
                           "needed repairs.", _fig_png(fig))
    return figs


# ---------------------------------------------------------------------------
# pictures
def _segmentation_pictures(run: RunData, gt: dict | None, gt_dir, stems: list) -> dict:
    """``{stem: png}``: front and side of each frame (and its wrong labels with ground truth)."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.io.render_previews import preview_png

    layout = RunLayout(run.path)
    truth_layout = RunLayout(gt_dir) if gt_dir is not None else None  # ground truth: the run's labels/ layout
    out = {}
    for s in stems:
        try:
            data = adapter.load_mesh(layout.mesh_path(s))
        except MeshlabFiltersError as exc:
            log.warning("no picture of %s: %s", s, exc)
            continue
        if data.vertex_quality is None:
            log.warning("no picture of %s: its mesh has no vertex quality (part id)", s)
            continue
        labels = np.rint(data.vertex_quality).astype(int)
        truth = None
        if gt_dir is not None:
            gp, lp = truth_layout.labels_path(s), layout.labels_path(s)
            if gp.is_file() and lp.is_file():
                t, lab_in = np.load(gp), np.load(lp)
                # the working mesh is the input mesh when its labels are the input's: then the truth applies
                if t.shape == labels.shape and lab_in.shape == labels.shape and np.array_equal(lab_in, labels):
                    truth = t
        out[s] = preview_png(data.vertices, data.faces, labels, run.skeletons[s], title=s, size=360, truth=truth)
    return out


def _picture_caption(s: str, run: RunData, gt: dict | None, frames: dict) -> str:
    bits = []
    if s == run.stems[0]:
        bits.append("the first frame (the reference of the sequence)")
    acc = (gt or {}).get("accuracy", {}).get(s)
    if acc:
        worst = min((p for p in PART_NAMES if np.isfinite(acc.get(p, np.nan))), key=lambda p: acc[p], default=None)
        bits.append(f"label accuracy {acc['overall']:.1%}" + (f", worst part {worst} ({acc[worst]:.1%})" if worst else ""))
    e = frames.get(s) or {}
    if e.get("converged") is False:
        bits.append(f"tracking did not converge ({e.get('realignments')} realignments)")
    if e.get("missing_parts"):
        bits.append("missing parts: " + ", ".join(e["missing_parts"]))
    said = recovery_sentence(e.get("recovery") or {})
    if said:
        bits.append(said)
    if e.get("uncertain_parts"):
        conf = e.get("confidence") or {}
        bits.append("uncertain: " + ", ".join(f"{p} ({conf[p]:.2f})" if p in conf else p for p in e["uncertain_parts"]))
    if e.get("fused_regions"):
        touching = [g for g in e["fused_regions"] if g != "l_leg+r_leg"]
        if touching:
            bits.append("touching limbs: " + ", ".join(touching))
    text = "; ".join(bits)
    return text[:1].upper() + text[1:] + "." if text else ""


def _palette_html() -> str:
    chips = "".join(f'<span class="chip"><span style="background:rgb{c}"></span>{html.escape(p)}</span>'
                    for p, c in zip(PART_NAMES, PART_COLORS))
    chips += f'<span class="chip"><span style="background:rgb{UNASSIGNED_COLOR}"></span>unassigned</span>'
    return f'<p class="palette">{chips}</p>'


# ---------------------------------------------------------------------------
# the page
def _findings(run: RunData, gt: dict | None, report: dict, rot: dict) -> list:
    """The sentences at the top of the page, most important first."""
    out = []
    frames = _track_frames(report)
    stems = run.stems
    n = len(stems)
    failed = {s: (frames.get(s) or {}).get("error") for s in stems if (frames.get(s) or {}).get("status") == "failed"}
    if frames:
        if failed:
            out.append(f"{len(failed)} of {n} frames failed: " + "; ".join(f"{k} ({v})" for k, v in list(failed.items())[:5])
                       + ("; ..." if len(failed) > 5 else ""))
        nc = [s for s in stems if (frames.get(s) or {}).get("converged") is False]
        budget = _stages(report).get("track", {}).get("parameters", {}).get("max_iterations")
        if nc:
            out.append(f"tracking did not converge in {len(nc)} of {n} frames"
                       + (f" (the recursion used its budget of {budget} realignments or was cut short)" if budget else "")
                       + f": {_ranges(nc, stems)}")
        elif any("converged" in (frames.get(s) or {}) for s in stems):
            out.append(f"tracking converged in every frame ({n - len(failed)} tracked)")
        out += tracking_events_sentences(report, stems)
    acc = (gt or {}).get("accuracy") or {}
    if acc:
        overall = {s: a["overall"] for s, a in acc.items() if np.isfinite(a["overall"])}
        if overall:
            wf = min(overall, key=overall.get)
            per_part = {p: np.nanmean([a[p] for a in acc.values()]) for p in PART_NAMES}
            per_part = {p: v for p, v in per_part.items() if np.isfinite(v)}
            wp = min(per_part, key=per_part.get) if per_part else None
            out.append(f"label accuracy vs ground truth: median {np.median(list(overall.values())):.1%} over frames; worst "
                       f"frame {wf} ({overall[wf]:.1%})" + (f"; worst part {wp} (mean {per_part[wp]:.1%})" if wp else ""))
    je = (gt or {}).get("joint_error") or {}
    if je:
        wf = max(je, key=lambda s: je[s]["max"])
        out.append(f"joint error vs ground truth: median {np.median([e['mean'] for e in je.values()]):.2%} of height; worst "
                   f"frame {wf} ({je[wf]['worst_joint']} {je[wf]['max']:.1%} off)")
    out.append(rot["headline"])
    if run.areas:
        head = np.array([r["head"] * r["total_area"] for r in run.areas.values()])
        if head.mean() > 0:
            out.append(f"head area coefficient of variation {head.std() / head.mean():.2%} (stability of the segmentation)")
    return out


def _summary_rows(run: RunData, gt: dict | None) -> list:
    rows = [("frames", str(len(run.stems)))]
    for stage, f in run.failed.items():
        if not f and stage not in ("track", "run-preset"):
            continue
        rows.append((f"{stage}: failed frames", ", ".join(f"{k} ({v})" for k, v in f.items()) or "none"))
    for stage, t in run.timings.items():
        if t:
            rows.append((f"{stage}: median time per frame", f"{np.median(list(t.values())):.3f} s"))
    if gt:
        if gt.get("accuracy"):
            rows.append(("label accuracy (vertex-weighted, mean over frames)",
                         f"{np.mean([a['overall'] for a in gt['accuracy'].values()]):.2%}"))
        if gt.get("joint_error"):
            je = gt["joint_error"]
            rows.append(("joint error: mean / worst frame (share of height)",
                         f"{np.mean([e['mean'] for e in je.values()]):.2%} / {max(e['mean'] for e in je.values()):.2%}"))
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
            body.append(f"<tr><td>{_chip(p)}{p}</td><td>{np.mean(list(v.values())):.2%}</td>"
                        f"<td>{html.escape(worst)} ({v[worst]:.2%})</td></tr>")
    return (f"<h3>Label accuracy per part</h3><p class='caption'>Share of each true part's vertices that got its label, "
            f"mean over frames, and the frame where it was lowest.</p><table>{head}{''.join(body)}</table>")


def _chip(part: str) -> str:
    return f'<span class="dot" style="background:rgb{PART_COLORS[PART_IDS[part] - 1]}"></span>'


def _rotation_table(run: RunData, rot: dict) -> str:
    if not rot["registered"]:
        return ""
    per = rot.get("per_part") or {}
    over = rot.get("over_threshold") or {}
    conf = rot.get("confidence") or {}
    chain = rot.get("twist_from_chain") or {}
    unc = rot.get("uncertain") or {}
    chained = bool(conf or chain)
    head = "<tr><th>part</th><th>frames not measured</th>" + (
        "<th>twist from the chain</th>" if chained else "") + (
        f"<th>median error</th><th>worst error</th><th>frames over {ROTATION_ERROR_THRESHOLD:.0f}°</th>" if per else
        ("<th>confidence: median</th><th>lowest</th>" if conf else "")) + (
        f"<th>frames uncertain (confidence &lt; {UNCERTAIN_BELOW:g})</th>" if chained else "") + "</tr>"
    body = []
    for p in PART_NAMES:
        miss = rot["unmeasured"].get(p, [])
        cells = f"<td>{_chip(p)}{p}</td><td>{len(miss)}" + (f": {html.escape(_ranges(miss, run.stems))}" if miss else "") + "</td>"
        if chained:
            c = chain.get(p, [])
            cells += f"<td>{len(c)}" + (f": {html.escape(_ranges(c, run.stems))}" if c else "") + "</td>"
        if per:
            e = per.get(p)
            cells += (f"<td>{e['median']:.1f}°</td><td>{e['max']:.1f}° ({html.escape(e['frame'])})</td>" if e else "<td>-</td><td>-</td>")
            o = over.get(p, [])
            cells += f"<td>{len(o)}" + (f": {html.escape(_ranges(o, run.stems))}" if o else "") + "</td>"
        elif conf:
            c = conf.get(p)
            cells += (f"<td>{c['median']:.2f}</td><td>{c['min']:.2f} ({html.escape(c['frame'])})</td>" if c else "<td>-</td><td>-</td>")
        if chained:
            u = unc.get(p, [])
            cells += f"<td>{len(u)}" + (f": {html.escape(_ranges(u, run.stems))}" if u else "") + "</td>"
        bad = bool(miss) or bool(over.get(p)) or bool(unc.get(p))
        body.append(f"<tr{' class=bad' if bad else ''}>{cells}</tr>")
    caption = ("Frames where a part's rotation was not measured (the part was missing or too small, or no chain of "
               "accepted registrations reached frame 1)")
    if chained:
        caption = ("Every part has a rotation in every frame: its swing from the tracked bones, its twist about the bone "
                   "measured by ICP where the part's features constrain it, otherwise the kinematic chain's (the parent's "
                   "twist; for the head, the chain's whole rotation). The confidence (0-1) is the tracker's trust in the "
                   "part times a discount where the twist is the chain's; frames below "
                   f"{UNCERTAIN_BELOW:g} are flagged uncertain")
    return (f"<h3>Rotations per part</h3><p class='caption'>{caption}"
            + (", and the error against ground truth (median and worst over frames)" if per else
               (", and each part's confidence (median and lowest over frames)" if conf else "")) + ".</p>"
            f"<table>{head}{''.join(body)}</table>")


def recovery_sentence(recovery: dict) -> str:
    """One clause for a frame's ``recovery`` record: ``"r_arm, l_leg found again from the surface; ..."``."""
    bits = []
    if recovery.get("moved"):
        bits.append(f"skeleton moved back onto the body ({100 * recovery['moved']:.0f} % of the height)")
    if recovery.get("swapped"):
        bits.append("left and right " + " and ".join(recovery["swapped"]) + " exchanged")
    if recovery.get("limbs"):
        bits.append(", ".join(recovery["limbs"]) + " found again from the surface")
    if recovery.get("reinitialised"):
        bits.append(f"skeleton initialised again on the frame (it was {100 * recovery['reinitialised']:.0f} % of the "
                    "height away from the tracked one)")
    if recovery.get("kept_start"):
        bits.append("the recursion's result dropped for its start (it explained the surface worse)")
    if recovery.get("inside"):
        bits.append(", ".join(recovery["inside"]) + " placed back inside the body (out by "
                    + ", ".join(f"{100 * d:.0f} %" for d in recovery["inside"].values()) + " of the height)")
    if recovery.get("tips_inside"):
        bits.append(", ".join(recovery["tips_inside"]) + " pulled back onto the surface")
    return "; ".join(bits)


def tracking_events_sentences(report: dict, stems: list | None = None) -> list:
    """Sentences on what the tracker did beyond the thesis's recursion: recoveries and uncertain parts.

    Parameters
    ----------
    report : dict
        A run's ``report.json`` (its ``track`` frames' ``recovery`` and ``uncertain_parts``).
    stems : list of str, optional
        Frame order (default: the recorded frames in natural order).
    """
    frames = _track_frames(report)
    if stems is None:
        from meshlab_filters.io.run_folder import natural_key

        stems = sorted(frames, key=natural_key)
    out = []
    n = len(stems)
    for s in stems:
        init = (frames.get(s) or {}).get("initialisation")
        if init:
            out.append(f"skeleton initialised automatically on {init.get('frame', s)} (well-definedness "
                       f"{init.get('score', float('nan')):.2f}" + (", through contact" if init.get("through_contact") else "")
                       + ")" + (f", tracked back {init['tracked_back']} frames to {s}" if init.get("tracked_back") else ""))
    lost = [s for s in stems if {"moved", "swapped", "reinitialised"} & set((frames.get(s) or {}).get("recovery") or {})]
    if lost:
        out.append(f"the skeleton was lost and put back (moved onto the body, left/right exchanged or initialised again) in "
                   f"{_count(len(lost), 'frame')} of {n}: {_ranges(lost, stems)}")
    found = [s for s in stems if ((frames.get(s) or {}).get("recovery") or {}).get("limbs")]
    if found:
        out.append(f"limbs found again from the surface (their prediction was off) in {_count(len(found), 'frame')} "
                   f"of {n}: {_ranges(found, stems)}")
    inside = [s for s in stems if ((frames.get(s) or {}).get("recovery") or {}).get("inside")]
    if inside:
        out.append(f"limbs that left the body placed back inside in {_count(len(inside), 'frame')} of {n}: "
                   f"{_ranges(inside, stems)}")
    unc = [s for s in stems if (frames.get(s) or {}).get("uncertain_parts")]
    if unc:
        from collections import Counter

        parts = Counter(p for s in unc for p in frames[s]["uncertain_parts"]).most_common(3)
        out.append(f"parts uncertain (confidence below 0.5) in {_count(len(unc), 'frame')} of {n}: "
                   f"{_ranges(unc, stems)} (most often " + ", ".join(f"{p} in {k}" for p, k in parts) + ")")
    return out


def _events_table(run: RunData, report: dict) -> str:
    frames = _track_frames(report)
    rows = []
    for s in run.stems:
        e = frames.get(s) or {}
        rec, unc = recovery_sentence(e.get("recovery") or {}), e.get("uncertain_parts") or []
        if not rec and not unc:
            continue
        conf = e.get("confidence") or {}
        weak = e.get("confidence_weakest") or {}
        u = ", ".join(f"{p} {conf.get(p, float('nan')):.2f}" + (f" ({weak[p]})" if weak.get(p) else "") for p in unc)
        rows.append(f"<tr><td>{html.escape(s)}</td><td>{html.escape(rec or '-')}</td><td>{html.escape(u or '-')}</td></tr>")
    if not rows:
        return ""
    return ("<h3>Frames where tracking recovered or is uncertain</h3><p class='caption'>Recovery: what the tracker "
            "corrected in the frame's starting skeleton from the surface before its recursion. Uncertain: parts whose "
            "confidence (the weakest of its signals, named in brackets) is below 0.5.</p>"
            "<table><tr><th>frame</th><th>recovery</th><th>uncertain parts (confidence)</th></tr>" + "".join(rows) + "</table>")


def _tracking_table(run: RunData, report: dict) -> str:
    frames = _track_frames(report)
    bad = [s for s in run.stems if (frames.get(s) or {}).get("converged") is False
           or (frames.get(s) or {}).get("status") == "failed"]
    if not bad:
        return ""
    rows = []
    for s in bad:
        e = frames[s]
        if e.get("status") == "failed":
            rows.append(f"<tr class=bad><td>{html.escape(s)}</td><td colspan=3>failed: {html.escape(str(e.get('error')))}</td></tr>")
            continue
        moves = ", ".join(f"{m * 100:.2f}" for m in e.get("moves") or [])
        rows.append(f"<tr><td>{html.escape(s)}</td><td>{e.get('realignments')}</td><td>{moves}</td>"
                    f"<td>{html.escape(', '.join(g for g in e.get('fused_regions') or [] if g != 'l_leg+r_leg') or '-')}</td></tr>")
    return ("<h3>Frames that did not converge or failed</h3><table><tr><th>frame</th><th>realignments</th>"
            "<th>joint move of each realignment (% of height)</th><th>touching limbs</th></tr>" + "".join(rows) + "</table>")


def _short(v) -> str:
    """A summary value for the stages table: lists by their length, floats to 4 significant digits."""
    if isinstance(v, (list, tuple)):
        return str(len(v))
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _stages_table(report: dict, current: dict) -> str:
    stages = dict(_stages(report))
    stages["report"] = current
    rows = []
    for name, st in stages.items():
        params = st.get("parameters", {})
        ptxt = ", ".join(f"{k}={json.dumps(v, default=str)}" for k, v in params.items()) if isinstance(params, dict) else str(params)
        ver = st.get("versions") or report.get("versions") or {}
        vtxt = ", ".join(f"{k} {v}" for k, v in ver.items())
        sec = stage_seconds({"stages": {name: st}}).get(name)
        summ = st.get("summary") or {}
        stxt = ", ".join(f"{k}: {_short(v)}" for k, v in summ.items()) if isinstance(summ, dict) else ""
        finished = st.get("finished")
        if finished is None and isinstance(st.get("frames"), dict):  # a per-frame stage: its last frame
            finished = max((str(e.get("finished")) for e in st["frames"].values() if isinstance(e, dict) and e.get("finished")),
                           default=None)
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(str(finished or 'now'))}</td>"
                    f"<td>{'-' if sec is None else f'{sec:.1f} s'}</td><td class=small>{html.escape(ptxt)}</td>"
                    f"<td class=small>{html.escape(stxt)}</td><td class=small>{html.escape(vtxt)}</td></tr>")
    return ("<table><tr><th>stage</th><th>finished</th><th>time</th><th>parameters</th><th>summary</th><th>versions</th></tr>"
            + "".join(rows) + "</table>")


_STYLE = """body{font-family:sans-serif;max-width:1150px;margin:1em auto;padding:0 1em;color:#222;line-height:1.4}
h2{border-bottom:2px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{margin-top:1.4em}
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
tr.bad td{background:#fff1f0}td.small{font-size:80%;max-width:24em;word-break:break-word}
figure{margin:1.2em 0}img{max-width:100%}figcaption{color:#444;max-width:60em}figcaption b{color:#222}
p.caption{color:#444;max-width:60em}ul.findings li{margin:.3em 0}nav a{margin-right:1em}
.palette{display:flex;flex-wrap:wrap;gap:.3em 1em;font-size:85%}.chip span,.dot{display:inline-block;width:1.1em;height:1.1em;
vertical-align:middle;margin-right:.3em;border:1px solid #888}.dot{width:.8em;height:.8em;border-radius:50%}
.pictures{display:flex;flex-wrap:wrap;gap:0 2%}.pictures figure{margin:.4em 0;flex:0 1 49%}"""


def write_report(out_dir, *, gt_dir=None, output_dir=None, pictures: int = 3) -> Path:
    """Write ``report/index.html`` (self-contained), one PNG per figure and picture; return the HTML path.

    Parameters
    ----------
    out_dir : path
        A run's output folder (read only, except for the ``report/`` folder
        and the ``report`` stage of ``report.json``).
    gt_dir : path, optional
        Ground truth (``labels/``, ``skeletons/``), e.g. a synthetic sequence's ``gt/``.
    output_dir : path, optional
        Where to write (default ``out_dir/report``).
    pictures : int
        How many worst-scoring frames to picture (front and side), besides the first frame; 0 for none.

    Returns
    -------
    Path
        The HTML page.
    """
    from meshlab_filters.io.run_folder import record_stage

    t0 = time.perf_counter()
    run = load_run(out_dir)
    report = _report_json(run)
    gt = compare_with_ground_truth(run, gt_dir) if gt_dir is not None else None
    dest = Path(output_dir) if output_dir is not None else run.layout.report_dir
    frames = _track_frames(report)
    rot = summarise_rotations(run, gt)
    picked = worst_frames(run, gt, count=pictures) if pictures > 0 else []
    t_pics = time.perf_counter()
    pics = _segmentation_pictures(run, gt, gt_dir, picked) if picked else {}
    t_pics = time.perf_counter() - t_pics
    figs = make_figures(run, gt, report=report, report_started=t0)

    dest.mkdir(parents=True, exist_ok=True)
    by_section = {k: [] for k in SECTIONS}

    def figure(name, title, caption, png) -> str:
        atomic_write_bytes(dest / f"{name}.png", png)
        b64 = base64.b64encode(png).decode()
        return (f'<figure id="{html.escape(name)}"><img alt="{html.escape(title)}" src="data:image/png;base64,{b64}">'
                f"<figcaption><b>{html.escape(title)}.</b> {html.escape(caption)}</figcaption></figure>")

    if pics:
        why = ("lowest label accuracy against ground truth" if (gt or {}).get("accuracy")
               else "tracking did not converge or parts were missing" if any(
                   (frames.get(s) or {}).get("converged") is False for s in picked) else "spread over the sequence")
        cells = "".join(figure(f"segmentation_{s}", f"Segmentation of {s}", _picture_caption(s, run, gt, frames), png)
                        for s, png in pics.items())
        by_section["segmentation"].append(
            f"<h3>Pictures of the worst frames</h3><p class='caption'>The first frame and the frames that scored worst "
            f"({html.escape(why)}), front and side, coloured by part with the skeleton in black"
            + ("; with ground truth, the wrongly labelled vertices in black on grey" if gt_dir is not None else "")
            + ". Look at the borders between colours: each should cross a limb at its joint. A colour spilling "
            "onto a neighbour (a forearm colour on the trunk, a thigh colour on a hand) or a bone outside its limb is "
            f"what went wrong.</p>{_palette_html()}<div class='pictures'>{cells}</div>")
    for name, (section, title, caption, png) in figs.items():
        by_section[section].append(figure(name, title, caption, png))
    if gt:
        by_section["segmentation"].append(_per_part_table(gt))
    by_section["tracking"].insert(0, _tracking_table(run, report) + _events_table(run, report))
    by_section["rotations"].insert(0, f"<p><b>{html.escape(rot['headline'])}</b></p>")
    by_section["rotations"].append(_rotation_table(run, rot))

    seconds = time.perf_counter() - t0
    params = {"gt": None if gt_dir is None else str(Path(gt_dir).absolute()), "output": str(dest.absolute()),
              "pictures": pictures}
    current = {"parameters": params, "seconds": seconds, "summary": {"figures": len(figs), "pictures": len(pics)}}
    by_section["stages"].append(_stages_table(report, current))
    findings = "".join(f"<li>{html.escape(f)}</li>" for f in _findings(run, gt, report, rot))
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in _summary_rows(run, gt))
    by_section["findings"] += [f"<ul class='findings'>{findings}</ul>", f"<table>{rows}</table>"]
    nav = "".join(f'<a href="#{k}">{html.escape(v)}</a>' for k, v in SECTIONS.items() if by_section[k])
    body = "".join(f'<section id="{k}"><h2>{html.escape(SECTIONS[k])}</h2>{"".join(v)}</section>'
                   for k, v in by_section.items() if v)
    inp = _stages(report).get("track", _stages(report).get("run-preset", {})).get("input")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>meshlab_filters report: {html.escape(run.path.name)}</title>
<style>{_STYLE}</style></head>
<body><h1>Run report: {html.escape(run.path.parent.name + "/" + run.path.name)}</h1>
<p>Output folder <code>{html.escape(str(run.path))}</code>{f" (frames from <code>{html.escape(inp)}</code>)" if inp else ""};
{len(run.stems)} frames{f"; ground truth <code>{html.escape(str(gt_dir))}</code>" if gt_dir is not None else ""}.</p>
<nav>{nav}</nav>
{body}
</body></html>
"""
    path = dest / "index.html"
    atomic_write_text(path, page)
    if gt is not None:
        atomic_write_text(dest / "ground_truth.json", json.dumps(gt, indent=1, default=float) + "\n")
    seconds = time.perf_counter() - t0
    record_stage(run.path, "report", parameters=params, seconds=seconds, timings={"pictures": t_pics},
                 summary={"figures": len(figs), "pictures": len(pics), "rotation_headline": rot["headline"]},
                 outputs=[path])
    log.info("report written: %s (%d figures, %d pictures)", path, len(figs), len(pics))
    return path
