"""Part-wise multi-temporal registration (eq. 6.4) on a turning, nodding head, and the folder command."""
import argparse
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from meshlab_filters.model.body_model import JOINT_NAMES
from meshlab_filters.errors import InvalidParameterError, InvalidMeshError
from meshlab_filters.pipeline.register_folder import register_tracked_folder
from meshlab_filters.registration.register_parts_over_time import (REGISTRATION_KEY, TemporalRegistration, default_virtual_marker,
                                                      register_parts_over_time, temporal_weights)
from meshlab_filters.model.geometry import rotation_angle_degrees
from meshlab_filters.registration.icp import apply_transform, make_transform
from meshlab_filters.model.skeleton import Skeleton, read_skeleton, write_skeleton

from conftest import precise_rotation_angle_deg, unit_sphere

JOINTS = {
    "head_top": (0, 1.72, 0), "neck": (0, 1.50, 0), "chest": (0, 1.30, 0), "pelvis": (0, 0.95, 0),
    "l_shoulder": (0.2, 1.45, 0), "l_elbow": (0.25, 1.2, 0), "l_wrist": (0.28, 0.95, 0), "l_hand_tip": (0.3, 0.78, 0),
    "r_shoulder": (-0.2, 1.45, 0), "r_elbow": (-0.25, 1.2, 0), "r_wrist": (-0.28, 0.95, 0), "r_hand_tip": (-0.3, 0.78, 0),
    "l_hip": (0.1, 0.9, 0), "l_knee": (0.11, 0.5, 0), "l_ankle": (0.12, 0.08, 0), "l_toe": (0.12, 0.0, 0.15),
    "r_hip": (-0.1, 0.9, 0), "r_knee": (-0.11, 0.5, 0), "r_ankle": (-0.12, 0.08, 0), "r_toe": (-0.12, 0.0, 0.15),
}
REST = np.array([JOINTS[j] for j in JOINT_NAMES], float)


def head_mesh(n, seed):
    """Bumpy ellipsoid head (nose towards +z), centred between neck and head_top, long axis +y."""
    u, f = unit_sphere(n)
    r = 1 + np.random.default_rng(seed).normal(scale=0.002, size=n)
    for d, a, s in [((1, 0, 0.1), 0.25, 0.01), ((0, 1, 0), 0.12, 0.01), ((0, -1, 0), 0.12, 0.01), ((0.7, 0, -0.6), 0.1, 0.03)]:
        d = np.asarray(d, float) / np.linalg.norm(d)
        r += a * np.exp(-(1 - u @ d) / s)
    local = u * r[:, None] * np.array([0.09, 0.075, 0.11])
    v = np.c_[local[:, 1], local[:, 2], local[:, 0]] + [0, 1.61, 0]   # x->z (nose forward), z->y (up)
    return v, f.astype(np.int64)


def turning_head(n_frames=12, step=9.0):
    """Frames of a head turning ``step`` degrees per frame about its bone while nodding; ground-truth rotations."""
    V, F, L, S, R = [], [], [], [], []
    neck = REST[JOINT_NAMES.index("neck")]
    for k in range(n_frames):
        rot = (Rotation.from_euler("y", step * k, degrees=True) *
               Rotation.from_euler("x", 6 * np.sin(k / 2.0), degrees=True)).as_matrix()
        T = make_transform(rot, neck - rot @ neck + [0.003 * k, 0, 0])
        v, f = head_mesh(1500 + 37 * (k % 3), seed=k)
        joints = REST.copy()
        for j in ("neck", "head_top"):
            joints[JOINT_NAMES.index(j)] = apply_transform(T, REST[JOINT_NAMES.index(j)][None])[0]
        V.append(apply_transform(T, v)); F.append(f); L.append(np.ones(len(v), int))
        S.append(Skeleton(joints)); R.append(rot)
    return V, F, L, S, R


@pytest.fixture(scope="module")
def sequence():
    return turning_head()


def errors_against(reg, truth, part="head"):
    actual = [rotation_angle_degrees(reg.rotations[k][part] @ truth[k].T) for k in range(len(truth))]
    rel = [rotation_angle_degrees((reg.rotations[k][part] @ reg.rotations[k - 1][part].T) @ (truth[k] @ truth[k - 1].T).T)
           for k in range(1, len(truth))]
    return np.array(actual), np.array(rel)


def test_temporal_weights_are_those_of_eq_6_4():
    assert temporal_weights(1) == {0: 0.5, -1: 0.5, 1: 0.5}
    assert temporal_weights(2) == {-1: 0.25, 0: 0.5, 1: 0.25, -2: 0.25, 2: 0.25}
    w = temporal_weights(4)
    assert w[3] == 1 / 16 and w[4] == 1 / 8 and w[-4] == 1 / 8
    with pytest.raises(InvalidParameterError, match="window"):
        temporal_weights(0)


def test_head_rotation_recovered(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V, None, L, S, faces=F, window=1, feature_percentile=20, method="thesis")
    assert isinstance(reg, TemporalRegistration) and "t=1" in repr(reg)
    assert reg.parts == ["head"]
    actual, rel = errors_against(reg, R)
    # frame 1 is the reference: its rotation is the identity up to round-off of the SVD fit (~1e-13 degrees
    # with atan2; the arccos of errors_against resolves no better than ~1e-6 degrees)
    assert precise_rotation_angle_deg(reg.rotations[0]["head"] @ R[0].T) < 1e-6
    assert rel.mean() < 1.0
    assert actual[-1] < 5.0
    # frame 1 markers: the two joints and the default virtual marker
    m0 = reg.markers[0]["head"]
    assert np.allclose(m0[0], S[0]["neck"]) and np.allclose(m0[1], S[0]["head_top"])
    assert np.allclose(m0[2], default_virtual_marker(S[0], "head"))
    # the three markers stay a rigid copy of frame 1 (same pairwise distances)
    d0 = np.linalg.norm(m0[:, None] - m0[None], axis=2)
    for m in reg.markers:
        assert np.allclose(np.linalg.norm(m["head"][:, None] - m["head"][None], axis=2), d0, atol=1e-9)


def test_window_1_is_the_chain_of_consecutive_registrations(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V[:5], None, L[:5], S[:5], faces=F[:5], window=1, method="thesis")
    for k in range(1, 5):
        T = reg.pair_results[("head", k - 1, k)].transformation
        assert np.allclose(reg.markers[k]["head"], apply_transform(T, reg.markers[k - 1]["head"]), atol=1e-9)


def test_window_2_uses_longer_links_and_stays_accurate(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V, None, L, S, faces=F, window=2, icp_window=None,
                                   head_smoothing=0)  # None: the head's t = window; 0: the markers of eq. 6.4 as solved
    assert ("head", 0, 2) in reg.pair_results and ("head", 0, 3) not in reg.pair_results
    actual, rel = errors_against(reg, R)
    assert rel.mean() < 1.0 and actual[-1] < 5.0
    # fixed point of eq. 6.4: each frame's markers are the weighted mean of its neighbours' carried over
    k, w = 5, {1: 0.25, 2: 0.25}
    links = {}
    for (part, a, b), res in reg.pair_results.items():
        links[(a, b)] = res.transformation
        links[(b, a)] = np.linalg.inv(res.transformation)
    est = sum(w[abs(m - k)] * apply_transform(links[(m, k)], reg.markers[m]["head"]) for m in (3, 4, 6, 7))
    assert np.allclose(est / 1.0, reg.markers[k]["head"], atol=1e-9)


def test_the_head_has_its_own_longer_window_and_the_limbs_keep_theirs(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V, None, L, S, faces=F, window=2, icp_window=4)
    assert ("head", 0, 4) in reg.pair_results and ("head", 0, 5) not in reg.pair_results
    assert not any(m - n > 2 for (p, n, m) in reg.pair_results if p != "head")
    actual, rel = errors_against(reg, R)
    assert rel.mean() < 1.0 and actual[-1] < 5.0


def test_given_virtual_marker_is_kept(sequence):
    V, F, L, S, R = sequence
    s0 = S[0].copy()
    s0.markers["head"] = np.array([0.05, 1.65, 0.1])
    reg = register_parts_over_time(V[:3], None, L[:3], [s0] + S[1:3], faces=F[:3])
    assert np.allclose(reg.virtual_markers(0)["head"], [0.05, 1.65, 0.1])


def test_bad_input(sequence):
    V, F, L, S, R = sequence
    with pytest.raises(InvalidMeshError, match="per frame"):
        register_parts_over_time(V[:3], None, L[:2], S[:3], faces=F[:3])
    with pytest.raises(InvalidParameterError, match="window"):
        register_parts_over_time(V[:3], None, L[:3], S[:3], faces=F[:3], window=0)
    with pytest.raises(InvalidMeshError, match="faces"):
        register_parts_over_time(V[:3], None, L[:3], S[:3])
    with pytest.raises(InvalidParameterError, match="part"):
        register_parts_over_time(V[:3], None, L[:3], S[:3], faces=F[:3], parts=["nose"])


def _write_folder(root, sequence, n=6):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData

    V, F, L, S, R = sequence
    for k in range(n):
        adapter.save_mesh(root / "meshes" / f"f{k + 1}.ply", MeshData(V[k], F[k], vertex_quality=L[k].astype(float)))
        s = S[k].copy()
        s.extra["tracking"] = {"frame": k + 1}
        write_skeleton(root / "skeletons" / f"f{k + 1}.json", s)


def test_tracked_folder_is_updated_and_resumable(tmp_path, sequence):
    pytest.importorskip("pymeshlab")
    _write_folder(tmp_path, sequence)
    summary = register_tracked_folder(tmp_path, window=2, feature_percentile=20, method="thesis")
    assert summary["written"] == 6 and summary["skipped"] == 0
    R = sequence[4]
    for k in range(6):
        sk = read_skeleton(tmp_path / "skeletons" / f"f{k + 1}.json")
        assert sk.extra["tracking"] == {"frame": k + 1}              # other keys kept
        assert sk.extra[REGISTRATION_KEY]["window"] == 2
        assert set(sk.markers) == {"head"} and set(sk.rotations) == {"head"}
        assert rotation_angle_degrees(sk.rotations["head"] @ R[k].T) < 3.0
    again = register_tracked_folder(tmp_path, window=2, feature_percentile=20, method="thesis")
    assert again["written"] == 0 and again["skipped"] == 6
    # an interrupted run: one frame lost its record -> only that one is written
    sk = read_skeleton(tmp_path / "skeletons" / "f4.json")
    del sk.extra[REGISTRATION_KEY]
    write_skeleton(tmp_path / "skeletons" / "f4.json", sk)
    assert register_tracked_folder(tmp_path, window=2, feature_percentile=20, method="thesis")["written"] == 1
    assert register_tracked_folder(tmp_path, window=1, feature_percentile=20, method="thesis")["written"] == 6   # new parameters
    assert register_tracked_folder(tmp_path, window=1, feature_percentile=20, force=True, method="thesis")["written"] == 6


def test_register_command(tmp_path, sequence, capsys):
    pytest.importorskip("pymeshlab")
    from meshlab_filters.cli import register as register_command

    _write_folder(tmp_path, sequence, n=4)
    parser = argparse.ArgumentParser()
    register_command.add_arguments(parser)
    args = parser.parse_args([str(tmp_path), "--window", "2", "--feature-percentile", "20", "--json"])
    assert register_command.run(args) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["written"] == 4
    assert register_command.run(args) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["skipped"] == 4
    with pytest.raises(SystemExit):
        parser.parse_args([str(tmp_path), "--features", "0"])
    with pytest.raises(InvalidMeshError, match="skeletons"):
        register_command.run(parser.parse_args([str(tmp_path / "nothing")]))


def test_keep_skeleton_joints_uses_the_tracked_bone(sequence):
    V, F, L, S, R = sequence
    reg = register_parts_over_time(V[:6], None, L[:6], S[:6], faces=F[:6], window=2, keep_skeleton_joints=True)
    for k in range(6):
        assert np.allclose(reg.markers[k]["head"][0], S[k]["neck"]) and np.allclose(reg.markers[k]["head"][1], S[k]["head_top"])
    actual, rel = errors_against(reg, R[:6])
    assert actual.max() < 3.0


def test_a_part_missing_in_a_frame_is_unmeasured_not_identity(sequence):
    V, F, L, S, R = sequence
    n = 8
    L2 = [lab.copy() for lab in L[:n]]
    L2[4][:] = 0                                  # the head is lost in frame 5
    reg = register_parts_over_time(V[:n], None, L2, S[:n], faces=F[:n], window=1, parts=["head"], method="thesis")
    # with t = 1 nothing connects frames 5.. to frame 1: unmeasured, and no rotation or marker is written
    for k in range(n):
        assert ("head" in reg.unmeasured[k]) == (k >= 4)
        assert ("head" in reg.rotations[k]) == (k < 4)
        assert ("head" in reg.markers[k]) == (k < 4)
    # with t = 2 the links 4 -> 6 bridge the gap: only frame 5 is unmeasured, the others stay accurate
    reg2 = register_parts_over_time(V[:n], None, L2, S[:n], faces=F[:n], window=2, parts=["head"], method="thesis")
    assert [k for k in range(n) if "head" in reg2.unmeasured[k]] == [4]
    for k in range(n):
        if k != 4:
            assert rotation_angle_degrees(reg2.rotations[k]["head"] @ R[k].T) < 3.0
    assert "unmeasured" in repr(reg2)


def test_tracked_folder_says_which_rotations_are_unmeasured(tmp_path, sequence):
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.registration.register_parts_over_time import UNMEASURED_KEY

    V, F, L, S, R = sequence
    n = 5
    (tmp_path / "meshes").mkdir()
    (tmp_path / "skeletons").mkdir()
    for k in range(n):
        q = L[k].astype(float) * (0 if k == 3 else 1)     # head lost in frame 4
        adapter.save_mesh(tmp_path / "meshes" / f"f{k}.ply", MeshData(V[k], F[k], vertex_quality=q))
        write_skeleton(tmp_path / "skeletons" / f"f{k}.json", S[k])
    register_tracked_folder(tmp_path, window=1, parts=["head"], method="thesis")
    for k in range(n):
        sk = read_skeleton(tmp_path / "skeletons" / f"f{k}.json")
        assert ("head" in sk.rotations) == (k < 3)
        assert (sk.extra.get(UNMEASURED_KEY) == ["head"]) == (k >= 3)


def test_tracked_folder_passes_every_option_on(tmp_path, sequence):
    """--normal-smoothing and --keep-skeleton-joints reach the registration (they were recorded but not used)."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData

    V, F, L, S, R = sequence
    n = 4
    (tmp_path / "meshes").mkdir()
    (tmp_path / "skeletons").mkdir()
    for k in range(n):
        adapter.save_mesh(tmp_path / "meshes" / f"f{k}.ply", MeshData(V[k], F[k], vertex_quality=L[k].astype(float)))
        write_skeleton(tmp_path / "skeletons" / f"f{k}.json", S[k])
    register_tracked_folder(tmp_path, window=1, parts=["head"], normal_smoothing=0, keep_skeleton_joints=True)
    frames = [adapter.load_mesh(tmp_path / "meshes" / f"f{k}.ply") for k in range(n)]
    direct = register_parts_over_time([d.vertices for d in frames], None, [np.rint(d.vertex_quality).astype(int) for d in frames],
                                      S[:n], faces=[d.faces for d in frames], window=1, parts=["head"],
                                      normal_smoothing=0, keep_skeleton_joints=True)
    default = register_parts_over_time([d.vertices for d in frames], None, [np.rint(d.vertex_quality).astype(int) for d in frames],
                                       S[:n], faces=[d.faces for d in frames], window=1, parts=["head"])
    for k in range(1, n):
        written = read_skeleton(tmp_path / "skeletons" / f"f{k}.json").rotations["head"]
        assert np.allclose(written, direct.rotations[k]["head"], atol=1e-9)
    assert any(not np.allclose(direct.rotations[k]["head"], default.rotations[k]["head"], atol=1e-6) for k in range(1, n))


def test_register_command_passes_the_method_options(monkeypatch, tmp_path):
    from meshlab_filters.cli import register as register_command
    from meshlab_filters.pipeline import register_folder
    from meshlab_filters.registration.options import TemporalRegistrationOptions

    parser = argparse.ArgumentParser()
    register_command.add_arguments(parser)
    seen = {}

    def fake(out, **kwargs):
        seen.update(kwargs)
        return {"frames": 0, "written": 0, "skipped": 0, "seconds": 0.0}

    monkeypatch.setattr(register_folder, "register_tracked_folder", fake)
    assert register_command.run(parser.parse_args([str(tmp_path)])) == 0
    # the command's defaults are the library's
    assert seen["options"] == TemporalRegistrationOptions()
    # the spellings until issue 14 are still read
    register_command.run(parser.parse_args([str(tmp_path), "--features", "30", "--icp-normal-smoothing", "3",
                                            "--refinement-features", "60"]))
    assert (seen["options"].feature_percentile, seen["options"].objective_normal_smoothing,
            seen["options"].refinement_percentile) == (30.0, 3, 60.0)
    # the thesis as published
    register_command.run(parser.parse_args([str(tmp_path), "--normal-smoothing", "0", "--objective-normal-smoothing", "0",
                                            "--refinement-iterations", "0"]))
    o = seen["options"]
    assert (o.normal_smoothing, o.objective_normal_smoothing, o.refinement_iterations) == (0, 0, 0)
    for bad in (["--refinement-iterations", "-1"], ["--refinement-percentile", "0"], ["--objective-normal-smoothing", "x"],
                ["--normal-smoothing", "-1"]):
        with pytest.raises(SystemExit):
            parser.parse_args([str(tmp_path), *bad])
