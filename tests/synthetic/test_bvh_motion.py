"""Real motion capture (BVH) driving the synthetic generator (issue 16).

The clips are the two short CMU clips shipped in the package (a fresh clone
has no ``../shared``). The independent computations use the PyPI ``bvh``
package as the parser and a few lines of forward kinematics written here;
the 3dsMax-style and Daz/Poser-style files are derived from the shipped
MotionBuilder-style clip in the test (joints renamed, helper joints removed,
the rest pose changed to the T-pose, other rotation orders, other units),
the way those conversions differ.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES, PART_IDS, PART_NAMES
from meshlab_filters.errors import InvalidMotionError, MeshlabFiltersError
from meshlab_filters.synthetic import generate_frame, get_body, up_rotation
from meshlab_filters.synthetic.pose_and_skin import forward_kinematics, pose_joints, skin_vertices
from meshlab_filters.synthetic.read_bvh import parse_bvh, read_bvh, shipped_clip
from meshlab_filters.synthetic.retarget_bvh import (bvh_window, clip_duration, has_rest_frame, resolve_mapping,
                                                    retarget_window)

bvh = pytest.importorskip("bvh")
LOW = 2500   # target vertices: the properties tested here do not depend on the resolution


def _has_makehuman() -> bool:
    try:
        from meshlab_filters.synthetic.makehuman_body import makehuman_data_dir

        makehuman_data_dir()
        return True
    except ImportError:
        return False


BODIES = ["procedural"] + (["makehuman"] if _has_makehuman() else [])


# --- independent reading: the `bvh` package + our own few lines of forward kinematics ---------------
class Independent:
    """World rotations/positions of every joint and End Site of a BVH text, frame by frame."""

    def __init__(self, text: str):
        self.m = bvh.Bvh(text)
        self.names = self.m.get_joints_names()
        self.parent = {n: (self.m.joint_parent(n).name if self.m.joint_parent(n) else None) for n in self.names}
        self.offset = {n: np.array(self.m.joint_offset(n), float) for n in self.names}
        self.channels = {n: self.m.joint_channels(n) for n in self.names}
        self.ends = {}
        for n in self.names:
            for child in self.m.get_joint(n).filter("End"):
                self.ends[n] = np.array([float(x) for x in child["OFFSET"]])
        self.frame_time = self.m.frame_time

    def fk(self, frame: int):
        vals = [float(v) for v in self.m.frames[frame]]
        W, X, k = {}, {}, 0
        for n in self.names:                       # file order: parents first
            ch = self.channels[n]
            v = dict(zip(ch, vals[k:k + len(ch)]))
            k += len(ch)
            rot = [c for c in ch if c.endswith("rotation")]
            R = Rotation.from_euler("".join(c[0] for c in rot), [v[c] for c in rot], degrees=True).as_matrix()
            t = self.offset[n].copy()
            for i, a in enumerate("XYZ"):
                if a + "position" in v:
                    t[i] = v[a + "position"]
            p = self.parent[n]
            W[n] = R if p is None else W[p] @ R
            X[n] = t if p is None else X[p] + W[p] @ t
        for n, e in self.ends.items():
            X[n + "/end"] = X[n] + W[n] @ e
        return W, X


def _angle(a, b, c) -> float:
    """Bend at ``b`` (0 = straight) in degrees, by atan2 (accurate near 0, unlike arccos)."""
    u, v = np.asarray(b) - a, np.asarray(c) - b
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


ANGLES = {  # contract joints (a, b, c) -> clip joints (MotionBuilder-style), angle at b
    "l_knee": (("l_hip", "l_knee", "l_ankle"), ("LeftUpLeg", "LeftLeg", "LeftFoot")),
    "r_knee": (("r_hip", "r_knee", "r_ankle"), ("RightUpLeg", "RightLeg", "RightFoot")),
    "l_elbow": (("l_shoulder", "l_elbow", "l_wrist"), ("LeftArm", "LeftForeArm", "LeftHand")),
    "r_elbow": (("r_shoulder", "r_elbow", "r_wrist"), ("RightArm", "RightForeArm", "RightHand")),
}


# --- the reader ------------------------------------------------------------------------------------
@pytest.mark.parametrize("clip", ["walk", "wash"])
def test_reader_agrees_with_the_independent_parser(clip):
    text = shipped_clip(clip).read_text()
    ours, ind = parse_bvh(text), Independent(text)
    assert ours.names == ind.names and ours.n_frames == ind.m.nframes == len(ind.m.frames)
    assert ours.frame_time == pytest.approx(ind.frame_time)
    for j in ours.joints:
        np.testing.assert_array_equal(j.offset, ind.offset[j.name])
        assert list(j.channels) == ind.channels[j.name]
    np.testing.assert_array_equal(ours.motion, np.array(ind.m.frames, float))
    frames = [0, 1, ours.n_frames - 1]
    W, X = ours.forward_kinematics(*ours.local_transforms(frames))
    for f, frame in enumerate(frames):
        Wi, Xi = ind.fk(frame)
        for k, n in enumerate(ours.names):
            np.testing.assert_allclose(X[f, k], Xi[n], atol=1e-9)
            np.testing.assert_allclose(W[f, k], Wi[n], atol=1e-12)


def test_shipped_clips_start_with_the_conversions_t_pose():
    for clip in ("walk", "wash"):
        c = read_bvh(shipped_clip(clip))
        assert has_rest_frame(c) and len(c.sha256) == 64
        duration, first = clip_duration(c)
        assert first == 1 and duration == pytest.approx((c.n_frames - 2) * c.frame_time)
        assert resolve_mapping(c).convention == "motionbuilder"


# --- ground truth follows the clip -----------------------------------------------------------------
@pytest.mark.parametrize("body", BODIES)
def test_knee_and_elbow_angles_of_the_ground_truth_follow_the_clip(body, tmp_path):
    """<= 2 deg between the written ground-truth skeletons and the clip, on clip frames and between them."""
    pytest.importorskip("pymeshlab")
    from meshlab_filters.cli.main import main
    from meshlab_filters.model.skeleton import read_skeleton

    path = shipped_clip("wash")
    start, fps, n = 0.25, 12.0, 6          # 30 fps clip: times fall on frames and half-way between them
    out = tmp_path / "seq"
    assert main(["synth", "--motion", "bvh", "--bvh", str(path), "--start", str(start), "--fps", str(fps),
                 "--frames", str(n), "--body", body, "--vertices", str(LOW), "--cameras", "6", "--out", str(out),
                 "--no-progress"]) == 0
    ind = Independent(path.read_text())
    worst, moved = 0.0, {k: [] for k in ANGLES}
    for k in range(1, n + 1):
        sk = read_skeleton(out / "gt" / "skeletons" / f"frame_{k:04d}.json")
        x = 1 + (start + (k - 1) / fps) / ind.frame_time   # frame 0 of the file is the T-pose
        i0 = int(np.floor(x + 1e-6))
        u = x - i0 if x - i0 > 1e-6 else 0.0
        for name, (ours, theirs) in ANGLES.items():
            clip_angle = [_angle(*(ind.fk(i)[1][j] for j in theirs)) for i in (i0, i0 + 1)]
            expected = (1 - u) * clip_angle[0] + u * clip_angle[1]
            got = _angle(*(sk[j] for j in ours))
            worst = max(worst, abs(got - expected))
            moved[name].append(got)
    assert worst <= 2.0, f"ground-truth joint angle off the clip's by {worst:.2f} deg"
    assert max(np.ptp(v) for v in moved.values()) > 10     # the clip does bend them
    meta = json.loads((out / "gt" / "meta.json").read_text())
    assert meta["bvh"]["mapping"]["convention"] == "motionbuilder"


# --- three conventions -----------------------------------------------------------------------------
def _rodrigues(a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def _derive(text: str, spec: list, *, scale: float = 1.0, drop_first: bool = False, flat=()) -> str:
    """A BVH with another hierarchy and rest pose showing the same motion.

    ``spec`` rows: (name, parent, position source, rotation source, rotation order, End Site source).
    A source is a clip joint, ``NAME/end``, ``("mid", a, b)`` or, for rotations, ``("aim", joint, at)``.
    The new rest pose is the clip's frame 0 (the T-pose: legs straight down), except for the joints in
    ``flat`` (feet and toes), which keep the clip's rest orientation (feet flat; the T-pose rolls them).
    """
    ind = Independent(text)
    fks = [ind.fk(f) for f in range(ind.m.nframes)]

    def pos(src, f):
        if isinstance(src, tuple):
            return 0.5 * (fks[f][1][src[1]] + fks[f][1][src[2]])
        return fks[f][1][src]

    def world(src, f):
        if isinstance(src, tuple):          # the joint's rotation, turned to aim exactly at another point
            base = fks[f][0][src[1]] @ fks[0][0][src[1]].T
            v0 = pos(src[2], 0) - pos(src[1], 0)
            return _rodrigues(base @ v0, pos(src[2], f) - pos(src[1], f)) @ fks[f][0][src[1]]
        return fks[f][0][src]

    rest = {r[0]: (np.eye(3) if r[0] in flat else world(r[3], 0)) for r in spec}
    row_of = {r[0]: r for r in spec}

    def wrot(src, f, name):                 # world rotation relative to the new rest pose
        return world(src, f) @ rest[name].T

    def offset(name, parent, point):        # the point in the parent's new rest frame
        return rest[parent] @ world(row_of[parent][3], 0).T @ (pos(point, 0) - pos(row_of[parent][2], 0))

    par = {r[0]: r[1] for r in spec}
    lines = ["HIERARCHY"]

    def block(name, depth):
        row = next(r for r in spec if r[0] == name)
        ind_ = "  " * depth
        off = offset(name, row[1], row[2]) if row[1] else pos(row[2], 0)
        chans = ([f"{a}position" for a in "XYZ"] if row[1] is None else []) + [f"{a}rotation" for a in row[4]]
        lines.extend([f"{ind_}{'ROOT' if row[1] is None else 'JOINT'} {name}", f"{ind_}{{",
                      f"{ind_}  OFFSET {' '.join(f'{v:.10g}' for v in off * scale)}",
                      f"{ind_}  CHANNELS {len(chans)} {' '.join(chans)}"])
        for r in spec:
            if r[1] == name:
                block(r[0], depth + 1)
        if row[5] is not None:
            e = offset(name, name, row[5])
            lines.extend([f"{ind_}  End Site", f"{ind_}  {{", f"{ind_}    OFFSET {' '.join(f'{v:.10g}' for v in e * scale)}",
                          f"{ind_}  }}"])
        lines.append(f"{ind_}}}")

    block(spec[0][0], 0)
    order = [r[0] for r in spec]                # spec rows are listed parents first, in file order
    frames = range(1 if drop_first else 0, ind.m.nframes)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {ind.m.frame_time}"]
    for f in frames:
        vals = []
        for name in order:
            row = next(r for r in spec if r[0] == name)
            W = wrot(row[3], f, name)
            L = W if par[name] is None else wrot(row_of[par[name]][3], f, par[name]).T @ W
            if par[name] is None:
                vals += list(pos(row[2], f) * scale)
            vals += list(Rotation.from_matrix(L).as_euler(row[4], degrees=True))
        lines.append(" ".join(f"{v:.10g}" for v in vals))
    return "\n".join(lines) + "\n"


def _depth_first(rows):
    out = []

    def visit(name):
        out.append(next(r for r in rows if r[0] == name))
        for r in rows:
            if r[1] == name:
                visit(r[0])
    visit(rows[0][0])
    return out


def _spec_3dsmax(names):
    ren = {"LeftUpLeg": "LeftHip", "LeftLeg": "LeftKnee", "LeftFoot": "LeftAnkle", "LeftToeBase": "LeftToe",
           "LowerBack": "lowerback", "Spine": "Chest", "Spine1": "Chest2", "Neck": "lowerneck", "Neck1": "Neck",
           "LeftShoulder": "LeftCollar", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftElbow", "LeftHand": "LeftWrist"}
    ren.update({k.replace("Left", "Right"): v.replace("Left", "Right") for k, v in ren.items() if "Left" in k})
    ind = Independent(names)
    rows = []
    for n in ind.names:
        end = n + "/end" if n in ind.ends else None
        rows.append((ren.get(n, n), ren.get(ind.parent[n], ind.parent[n]) if ind.parent[n] else None, n, n, "YXZ", end))
    return rows


def _spec_daz():
    rows = [("hip", None, "Hips", "Hips", "ZYX", None), ("abdomen", "hip", "LowerBack", "LowerBack", "ZXY", None),
            ("chest", "abdomen", "Spine", "Spine", "ZXY", None),
            ("neck", "chest", "Neck", ("aim", "Neck", "Head"), "ZXY", None),
            ("head", "neck", "Head", "Head", "ZXY", "Head/end")]
    for s, S in (("l", "Left"), ("r", "Right")):
        H = "L" if s == "l" else "R"
        rows += [(f"{s}Collar", "chest", f"{S}Shoulder", f"{S}Shoulder", "YZX", None),
                 (f"{s}Shldr", f"{s}Collar", f"{S}Arm", f"{S}Arm", "ZYX", None),
                 (f"{s}ForeArm", f"{s}Shldr", f"{S}ForeArm", f"{S}ForeArm", "YZX", None),
                 (f"{s}Hand", f"{s}ForeArm", f"{S}Hand", f"{S}Hand", "ZYX", f"{S}HandIndex1"),
                 (f"{s}Buttock", "hip", ("mid", "Hips", f"{S}UpLeg"), f"{H}HipJoint", "ZXY", None),
                 (f"{s}Thigh", f"{s}Buttock", f"{S}UpLeg", f"{S}UpLeg", "ZXY", None),
                 (f"{s}Shin", f"{s}Thigh", f"{S}Leg", f"{S}Leg", "ZXY", None),
                 (f"{s}Foot", f"{s}Shin", f"{S}Foot", f"{S}Foot", "ZYX", f"{S}ToeBase")]
    return _depth_first(rows)


@pytest.fixture(scope="module")
def derived(tmp_path_factory):
    """The shipped walk in the three conventions: (path, convention) each."""
    src = shipped_clip("walk")
    text = src.read_text()
    d = tmp_path_factory.mktemp("conventions")
    (d / "max.bvh").write_text(_derive(text, _spec_3dsmax(text), drop_first=True,
                                       flat=("LeftAnkle", "RightAnkle", "LeftToe", "RightToe")))
    (d / "daz.bvh").write_text(_derive(text, _spec_daz(), scale=2.54, flat=("lFoot", "rFoot")))
    return {"motionbuilder": src, "3dsmax": d / "max.bvh", "daz": d / "daz.bvh"}


def test_derived_files_show_the_clips_motion(derived):
    """Check of the test's own derivation: the derived files move the corresponding points as the clip does."""
    mb = Independent(derived["motionbuilder"].read_text())
    mx = Independent(derived["3dsmax"].read_text())
    dz = Independent(derived["daz"].read_text())
    assert {"LeftHip", "Chest2", "lowerneck", "LeftCollar"} <= set(mx.names) and "LeftUpLeg" not in mx.names
    assert {"hip", "abdomen", "lButtock", "lShldr"} <= set(dz.names) and len(dz.names) < len(mb.names)
    for f in (1, 30, 70):
        Xm = mb.fk(f)[1]
        Xx = mx.fk(f - 1)[1]                  # the 3dsMax-style file has no T-pose frame
        Xd = dz.fk(f)[1]
        np.testing.assert_allclose(Xx["LeftKnee"], Xm["LeftLeg"], atol=1e-6)
        np.testing.assert_allclose(Xd["lShin"], Xm["LeftLeg"] * 2.54, atol=1e-6)
        # one neck segment for the clip's two (Neck, Neck1), whose end-to-end length varies: the head is
        # placed to within that stretch (about 1 mm)
        np.testing.assert_allclose(Xd["head/end"], Xm["Head/end"] * 2.54, atol=0.03 * 2.54)
        np.testing.assert_allclose(Xd["neck"], Xm["Neck"] * 2.54, atol=1e-6)
        Wm = mb.fk(f)[0]
        X0, W0 = mb.fk(0)[1], mb.fk(0)[0]   # fingers held at rest: the hand tip moves rigidly with the hand
        tip = Xm["RightHand"] + Wm["RightHand"] @ W0["RightHand"].T @ (X0["RightHandIndex1"] - X0["RightHand"])
        np.testing.assert_allclose(Xd["rHand/end"], tip * 2.54, atol=1e-5)
    # the rest pose changed: legs straight down in the derived files (20 deg apart in the clip's)
    leg = lambda ind, hip, knee: ind.offset[knee] / np.linalg.norm(ind.offset[knee])  # noqa: E731
    assert abs(leg(dz, "lThigh", "lShin")[0]) < 0.05 and abs(leg(mb, "LeftUpLeg", "LeftLeg")[0]) > 0.3


@pytest.mark.parametrize("body", BODIES)
def test_the_three_conventions_give_the_same_ground_truth(derived, body):
    rig = get_body(body)
    out = {}
    for conv, path in derived.items():
        clip = read_bvh(path)
        mapping = resolve_mapping(clip)
        assert mapping.convention == conv
        win = retarget_window(clip, mapping, rig, start=0.2, fps=10.0, frames=15)
        RT = [forward_kinematics(rig.joints, p) for p in win.poses]
        out[conv] = (np.array([pose_joints(rig.joints, *rt) for rt in RT]),
                     np.array([rt[0] @ RT[0][0].transpose(0, 2, 1) for rt in RT]))
    H = rig.height
    head = PART_IDS["head"] - 1
    for conv in ("3dsmax", "daz"):
        J, R = out[conv]
        J0, R0 = out["motionbuilder"]
        rest = [i for i in range(len(JOINT_NAMES)) if JOINT_NAMES[i] != "head_top"]
        np.testing.assert_allclose(J[:, rest], J0[:, rest], atol=1e-6 * H)
        np.testing.assert_allclose(np.delete(R, head, axis=1), np.delete(R0, head, axis=1), atol=1e-6)
        # the Daz/Poser-style head hangs from one neck segment instead of two (see above): within 1 mm
        np.testing.assert_allclose(J[:, JOINT_INDEX["head_top"]], J0[:, JOINT_INDEX["head_top"]], atol=1e-3 * H)
        np.testing.assert_allclose(R[:, head], R0[:, head], atol=np.radians(0.5))
    assert np.ptp(out["daz"][0][:, JOINT_INDEX["pelvis"], 2]) > 0.5     # it walks


# --- other conventions, mapping files ----------------------------------------------------------------
def test_a_file_lacking_joints_is_named_and_a_mapping_file_maps_it(tmp_path):
    text = shipped_clip("walk").read_text()
    renamed = text.replace("JOINT LeftForeArm", "JOINT LeftLowerArm").replace("JOINT RightLeg\n", "JOINT RightShin\n")
    p = tmp_path / "renamed.bvh"
    p.write_text(renamed)
    with pytest.raises(InvalidMotionError) as e:
        resolve_mapping(read_bvh(p))
    msg = str(e.value)
    assert "LeftForeArm" in msg and "RightLeg" in msg and "--bvh-mapping" in msg and "MotionBuilder" in msg
    assert "\n" not in msg
    from meshlab_filters.synthetic.retarget_bvh import CONVENTIONS

    joints = dict(CONVENTIONS["motionbuilder"]["joints"], l_elbow="LeftLowerArm", r_knee="RightShin")
    mfile = tmp_path / "mapping.json"
    mfile.write_text(json.dumps({"joints": joints, "parts": {"head": "Head"}}))
    mapping = resolve_mapping(read_bvh(p), mfile)
    assert mapping.convention == "file" and mapping.names["parts"]["l_lower_arm"] == "LeftLowerArm"
    rig = get_body("procedural")
    a = retarget_window(read_bvh(p), mapping, rig, start=0.0, fps=10, frames=5)
    b = bvh_window(shipped_clip("walk"), body="procedural", start=0.0, fps=10, frames=5)
    for pa, pb in zip(a.poses, b.poses):
        np.testing.assert_allclose(pa.local_rotations, pb.local_rotations, atol=1e-12)
        np.testing.assert_allclose(pa.root_translation, pb.root_translation, atol=1e-12)
    # names of no known convention
    foreign = text
    for i, n in enumerate(read_bvh(shipped_clip("walk")).names):
        foreign = foreign.replace(f" {n}\n", f" bone{i}\n", 1)
    p2 = tmp_path / "foreign.bvh"
    p2.write_text(foreign)
    with pytest.raises(InvalidMotionError, match="expected joint names of a MotionBuilder-, 3dsMax- or Daz"):
        resolve_mapping(read_bvh(p2))
    # an incomplete mapping file is refused with the missing joints named
    mfile.write_text(json.dumps({"joints": {"pelvis": "Hips"}}))
    with pytest.raises(InvalidMotionError, match="missing head_top"):
        resolve_mapping(read_bvh(p), mfile)


# --- bad input: one sentence, exit 2, nothing written ------------------------------------------------
def _walk_text():
    return shipped_clip("walk").read_text()


def _bad_files():
    t = _walk_text()
    head, _, motion = t.partition("MOTION\n")
    rows = motion.splitlines()
    nan = rows[5].split()
    nan[7] = "nan"
    inf = rows[5].split()
    inf[3] = "inf"
    return {
        "not a BVH": ("ply\nformat ascii 1.0\nend_header\n", "starting with HIERARCHY"),
        "no MOTION section": (head, "MOTION section"),
        "channel count": (head + "MOTION\n" + "\n".join(rows[:4] + [" ".join(rows[4].split()[:-2])] + rows[5:]) + "\n",
                          "expected 96 values per frame"),
        "NaN": (head + "MOTION\n" + "\n".join(rows[:5] + [" ".join(nan)] + rows[6:]) + "\n", "finite"),
        "Inf": (head + "MOTION\n" + "\n".join(rows[:5] + [" ".join(inf)] + rows[6:]) + "\n", "finite"),
        "zero frames": (head + "MOTION\nFrames: 0\nFrame Time: 0.0333332\n", "at least one frame"),
        "frames line count": (head + "MOTION\n" + "\n".join(rows[:-3]) + "\n", "expected 77 data lines"),
        "unbalanced": (t.replace("End Site\n\t\t\t\t\t\t{", "End Site\n", 1), "expected"),
    }


@pytest.mark.parametrize("case", list(_bad_files()))
def test_bad_bvh_files_exit_2_with_one_sentence_and_write_nothing(case, tmp_path, capsys):
    from meshlab_filters.cli.main import main

    text, words = _bad_files()[case]
    p = tmp_path / "bad.bvh"
    p.write_text(text)
    with pytest.raises(InvalidMotionError, match=words):
        read_bvh(p)
    out = tmp_path / "out"
    assert main(["synth", "--motion", "bvh", "--bvh", str(p), "--frames", "3", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("meshlab-filters synth: error:") and words.split()[0] in err[0]
    assert not out.exists()


@pytest.mark.parametrize("args, words", [
    (["--start", "2.6"], "past the end"),
    (["--start", "1.0", "--frames", "20"], "at most 16 frames fit"),
    (["--frames", "40", "--fps", "12"], "at most 31 frames fit"),
    (["--start", "-1"], "--start >= 0"),
    ([], None),
])
def test_bad_windows_exit_2_and_write_nothing(args, words, tmp_path, capsys):
    from meshlab_filters.cli.main import main

    out = tmp_path / "out"
    argv = ["synth", "--motion", "bvh", "--bvh", str(shipped_clip("walk")), "--frames", "3", "--out", str(out),
            "--no-progress"] + args
    if words is None:   # --motion bvh without --bvh, and --bvh without --motion bvh
        assert main(["synth", "--motion", "bvh", "--out", str(out)]) == 2
        assert main(["synth", "--motion", "walk", "--bvh", str(shipped_clip("walk")), "--out", str(out)]) == 2
        assert not out.exists()
        return
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert not out.exists()


def test_a_body_leaving_the_capture_area_is_refused(tmp_path):
    # the walk, ten times as far: 30 m in 2.5 s
    clip = read_bvh(shipped_clip("walk"))
    clip.motion[:, 2] *= 10.0
    clip.motion[0, 2] = clip.motion[1, 2]
    with pytest.raises(InvalidMotionError, match="capture area"):
        retarget_window(clip, resolve_mapping(clip), get_body("procedural"), start=0, fps=10, frames=20)


# --- floor, studio, units ---------------------------------------------------------------------------
@pytest.mark.parametrize("body", BODIES)
def test_feet_on_the_floor_path_centred_and_legs_scaled(body):
    rig = get_body(body)
    win = bvh_window(shipped_clip("walk"), body=body, start=0.0, fps=10, frames=25)
    feet = np.isin(rig.labels, [PART_IDS["l_foot"], PART_IDS["r_foot"]])
    low = [skin_vertices(rig.vertices[feet], rig.weights[feet], *forward_kinematics(rig.joints, p))[:, 1].min()
           for p in win.poses]
    assert min(low) == pytest.approx(0.0, abs=1e-9)          # the lowest foot point of the window on the floor
    assert max(low) < 0.03 * rig.height                       # walking: a foot is always down
    P = np.array([pose_joints(rig.joints, *forward_kinematics(rig.joints, p))[JOINT_INDEX["pelvis"]]
                  for p in win.poses])
    np.testing.assert_allclose((P[:, [0, 2]].min(0) + P[:, [0, 2]].max(0)) / 2, 0.0, atol=1e-12)
    # 07_06 walks about 1.24 m/s with legs of about 0.8 m: the body walks at its own leg length's pace
    speed = np.linalg.norm(P[-1, [0, 2]] - P[0, [0, 2]]) / 2.4
    legs = np.mean([np.linalg.norm(rig.joints[JOINT_INDEX[f"{s}_knee"]] - rig.joints[JOINT_INDEX[f"{s}_hip"]])
                    + np.linalg.norm(rig.joints[JOINT_INDEX[f"{s}_ankle"]] - rig.joints[JOINT_INDEX[f"{s}_knee"]])
                    for s in "lr"])
    assert 1.1 * legs / 0.81 < speed < 1.4 * legs / 0.81


def test_z_up_millimetres_are_the_same_frame(tmp_path):
    kw = dict(motion="bvh", bvh=shipped_clip("wash"), start=1.0, frames=4, vertices=LOW, cameras=6)
    a = generate_frame(3, **kw)
    b = generate_frame(3, scale=1000.0, up="z", **kw)
    Q = up_rotation("z")
    np.testing.assert_allclose(b.vertices, a.vertices @ Q.T * 1000.0, atol=1e-6)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_allclose(b.skeleton.joints, a.skeleton.joints @ Q.T * 1000.0, atol=1e-6)
    for part in PART_NAMES:
        np.testing.assert_allclose(b.skeleton.rotations[part], Q @ a.skeleton.rotations[part] @ Q.T, atol=1e-12)
    assert b.height == pytest.approx(1000 * a.height)
    # up is +z in the output: the head is above the feet along z, and the feet are on z = 0
    J = b.skeleton.joints
    assert J[JOINT_INDEX["head_top"], 2] > J[JOINT_INDEX["pelvis"], 2] > J[JOINT_INDEX["l_ankle"], 2] > 0
    assert b.skin_vertices[:, 2].min() == pytest.approx(0.0, abs=0.02 * b.height)


def test_sequence_meta_records_the_clip_and_resumes_only_for_the_same_clip(tmp_path):
    pytest.importorskip("pymeshlab")
    import hashlib
    import shutil

    from meshlab_filters.synthetic import generate_sequence

    src = shipped_clip("wash")
    copy = tmp_path / "copy.bvh"
    shutil.copy(src, copy)
    kw = dict(motion="bvh", frames=2, vertices=LOW, cameras=6, progress=False)
    out = generate_sequence(tmp_path / "seq", bvh=src, start=0.5, **kw)
    meta = json.loads((out / "gt" / "meta.json").read_text())
    sha = hashlib.sha256(src.read_bytes()).hexdigest()
    assert meta["parameters"]["bvh_sha256"] == sha and meta["parameters"]["start"] == 0.5
    rec = meta["bvh"]
    assert rec["sha256"] == sha and rec["file"] == str(src.resolve()) and rec["times"] == [0.5, 0.6]
    assert rec["window"]["start"] == 0.5 and rec["window"]["frames"] == 2 and rec["rest_frame_skipped"]
    assert rec["mapping"]["convention"] == "motionbuilder" and rec["mapping"]["parts"]["head"] == "Head"
    assert set(rec["mapping"]["joints"]) == set(JOINT_NAMES)
    ply = out / "frames" / "frame_0002.ply"
    before = ply.stat().st_mtime_ns
    generate_sequence(tmp_path / "seq", bvh=copy, start=0.5, **kw)       # same content elsewhere: resumes
    assert ply.stat().st_mtime_ns == before
    with pytest.raises(FileExistsError):
        generate_sequence(tmp_path / "seq", bvh=src, start=0.6, **kw)    # another window
    with pytest.raises(FileExistsError):
        generate_sequence(tmp_path / "seq", bvh=shipped_clip("walk"), start=0.5, **kw)   # another clip


def test_errors_are_package_errors():
    with pytest.raises(MeshlabFiltersError):
        parse_bvh("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Wrotation\n}\nMOTION\n")
    assert issubclass(InvalidMotionError, ValueError)
