"""The options dataclasses (issue 14): one home for each default, one name for each knob, the resume record."""
from __future__ import annotations

import argparse
import dataclasses
import math

import pytest

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.options import Options
from meshlab_filters.registration.icp import ICPCriteria
from meshlab_filters.registration.options import LIMB_PARTS, TemporalRegistrationOptions
from meshlab_filters.segmentation.options import SegmentationOptions
from meshlab_filters.skeleton.options import RealignmentOptions
from meshlab_filters.tracking.options import TrackingOptions

ALL = (SegmentationOptions, RealignmentOptions, TrackingOptions, TemporalRegistrationOptions)


@pytest.mark.parametrize("cls", ALL)
def test_frozen_with_a_repr_that_reads_back_and_a_json_record(cls):
    o = cls()
    assert repr(o) == f"{cls.__name__}()" and eval(repr(o)) == o      # noqa: S307 - our own repr
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.__setattr__(dataclasses.fields(o)[0].name, None)
    record = o.record()
    assert record == dataclasses.asdict(o) or cls is TemporalRegistrationOptions  # tuples become lists
    assert cls.from_record(record) == o
    hash(o)


@pytest.mark.parametrize("cls", ALL)
def test_every_keyword_names_exactly_one_option(cls):
    names = cls.option_names()
    assert len(names) == len(set(names)), "a nested field shadows another: its keyword would be ambiguous"
    with pytest.raises(TypeError, match="unexpected keyword argument 'no_such_knob'"):
        cls.from_keywords(None, no_such_knob=1)
    with pytest.raises(TypeError, match="expected a"):
        cls.from_keywords(object())


def test_keyword_overrides_reach_the_nested_options():
    o = TrackingOptions.from_keywords(None, max_iterations=3, inward_rays=False, rigid_head=False)
    assert o.max_iterations == 3 and o.segmentation.inward_rays is False and o.realignment.rigid_head is False
    assert o.realignment.anatomical_limits is True            # the rest of tracking's realignment is kept
    given = TrackingOptions(segmentation=SegmentationOptions(hierarchy=False))
    both = TrackingOptions.from_keywords(given, inward_cosine=0.5)
    assert both.segmentation == SegmentationOptions(hierarchy=False, inward_cosine=0.5)
    assert TemporalRegistrationOptions.from_keywords(None, max_iterations=7).criteria == ICPCriteria(max_iterations=7)
    assert repr(o) == ("TrackingOptions(max_iterations=3, segmentation=SegmentationOptions(inward_rays=False), "
                       "realignment=RealignmentOptions(anatomical_limits=True))")


def test_tracking_turns_the_head_fit_and_the_anatomical_limits_on():
    assert RealignmentOptions().rigid_head is False and RealignmentOptions().anatomical_limits is False
    assert TrackingOptions().realignment == RealignmentOptions(rigid_head=True, anatomical_limits=True)


@pytest.mark.parametrize("cls, kw, where", [
    (SegmentationOptions, dict(inward_cosine=1.5), "SegmentationOptions.inward_cosine"),
    (SegmentationOptions, dict(inward_rays=1), "SegmentationOptions.inward_rays"),
    (SegmentationOptions, dict(min_patch_ratio=0), "SegmentationOptions.min_patch_ratio"),
    (RealignmentOptions, dict(max_bone_turn=-0.1), "RealignmentOptions.max_bone_turn"),
    (RealignmentOptions, dict(min_vertices=0), "RealignmentOptions.min_vertices"),
    (TrackingOptions, dict(predictor="spline"), "TrackingOptions.predictor"),
    (TrackingOptions, dict(max_iterations=-1), "TrackingOptions.max_iterations"),
    (TrackingOptions, dict(tolerance=math.nan), "TrackingOptions.tolerance"),
    (TrackingOptions, dict(segmentation={}), "TrackingOptions.segmentation"),
    (TemporalRegistrationOptions, dict(window=0), "TemporalRegistrationOptions.window"),
    (TemporalRegistrationOptions, dict(feature_percentile=0), "TemporalRegistrationOptions.feature_percentile"),
    (TemporalRegistrationOptions, dict(parts=("nose",)), "TemporalRegistrationOptions.parts"),
    (TemporalRegistrationOptions, dict(error="l1"), "TemporalRegistrationOptions.error"),
    (TemporalRegistrationOptions, dict(max_link_disagreement=0), "TemporalRegistrationOptions.max_link_disagreement"),
    (TemporalRegistrationOptions, dict(twist_only_parts=["tail"]), "TemporalRegistrationOptions.twist_only_parts"),
])
def test_a_bad_value_is_refused_with_what_was_expected(cls, kw, where):
    with pytest.raises(InvalidParameterError, match=where.replace(".", r"\.") + ": expected"):
        cls(**kw)


def test_values_are_normalised():
    o = TemporalRegistrationOptions(feature_percentile=20, twist_only_parts="limbs", parts=["head"])
    assert isinstance(o.feature_percentile, float) and o.twist_only_parts == LIMB_PARTS and o.parts == ("head",)
    assert TrackingOptions(fused_max_correction=math.inf).fused_max_correction == math.inf
    assert TrackingOptions(tolerance=0).tolerance == 0.0     # 0: run the whole budget


def test_the_old_name_of_the_feature_percentile_still_works():
    with pytest.warns(DeprecationWarning, match="feature_percentile"):
        o = TemporalRegistrationOptions.from_keywords(None, percentile=30)
    assert o.feature_percentile == 30.0


def test_the_core_functions_take_options_or_keywords():
    from meshlab_filters.segmentation.segment_by_skeleton import segment_by_skeleton
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(1, motion="turn360", frames=4, vertices=3000)
    a = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, options=SegmentationOptions(inward_rays=False))
    b = segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, inward_rays=False)
    assert (a.labels == b.labels).all()
    with pytest.raises(TypeError, match="inward_ray"):
        segment_by_skeleton(fr.vertices, fr.faces, fr.skeleton, inward_ray=False)


def test_the_track_command_has_one_option_per_field_with_the_class_defaults():
    from meshlab_filters.cli import track as track_command
    from meshlab_filters.cli.options import option_flag

    parser = argparse.ArgumentParser()
    track_command.add_arguments(parser)
    flags = {s for a in parser._actions for s in a.option_strings}
    for name in TrackingOptions.option_names():
        if name not in ("segmentation", "realignment"):
            assert option_flag(name) in flags, name
    args = parser.parse_args(["frames", "--out", "o"])
    assert track_command.track_options(args)["options"] == TrackingOptions()
    args = parser.parse_args(["frames", "--out", "o", "--no-aim-at-rings", "--fused-max-correction", "inf",
                              "--hold-second-frame", "--min-patch-ratio", "1"])
    assert track_command.track_options(args)["options"] == TrackingOptions(
        aim_at_rings=False, fused_max_correction=math.inf, hold_second_frame=True).replace(min_patch_ratio=1.0)


def test_options_base_is_shared():
    assert all(issubclass(c, Options) for c in ALL)


def test_a_tracked_folder_records_every_option_and_redoes_frames_when_one_changes(tmp_path):
    pytest.importorskip("pymeshlab")
    import json

    from meshlab_filters.pipeline.track_folder import track_folder
    from meshlab_filters.synthetic import generate_sequence

    seq = generate_sequence(tmp_path / "seq", motion="turn360", frames=2, vertices=2500, cameras=6, progress=False)
    init = seq / "gt" / "skeletons" / "frame_0001.json"
    out = tmp_path / "run"
    first = track_folder(seq / "frames", out, skeleton=init, max_iterations=2, progress=False)
    assert len(first.done) == 2
    params = json.loads((out / "report.json").read_text())["stages"]["track"]["parameters"]
    assert TrackingOptions.from_record({k: v for k, v in params.items() if k in TrackingOptions.option_names()}) \
        == TrackingOptions(max_iterations=2)
    assert params["segmentation"]["inward_rays"] is True and params["realignment"]["rigid_head"] is True
    again = track_folder(seq / "frames", out, skeleton=init, options=TrackingOptions(max_iterations=2), progress=False)
    assert len(again.skipped) == 2
    other = track_folder(seq / "frames", out, skeleton=init, max_iterations=2, inward_cosine=0.5, progress=False)
    assert len(other.done) == 2 and not other.skipped          # a nested switch changed: the frames are redone
