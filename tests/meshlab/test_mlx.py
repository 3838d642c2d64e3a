"""MLX presets: mixed built-in/custom runs, recording, round trips, and clear errors."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest

import meshlab_filters
from meshlab_filters.meshlab import adapter, mlx
from meshlab_filters.errors import PresetError

from conftest import make_frame

MIXED = """<!DOCTYPE FilterScript>
<FilterScript>
 <filter name="Remove Duplicate Faces"/>
 <filter name="Remove Isolated pieces (wrt Diameter)">
  <Param type="RichAbsPerc" name="MinComponentDiag" value="0.1" min="0" max="3" percentage="5"/>
  <Param type="RichBool" name="removeUnref" value="true"/>
 </filter>
 <filter name="Simplification: Fast Quadric Edge Collapse (fast-simplification)">
  <Param type="RichInt" name="target_face_count" value="1500"/>
 </filter>
 <filter name="Laplacian Smooth">
  <Param type="RichInt" name="stepSmoothNum" value="2"/>
  <Param type="RichBool" name="Boundary" value="true"/>
  <Param type="RichBool" name="cotangentWeight" value="true"/>
  <Param type="RichBool" name="Selected" value="false"/>
 </filter>
</FilterScript>
"""


def _meshset(seed=3, scale=1.0):
    d = make_frame(seed)
    d.vertices = d.vertices * scale
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(d), "frame")
    return ms


def test_mixed_preset_equals_the_same_steps_by_hand(tmp_path):
    path = tmp_path / "mixed.mlx"
    path.write_text(MIXED)
    a = _meshset()
    meshlab_filters.run_preset(a, path)
    b = _meshset()
    b.meshing_remove_duplicate_faces()
    b.meshing_remove_connected_component_by_diameter(mincomponentdiag=pymeshlab.PercentageValue(5), removeunref=True)
    b.meshing_decimation_fast_simplification(target_face_count=1500)
    b.apply_coord_laplacian_smoothing(stepsmoothnum=2, boundary=True, cotangentweight=True, selected=False)
    va, vb = a.current_mesh().vertex_matrix(), b.current_mesh().vertex_matrix()
    assert a.current_mesh().face_number() == b.current_mesh().face_number() == 1500
    np.testing.assert_allclose(va, vb, atol=1e-5)
    np.testing.assert_array_equal(a.current_mesh().face_matrix(), b.current_mesh().face_matrix())


def test_relative_distance_follows_the_mesh_unit(tmp_path):
    """5 % of the diagonal removes the floater in metres and in millimetres alike."""
    path = tmp_path / "mixed.mlx"
    path.write_text(MIXED)
    counts = []
    for scale in (1.0, 1000.0):
        ms = _meshset(scale=scale)
        meshlab_filters.run_preset(ms, path)
        counts.append(ms.current_mesh().vertex_number())
    assert counts[0] == counts[1]


def test_recorded_chain_replays_and_round_trips(tmp_path):
    path = tmp_path / "mixed.mlx"
    path.write_text(MIXED)
    ms = _meshset()
    ms.clear_filter_script()
    ms.meshing_remove_duplicate_vertices()          # by hand, built-in
    meshlab_filters.run_preset(ms, path)            # preset: built-in, custom, built-in
    ms.meshing_decimation_fast_simplification(target_ratio=0.5)   # by hand, custom
    saved = tmp_path / "chain.mlx"
    meshlab_filters.save_filter_script(ms, saved)
    names = [s.name for s in mlx.read_preset(saved).steps]
    assert names == ["Remove Duplicate Vertices", "Remove Duplicate Faces", "Remove Isolated pieces (wrt Diameter)",
                     "Simplification: Fast Quadric Edge Collapse (fast-simplification)", "Laplacian Smooth",
                     "Simplification: Fast Quadric Edge Collapse (fast-simplification)"]
    # relative distance survives the record
    step = mlx.read_preset(saved).steps[2]
    assert step.param("MinComponentDiag").attributes["percentage"] == "5"
    # save -> load -> save is identical
    again = tmp_path / "again.mlx"
    mlx.write_preset(again, mlx.read_preset(saved))
    assert again.read_text() == saved.read_text()
    # replaying the saved chain gives the same mesh
    replay = _meshset()
    meshlab_filters.run_preset(replay, saved)
    np.testing.assert_allclose(replay.current_mesh().vertex_matrix(), ms.current_mesh().vertex_matrix(), atol=1e-5)


def test_builtin_only_preset_runs_through_pymeshlabs_own_loader():
    """The shipped cleanup preset is plain MeshLab: pymeshlab's loader runs it.

    MeshLab reads the absolute ``value``; on a mesh whose diagonal is 2 it
    equals the preset's 2 %, so both runs must agree exactly.
    """
    def unit_diag():
        ms = _meshset()
        d = ms.current_mesh().bounding_box().diagonal()
        ms.compute_matrix_from_scaling_or_normalization(axisx=2.0 / d, uniformflag=True, freeze=True)
        return ms

    a = unit_diag()
    assert a.current_mesh().bounding_box().diagonal() == pytest.approx(2.0)
    a.load_filter_script(str(mlx.shipped_preset_path("cleanup")))
    a.apply_filter_script()
    b = unit_diag()
    meshlab_filters.run_preset(b, "cleanup")
    assert a.current_mesh().vertex_number() == b.current_mesh().vertex_number()
    np.testing.assert_allclose(a.current_mesh().vertex_matrix(), b.current_mesh().vertex_matrix())
    # the floater (diameter 2 % of ...) is gone and the duplicated faces too
    assert a.current_mesh().face_number() < _meshset().current_mesh().face_number()


@pytest.mark.parametrize("text, message", [
    ("<FilterScript><filter name='Remove Duplicate Faces'>", r"line 1: malformed XML"),
    ("<!DOCTYPE FilterScript>\n<FilterScript>\n <filter name='No Such Filter'/>\n</FilterScript>", r"line 3: unknown filter 'No Such Filter'"),
    ("<FilterScript>\n<filter name='Simplification: Fast Quadric Edge Collapse (fast-simplification)'>\n"
     "<Param type='RichInt' name='faces' value='3'/></filter></FilterScript>", r"line 3: unknown parameter 'faces'"),
    ("<FilterScript>\n<filter name='Merge Close Vertices'>\n<Param type='RichAbsPerc' name='Thresholdd' value='1'/>"
     "</filter></FilterScript>", r"line 3: unknown parameter 'Thresholdd' for MeshLab filter"),
    ("<FilterScript>\n<filter name='Simplification: Fast Quadric Edge Collapse (fast-simplification)'>\n"
     "<Param type='RichInt' name='target_face_count' value='many'/></filter></FilterScript>", r"line 3: .*expected an integer, got 'many'"),
    ("<FilterScript>\n<filter name='Simplification: Fast Quadric Edge Collapse (fast-simplification)'>\n"
     "<Param type='RichString' name='target_ratio' value='0.5'/></filter></FilterScript>", r"line 3: .*expected type RichDynamicFloat/RichFloat, got RichString"),
    ("<FilterScript>\n<filter name='X'>\n<Param type='RichWhatever' name='a' value='1'/></filter></FilterScript>", r"line 3: .*unknown type 'RichWhatever'"),
    ("<Script/>", r"expected root element <FilterScript>"),
])
def test_bad_presets_give_clear_errors(tmp_path, text, message):
    path = tmp_path / "bad.mlx"
    path.write_text(text)
    ms = _meshset()
    with pytest.raises(PresetError, match=message) as info:
        meshlab_filters.run_preset(ms, path)
    assert str(path) in str(info.value)


def test_missing_preset_file(tmp_path):
    with pytest.raises(PresetError, match="no such preset file"):
        mlx.read_preset(tmp_path / "nope.mlx")
    with pytest.raises(PresetError, match="no shipped preset of that name"):
        mlx.read_preset("no_such_preset")


def test_hostile_xml_is_refused(tmp_path):
    bomb = ('<?xml version="1.0"?>\n<!DOCTYPE FilterScript [\n <!ENTITY a "aaaaaaaaaa">\n <!ENTITY b "&a;&a;&a;&a;&a;&a;">\n]>\n'
            '<FilterScript><filter name="&b;"/></FilterScript>')
    external = ('<?xml version="1.0"?>\n<!DOCTYPE FilterScript [<!ENTITY x SYSTEM "file:///etc/passwd">]>\n'
                '<FilterScript><filter name="&x;"/></FilterScript>')
    for text in (bomb, external):
        p = tmp_path / "hostile.mlx"
        p.write_text(text)
        with pytest.raises(PresetError, match="refused hostile XML"):
            mlx.read_preset(p)


def test_every_rich_type_reads_and_writes(tmp_path):
    text = """<!DOCTYPE FilterScript>
<FilterScript>
 <filter name="Any">
  <Param type="RichBool" name="b" value="true"/>
  <Param type="RichInt" name="i" value="3"/>
  <Param type="RichFloat" name="f" value="0.5"/>
  <Param type="RichString" name="s" value="x &lt; y"/>
  <Param type="RichAbsPerc" name="d" value="0.2" min="0" max="2" percentage="1.5"/>
  <Param type="RichDynamicFloat" name="df" value="0.3" min="0" max="1"/>
  <Param type="RichEnum" name="e" value="1" enum_cardinality="2" enum_val0="a" enum_val1="b"/>
  <Param type="RichColor" name="c" R="10" G="20" B="30" A="255"/>
  <Param type="RichMatrix44f" name="m" val0="1" val1="0" val2="0" val3="0" val4="0" val5="1" val6="0" val7="0" val8="0" val9="0" val10="1" val11="0" val12="0" val13="0" val14="0" val15="1"/>
  <Param type="RichPosition" name="p" x="1" y="2" z="3"/>
  <Param type="RichDirection" name="dir" x="0" y="0" z="1"/>
  <Param type="RichMesh" name="mesh" value="0"/>
  <Param type="RichOpenFile" name="in" value="a.ply"/>
  <Param type="RichSaveFile" name="out" value="b.ply"/>
 </filter>
</FilterScript>
"""
    p = tmp_path / "all.mlx"
    p.write_text(text)
    preset = mlx.read_preset(p)
    assert [q.type for q in preset.steps[0].params][:3] == ["RichBool", "RichInt", "RichFloat"]
    assert preset.steps[0].param("s").value == "x < y"
    assert mlx.preset_to_text(preset) == text
