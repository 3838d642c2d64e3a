"""Automatic skeleton initialisation from geodesic bands (issue 4) on synthetic frames with ground truth."""
from __future__ import annotations

import functools
import json

import networkx as nx
import numpy as np
import pytest

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES
from meshlab_filters.errors import InvalidMeshError, SkeletonInitialisationError
from meshlab_filters.skeleton.initialise_from_geodesic_bands import EXTREMITY_NAMES, InitialisationResult, initialise_skeleton

synthetic = pytest.importorskip("meshlab_filters.synthetic")

MOTIONS = ("arm_swing", "walk", "run", "turn360", "touch", "dance")
REASONS = {"too_small", "extremity_count", "loop", "ambiguous_extremities", "fused_limbs", "facing_direction",
           "proportions"}
TIPS = ("head_top", "l_hand_tip", "r_hand_tip", "l_toe", "r_toe")


@functools.lru_cache(maxsize=None)
def frame(motion="turn360", index=1, body="procedural", scale=1.0, up="y"):
    try:
        return synthetic.generate_frame(index, motion=motion, frames=40, body=body, vertices=30000, scale=scale, up=up)
    except (ImportError, FileNotFoundError) as exc:  # the MakeHuman body needs the [makehuman] extra
        pytest.skip(f"{body} body unavailable: {exc}")


def _bodies():
    out = ["procedural"]
    try:
        synthetic.get_body("makehuman")
        out.append("makehuman")
    except Exception:  # noqa: BLE001 - extra not installed or not implemented yet
        pass
    return out


def _check_against_ground_truth(res, fr):
    gt = fr.skeleton.joints
    est = res.skeleton.joints
    err = np.linalg.norm(est - gt, axis=1) / fr.height
    assert err.mean() <= 0.04, f"mean joint error {err.mean():.3f} H > 4%"
    assert err.max() <= 0.10, f"joint {JOINT_NAMES[err.argmax()]} off by {err.max():.3f} H > 10%"
    # head, hands and feet never swapped: each tip is nearest its own ground truth tip
    for name in TIPS:
        d = {other: np.linalg.norm(est[JOINT_INDEX[name]] - gt[JOINT_INDEX[other]]) for other in TIPS}
        assert min(d, key=d.get) == name, f"{name} swapped with {min(d, key=d.get)}"
    # left / right correct on every paired joint
    for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
        for side, other in (("l", "r"), ("r", "l")):
            e = est[JOINT_INDEX[f"{side}_{j}"]]
            assert np.linalg.norm(e - gt[JOINT_INDEX[f"{side}_{j}"]]) < np.linalg.norm(e - gt[JOINT_INDEX[f"{other}_{j}"]])
    return err


@pytest.mark.parametrize("body", _bodies())
@pytest.mark.parametrize("motion", MOTIONS)
def test_first_frame_of_every_motion_matches_ground_truth(motion, body):
    fr = frame(motion, 1, body)
    res = initialise_skeleton(fr.vertices, fr.faces)
    _check_against_ground_truth(res, fr)
    # the extremity vertices are the surface tips of the named parts
    for name, vi in res.extremities.items():
        d = {o: np.linalg.norm(fr.vertices[vi] - fr.skeleton[o]) for o in TIPS}
        assert min(d, key=d.get) == name


@pytest.mark.parametrize("body, scale, up", [("procedural", 1000.0, "z"), ("procedural", 0.01, "x")]
                         + [("makehuman", 1000.0, "z")] * ("makehuman" in _bodies()))
def test_scale_and_up_axis_change_nothing_but_the_coordinates(body, scale, up):
    ref_fr = frame("turn360", 1, body)
    fr = frame("turn360", 1, body, scale=scale, up=up)
    ref = initialise_skeleton(ref_fr.vertices, ref_fr.faces)
    res = initialise_skeleton(fr.vertices, fr.faces)
    _check_against_ground_truth(res, fr)
    Q = synthetic.up_rotation(up)
    expected = scale * ref.skeleton.joints @ Q.T
    np.testing.assert_allclose(res.skeleton.joints, expected, atol=1e-3 * fr.height)
    assert res.body_height == pytest.approx(scale * ref.body_height, rel=1e-3)
    assert res.extremities == ref.extremities


def test_left_and_right_follow_the_subject_in_a_mirrored_frame():
    """Mirroring the mesh turns the subject's left hand into a right hand: the labels must follow."""
    fr = frame("walk", 1)
    ref = initialise_skeleton(fr.vertices, fr.faces)
    mirror = np.diag([-1.0, 1.0, 1.0])
    res = initialise_skeleton(fr.vertices @ mirror, fr.faces[:, ::-1])
    swap = [JOINT_INDEX[n.replace("l_", "#").replace("r_", "l_").replace("#", "r_")] if n[:2] in ("l_", "r_")
            else JOINT_INDEX[n] for n in JOINT_NAMES]
    np.testing.assert_allclose(res.skeleton.joints, (ref.skeleton.joints @ mirror)[swap], atol=1e-3 * fr.height)
    # facing is the chest normal towards the toes, left = up x facing
    np.testing.assert_allclose(res.left, np.cross(res.up, res.facing), atol=1e-9)
    assert (res.skeleton["l_shoulder"] - res.skeleton["r_shoulder"]) @ res.left > 0


def test_result_carries_the_unstructured_graph_and_band_parameters():
    fr = frame("turn360", 1)
    res = initialise_skeleton(fr.vertices, fr.faces, n_bands=30)
    assert isinstance(res, InitialisationResult)
    assert nx.is_tree(res.graph)
    leaves = [u for u in res.graph.nodes if res.graph.degree(u) == 1]
    assert sorted(res.graph.nodes[u]["role"] for u in leaves) == sorted(EXTREMITY_NAMES)
    assert list(res.extremities) == list(EXTREMITY_NAMES)
    assert 25 <= res.n_bands <= 31 and res.band_width > 0
    assert len(res.seed_vertices) > 10
    # the seed ring is the central cross-section: between the shoulders and the hips
    seed_centre = fr.vertices[res.seed_vertices].mean(axis=0)
    up = res.up
    assert (fr.skeleton["pelvis"] @ up) < seed_centre @ up < (fr.skeleton["neck"] @ up)
    assert res.body_height == pytest.approx(fr.height, rel=0.08)
    r = repr(res)
    assert "head_top=v" in r and "bands of width" in r and "genus" in r
    assert set(res.joints) == set(JOINT_NAMES)


def test_fused_limbs_are_refused_with_a_reason_not_answered_wrongly():
    fr = frame("touch", 30)  # hands on thighs, arms against the torso, legs together
    with pytest.raises(SkeletonInitialisationError, match=r"cannot initialise the skeleton \(") as info:
        initialise_skeleton(fr.vertices, fr.faces)
    assert info.value.reason in REASONS
    assert info.value.reason in str(info.value) and "skeleton JSON" in str(info.value)


@pytest.mark.parametrize("index", [12, 20])
def test_touch_frames_are_answered_right_or_refused(index):
    fr = frame("touch", index)
    try:
        res = initialise_skeleton(fr.vertices, fr.faces)
    except SkeletonInitialisationError as exc:
        assert exc.reason in REASONS
        return
    _check_against_ground_truth(res, fr)


def _sphere(n_theta=24, n_phi=48):
    th = np.linspace(0, np.pi, n_theta)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    v = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    v = np.vstack([v, [[0, 0, 1], [0, 0, -1]]])
    n_r = len(th)
    idx = lambda i, j: i * n_phi + (j % n_phi)  # noqa: E731
    faces = []
    for i in range(n_r - 1):
        for j in range(n_phi):
            faces += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]
    top, bottom = len(v) - 2, len(v) - 1
    for j in range(n_phi):
        faces += [(top, idx(0, j + 1), idx(0, j)), (bottom, idx(n_r - 1, j), idx(n_r - 1, j + 1))]
    return v, np.array(faces)


def test_a_blob_without_limbs_is_refused_for_its_extremity_count():
    v, f = _sphere()
    v = v * [1.0, 3.0, 0.5]  # an elongated blob: two ends at most
    with pytest.raises(SkeletonInitialisationError) as info:
        initialise_skeleton(v, f)
    assert info.value.reason == "extremity_count" and "expected 5" in str(info.value)


def test_bad_input_is_refused_at_the_boundary():
    v, f = _sphere()
    bad = v.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InvalidMeshError, match="NaN"):
        initialise_skeleton(bad, f)
    with pytest.raises(InvalidMeshError, match="face indices"):
        initialise_skeleton(v, f + len(v))
    with pytest.raises(SkeletonInitialisationError) as info:
        initialise_skeleton(v, f[:50])
    assert info.value.reason == "too_small"
    with pytest.raises(ValueError, match="n_bands"):
        initialise_skeleton(v, f, n_bands=2)
    with pytest.raises(ValueError, match="unknown proportion"):
        initialise_skeleton(v, f, proportions={"tail": 1.0})


# -- the MeshSet filters and the command -------------------------------------
def test_filter_adds_a_skeleton_layer_and_returns_the_joints(tmp_path):
    pymeshlab = pytest.importorskip("pymeshlab")
    import meshlab_filters  # noqa: F401  (installs the filters)
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import read_skeleton

    fr = frame("turn360", 1)
    ms = pymeshlab.MeshSet()
    adapter.add_layer(ms, MeshData(fr.vertices, fr.faces), "frame", set_as_current=True)
    body_id = ms.current_mesh_id()
    out = ms.generate_skeleton_by_geodesic_bands(add_graph_layer=True, save_skeleton=str(tmp_path / "s.json"))
    assert ms.current_mesh_id() == body_id and ms.mesh_number() == 3
    joints = np.array([out["joints"][n] for n in JOINT_NAMES])
    direct = initialise_skeleton(fr.vertices, fr.faces)
    np.testing.assert_allclose(joints, direct.skeleton.joints, atol=1e-9)
    ms.set_current_mesh(out["skeleton_mesh_id"])
    m = ms.current_mesh()
    assert m.vertex_number() == 20 and m.edge_number() == 19 and m.face_number() == 0
    np.testing.assert_allclose(m.vertex_matrix(), joints)
    np.testing.assert_allclose(read_skeleton(tmp_path / "s.json").joints, joints)
    # drawing a skeleton JSON file adds the same layer
    ms.set_current_mesh(body_id)
    drawn = ms.generate_skeleton_from_json_file(file_name=str(tmp_path / "s.json"))
    ms.set_current_mesh(drawn["skeleton_mesh_id"])
    np.testing.assert_allclose(ms.current_mesh().vertex_matrix(), joints)
    assert ms.current_mesh().edge_number() == 19


def test_filter_refusal_and_bad_json_raise_clear_errors(tmp_path):
    pymeshlab = pytest.importorskip("pymeshlab")
    import meshlab_filters  # noqa: F401
    from meshlab_filters.errors import InvalidSkeletonError

    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)
    with pytest.raises(SkeletonInitialisationError, match="extremity_count"):
        ms.generate_skeleton_by_geodesic_bands()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "tvm-skeleton", "version": 1, "joints": {"neck": [0, 0, 0]}}))
    with pytest.raises(InvalidSkeletonError, match=r"bad.json: joint 'head_top' is missing"):
        ms.generate_skeleton_from_json_file(file_name=str(bad))
    assert ms.mesh_number() == 1


def test_init_skeleton_command_writes_contract_json(tmp_path):
    pytest.importorskip("pymeshlab")
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.cli.main import main
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import read_skeleton

    fr = frame("walk", 1)
    frames = tmp_path / "frames"
    adapter.save_mesh(frames / "frame_0001.ply", MeshData(fr.vertices, fr.faces))
    fused = frame("touch", 30)
    adapter.save_mesh(frames / "frame_0030.ply", MeshData(fused.vertices, fused.faces))
    out = tmp_path / "out" / "skeleton.json"
    assert main(["init-skeleton", str(frames / "frame_0001.ply"), "--out", str(out), "--ply", str(tmp_path / "out" / "s.ply")]) == 0
    skel = read_skeleton(out)
    ref = initialise_skeleton(fr.vertices, fr.faces)
    np.testing.assert_allclose(skel.joints, ref.skeleton.joints, atol=1e-6 * fr.height)
    assert skel.extra["initialisation"]["method"] == "geodesic_bands"
    assert (tmp_path / "out" / "s.ply").is_file()
    # a fused frame: exit status 2, nothing written
    assert main(["init-skeleton", str(frames / "frame_0030.ply"), "--out", str(tmp_path / "out" / "fused.json")]) == 2
    assert not (tmp_path / "out" / "fused.json").exists()
    # never into the input folder
    assert main(["init-skeleton", str(frames / "frame_0001.ply"), "--out", str(frames / "s.json")]) == 2
    assert sorted(p.name for p in frames.iterdir()) == ["frame_0001.ply", "frame_0030.ply"]


def test_skeleton_layer_follows_the_layer_transform_of_its_mesh():
    pymeshlab = pytest.importorskip("pymeshlab")
    from meshlab_filters.meshlab.filters.skeleton import add_skeleton_layer

    fr = frame("turn360", 1)
    ms = pymeshlab.MeshSet()
    ms.create_sphere()
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    ms.set_matrix(transformmatrix=T, freeze=False)
    layer = add_skeleton_layer(ms, fr.skeleton)
    assert ms.current_mesh_id() != layer
    ms.set_current_mesh(layer)
    np.testing.assert_allclose(ms.current_mesh().transform_matrix(), T)
    np.testing.assert_allclose(ms.current_mesh().vertex_matrix(), fr.skeleton.joints)
