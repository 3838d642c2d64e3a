"""The report page shows what went wrong: sections, captions, a palette whose parts can be told apart,
pictures of the worst frames, a rotation headline that names the worst part and counts what was not measured."""
from __future__ import annotations

import base64
import html
import io
import json
import re

import numpy as np
import pytest

from meshlab_filters.model.body_model import PART_COLORS, PART_IDS, PART_NAMES, UNASSIGNED_COLOR
from meshlab_filters.io.run_folder import record_stage

from conftest import ground_truth_run

STEMS = [f"frame_{k:04d}" for k in range(1, 7)]
WRONG_ROTATION_FRAMES = STEMS[2:5]      # r_lower_arm registered 95° off
UNMEASURED_FRAMES = STEMS[3:6]          # l_hand not measured
MISLABELLED_FRAME = STEMS[4]            # 40% of r_upper_leg labelled body
NOT_CONVERGED_FRAME = STEMS[2]


def _rot_x(deg):
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


@pytest.fixture(scope="module")
def flawed_run(tmp_path_factory):
    """A 'run' made from a synthetic sequence's ground truth, with known defects put in."""
    from meshlab_filters.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("flawed")
    seq = generate_sequence(base / "seq", motion="arm_swing", frames=6, vertices=4000, cameras=8, seed=3, progress=False)
    run = base / "run"
    rng = np.random.default_rng(0)
    def edit_skeleton(s, sk):
        if s in WRONG_ROTATION_FRAMES:
            sk["rotations"]["r_lower_arm"] = (np.asarray(sk["rotations"]["r_lower_arm"]) @ _rot_x(95.0)).tolist()
        if s in UNMEASURED_FRAMES:
            del sk["rotations"]["l_hand"]
            sk["unmeasured_rotations"] = ["l_hand"]
        return sk

    def edit_labels(s, labels):
        if s == MISLABELLED_FRAME:
            leg = np.flatnonzero(labels == PART_IDS["r_upper_leg"])
            labels = labels.copy()
            labels[rng.choice(leg, int(0.4 * len(leg)), replace=False)] = PART_IDS["body"]
        return labels

    ground_truth_run(seq, run, edit_skeleton=edit_skeleton, edit_labels=edit_labels)
    frames = {s: {"status": "done", "file": f"{s}.ply", "seconds": 0.5, "realignments": 8 if s == NOT_CONVERGED_FRAME else 2,
                  "moves": [0.01, 0.005] if s != NOT_CONVERGED_FRAME else [0.02] * 8,
                  "converged": s != NOT_CONVERGED_FRAME, "fused_regions": [], "missing_parts": [],
                  "timings": {"load": 0.1, "preset": 0.0, "track": 0.35, "save": 0.05}} for s in STEMS}
    frames[STEMS[1]]["moves"] = [0.01, 0.001]
    (run / "report.json").write_text(json.dumps({
        "format": "meshlab-filters-report", "version": 1,
        "stages": {"track": {"frames": frames, "parameters": {"max_iterations": 8, "tolerance": 0.002},
                             "summary": {"frames": 6, "done": 6, "failed": 0}}}}))
    record_stage(run, "register", parameters={"window": 2}, seconds=2.5)
    record_stage(run, "export-bvh", parameters={"unit": None}, seconds=0.125)
    return seq, run


@pytest.fixture(scope="module")
def page(flawed_run):
    """Write the report once, keeping every matplotlib figure it made."""
    import meshlab_filters.io.write_report as wr

    seq, run = flawed_run
    figures = []
    original = wr._fig_png

    def keep(fig):
        fig.canvas.draw()
        figures.append(fig)
        return original(fig)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(wr, "_fig_png", keep)
        path = wr.write_report(run, gt_dir=seq / "gt")
    return path.read_text(), figures, path


def _figure(figures, title_start):
    for fig in figures:
        titles = [ax.get_title() for ax in fig.axes] + [fig._suptitle.get_text() if fig._suptitle else ""]
        if any(t.startswith(title_start) for t in titles):
            return fig
    raise AssertionError(f"no figure titled {title_start!r}")


def test_the_page_has_a_section_and_heading_for_each_question(page):
    from meshlab_filters.io.write_report import SECTIONS

    text, _, _ = page
    headings = re.findall(r"<h2>(.*?)</h2>", text)
    assert headings == list(SECTIONS.values())
    for key in SECTIONS:
        assert f'<section id="{key}">' in text and f'href="#{key}"' in text
    captions = re.findall(r"<figcaption><b>(.*?)</b>(.*?)</figcaption>", text)
    assert len(captions) == text.count("<figure")
    for title, caption in captions:  # every caption says what to look at, not only what is drawn
        assert len(caption.strip()) > 40, title


def test_the_fifteen_part_colours_are_told_apart():
    """CIEDE2000 between any two parts and the unassigned grey: >= 20 (the old palette had 14.1 and 15.0)."""
    from skimage.color import deltaE_ciede2000, rgb2lab

    rgb = np.array(PART_COLORS + (UNASSIGNED_COLOR,), float) / 255.0
    assert len(set(PART_COLORS)) == 15
    lab = rgb2lab(rgb.reshape(1, -1, 3)).reshape(-1, 3)
    d = deltaE_ciede2000(lab[:, None, :], lab[None, :, :])
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    names = PART_NAMES + ("unassigned",)
    assert d.min() >= 20.0, f"{names[i]} and {names[j]}: CIEDE2000 {d.min():.1f}"


def test_the_rotation_headline_names_the_worst_part_and_counts_what_was_not_measured(flawed_run, page):
    from meshlab_filters.io.write_report import compare_with_ground_truth, load_run, summarise_rotations

    seq, run_dir = flawed_run
    run = load_run(run_dir)
    rot = summarise_rotations(run, compare_with_ground_truth(run, seq / "gt"))
    assert rot["worst_part"] == "r_lower_arm"
    assert rot["worst_error"] == pytest.approx(95.0, abs=0.5)
    assert rot["over_threshold"] == {"r_lower_arm": WRONG_ROTATION_FRAMES}
    assert rot["unmeasured"] == {"l_hand": UNMEASURED_FRAMES}
    assert rot["unmeasured_part_frames"] == 3 and rot["frames_with_unmeasured"] == UNMEASURED_FRAMES
    head = rot["headline"]
    assert "worst part r_lower_arm" in head and "median" in head
    assert "over 30° in 3 frames (frame_0003–frame_0005)" in head
    assert "not measured: 3 part-frames, in 3 of 6 frames (l_hand in 3)" in head
    text, _, _ = page
    findings = text[text.index('<section id="findings">'):text.index('<section id="segmentation">')]
    assert html.escape(head) in findings
    assert "mean over parts and frames" not in text  # the average that hid the wrong arm


def test_without_ground_truth_the_headline_still_counts_unmeasured_rotations(flawed_run):
    from meshlab_filters.io.write_report import load_run, summarise_rotations

    _, run_dir = flawed_run
    head = summarise_rotations(load_run(run_dir))["headline"]
    assert head.startswith("part rotations: 87 of 90 part-frames measured")
    assert "l_hand in 3" in head


def test_the_worst_frames_are_pictured_front_and_side_in_the_page(flawed_run, page):
    from PIL import Image

    from meshlab_filters.io.write_report import compare_with_ground_truth, load_run, worst_frames

    seq, run_dir = flawed_run
    text, _, path = page
    run = load_run(run_dir)
    picked = worst_frames(run, compare_with_ground_truth(run, seq / "gt"))
    assert picked[0] == STEMS[0] and MISLABELLED_FRAME in picked and len(picked) == 4
    for s in picked:
        m = re.search(rf'<figure id="segmentation_{s}"><img alt="[^"]*" src="data:image/png;base64,([^"]+)"', text)
        assert m, s
        png = base64.b64decode(m.group(1))
        assert png == (path.parent / f"segmentation_{s}.png").read_bytes()
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        assert img.shape[0] > 300 and img.shape[1] > 2 * img.shape[0] // 2
        # the wrongly labelled vertices (black on grey) are drawn in the worst frame: 40% of a thigh
        if s == MISLABELLED_FRAME:
            grey = (np.abs(img - img.mean(axis=2, keepdims=True)).max(axis=2) < 6)
            assert ((img.max(axis=2) < 60) & grey).sum() > 500
    caption = re.search(rf'<figure id="segmentation_{MISLABELLED_FRAME}">.*?<figcaption>(.*?)</figcaption>', text).group(1)
    assert "worst part r_upper_leg" in caption
    # a colour legend for the pictures, one chip per part
    assert all(f"</span>{p}</span>" in text for p in PART_NAMES)


def test_without_ground_truth_the_frames_that_did_not_converge_are_pictured(flawed_run):
    from meshlab_filters.io.write_report import load_run, worst_frames

    _, run_dir = flawed_run
    assert worst_frames(load_run(run_dir)) == [STEMS[0], NOT_CONVERGED_FRAME]


def test_frames_that_did_not_converge_are_named_at_the_top(page):
    text, _, _ = page
    findings = text[text.index('<section id="findings">'):text.index('<section id="segmentation">')]
    assert "tracking did not converge in 1 of 6 frames" in findings and NOT_CONVERGED_FRAME in findings


def test_legends_are_outside_the_axes(page):
    _, figures, _ = page
    with_legend = 0
    for fig in figures:
        axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
        legends = [ax.get_legend() for ax in axes if ax.get_legend() is not None] + list(fig.legends)
        for leg in legends:
            box = leg.get_window_extent()
            for ax in axes:
                assert not box.overlaps(ax.get_window_extent()), (fig._suptitle, ax.get_title())
            with_legend += 1
    assert with_legend >= 7


def test_rotation_curves_mark_the_frames_not_measured(page):
    _, figures, _ = page
    fig = _figure(figures, "Rotation of each part")
    ax = next(a for a in fig.axes if a.get_title().startswith("l_hand"))
    assert "3 not measured" in ax.get_title()
    idx = [STEMS.index(s) for s in UNMEASURED_FRAMES]
    crosses = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert len(crosses) == 1 and list(crosses[0].get_xdata()) == idx
    measured = next(ln for ln in ax.get_lines() if ln.get_label() == "measured")
    y = np.asarray(measured.get_ydata(), float)
    assert np.isnan(y[idx]).all() and np.isfinite(np.delete(y, idx)).all()
    spans = sorted((p.get_x(), p.get_x() + p.get_width()) for p in ax.patches)  # shaded frames not measured
    assert spans == [(idx[0] - 0.5, idx[-1] + 0.5)]
    wrong = next(a for a in fig.axes if a.get_title().startswith("r_lower_arm"))
    assert "3 >30° off" in wrong.get_title()


def test_the_time_figure_shows_every_stage(flawed_run, page):
    from meshlab_filters.io.write_report import stage_seconds

    _, run_dir = flawed_run
    _, figures, _ = page
    fig = _figure(figures, "Time per stage")
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert labels == ["track", "register", "export-bvh", "report (this page, so far)"]
    widths = [p.get_width() for p in fig.axes[0].patches]
    assert widths[:3] == pytest.approx([3.0, 2.5, 0.125])
    # the report recorded itself: the next page shows it among the stages
    rep = json.loads((run_dir / "report.json").read_text())
    assert list(stage_seconds(rep)) == ["track", "register", "export-bvh", "report"]
    assert rep["stages"]["report"]["seconds"] > 0 and rep["stages"]["report"]["outputs"] == ["report/index.html"]
