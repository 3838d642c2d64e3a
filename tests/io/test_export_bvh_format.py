"""BVH export, read back with an independent parser (the ``bvh`` package): End Sites, units, continuous angles.

The skeletons are the synthetic generator's exact ones (rigid parts, constant
bone lengths) for a body turning 360° about the vertical: the BVH can
represent them exactly, so the forward kinematics read from the file must give
the tracked joints back up to the file's six decimals (1e-5 of the body height
is a hundred times that round-off).
"""
from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshlab_filters.model.body_model import JOINT_NAMES, PART_NAMES
from meshlab_filters.cli.main import main
from meshlab_filters.model.skeleton import Skeleton, write_skeleton

bvh = pytest.importorskip("bvh")

LEAVES = {"head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe"}
#: the file's exact-representation error, as a share of body height (six decimals written)
FK_TOLERANCE = 1e-5


def turning_skeletons(n: int = 24, *, scale: float = 1.0) -> list:
    """Ground-truth skeletons of the synthetic ``turn360`` motion (with part rotations relative to frame 1)."""
    from meshlab_filters.synthetic.motions import motion_pose
    from meshlab_filters.synthetic.pose_and_skin import forward_kinematics, pose_joints
    from meshlab_filters.synthetic.procedural_body import rest_joints

    rest = rest_joints()
    out, R1 = [], None
    for k in range(1, n + 1):
        R, t = forward_kinematics(rest, motion_pose("turn360", k, frames=n))
        R1 = R if R1 is None else R1
        rotations = {p: R[i] @ R1[i].T for i, p in enumerate(PART_NAMES)}
        out.append(Skeleton(pose_joints(rest, R, t) * scale, rotations=rotations))
    return out


def make_run(folder, skeletons):
    for i, sk in enumerate(skeletons, start=1):
        write_skeleton(folder / "skeletons" / f"frame_{i:04d}.json", sk)
    return folder


def parse(path):
    return bvh.Bvh(path.read_text())


def nodes(mocap):
    """Every ROOT/JOINT node of the parsed file."""
    out = []

    def visit(node):
        out.append(node)
        for c in node.filter("JOINT"):
            visit(c)

    visit(next(mocap.root.filter("ROOT")))
    return out


def fk(mocap, frame):
    """Forward kinematics from what the parser read: joint positions and End Site positions (by parent joint)."""
    pos, rot, ends = {}, {}, {}

    def visit(node, parent):
        name = node.name
        off = np.array([float(x) for x in node["OFFSET"]])
        chans = mocap.joint_channels(name)
        vals = mocap.frame_joint_channels(frame, name, chans)
        t = np.zeros(3)
        for c, v in zip(chans, vals):
            if c.endswith("position"):
                t["XYZ".index(c[0])] = v
        order = "".join(c[0] for c in chans if c.endswith("rotation"))
        R = Rotation.from_euler(order, [v for c, v in zip(chans, vals) if c.endswith("rotation")], degrees=True).as_matrix()
        if parent is None:
            pos[name], rot[name] = t + off, R
        else:
            pos[name] = pos[parent] + rot[parent] @ off
            rot[name] = rot[parent] @ R
        for child in node.filter("JOINT"):
            visit(child, name)
        for child in node.filter("End"):
            ends[name] = pos[name] + rot[name] @ np.array([float(x) for x in child["OFFSET"]])

    visit(next(mocap.root.filter("ROOT")), None)
    return pos, ends, rot


def contract_positions(mocap, frame):
    """The 20 contract joints from the file: joints by name ("head" sits at the neck), leaves from End Sites."""
    pos, ends, _ = fk(mocap, frame)
    out = {j: p for j, p in pos.items() if j in JOINT_NAMES}
    leaf_of = {"head": "head_top", "l_wrist": "l_hand_tip", "r_wrist": "r_hand_tip", "l_ankle": "l_toe", "r_ankle": "r_toe"}
    for parent, p in ends.items():
        out[leaf_of[parent]] = p
    return out, pos


@pytest.fixture(scope="module")
def turning(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bvh_run")
    skels = turning_skeletons()
    make_run(folder / "run", skels)
    out = folder / "motion.bvh"
    assert main(["export-bvh", str(folder / "run"), "--out", str(out), "--fps", "10"]) == 0
    return skels, out


def test_end_sites_only_close_joints_without_children(turning):
    skels, out = turning
    mocap = parse(out)
    n_end = 0
    for node in nodes(mocap):
        joints, end_sites = list(node.filter("JOINT")), list(node.filter("End"))
        assert not (joints and end_sites), f"joint {node.name} has both child joints and an End Site"
        assert len(end_sites) == (0 if joints else 1), f"joint {node.name}: a leaf joint needs exactly one End Site"
        n_end += len(end_sites)
    assert n_end == len(LEAVES)
    # the head top hangs off its own joint at the neck, not off the neck beside the shoulders
    assert mocap.joint_parent("head").name == "neck"
    assert [c.name for c in mocap.get_joint("neck").filter("JOINT")] == ["head", "l_shoulder", "r_shoulder"]
    assert np.allclose(mocap.joint_offset("head"), 0.0)


def test_forward_kinematics_of_the_file_gives_the_tracked_joints_back(turning):
    skels, out = turning
    mocap = parse(out)
    assert mocap.nframes == len(skels) and mocap.frame_time == pytest.approx(0.1)
    height = skels[0].height()
    worst = 0.0
    for i, sk in enumerate(skels):
        joints, pos = contract_positions(mocap, i)
        assert set(joints) == set(JOINT_NAMES)
        worst = max(worst, max(np.linalg.norm(joints[j] - sk[j]) for j in JOINT_NAMES) / height)
        np.testing.assert_allclose(pos["head"], pos["neck"], atol=1e-9)
    assert worst < FK_TOLERANCE, f"BVH forward kinematics off by {worst:.2e} of body height"


def test_euler_angles_are_continuous_over_a_full_turn(turning):
    skels, out = turning
    mocap = parse(out)
    names = mocap.get_joints_names()
    for name in names:
        chans = [c for c in mocap.joint_channels(name) if c.endswith("rotation")]
        A = np.array(mocap.frames_joint_channels(name, chans))
        assert np.abs(np.diff(A, axis=0)).max() < 180.0, f"{name}: an angle jumps between frames"
    # the body turns once round: the pelvis' vertical (Y) angle runs through +-180 without jumping,
    # ending 23/24 of a turn away from the start
    yaw = np.array(mocap.frames_joint_channels("pelvis", ["Yrotation"]))[:, 0]
    steps = np.diff(yaw)
    assert np.all(np.sign(steps) == np.sign(steps[0])) and np.abs(steps).max() < 30.0
    assert abs(yaw[-1] - yaw[0]) == pytest.approx(360.0 * 23 / 24, abs=0.5)


def test_unwrapped_angles_compose_the_same_rotations_through_gimbal_lock():
    from meshlab_filters.io.export_bvh import unwrap_euler_zxy

    # a smooth path whose X angle crosses 90 degrees (where the principal ZXY angles flip by 180)
    # and whose Z angle turns past 180
    t = np.linspace(0.0, 1.0, 60)
    R = Rotation.from_euler("ZXY", np.c_[40 + 200 * t, 60 + 60 * t, -30 + 90 * t], degrees=True)
    raw = R.as_euler("ZXY", degrees=True)
    assert np.abs(np.diff(raw, axis=0)).max() > 90  # the principal angles jump
    out = unwrap_euler_zxy(raw)
    assert np.abs(np.diff(out, axis=0)).max() < 10.0  # 60 steps of a path that moves < 4 degrees per step
    again = Rotation.from_euler("ZXY", out, degrees=True)
    assert np.degrees((again.inv() * R).magnitude()).max() < 1e-9


@pytest.mark.parametrize("unit, factor", [("cm", 100.0), ("mm", 1000.0), ("in", 1 / 0.0254), ("m", 1.0)])
def test_unit_scales_offsets_and_positions(tmp_path, unit, factor):
    skels = turning_skeletons(6)
    make_run(tmp_path / "run", skels)
    out = tmp_path / f"motion_{unit}.bvh"
    assert main(["export-bvh", str(tmp_path / "run"), "--out", str(out), "--unit", unit, "--mesh-unit", "m"]) == 0
    mocap = parse(out)
    height = skels[0].height()
    for i, sk in enumerate(skels):
        joints, _ = contract_positions(mocap, i)
        err = max(np.linalg.norm(joints[j] / factor - sk[j]) for j in JOINT_NAMES) / height
        assert err < FK_TOLERANCE


def test_default_is_the_meshes_unit_and_the_mesh_unit_is_told_from_the_body_height(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="meshlab_filters")
    skels = turning_skeletons(4, scale=1000.0)  # a body in millimetres
    make_run(tmp_path / "run", skels)
    plain, in_m = tmp_path / "plain.bvh", tmp_path / "in_m.bvh"
    assert main(["export-bvh", str(tmp_path / "run"), "--out", str(plain)]) == 0
    assert main(["export-bvh", str(tmp_path / "run"), "--out", str(in_m), "--unit", "m"]) == 0
    assert "meshes taken to be in mm" in caplog.text
    a, b = parse(plain), parse(in_m)
    np.testing.assert_allclose(np.array(a.joint_offset("l_elbow")) / 1000.0, b.joint_offset("l_elbow"), atol=1e-6)
    joints, _ = contract_positions(a, 3)
    assert max(np.linalg.norm(joints[j] - skels[3][j]) for j in JOINT_NAMES) < FK_TOLERANCE * skels[3].height()


def test_a_mesh_unit_that_cannot_be_told_is_refused_and_nothing_written(tmp_path, capsys):
    skels = turning_skeletons(3, scale=10.0)  # about 17 units tall: not a person in m, cm or mm
    make_run(tmp_path / "run", skels)
    out = tmp_path / "motion.bvh"
    assert main(["export-bvh", str(tmp_path / "run"), "--out", str(out), "--unit", "cm"]) == 2
    err = capsys.readouterr().err
    assert "--mesh-unit" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    # said explicitly, it is converted
    assert main(["export-bvh", str(tmp_path / "run"), "--out", str(out), "--unit", "cm", "--mesh-unit", "in"]) == 0
    upper_arm = np.linalg.norm(skels[0]["l_elbow"] - skels[0]["l_shoulder"])
    assert np.linalg.norm(parse(out).joint_offset("l_elbow")) == pytest.approx(2.54 * upper_arm, rel=1e-5)


def test_the_command_offers_every_known_unit():
    import argparse

    from meshlab_filters.cli import export_bvh as export_bvh_command
    from meshlab_filters.io.export_bvh import UNITS

    p = argparse.ArgumentParser()
    export_bvh_command.add_arguments(p)
    choices = {a.dest: a.choices for a in p._actions}
    assert set(choices["unit"]) == set(UNITS) == set(choices["mesh_unit"])
