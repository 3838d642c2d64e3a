"""The knobs of the skeleton stages: :class:`RealignmentOptions` (thesis 4.3) and
:class:`InitialisationOptions` (4.1).

Kept apart from :mod:`meshlab_filters.skeleton.realign_to_segmentation` and
:mod:`meshlab_filters.skeleton.initialise_from_geodesic_bands` (which use them)
so that the command line can declare its options without importing the
algorithms and scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from meshlab_filters.options import Options, check_bool, check_int, check_number

__all__ = ["RealignmentOptions", "InitialisationOptions"]


@dataclass(frozen=True, repr=False)
class RealignmentOptions(Options):
    """How :func:`~meshlab_filters.skeleton.realign_to_segmentation.realign_skeleton` moves a skeleton (4.3).

    The skeleton is moved onto a segmented frame, bone lengths fixed.

    The defaults are those of one realignment on its own (the thesis's method plus
    the near-bone window); :class:`~meshlab_filters.tracking.track_frame.TrackingOptions`
    turns ``rigid_head`` and ``anatomical_limits`` on for tracking.

    Parameters
    ----------
    max_shoulder_step : float
        Largest shoulder move from the previous frame's relative to the neck's move
        (the trunk may translate freely), as a fraction of body height (>= 0).
    min_vertices : int
        Segments with fewer vertices are not trusted (the bone keeps its input direction).
    fit_iterations : int
        ICP iterations of each rigid fit (trunk, and head with ``rigid_head``).
    whole_mesh_trunk : bool
        Fit the chest and body templates to the whole mesh (trimmed ICP) rather
        than to their own segments, so that a torso cut up by limbs lying
        against it (fused regions) still anchors the skeleton.
    max_bone_turn : float
        Largest turn of an aimed bone in one realignment, in radians, in (0, pi]: a
        bone whose segment is misplaced by a poor start moves towards it over
        several iterations instead of flipping.
    rigid_head : bool
        Fit the head's reference segment (trimmed ICP, from the chest's rotation turned
        onto the current head bone) and put the neck at its reference distance from the
        fitted skull's centre, moving it at most ``max_neck_correction`` from where the
        chest's fit put it.
    max_neck_correction : float
        Largest move of the neck by ``rigid_head``, as a fraction of the reference height (>= 0).
    anatomical_limits : bool
        A hand or foot turns at most its anatomical range (wrist 80°, ankle 50°) away from
        its reference angle to the forearm or lower leg
        (:data:`~meshlab_filters.skeleton.realign_to_segmentation.EXTREMITY_LIMITS`).

    Examples
    --------
    >>> RealignmentOptions(rigid_head=True)
    RealignmentOptions(rigid_head=True)
    """

    max_shoulder_step: float = 0.04
    min_vertices: int = 10
    fit_iterations: int = 12
    whole_mesh_trunk: bool = True
    max_bone_turn: float = math.radians(25.0)
    rigid_head: bool = False
    max_neck_correction: float = 0.02
    anatomical_limits: bool = False

    def __post_init__(self):
        for name in ("whole_mesh_trunk", "rigid_head", "anatomical_limits"):
            object.__setattr__(self, name, check_bool(self, name, getattr(self, name)))
        for name in ("max_shoulder_step", "max_neck_correction"):
            object.__setattr__(self, name, check_number(self, name, getattr(self, name), 0.0))
        object.__setattr__(self, "min_vertices", check_int(self, "min_vertices", self.min_vertices, 1))
        object.__setattr__(self, "fit_iterations", check_int(self, "fit_iterations", self.fit_iterations, 0))
        object.__setattr__(self, "max_bone_turn", check_number(self, "max_bone_turn", self.max_bone_turn, 0.0, math.pi,
                                                               include_low=False))


@dataclass(frozen=True, repr=False)
class InitialisationOptions(Options):
    """How :func:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton` fits a frame (4.1).

    The first seven fields are the method's own (see that function); the last
    three say what it does when the frame is not well defined (limbs touching
    each other or the body).

    Parameters
    ----------
    n_bands : int
        Geodesic-distance bands between the seed ring and the farthest vertex (>= 8).
    min_band_width : float
        Smallest band width, in mean edge lengths (> 0).
    prune_fraction : float
        Leaf branches shorter than this fraction of the largest geodesic distance are pruned, in [0, 1].
    extremity_fraction : float
        A leaf nearer the seed than this fraction of the largest distance is no extremity, in [0, 1].
    loop_tolerance : int
        Loops of the band graph spanning at most this many bands are noise (contracted).
    seed_fraction : float
        Position of the central cross-section along head → foot, in (0, 1).
    max_limb_radius : float
        Largest RMS radius of a mid-limb level set, as a fraction of the height (> 0).
    proportions : dict or None
        Overrides of :data:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.VITRUVIAN_PROPORTIONS`.
    through_contact : bool
        When the frame is refused (a long loop of the band graph: a hand on the
        chest, knees together; or too few extremities, fused limbs, ...), cut the
        mesh's vertex graph across the loop at its thinnest place (the band
        crossing with the shortest cross-section) and fit again, instead of
        refusing. The result says which cuts were made
        (:attr:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.InitialisationResult.actions`)
        and its well-definedness score is lowered for each.
    max_cuts : int
        Largest number of cuts combined on one frame (>= 1).
    max_attempts : int
        Largest number of fits tried through contact on one frame (>= 1); the
        best-scored one is kept.

    Examples
    --------
    >>> InitialisationOptions(through_contact=True)
    InitialisationOptions(through_contact=True)
    """

    n_bands: int = 40
    min_band_width: float = 2.0
    prune_fraction: float = 0.1
    extremity_fraction: float = 0.35
    loop_tolerance: int = 3
    seed_fraction: float = 0.33
    max_limb_radius: float = 0.08
    proportions: dict | None = None
    through_contact: bool = False
    max_cuts: int = 3
    max_attempts: int = 8

    def __post_init__(self):
        from meshlab_filters.errors import InvalidParameterError

        object.__setattr__(self, "n_bands", check_int(self, "n_bands", self.n_bands, 8))
        object.__setattr__(self, "min_band_width", check_number(self, "min_band_width", self.min_band_width, 0.0,
                                                                include_low=False))
        for name in ("prune_fraction", "extremity_fraction"):
            object.__setattr__(self, name, check_number(self, name, getattr(self, name), 0.0, 1.0))
        object.__setattr__(self, "seed_fraction", check_number(self, "seed_fraction", self.seed_fraction, 0.0, 1.0,
                                                               include_low=False, include_high=False))
        object.__setattr__(self, "max_limb_radius", check_number(self, "max_limb_radius", self.max_limb_radius, 0.0,
                                                                 include_low=False))
        object.__setattr__(self, "loop_tolerance", check_int(self, "loop_tolerance", self.loop_tolerance, 0))
        object.__setattr__(self, "through_contact", check_bool(self, "through_contact", self.through_contact))
        object.__setattr__(self, "max_cuts", check_int(self, "max_cuts", self.max_cuts, 1))
        object.__setattr__(self, "max_attempts", check_int(self, "max_attempts", self.max_attempts, 1))
        if self.proportions is not None and not isinstance(self.proportions, dict):
            raise InvalidParameterError(f"InitialisationOptions.proportions: expected a dict or None, "
                                        f"got {type(self.proportions).__name__}")
