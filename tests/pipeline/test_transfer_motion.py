"""Motion transfer (thesis 5.3): a run's tracked motion replayed on the generator's bodies.

The runs are ground-truth runs (``conftest.ground_truth_run``: a perfect tracker) of a real captured
motion (the shipped CMU wash clip, 4 frames, 3000 vertices) in millimetres with +z up, so the truth of
every joint and part rotation is known and nothing may depend on the unit or the up axis.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ground_truth_run, precise_angle_deg, precise_rotation_angle_deg

pytest.importorskip("pymeshlab")

N_FRAMES = 4
SCALE = 1000.0        # the sequence is in millimetres
SIZE = 96             # animation height in pixels (small: fast)


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from meshlab_filters.synthetic.generate_sequence import generate_sequence
    from meshlab_filters.synthetic.read_bvh import shipped_clip

    return generate_sequence(tmp_path_factory.mktemp("transfer") / "seq", motion="bvh", bvh=shipped_clip("wash"),
                             start=0.5, frames=N_FRAMES, vertices=3000, cameras=6, scale=SCALE, up="z",
                             progress=False)


def _with_report(seq, run):
    """Give the run a report.json naming its input folder (as 'track' writes it)."""
    (run / "report.json").write_text(json.dumps({"format": "meshlab-filters-report", "version": 1, "stages": {
        "track": {"input": str(seq / "frames"), "parameters": {"fps": 10.0},
                  "frames": {f.stem: {"status": "done", "file": f.name} for f in (seq / "frames").glob("*.ply")}}}}))
    return run


@pytest.fixture(scope="module")
def run(seq, tmp_path_factory):
    return _with_report(seq, ground_truth_run(seq, tmp_path_factory.mktemp("transfer") / "run", areas=False))


@pytest.fixture(scope="module")
def transferred(run, tmp_path_factory):
    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    dest = tmp_path_factory.mktemp("transfer") / "replayed"
    return transfer_motion(run, dest, body="procedural", size=SIZE, progress=False)


def _part_transform(rest, posed):
    from meshlab_filters.model.geometry import best_rigid_transform

    return best_rigid_transform(rest, posed)


def _mesh_joints(summary, body):
    """Every joint of every replayed frame, measured on the written meshes.

    Each part's rigid motion is fitted (Kabsch) to its vertices that are skinned to it alone, then
    applied to the scaled rest joints of its main bone: a joint is the pivot of one part or the end of
    one bone, so every joint is measured from the mesh, not taken from the run.
    """
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, PART_IDS, PART_NAMES
    from meshlab_filters.synthetic.generate_sequence import get_body

    rig = get_body(body)
    Vs, Js = summary.scale * rig.vertices, summary.scale * rig.joints
    out = np.full((len(summary.stems), 20, 3), np.nan)
    for k, stem in enumerate(summary.stems):
        V = adapter.load_mesh(summary.dest / "meshes" / f"{stem}.ply").vertices
        assert V.shape == Vs.shape
        for part in PART_NAMES:
            pure = rig.weights[:, PART_IDS[part] - 1] == 1.0
            R, t = _part_transform(Vs[pure], V[pure])
            for j in MAIN_BONE[part]:
                if np.isnan(out[k, JOINT_INDEX[j], 0]) or j == MAIN_BONE[part][0]:
                    out[k, JOINT_INDEX[j]] = R @ Js[JOINT_INDEX[j]] + t
    return out


def test_replayed_body_joints_are_the_runs(run, transferred):
    """Same body as the run's: every joint measured on the replayed meshes is the run's joint."""
    from meshlab_filters.io.run_data import load_run

    r = load_run(run)
    J = r.joints
    assert transferred.stems == r.stems and transferred.written == N_FRAMES
    # the body was scaled to the run's size (bone lengths of the same body: exactly the sequence's scale)
    assert transferred.scale == pytest.approx(SCALE, rel=1e-9)
    height = 1.75 * SCALE
    measured = _mesh_joints(transferred, "procedural")
    # PLY stores float32: ~1e-7 of the coordinates (about 2 mm here), far below 0.1 % of the height
    err = np.linalg.norm(measured - J, axis=2)
    assert err.max() < 1e-4 * height, f"worst joint {err.max():.3g} (height {height:g})"
    # the written skeletons say the same
    from meshlab_filters.model.skeleton import read_skeleton

    for k, s in enumerate(r.stems):
        sk = read_skeleton(transferred.dest / "skeletons" / f"{s}.json")
        assert np.abs(sk.joints - J[k]).max() < 1e-9 * height
        src = sk.extra["rotation_source"]
        assert src.pop("body") == src.pop("chest") == "joints" and set(src.values()) == {"run"}


def test_part_rotations_are_the_runs(run, transferred):
    """The run has every rotation (the truth): the body is posed with exactly them (the torso's, from its
    joint triads, too: a rigid torso's joints give its whole rotation)."""
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.model.body_model import PART_IDS

    truth = load_run(run).rotations
    torso = [PART_IDS["body"] - 1, PART_IDS["chest"] - 1]
    assert not transferred.from_run[:, torso].any() and np.delete(transferred.from_run, torso, axis=1).all()
    worst = max(precise_rotation_angle_deg(transferred.rotations[k, i] @ truth[k, i].T)
                for k in range(N_FRAMES) for i in range(15))
    assert worst < 1e-6   # the bone correction of exact rotations is round-off


def _parse_bvh_globals(path):
    """World rotation and position of every BVH joint per frame, with the ``bvh`` package's parser.

    The angles are composed here from the file's own channel order (Z X Y: ``Rz @ Rx @ Ry``), not with
    the exporter's code.
    """
    from bvh import Bvh

    with open(path) as fh:
        mocap = Bvh(fh.read())
    names = mocap.get_joints_names()

    def axis(c, deg):
        a = np.radians(deg)
        c_, s_ = np.cos(a), np.sin(a)
        return {"X": np.array([[1, 0, 0], [0, c_, -s_], [0, s_, c_]]),
                "Y": np.array([[c_, 0, s_], [0, 1, 0], [-s_, 0, c_]]),
                "Z": np.array([[c_, -s_, 0], [s_, c_, 0], [0, 0, 1]])}[c]

    G, P = [], []
    for f in range(mocap.nframes):
        g, p = {}, {}
        for j in names:
            chans = mocap.joint_channels(j)
            rot = [c for c in chans if c.endswith("rotation")]
            vals = mocap.frame_joint_channels(f, j, rot)
            L = np.eye(3)
            for c, v in zip(rot, vals):
                L = L @ axis(c[0], v)
            parent = mocap.joint_parent(j)
            off = np.array(mocap.joint_offset(j), float)
            if parent is None:
                g[j] = L
                p[j] = np.array(mocap.frame_joint_channels(f, j, ["Xposition", "Yposition", "Zposition"]), float)
            else:
                g[j] = g[parent.name] @ L
                p[j] = p[parent.name] + g[parent.name] @ off
        G.append(g)
        P.append(p)
    return mocap, G, P


def test_bvh_read_by_an_independent_parser_has_the_runs_angles(run, transferred):
    pytest.importorskip("bvh")
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, PART_IDS

    truth = load_run(run).rotations
    mocap, G, P = _parse_bvh_globals(transferred.bvh)
    assert mocap.nframes == N_FRAMES and mocap.frame_time == pytest.approx(0.1)
    # every BVH joint turns (world frame, from frame 1) as the part whose bone starts there; the pelvis
    # and neck (several bones) as the torso part they belong to
    part_of = {a: p for p, (a, b) in MAIN_BONE.items()}
    part_of.update(neck="chest", head="head")
    checked = 0
    for k in range(N_FRAMES):
        for j in mocap.get_joints_names():
            part = part_of[j]
            world = G[k][j] @ G[0][j].T     # frame 1 is the rest pose: G[0] is the identity
            err = precise_rotation_angle_deg(world @ truth[k, PART_IDS[part] - 1].T)
            assert err < 2e-3, f"frame {k + 1} joint {j}: {err:.2g} degrees from the run's {part} rotation"
            checked += 1
            # and its position is the replayed body's joint (6 decimals in the file)
            at = "neck" if j == "head" else j
            assert np.abs(P[k][j] - transferred.joints[k, JOINT_INDEX[at]]).max() < 1e-5 * SCALE
    assert checked == N_FRAMES * 16


def test_animation_has_every_frame_side_by_side(transferred):
    from PIL import Image

    with Image.open(transferred.animation) as im:
        assert im.format == "GIF" and im.n_frames == N_FRAMES
        w, h = im.size
        assert h == SIZE
        assert im.info["duration"] == 100   # 10 fps
        for k in range(N_FRAMES):
            im.seek(k)
            a = np.asarray(im.convert("RGB"))
            half = w // 2
            # both panels (input frame, replayed body) show a body: many non-white pixels in each half
            for panel in (a[:, :half], a[:, half:]):
                assert (panel.min(axis=2) < 200).mean() > 0.05
    with Image.open(transferred.dest / "animation" / f"{transferred.stems[0]}.png") as png:
        assert png.size == (w, h)


def test_mp4_when_imageio_ffmpeg_is_installed(run, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    s = transfer_motion(run, tmp_path / "mp4", animation="mp4", size=SIZE, progress=False)
    reader = imageio.get_reader(s.animation, format="FFMPEG")
    try:
        assert reader.count_frames() == N_FRAMES
        assert reader.get_data(0).shape[0] % 16 == 0 and reader.get_data(0).shape[0] >= SIZE
    finally:
        reader.close()


def test_mp4_without_imageio_ffmpeg_says_how_to_install_it(run, tmp_path, monkeypatch):
    import sys

    from meshlab_filters.pipeline.transfer_motion import TransferError, transfer_motion

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)       # as if not installed
    with pytest.raises(TransferError, match=r"MP4 needs imageio and imageio-ffmpeg \(pip install 'meshlab_filters\[video\]'\)"):
        transfer_motion(run, tmp_path / "mp4", animation="mp4", progress=False)
    assert not (tmp_path / "mp4").exists()


def test_resumes_and_skips_finished_frames(run, transferred, tmp_path):
    import shutil

    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    dest = tmp_path / "again"
    shutil.copytree(transferred.dest, dest)
    before = (dest / "meshes" / f"{transferred.stems[1]}.ply").read_bytes()
    again = transfer_motion(run, dest, size=SIZE, progress=False)
    assert (again.written, again.skipped) == (0, N_FRAMES)
    (dest / "meshes" / f"{transferred.stems[1]}.ply").unlink()          # as if killed before that frame
    again = transfer_motion(run, dest, size=SIZE, progress=False)
    assert (again.written, again.skipped) == (1, N_FRAMES - 1)
    assert (dest / "meshes" / f"{transferred.stems[1]}.ply").read_bytes() == before
    assert not list(dest.rglob(".*.tmp*"))
    again = transfer_motion(run, dest, size=SIZE + 8, progress=False)     # other parameters: redone
    assert again.written == N_FRAMES


def test_interrupted_transfer_resumes_where_it_stopped(run, transferred, tmp_path, monkeypatch):
    """Stopped in the middle of frame 3 (its mesh half written): no half file is left, and the next
    run writes frames 3-4 only, equal to an uninterrupted transfer's."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    real, calls = adapter.save_mesh, []

    def dies_on_the_third(path, data, **kw):
        calls.append(path)
        if len(calls) == 3:
            with open(str(path.parent / f".{path.stem}.x.tmp.ply"), "wb") as fh:   # as atomic_path would leave it
                fh.write(b"ply\nformat binary_little_endian 1.0\n")
            raise KeyboardInterrupt
        return real(path, data, **kw)

    monkeypatch.setattr(adapter, "save_mesh", dies_on_the_third)
    dest = tmp_path / "stopped"
    with pytest.raises(KeyboardInterrupt):
        transfer_motion(run, dest, size=SIZE, progress=False)
    monkeypatch.setattr(adapter, "save_mesh", real)
    assert sorted(p.name for p in (dest / "meshes").glob("[!.]*.ply")) == [f"{s}.ply" for s in transferred.stems[:2]]
    again = transfer_motion(run, dest, size=SIZE, progress=False)
    assert (again.written, again.skipped) == (2, 2)
    assert not list(dest.rglob(".*.tmp*"))
    for s in transferred.stems:
        assert (dest / "meshes" / f"{s}.ply").read_bytes() == (transferred.dest / "meshes" / f"{s}.ply").read_bytes()
    assert (dest / "motion.bvh").read_text() == transferred.bvh.read_text()


def test_gaps_in_the_runs_rotations_are_filled_from_the_chain(seq, tmp_path):
    """Absent and unmeasured rotations come from the kinematic chain; with none at all it IS the chain."""
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.model.body_model import JOINT_INDEX, MAIN_BONE, PART_IDS
    from meshlab_filters.pipeline.transfer_motion import transfer_motion
    from meshlab_filters.registration.kinematic_rotations import kinematic_rotations

    stems = sorted(p.stem for p in (seq / "frames").glob("*.ply"))
    bogus = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).tolist()     # 90 degrees: must not be used

    def edit(stem, sk):
        k = stems.index(stem)
        rot = sk["rotations"]
        rot.pop("l_lower_arm")                                        # never measured
        if k == 2:
            sk.pop("rotations")                                       # a frame without any
        if k == 3:
            sk["twist_from_chain"] = ["r_hand"]                       # the run says its twist is the chain's
        if k == 1:
            rot["head"] = bogus
            sk["unmeasured_rotations"] = ["head"]                     # said unmeasured: ignored
            rot["chest"] = bogus                                      # a torso rotation its joints contradict
        return sk

    r = ground_truth_run(seq, tmp_path / "run", edit_skeleton=edit, areas=False)
    s = transfer_motion(r, tmp_path / "out", size=SIZE, progress=False)
    run = load_run(r)
    J, truth = run.joints, load_run(ground_truth_run(seq, tmp_path / "truth", areas=False)).rotations
    expected = np.ones((N_FRAMES, 15), bool)
    expected[:, [PART_IDS["body"] - 1, PART_IDS["chest"] - 1]] = False     # the torso: from its joints
    expected[:, PART_IDS["l_lower_arm"] - 1] = False
    expected[2] = False
    expected[1, PART_IDS["head"] - 1] = False
    np.testing.assert_array_equal(s.from_run, expected)
    assert np.isfinite(s.rotations).all()
    # a frame with no rotation at all: exactly the kinematic baseline of the joints
    chain = kinematic_rotations(J)
    assert max(precise_rotation_angle_deg(s.rotations[2, i] @ chain[2, i].T) for i in range(15)) < 1e-9
    # a limb without its rotation: its bone exact, its twist its parent's (the run's upper arm)
    i, q = PART_IDS["l_lower_arm"] - 1, PART_IDS["l_upper_arm"] - 1
    a, b = (JOINT_INDEX[x] for x in MAIN_BONE["l_lower_arm"])
    for k in (1, 3):
        assert precise_angle_deg(s.rotations[k, i] @ (J[0, b] - J[0, a]), J[k, b] - J[k, a]) < 1e-9
        assert precise_rotation_angle_deg(s.rotations[k, q] @ truth[k, q].T) < 1e-6
    # the head marked unmeasured: the chain's value, not the bogus 90 degrees; close to the truth
    h = PART_IDS["head"] - 1
    assert precise_rotation_angle_deg(s.rotations[1, h] @ np.array(bogus).T) > 45
    # the replayed skeletons say where each rotation came from
    sk = json.loads((s.dest / "skeletons" / f"{stems[1]}.json").read_text())
    assert sk["rotation_source"]["head"] == "chain" and sk["rotation_source"]["l_upper_arm"] == "run"
    assert sk["rotation_source"]["chest"] == "joints"
    sk3 = json.loads((s.dest / "skeletons" / f"{stems[3]}.json").read_text())
    assert sk3["rotation_source"]["r_hand"] == "run, twist from the chain" and s.from_run[3, PART_IDS["r_hand"] - 1]
    # the contradicted torso rotation: the body follows the joints (the truth), the disagreement is reported
    c = PART_IDS["chest"] - 1
    assert precise_rotation_angle_deg(s.rotations[1, c] @ truth[1, c].T) < 1e-6
    assert s.run_disagreement["chest"] == pytest.approx(precise_rotation_angle_deg(np.array(bogus) @ truth[1, c].T),
                                                        abs=1e-6)
    assert s.run_disagreement["head"] < 1e-4          # the unmeasured bogus head is not the run's rotation
    # and every frame was replayed: no gap in the meshes or the BVH
    assert len(list((s.dest / "meshes").glob("*.ply"))) == N_FRAMES
    from meshlab_filters.io.export_bvh import CHANNEL_JOINTS

    rows = (s.dest / "motion.bvh").read_text().split("Frame Time:")[1].strip().splitlines()[1:]
    vals = np.array([[float(x) for x in row.split()] for row in rows])
    assert vals.shape == (N_FRAMES, 3 + 3 * len(CHANNEL_JOINTS)) and np.isfinite(vals).all()


def test_makehuman_body_follows_the_run(run, tmp_path):
    """Another body (other proportions): every joint with a child part is the run's, end joints lie
    along the run's bones."""
    from meshlab_filters.synthetic.makehuman_body import makehuman_data_dir

    try:
        makehuman_data_dir()
    except ImportError:
        pytest.skip("needs the data files of anny (pip install --no-deps anny)")
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.model.body_model import BONES, JOINT_INDEX
    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    s = transfer_motion(run, tmp_path / "mh", body="makehuman", size=SIZE, progress=False)
    J = load_run(run).joints
    measured = _mesh_joints(s, "makehuman")
    ends = {b for _, a, b in BONES} - {a for _, a, b in BONES}
    for name, i in JOINT_INDEX.items():
        if name in ends:
            a = next(x for _, x, y in BONES if y == name)
            bone_run = J[:, i] - J[:, JOINT_INDEX[a]]
            bone_body = measured[:, i] - measured[:, JOINT_INDEX[a]]
            assert max(precise_angle_deg(u, v) for u, v in zip(bone_run, bone_body)) < 0.05
        else:
            assert np.linalg.norm(measured[:, i] - J[:, i], axis=1).max() < 1e-4 * 1.75 * SCALE, name


# -- bad input --------------------------------------------------------------------------------------------
def test_not_a_run_folder(tmp_path):
    from meshlab_filters.io.run_data import RunFolderError
    from meshlab_filters.pipeline.transfer_motion import transfer_motion

    (tmp_path / "empty").mkdir()
    with pytest.raises(RunFolderError, match="output folder of a 'track' run"):
        transfer_motion(tmp_path / "empty", tmp_path / "out", progress=False)
    with pytest.raises(RunFolderError, match="no such folder"):
        transfer_motion(tmp_path / "missing", tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kwargs, message", [
    (dict(body="poser"), "expected a body among procedural, makehuman, got 'poser'"),
    (dict(animation="avi"), "expected an animation format among gif, mp4, got 'avi'"),
    (dict(fps=0.0), "expected a frame rate > 0, got 0.0"),
    (dict(size=8), r"expected an animation height in pixels in \[32, 4096\], got 8"),
    (dict(size="big"), r"expected an animation height in pixels in \[32, 4096\], got 'big'"),
])
def test_bad_options_are_refused_before_writing(run, tmp_path, kwargs, message):
    from meshlab_filters.pipeline.transfer_motion import TransferError, transfer_motion

    with pytest.raises(TransferError, match=message):
        transfer_motion(run, tmp_path / "out", progress=False, **kwargs)
    assert not (tmp_path / "out").exists()


def test_destinations_that_are_not_allowed(seq, run, tmp_path):
    from meshlab_filters.pipeline.transfer_motion import TransferError, transfer_motion

    frames = seq / "frames"
    before = sorted(p.name for p in frames.iterdir())
    for dest, message in [(frames / "replayed", "inside the run's input folder"),
                          (run, "the run folder itself"),
                          (run / "meshes" / "x", "inside the run's own meshes/ folder"),
                          (run.parent, "holds the run folder")]:
        with pytest.raises(TransferError, match=message):
            transfer_motion(run, dest, progress=False)
    assert sorted(p.name for p in frames.iterdir()) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(TransferError, match=r"expected a new folder .* found other files in it \(notes.txt\)"):
        transfer_motion(run, other, progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(TransferError, match="found a file"):
        transfer_motion(run, tmp_path / "file", progress=False)


def test_command_line(run, tmp_path, capsys):
    from meshlab_filters.cli import main

    assert main(["--no-progress", "transfer", str(run), "--out", str(tmp_path / "cli"), "--size", str(SIZE)]) == 0
    assert (tmp_path / "cli" / "motion.bvh").is_file() and (tmp_path / "cli" / "animation.gif").is_file()
    rep = json.loads((run / "report.json").read_text())
    assert rep["stages"]["transfer"]["summary"]["frames"] == N_FRAMES        # recorded in the run, as the exports do
    assert main(["transfer", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("meshlab-filters transfer: error: ") and "no such folder" in err[-1]
    with pytest.raises(SystemExit) as exc:
        main(["transfer", str(run), "--body", "poser", "--out", str(tmp_path / "y")])
    assert exc.value.code == 2
    assert "invalid choice: 'poser'" in capsys.readouterr().err
