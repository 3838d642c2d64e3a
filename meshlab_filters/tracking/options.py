"""The knobs of tracking (thesis chapter 4, Fig. 4.9): :class:`TrackingOptions`.

Kept apart from :mod:`meshlab_filters.tracking.track_frame` (which re-exports
it) so that the command line can declare its options without importing the
algorithms and scipy.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.options import Options, check_bool, check_choice, check_int, check_number
from meshlab_filters.segmentation.options import SegmentationOptions
from meshlab_filters.skeleton.options import RealignmentOptions
from meshlab_filters.skeleton.predict_motion import PREDICTORS

__all__ = ["TrackingOptions"]


def _tracking_realignment() -> RealignmentOptions:
    """The realignment of tracking: :class:`RealignmentOptions` with the head fit and the anatomical limits on."""
    return RealignmentOptions(rigid_head=True, anatomical_limits=True)


@dataclass(frozen=True, repr=False)
class TrackingOptions(Options):
    """How a sequence is tracked: the recursion of each frame (thesis Fig. 4.9) and the sequence's switches.

    :func:`~meshlab_filters.tracking.track_frame.track_frame` reads the recursion's fields; ``predictor``, ``color`` and
    ``hold_second_frame`` are the sequence's (:class:`~meshlab_filters.tracking.track_frame.SequenceTracker`,
    :func:`meshlab_filters.pipeline.track_folder.track_folder`). ``record()`` of
    these options is what a tracked folder records in ``report.json`` and compares
    on resume. Keyword overrides (``track_frame(..., inward_cosine=0.5)``,
    ``SequenceTracker(rigid_head=False)``) reach the fields of ``segmentation``
    and ``realignment`` by name.

    Parameters
    ----------
    predictor : {"previous", "linear", "bezier"}
        Motion predictor for the next frame's starting skeleton (:mod:`~meshlab_filters.skeleton.predict_motion`).
    max_iterations : int
        Largest number of realignments per frame.
    tolerance : float
        Stop when no joint moves more than this fraction of body height (>= 0; 0: run
        every realignment of the budget).
    color : bool
        Colour refinement of part boundaries (thesis 4.2.4) with histograms learnt
        from the tracked frames (needs vertex colours).
    realign : bool
        Realign the skeleton to each segmentation (off: segment once with the starting skeleton).
    fused_iterations : int
        When limbs are fused (a fused region other than the two legs at the
        crotch), at most this many realignments run: the segments of fused limbs
        are unreliable, the motion prediction less so.
    fused_max_correction : float
        When limbs are fused, no joint moves farther than this fraction of body
        height from the starting skeleton (> 0; ``inf``: no limit).
    hold_second_frame : bool
        Apply ``fused_iterations`` and ``fused_max_correction`` to the second frame
        too. Off by default: its start is only the first frame's pose (no motion to
        predict from yet), so a fast limb is far from its start and a false "fused"
        call from that start would hold it there.
    realignment_inward_cosine : float
        Inward cone of the segmentations made during the recursion, in [-1, 1] (0:
        the thesis's half-space; 0.35: a cone of half-angle ≈ 70°). The half-space
        lets the trunk and thigh surface next to a hand or forearm pressed against
        them pull the limb's bones off (MakeHuman ``touch``: wrists 5-7% of height
        off), a narrow cone (>= 0.45) lets a limb lying against the trunk sink into
        it over the realignments. The final segmentation uses ``segmentation``
        (cone 0.65 by default) and keeps the fused regions the recursion found.
    follow_fused_extremities : bool
        Hands and feet whose segment touches a part they are not joined to
        (:func:`~meshlab_filters.tracking.track_frame.fused_extremities`) keep their reference angle to the forearm
        or lower leg during realignment instead of aiming at their segment.
        Off by default: on MakeHuman ``touch`` it lowers the worst joint error
        from 11.5% to 6.8% of height but costs 0.1-0.2 point of accuracy
        (docs/benchmarks/segmentation.md).
    aim_at_rings : bool
        Upper arms and forearms aim at their border ring with the next segment
        (``edges`` of :func:`~meshlab_filters.skeleton.realign_to_segmentation.realign_skeleton`)
        when the ring can be trusted (the arm fused with nothing and not lying against
        the trunk or a leg: ``track_frame.trusted_ring_parts``).
    recover_limbs : bool
        Before each frame's recursion, find the free limbs again from the surface
        (:mod:`~meshlab_filters.tracking.find_limbs_from_extremities`: geodesic extremities
        assigned to the limbs by their roots, joints at the bands calibrated on frame 1) and start
        every limb whose found joints are farther than ``recover_distance`` from the prediction
        from the found ones. Real motion at 10 fps moves a hand up to a third of the body height
        between frames; no prediction follows that. A limb touching the body has no extremity
        and keeps its prediction.
    reanchor_trunk : bool
        Before each frame's recursion, move the starting skeleton back onto the body when its trunk
        is out of the surface and the surface's centroid is farther than 8 % of the height from
        where the trunk puts it on frame 1
        (:func:`~meshlab_filters.tracking.reanchor_trunk.reanchor_trunk`: a wrong frame, a jump);
        and on frames with no motion to predict from (frame 2, the frame after a lost one) move the
        start as the surface's centroid moved.
    correct_sides : bool
        Before each frame's recursion, exchange left and right arms (or legs) that sit on the wrong
        side of the facing direction the feet give
        (:func:`~meshlab_filters.tracking.reanchor_trunk.correct_sides`).
    keep_better_start : bool
        After each frame's recursion (frames after the first), keep its start instead when the
        recursion's skeleton explains the surface more than 5 % worse (mean distance of the
        vertices to their nearest bone): wrong labels can drag a well-started limb onto the head
        or the trunk.
    reinitialise : bool
        After the recursion of each frame the tracker corrected much (trunk moved back, sides
        exchanged, a limb found 15 % of the height away, the recursion dropped) or has a part of
        confidence below 0.5 in (frames after the first), initialise the frame on its own
        (:func:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton`); when it is
        well defined (score >= 0.8) and its joints are farther than ``reinitialise_distance`` on average
        from the tracked ones, track the frame again from it and keep whichever skeleton explains the
        surface better (mean vertex-to-bone distance). A lost skeleton is found again on the next
        well-defined frame.
    reinitialise_distance : float
        Mean joint distance, as a fraction of the body height, above which the initialisation is tried
        (> 0).
    recover_distance : float
        Fraction of the body height a found limb joint must differ from the prediction by to
        replace it (> 0).
    keep_limbs_inside : bool
        After each frame's recursion (frames after the first), a limb whose bones leave the closed
        surface by more than ``inside_tolerance`` is placed as the frame's start, the previous frame
        (carried by the limb's root) or its extremity places it, whichever is inside and explains the
        surface near it best (:func:`~meshlab_filters.tracking.keep_limbs_inside.keep_limbs_inside`). The
        frame's labels stay the recursion's; the next frame starts from the corrected skeleton.
    inside_tolerance : float
        Fraction of the body height a limb may be outside the surface by (reconstruction noise) (>= 0).
    pull_tips_inside : bool
        Every tracked frame's tip joints (top of the head, hand tips, toes) that lie outside the
        surface are moved back along their bone onto it
        (:func:`~meshlab_filters.tracking.keep_limbs_inside.pull_tips_inside`).
    fused_limb_skeletons : bool
        When limbs are fused, re-extract the skeletons of the touching limbs
        from geodesic bands (thesis 4.3.1,
        :func:`~meshlab_filters.skeleton.extract_fused_limb_skeletons.fused_limb_skeletons`,
        with frame 1's trunk surface) after each realignment. Off by default:
        on ``touch`` it does not beat the realignment (docs/benchmarks/fused_limb_skeletons.md).
    segmentation : SegmentationOptions
        The final segmentation of each frame (and, with ``realignment_inward_cosine``
        as its cone, the recursion's).
    realignment : RealignmentOptions
        Each realignment; default ``RealignmentOptions(rigid_head=True, anatomical_limits=True)``:
        the neck is put at its frame-1 distance from the skull fitted by ICP, and hands
        and feet stay within the wrist's and ankle's ranges.

    Examples
    --------
    >>> TrackingOptions(max_iterations=4).replace(rigid_head=False)
    TrackingOptions(max_iterations=4, realignment=RealignmentOptions(anatomical_limits=True))
    """

    predictor: str = field(default="bezier", metadata={"choices": PREDICTORS})
    max_iterations: int = 8
    tolerance: float = 0.002
    color: bool = False
    realign: bool = True
    fused_iterations: int = 2
    fused_max_correction: float = 0.04
    hold_second_frame: bool = False
    realignment_inward_cosine: float = 0.35
    follow_fused_extremities: bool = False
    aim_at_rings: bool = True
    recover_limbs: bool = True
    reanchor_trunk: bool = True
    correct_sides: bool = True
    keep_better_start: bool = True
    reinitialise: bool = True
    reinitialise_distance: float = 0.06
    recover_distance: float = 0.04
    keep_limbs_inside: bool = True
    inside_tolerance: float = 0.02
    pull_tips_inside: bool = True
    fused_limb_skeletons: bool = False
    segmentation: SegmentationOptions = field(default_factory=SegmentationOptions)
    realignment: RealignmentOptions = field(default_factory=_tracking_realignment)

    def __post_init__(self):
        check_choice(self, "predictor", self.predictor, PREDICTORS)
        for name in ("color", "realign", "hold_second_frame", "follow_fused_extremities", "aim_at_rings",
                     "fused_limb_skeletons", "recover_limbs", "reanchor_trunk", "correct_sides",
                     "keep_better_start", "reinitialise", "keep_limbs_inside", "pull_tips_inside"):
            object.__setattr__(self, name, check_bool(self, name, getattr(self, name)))
        for name in ("max_iterations", "fused_iterations"):
            object.__setattr__(self, name, check_int(self, name, getattr(self, name), 0))
        object.__setattr__(self, "tolerance", check_number(self, "tolerance", self.tolerance, 0.0))
        object.__setattr__(self, "fused_max_correction", check_number(self, "fused_max_correction",
                                                                      self.fused_max_correction, 0.0,
                                                                      include_low=False, allow_inf=True))
        object.__setattr__(self, "reinitialise_distance", check_number(self, "reinitialise_distance",
                                                                      self.reinitialise_distance, 0.0, include_low=False))
        object.__setattr__(self, "inside_tolerance", check_number(self, "inside_tolerance", self.inside_tolerance, 0.0))
        object.__setattr__(self, "recover_distance", check_number(self, "recover_distance", self.recover_distance,
                                                                  0.0, include_low=False))
        object.__setattr__(self, "realignment_inward_cosine",
                           check_number(self, "realignment_inward_cosine", self.realignment_inward_cosine, -1.0, 1.0))
        for name, cls in (("segmentation", SegmentationOptions), ("realignment", RealignmentOptions)):
            if not isinstance(getattr(self, name), cls):
                raise InvalidParameterError(f"TrackingOptions.{name}: expected a {cls.__name__}, "
                                           f"got {type(getattr(self, name)).__name__}")
