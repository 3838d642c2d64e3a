"""Results people can use: BVH (checked with an independent parser), MeshLab projects, previews, report."""
from __future__ import annotations

import json

import numpy as np
import pytest

from meshlab_filters.cli.main import main
from meshlab_filters.io.run_folder import natural_key
from meshlab_filters.model.skeleton import read_skeleton

from conftest import ground_truth_run


@pytest.fixture(scope="module")
def gt_run(tmp_path_factory):
    """A synthetic sequence, and a 'run' folder made from its ground truth (a perfect tracker)."""
    from meshlab_filters.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("gt_run")
    seq = generate_sequence(base / "seq", motion="arm_swing", frames=6, vertices=4000, cameras=8, seed=3, progress=False)
    return seq, ground_truth_run(seq, base / "run")


def _bvh_fk(mocap, frame):
    """Forward kinematics from what the independent `bvh` parser read (ZXY Euler, degrees)."""
    from scipy.spatial.transform import Rotation

    pos, rot = {}, {}

    def visit(node, parent):
        name = node.name
        off = np.array([float(x) for x in next(n for n in node.children if n.value and n.value[0] == "OFFSET").value[1:]])
        chans = mocap.joint_channels(name)
        vals = mocap.frame_joint_channels(frame, name, chans)
        R = np.eye(3)
        t = np.zeros(3)
        for c, v in zip(chans, vals):
            if c.endswith("position"):
                t["XYZ".index(c[0])] = v
        angles = [v for c, v in zip(chans, vals) if c.endswith("rotation")]
        order = "".join(c[0] for c in chans if c.endswith("rotation"))
        R = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        if parent is None:
            pos[name], rot[name] = t + off, R
        else:
            pos[name] = pos[parent] + rot[parent] @ off
            rot[name] = rot[parent] @ R
        ends = []
        for child in node.filter("JOINT"):
            visit(child, name)
        for child in node.filter("End"):
            eo = np.array([float(x) for x in child["OFFSET"]])
            ends.append(pos[name] + rot[name] @ eo)
        pos[name + "/ends"] = ends

    visit(next(mocap.root.filter("ROOT")), None)
    return pos


def test_bvh_parsed_by_an_independent_library_matches_the_tracked_joints(gt_run, tmp_path):
    bvh = pytest.importorskip("bvh")
    seq, run = gt_run
    out = tmp_path / "motion.bvh"
    assert main(["export-bvh", str(run), "--out", str(out), "--fps", "10"]) == 0
    mocap = bvh.Bvh(out.read_text())
    skels = [read_skeleton(p) for p in sorted((run / "skeletons").glob("*.json"), key=lambda p: natural_key(p.name))]
    assert mocap.nframes == len(skels) and mocap.frame_time == pytest.approx(0.1)
    # the 15 joints with children, and "head" (at the neck) so that the head top's End Site closes a joint of its own
    assert set(mocap.get_joints_names()) == {"pelvis", "chest", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder",
                                             "r_elbow", "r_wrist", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"}
    height = skels[0].height()
    worst = 0.0
    for i, sk in enumerate(skels):
        pos = _bvh_fk(mocap, i)
        for j in mocap.get_joints_names():
            worst = max(worst, np.linalg.norm(pos[j] - sk[{"head": "neck"}.get(j, j)]) / height)  # "head" sits at the neck
        # end sites: the hand tips, toes and head top
        ends = np.array([e for j in mocap.get_joints_names() for e in pos[j + "/ends"]])
        for name in ("head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe"):
            worst = max(worst, np.min(np.linalg.norm(ends - sk[name], axis=1)) / height)
    assert worst <= 0.01, f"BVH forward kinematics off by {worst:.2%} of body height"


def test_meshlab_projects_open_with_mesh_and_skeleton_layers(gt_run):
    import pymeshlab

    seq, run = gt_run
    assert main(["export-mlp", str(run), "--range", "2-4"]) == 0
    stems = sorted((p.stem for p in (run / "meshes").glob("*.ply")), key=natural_key)
    for s in stems:
        ms = pymeshlab.MeshSet()
        ms.load_project(str(run / "projects" / f"{s}.mlp"))
        assert ms.mesh_number() == 2
        ms.set_current_mesh(1)
        skel = ms.current_mesh()
        assert skel.vertex_number() == 20 and skel.edge_number() == 19
        np.testing.assert_allclose(skel.vertex_matrix(), read_skeleton(run / "skeletons" / f"{s}.json").joints)
    ms = pymeshlab.MeshSet()
    ms.load_project(str(run / "projects" / "frames_2-4.mlp"))
    assert ms.mesh_number() == 6
    with pytest.raises(Exception):
        from meshlab_filters.io.export_meshlab_project import write_projects
        write_projects(run, frame_range=(3, 99))


def test_previews_show_the_parts_front_and_side(gt_run):
    from PIL import Image

    from meshlab_filters.model.body_model import part_color_table

    seq, run = gt_run
    assert main(["export-mlp", str(run), "--previews"]) == 0
    pngs = sorted((run / "previews").glob("*.png"))
    assert len(pngs) == 6
    img = np.asarray(Image.open(pngs[0]).convert("RGB")).reshape(-1, 3).astype(int)
    # most part colours appear (shaded, so compare hue by nearest table colour among non-white pixels)
    table = part_color_table()[1:].astype(int)
    fg = img[(img < 245).any(1) & ((img.max(1) - img.min(1)) > 40)]
    near = np.argmin(((fg[:, None, :] / (fg.max(1, keepdims=True)[:, None] + 1) - table[None] / table.max(1, keepdims=True)[None]) ** 2).sum(-1), axis=1)
    assert len(np.unique(near)) >= 10


def test_report_with_ground_truth(gt_run):
    seq, run = gt_run
    assert main(["report", str(run), "--gt", str(seq / "gt")]) == 0
    page = (run / "report" / "index.html").read_text()
    for fig in ("area_ratios", "head_area", "joint_trajectories", "rotations", "gt_label_accuracy", "gt_joint_error", "gt_rotation_error"):
        assert f'id="{fig}"' in page and (run / "report" / f"{fig}.png").stat().st_size > 1000
    assert "data:image/png;base64," in page and "src=\"http" not in page  # self-contained
    gt = json.loads((run / "report" / "ground_truth.json").read_text())
    # the 'run' is the ground truth itself: perfect scores are the only right answer
    assert all(a["overall"] == 1.0 for a in gt["accuracy"].values())
    assert all(e["max"] == 0.0 for e in gt["joint_error"].values())
    assert max(v for d in gt["rotation_error"].values() for v in d.values()) < 1e-3


def test_report_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "is this the output folder of a 'track' run?" in capsys.readouterr().err


def _chromium():
    import shutil as _sh

    return _sh.which("chromium") or _sh.which("chromium-browser")


def test_report_page_loads_in_a_real_headless_browser_and_shows_every_figure(gt_run, tmp_path):
    """Chromium (Debian's package) opens the report: no errors, every figure decoded and drawn."""
    browser_path = _chromium()
    if browser_path is None:
        pytest.skip("Chromium is not installed (Debian package 'chromium'; .ci/run installs it)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (test extra) is not installed")
    seq, run = gt_run
    out = tmp_path / "report"
    assert main(["report", str(run), "--gt", str(seq / "gt"), "--output", str(out)]) == 0
    errors = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=browser_path, args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run", "--disable-quic"])
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("requestfailed", lambda r: errors.append(f"request failed: {r.url}"))
            page.goto((out / "index.html").as_uri())
            page.wait_for_load_state("load")
            images = page.evaluate("Array.from(document.images).map(i => ({alt: i.alt, ok: i.complete && i.naturalWidth > 0,"
                                   " w: i.getBoundingClientRect().width}))")
            page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        finally:
            browser.close()
    assert not errors, errors
    # every figure and segmentation picture written beside the page is shown in it
    assert len(images) == len(list(out.glob("*.png"))) >= 7
    assert all(i["ok"] and i["w"] > 100 for i in images), images


def test_recovery_records_become_sentences():
    """Each kind of correction the tracker records per frame is said in words, with the frames listed."""
    from meshlab_filters.io.write_report import recovery_sentence, tracking_events_sentences

    rec = {"limbs": ["r_arm"], "inside": {"l_arm": 0.052, "r_leg": 0.031}, "tips_inside": ["l_toe"]}
    text = recovery_sentence(rec)
    assert "r_arm found again from the surface" in text
    assert "l_arm, r_leg placed back inside the body (out by 5 %, 3 % of the height)" in text
    assert "l_toe pulled back onto the surface" in text
    assert recovery_sentence({}) == ""
    frames = {f"frame_{k:04d}": {"status": "done", "recovery": rec if k in (3, 4, 7) else {}} for k in range(1, 9)}
    report = {"stages": {"track": {"frames": frames}}}
    said = " ".join(tracking_events_sentences(report))
    assert "limbs that left the body placed back inside in 3 frames of 8: frame_0003–frame_0004, frame_0007" in said, said
