"""The knobs of the skeleton realignment (thesis 4.3): :class:`RealignmentOptions`.

Kept apart from :mod:`meshlab_filters.skeleton.realign_to_segmentation` (which
re-exports it) so that the command line can declare its options without
importing the algorithm and scipy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from meshlab_filters.options import Options, check_bool, check_int, check_number

__all__ = ["RealignmentOptions"]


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
