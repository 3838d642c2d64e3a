"""Custom filters are MeshSet methods, typed like pymeshlab's, and listed like them."""
from __future__ import annotations

import numpy as np
import pymeshlab
import pytest

import meshlab_filters
from meshlab_filters.meshlab import adapter, registry
from meshlab_filters.errors import FilterParameterError
from meshlab_filters.meshlab.registry import Param, custom_filter

from conftest import make_frame


def test_every_custom_filter_is_a_meshset_method_and_listed():
    names = meshlab_filters.filter_list()
    assert "meshing_decimation_fast_simplification" in names
    builtin = set(pymeshlab.filter_list())
    for name in names:
        assert callable(getattr(pymeshlab.MeshSet, name)), name
        assert name not in builtin
        assert registry._NAME_GRAMMAR.match(name), name
        spec = registry.get_filter(name)
        assert spec.display_name and spec.description and spec.category


def test_print_functions_mirror_pymeshlab(capsys):
    meshlab_filters.print_filter_list()
    meshlab_filters.print_filter_parameter_list("meshing_decimation_fast_simplification")
    out = capsys.readouterr().out
    assert "meshing_decimation_fast_simplification" in out
    assert "target_face_count : int = 30000" in out


def test_wrong_parameter_name_and_type_give_pymeshlab_like_errors():
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(make_frame(1, subdiv=2)), "m")
    with pytest.raises(FilterParameterError, match="Parameter bogus not found for filter meshing_decimation_fast_simplification"):
        ms.meshing_decimation_fast_simplification(bogus=3)
    with pytest.raises(FilterParameterError, match="expected float, got str"):
        ms.meshing_decimation_fast_simplification(target_ratio="half")
    with pytest.raises(FilterParameterError, match="expected int, got bool"):
        ms.meshing_decimation_fast_simplification(target_face_count=True)


def test_name_grammar_and_collisions_are_refused():
    with pytest.raises(ValueError, match="grammar"):
        custom_filter("DoSegmentation", display_name="x", category="c", description="d")
    with pytest.raises(ValueError, match="declared twice"):
        custom_filter("meshing_decimation_fast_simplification", display_name="other", category="c", description="d")(lambda ms: None)
    # a name that is a pymeshlab built-in is refused when filters are installed
    custom_filter("meshing_remove_duplicate_faces", display_name="Clash (test)", category="c", description="d")(lambda ms: None)
    try:
        with pytest.raises(RuntimeError, match="collides with pymeshlab's built-in"):
            registry.install_filters()
    finally:
        spec = registry._REGISTRY.pop("meshing_remove_duplicate_faces")
        registry._BY_DISPLAY.pop(spec.display_name)
    registry.install_filters()


def test_distance_parameters_absolute_or_relative_to_the_diagonal():
    seen = {}

    @custom_filter("get_distance_probe_for_test", display_name="Distance probe (test)", category="Test",
                   description="records its distance", params=[Param("max_distance", "distance", ("percentage", 10.0), "d")])
    def _probe(ms, *, max_distance):
        seen["d"] = max_distance
        return {"d": max_distance}

    registry.install_filters()
    try:
        ms = pymeshlab.MeshSet()
        ms.create_cube(size=2.0)  # diagonal 2*sqrt(3)
        diag = ms.current_mesh().bounding_box().diagonal()
        assert ms.get_distance_probe_for_test()["d"] == pytest.approx(0.1 * diag)
        assert ms.get_distance_probe_for_test(max_distance=pymeshlab.PercentageValue(50))["d"] == pytest.approx(0.5 * diag)
        assert ms.get_distance_probe_for_test(max_distance=pymeshlab.PureValue(0.25))["d"] == pytest.approx(0.25)
        assert ms.get_distance_probe_for_test(max_distance=0.3)["d"] == pytest.approx(0.3)
        with pytest.raises(FilterParameterError, match="PercentageValue, PureValue or float"):
            ms.get_distance_probe_for_test(max_distance="far")
    finally:
        spec = registry._REGISTRY.pop("get_distance_probe_for_test")
        registry._BY_DISPLAY.pop(spec.display_name)
        delattr(pymeshlab.MeshSet, "get_distance_probe_for_test")


def test_write_vertex_results_lands_where_meshlab_users_look():
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)
    ms.clear_filter_script()
    n = ms.current_mesh().vertex_number()
    rng = np.random.default_rng(0)
    q = rng.random(n)
    c = rng.random((n, 3))
    sel = q > 0.7
    adapter.write_vertex_results(ms, quality=q, colors=c, selection=sel, attributes={"part": np.arange(n) % 16})
    m = ms.current_mesh()
    np.testing.assert_allclose(m.vertex_scalar_array(), q)
    np.testing.assert_allclose(m.vertex_color_matrix()[:, :3], c, atol=1 / 255)
    np.testing.assert_array_equal(m.vertex_selection_array(), sel)
    np.testing.assert_array_equal(m.vertex_custom_scalar_attribute_array("part"), np.arange(n) % 16)
    # overwrite an existing attribute; quality stays
    adapter.write_vertex_results(ms, attributes={"part": np.full(n, 3.0)})
    m = ms.current_mesh()
    np.testing.assert_array_equal(m.vertex_custom_scalar_attribute_array("part"), 3.0)
    np.testing.assert_allclose(m.vertex_scalar_array(), q)
    # nothing of this is recorded as a filter, and no temporary layer stays
    assert registry.builtin_script_length(ms) == 0
    assert ms.mesh_number() == 1


def test_readme_filter_table_is_up_to_date():
    from pathlib import Path

    from meshlab_filters.meshlab.docs_tables import update_readme_text

    readme = Path(__file__).resolve().parents[2] / "README.md"
    text = readme.read_text(encoding="utf-8")
    assert update_readme_text(text) == text, "run: python scripts/update_readme.py"


def test_renamed_filters_keep_their_old_names_as_deprecated_aliases():
    """Layer-creating filters are generate_* (pymeshlab's grammar); the old names still work and warn."""
    renamed = {"compute_skeleton_by_segmentation_realignment": "generate_skeleton_by_segmentation_realignment",
               "compute_skeleton_by_geodesic_bands_in_fused_regions":
                   "generate_skeleton_by_geodesic_bands_in_fused_regions"}
    assert registry.deprecated_names() == renamed
    names = meshlab_filters.filter_list()
    for old, new in renamed.items():
        assert new in names and old not in names
        assert registry.get_filter(old) is registry.get_filter(new)
        assert callable(getattr(pymeshlab.MeshSet, old)) and "Deprecated" in getattr(pymeshlab.MeshSet, old).__doc__
    # MLX presets name filters by display name, which the rename did not change
    assert registry.find_by_display_name("Skeleton: Realign to Segmentation (thesis 4.3)").name == \
        "generate_skeleton_by_segmentation_realignment"
    assert registry.find_by_display_name("Skeleton: Re-extract Fused Limbs from Geodesic Bands (thesis 4.3.1)").name == \
        "generate_skeleton_by_geodesic_bands_in_fused_regions"


def test_a_deprecated_name_warns_names_the_new_one_and_records_the_new_one():
    @custom_filter("get_alias_probe_for_test", display_name="Alias probe (test)", category="Test",
                   description="returns one", params=[Param("k", "int", 1, "k")])
    def _probe(ms, *, k):
        return {"k": k}

    registry.deprecated_alias("compute_alias_probe_for_test", "get_alias_probe_for_test")
    registry.install_filters()
    try:
        ms = pymeshlab.MeshSet()
        ms.create_cube()
        with pytest.warns(DeprecationWarning, match="now called get_alias_probe_for_test") as caught:
            assert ms.compute_alias_probe_for_test(k=3) == {"k": 3}
        assert caught[0].filename == __file__  # the warning points at the caller
        assert [s.name for s in registry.recorded_steps(ms)] == ["get_alias_probe_for_test"]
        assert "compute_alias_probe_for_test" not in meshlab_filters.filter_list()
        with pytest.raises(ValueError, match="declared twice"):
            registry.deprecated_alias("compute_alias_probe_for_test", "get_alias_probe_for_test")
    finally:
        spec = registry._REGISTRY.pop("get_alias_probe_for_test")
        registry._BY_DISPLAY.pop(spec.display_name)
        registry._ALIASES.pop("compute_alias_probe_for_test")
        for name in ("get_alias_probe_for_test", "compute_alias_probe_for_test"):
            delattr(pymeshlab.MeshSet, name)


def test_one_record_per_meshset_holds_custom_steps_and_preset_annotations(tmp_path):
    """The custom steps and the relative distances of preset steps live in one record, dropped with the MeshSet."""
    import gc

    from meshlab_filters.meshlab import mlx

    assert not hasattr(registry, "_history") and not hasattr(mlx, "_annotations")
    preset = tmp_path / "p.mlx"
    preset.write_text('<!DOCTYPE FilterScript>\n<FilterScript>\n'
                      ' <filter name="Remove Isolated pieces (wrt Diameter)">\n'
                      '  <Param type="RichAbsPerc" name="MinComponentDiag" value="0.1" min="0" max="3" percentage="5"/>\n'
                      ' </filter>\n'
                      ' <filter name="Simplification: Fast Quadric Edge Collapse (fast-simplification)">\n'
                      '  <Param type="RichInt" name="target_face_count" value="500"/>\n'
                      ' </filter>\n</FilterScript>\n')
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(make_frame(1, subdiv=2)), "m")
    mlx.run_preset(ms, preset)
    record = registry.meshset_record(ms)
    assert [s.name for s in record.steps] == ["meshing_decimation_fast_simplification"]
    assert record.annotations == {0: {"MinComponentDiag": "5"}}
    assert record.steps is registry.recorded_steps(ms) and record.annotations is mlx.builtin_annotations(ms)
    n = len(registry._records)
    del ms, record
    gc.collect()
    assert len(registry._records) == n - 1
