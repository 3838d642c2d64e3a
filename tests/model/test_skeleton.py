"""The Skeleton model and its JSON validator (issue 4, contract skeleton JSON v1)."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from meshlab_filters.model.body_model import BONES, JOINT_NAMES, PART_NAMES, SUBPARTS
from meshlab_filters.errors import InvalidSkeletonError
from meshlab_filters.model.skeleton import (Skeleton, parse_skeleton_dict, read_skeleton, skeleton_distance,
                                      write_skeleton, write_skeleton_ply)


def _joints() -> np.ndarray:
    """A plausible standing skeleton (height ~1.7, z up, facing -y: nothing assumes y-up)."""
    j = {
        "head_top": (0, 0, 1.70), "neck": (0, 0, 1.50), "chest": (0, 0, 1.30), "pelvis": (0, 0, 0.90),
        "l_shoulder": (0.19, 0, 1.45), "l_elbow": (0.25, 0, 1.18), "l_wrist": (0.30, 0, 0.94), "l_hand_tip": (0.33, 0, 0.82),
        "r_shoulder": (-0.19, 0, 1.45), "r_elbow": (-0.25, 0, 1.18), "r_wrist": (-0.30, 0, 0.94), "r_hand_tip": (-0.33, 0, 0.82),
        "l_hip": (0.09, 0, 0.86), "l_knee": (0.10, 0, 0.47), "l_ankle": (0.10, 0, 0.08), "l_toe": (0.10, -0.13, 0.03),
        "r_hip": (-0.09, 0, 0.86), "r_knee": (-0.10, 0, 0.47), "r_ankle": (-0.10, 0, 0.08), "r_toe": (-0.10, -0.13, 0.03),
    }
    return np.array([j[n] for n in JOINT_NAMES], float)


def _doc() -> dict:
    return Skeleton(_joints()).to_dict()


def _write(tmp_path, doc, name="skel.json"):
    p = tmp_path / name
    p.write_text(json.dumps(doc) if not isinstance(doc, str) else doc, encoding="utf-8")
    return p


# -- the model ---------------------------------------------------------------
def test_model_tables_and_graph():
    s = Skeleton(_joints())
    assert s.joints.shape == (20, 3) and s.joints.dtype == np.float64
    assert len(s.bones) == len(BONES) == 19 and s.parts == PART_NAMES and s.subparts == SUBPARTS
    g = s.graph()
    import networkx as nx

    assert nx.is_tree(g) and g.number_of_nodes() == 20 and g.number_of_edges() == 19
    assert g.edges["l_knee", "l_ankle"]["part"] == "l_lower_leg"
    assert g.edges["l_knee", "l_ankle"]["length"] == pytest.approx(np.linalg.norm(s["l_ankle"] - s["l_knee"]))
    np.testing.assert_allclose(s["l_elbow"], (0.25, 0, 1.18))
    starts, ends, ids = s.bone_segments()
    assert starts.shape == ends.shape == (19, 3) and set(ids) == set(range(1, 16))
    r = repr(s)
    assert "20 joints" in r and "19 bones" in r and "15 parts" in r and "height" in r


def test_height_does_not_depend_on_pose_axis_or_unit():
    s = Skeleton(_joints())
    R = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], float)  # z-up -> y-up, say
    t = Skeleton(1000.0 * s.joints @ R.T + 5.0)
    assert t.height() == pytest.approx(1000.0 * s.height())
    assert 1.4 < s.height() < 1.8


def test_unknown_joint_access_names_the_choices():
    with pytest.raises(KeyError, match="unknown joint 'l_foot'.*head_top"):
        Skeleton(_joints())["l_foot"]


def test_bone_lengths_fixed_but_interior_lengths_flexible():
    s = Skeleton(_joints())
    lengths = {k: 2 * v for k, v in s.bone_lengths().items()}
    t = s.with_bone_lengths(lengths)
    got = t.bone_lengths()
    for key, L in lengths.items():
        if key in (("neck", "head_top"), ("pelvis", "chest")):
            assert got[key] == pytest.approx(s.bone_lengths()[key])    # flexible: kept
        else:
            assert got[key] == pytest.approx(L)
    # directions are kept
    d0 = s["l_knee"] - s["l_hip"]
    d1 = t["l_knee"] - t["l_hip"]
    np.testing.assert_allclose(d1 / np.linalg.norm(d1), d0 / np.linalg.norm(d0), atol=1e-12)


def test_edge_mesh_is_the_kinematic_tree():
    v, e = Skeleton(_joints()).as_edge_mesh()
    assert v.shape == (20, 3) and e.shape == (19, 2)
    assert {tuple(sorted((JOINT_NAMES[a], JOINT_NAMES[b]))) for a, b in e} == {tuple(sorted((a, b))) for _, a, b in BONES}


# -- JSON round trip -------------------------------------------------------
def test_round_trip_keeps_values_markers_rotations_and_unknown_keys(tmp_path):
    doc = _doc()
    doc["subject"] = {"name": "A", "notes": [1, 2, 3]}
    doc["markers"] = {"head": [0.05, 0.0, 1.6]}
    th = 0.3
    doc["rotations"] = {"l_hand": [[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]]}
    p = _write(tmp_path, doc)
    s = read_skeleton(p)
    assert s.extra == {"subject": {"name": "A", "notes": [1, 2, 3]}}
    out = tmp_path / "out" / "again.json"
    write_skeleton(out, s)
    back = json.loads(out.read_text())
    assert back["subject"] == doc["subject"] and back["format"] == "tvm-skeleton" and back["version"] == 1
    t = read_skeleton(out)
    np.testing.assert_array_equal(t.joints, s.joints)
    np.testing.assert_allclose(t.markers["head"], [0.05, 0.0, 1.6])
    np.testing.assert_allclose(t.rotations["l_hand"], np.array(doc["rotations"]["l_hand"]))
    assert skeleton_distance(s, t).max() == 0.0
    assert not list(out.parent.glob(".*tmp*"))  # atomic write leaves no temporary


def test_skeleton_ply_is_an_edge_mesh_meshlab_reads(tmp_path):
    pymeshlab = pytest.importorskip("pymeshlab")
    s = Skeleton(_joints())
    p = tmp_path / "skel.ply"
    write_skeleton_ply(p, s)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(p))
    m = ms.current_mesh()
    assert m.vertex_number() == 20 and m.edge_number() == 19
    np.testing.assert_allclose(m.vertex_matrix(), s.joints)
    got = {tuple(sorted(e)) for e in m.edge_matrix().tolist()}
    assert got == {tuple(sorted(e)) for e in s.as_edge_mesh()[1].tolist()}


# -- the validator: each kind of bad JSON -> one clear error --------------------
def _bad(tmp_path, mutate):
    doc = copy.deepcopy(_doc())
    mutate(doc)
    return _write(tmp_path, doc)


@pytest.mark.parametrize("mutate, pattern", [
    (lambda d: d["joints"].pop("l_knee"), r"joint 'l_knee' is missing"),
    (lambda d: d["joints"].update(l_finger=[0, 0, 0]), r"unknown joint 'l_finger'"),
    (lambda d: d["joints"].update(r_elbow=[0.1, 0.2]), r"joint 'r_elbow'.*\[x, y, z\].*got 2 values"),
    (lambda d: d["joints"].update(r_elbow=[0.1, 0.2, 0.3, 0.4]), r"joint 'r_elbow'.*got 4 values"),
    (lambda d: d["joints"].update(neck="0 0 1.5"), r"joint 'neck'.*expected a list.*got str"),
    (lambda d: d["joints"].update(neck=[0, "1.5", 0]), r"joint 'neck'.*expected numbers, got str"),
    (lambda d: d["joints"].update(neck=[0, True, 0]), r"joint 'neck'.*expected numbers, got bool"),
    (lambda d: d["joints"].update(l_wrist=d["joints"]["l_elbow"]), r"zero length.*'l_elbow' and 'l_wrist'"),
    (lambda d: d.update(joints=[[0, 0, 0]] * 20), r"expected \"joints\": an object"),
    (lambda d: d.pop("joints"), r"expected \"joints\".*found nothing"),
    (lambda d: d.update(format="obj-skeleton"), r"expected \"format\": \"tvm-skeleton\""),
    (lambda d: d.update(version=2), r"expected \"version\": 1, found 2"),
    (lambda d: d.update(markers={"tail": [0, 0, 0]}), r"marker of unknown part 'tail'"),
    (lambda d: d.update(rotations={"head": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}), r"rotation 'head'.*proper rotation"),
    (lambda d: d.update(rotations={"head": [[1, 0, 0], [0, 1, 0]]}), r"rotation 'head'.*3×3"),
], ids=["missing", "extra", "short", "long", "string", "string-coordinate", "bool", "zero-length", "joints-list",
        "no-joints", "format", "version", "marker-part", "rotation-not-rotation", "rotation-shape"])
def test_each_bad_skeleton_json_is_refused_naming_file_and_joint(tmp_path, mutate, pattern):
    p = _bad(tmp_path, mutate)
    with pytest.raises(InvalidSkeletonError, match=pattern) as info:
        read_skeleton(p)
    assert str(p) in str(info.value)  # names the file


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_nan_or_inf_joint_is_refused(tmp_path, token):
    text = json.dumps(_doc())
    head = json.dumps(_doc()["joints"]["l_ankle"])
    text = text.replace(f'"l_ankle": {head}', f'"l_ankle": [0.1, {token}, 0.08]', 1)
    assert token in text
    p = _write(tmp_path, text)
    with pytest.raises(InvalidSkeletonError, match=r"joint 'l_ankle'.*finite") as info:
        read_skeleton(p)
    assert str(p) in str(info.value)


def test_invalid_json_and_missing_file_name_the_file(tmp_path):
    p = _write(tmp_path, '{"format": "tvm-skeleton",\n "joints": {')
    with pytest.raises(InvalidSkeletonError, match=r"skel.json: line 2: not valid JSON"):
        read_skeleton(p)
    with pytest.raises(InvalidSkeletonError, match=r"nope.json: cannot read"):
        read_skeleton(tmp_path / "nope.json")
    p = _write(tmp_path, "[1, 2, 3]", name="list.json")
    with pytest.raises(InvalidSkeletonError, match=r"list.json: expected a JSON object, got list"):
        read_skeleton(p)


def test_array_constructor_validates_too():
    j = _joints()
    with pytest.raises(InvalidSkeletonError, match=r"shape \(20, 3\), got \(19, 3\)"):
        Skeleton(j[:19])
    j2 = j.copy()
    j2[3, 1] = np.nan
    with pytest.raises(InvalidSkeletonError, match="joint 'pelvis'.*NaN"):
        Skeleton(j2)
    with pytest.raises(InvalidSkeletonError, match="expected joints as a"):
        Skeleton("not joints")
    with pytest.raises(InvalidSkeletonError, match=r"<memory>: joint 'neck' is missing"):
        doc = _doc()
        del doc["joints"]["neck"]
        parse_skeleton_dict(doc, source="<memory>")
