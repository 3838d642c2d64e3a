"""Property-based tests of the readers and validators: any input gives a result or our clear error, never a crash."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from meshlab_filters.meshlab import mlx
from meshlab_filters.model.body_model import JOINT_NAMES
from meshlab_filters.errors import InvalidMeshError, InvalidSkeletonError, PresetError
from meshlab_filters.model.skeleton import Skeleton, parse_skeleton_dict, read_skeleton
from meshlab_filters.model.validation import validate_mesh

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

xml_chars = st.sampled_from(list("<>/=\"' &;!?-[]abcFilterScriptParamnametypevalue0123456789\n\t"))
xmlish = st.lists(st.one_of(
    st.sampled_from(["<!DOCTYPE FilterScript>", "<FilterScript>", "</FilterScript>", "<filter name=\"Remove Duplicate Faces\"/>",
                     "<filter name=\"x\">", "</filter>", "<Param type=\"RichFloat\" name=\"a\" value=\"1\"/>",
                     "<Param type=\"RichInt\" name=\"b\" value=\"q\"/>", "<!ENTITY e \"x\">", "&e;", "<![CDATA[x]]>"]),
    st.text(xml_chars, max_size=12)), max_size=12).map("".join)


@FAST
@given(xmlish)
def test_mlx_reader_never_crashes(text):
    try:
        preset = mlx.read_preset("<" + text if not text.startswith("<") else text)
    except PresetError as exc:
        assert "<string>" in str(exc)
    else:
        assert isinstance(preset, mlx.Preset)


rich = st.sampled_from(["RichBool", "RichInt", "RichFloat", "RichString", "RichAbsPerc", "RichEnum"])
names = st.text(st.sampled_from(list("abcdefXYZ_")), min_size=1, max_size=8)


def _value(t, draw):
    if t == "RichBool":
        return draw(st.sampled_from(["true", "false"]))
    if t in ("RichInt", "RichEnum"):
        return str(draw(st.integers(-5, 5000)))
    if t in ("RichFloat", "RichAbsPerc"):
        return repr(draw(st.floats(-1e6, 1e6, allow_nan=False)))
    return draw(st.text(max_size=10).filter(lambda s: "\x00" not in s and all(ord(c) >= 32 or c in "\t" for c in s)))


@st.composite
def presets(draw):
    steps = []
    for _ in range(draw(st.integers(0, 5))):
        params = []
        for name in draw(st.lists(names, max_size=4, unique=True)):
            t = draw(rich)
            params.append(mlx.PresetParam({"type": t, "name": name, "value": _value(t, draw)}))
        steps.append(mlx.PresetStep(draw(names), params))
    return mlx.Preset(steps)


@FAST
@given(presets())
def test_mlx_write_read_write_is_identical(preset):
    text = mlx.preset_to_text(preset)
    again = mlx.read_preset(text)
    assert [s.name for s in again.steps] == [s.name for s in preset.steps]
    assert [[p.attributes for p in s.params] for s in again.steps] == [[p.attributes for p in s.params] for s in preset.steps]
    assert mlx.preset_to_text(again) == text


def _valid_joints(seed=0):
    rng = np.random.default_rng(seed)
    return {n: [float(x) for x in rng.normal(size=3)] for n in JOINT_NAMES}


json_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=5)),
                           lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=5), c, max_size=4)),
                           max_leaves=12)


@FAST
@given(json_values)
def test_skeleton_parser_never_crashes_on_any_json(value):
    try:
        parse_skeleton_dict(value, source="fuzz.json")
    except InvalidSkeletonError as exc:
        assert "fuzz.json" in str(exc)


@FAST
@given(st.sampled_from(JOINT_NAMES), st.sampled_from(["drop", "nan", "inf", "string", "short", "bool", "nested"]))
def test_each_broken_joint_is_named(joint, how):
    data = {"format": "tvm-skeleton", "version": 1, "joints": _valid_joints()}
    if how == "drop":
        del data["joints"][joint]
    else:
        data["joints"][joint] = {"nan": [math.nan, 0, 0], "inf": [0, math.inf, 0], "string": "1 2 3", "short": [1.0, 2.0],
                                 "bool": [True, 0, 0], "nested": [[1], [2], [3]]}[how]
    with pytest.raises(InvalidSkeletonError, match=f"'{joint}'"):
        parse_skeleton_dict(data, source="f.json")


def test_skeleton_file_round_trip_keeps_unknown_keys(tmp_path):
    from meshlab_filters.model.skeleton import write_skeleton

    data = {"format": "tvm-skeleton", "version": 1, "joints": _valid_joints(), "studio": {"take": 7}}
    sk = parse_skeleton_dict(data)
    write_skeleton(tmp_path / "s.json", sk)
    back = json.loads((tmp_path / "s.json").read_text())
    assert back["studio"] == {"take": 7}
    np.testing.assert_array_equal(read_skeleton(tmp_path / "s.json").joints, sk.joints)
    (tmp_path / "bad.json").write_text("{\"joints\": [1,")
    with pytest.raises(InvalidSkeletonError, match=r"bad.json: line 1: not valid JSON"):
        read_skeleton(tmp_path / "bad.json")


arrays = st.one_of(
    st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=4), max_size=6),
    st.lists(st.integers(-3, 10), max_size=9),
    st.just([]), st.just("not an array"), st.none())


@FAST
@given(arrays, arrays)
def test_mesh_validator_gives_a_mesh_or_a_clear_error(vertices, faces):
    try:
        v, f = validate_mesh(vertices, faces)
    except InvalidMeshError as exc:
        assert "expected" in str(exc)
    else:
        assert v.dtype == np.float64 and v.shape[1] == 3 and np.isfinite(v).all()
        assert f.dtype == np.int64 and f.shape[1] == 3 and f.min() >= 0 and f.max() < len(v)
