"""The knobs of the multi-temporal registration (thesis 6.1-6.3): :class:`TemporalRegistrationOptions`.

Kept apart from :mod:`meshlab_filters.registration.register_parts_over_time`
(which re-exports it), like the options of the other subpackages.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

from meshlab_filters.errors import InvalidParameterError
from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.options import Options, check_bool, check_choice, check_int, check_names, check_number
from meshlab_filters.registration.icp import ERRORS, UPDATES, ICPCriteria

__all__ = ["TemporalRegistrationOptions", "LIMB_PARTS", "METHODS"]

#: ``method`` of :class:`TemporalRegistrationOptions`: ``"chain"`` (the kinematic chain first, ICP for the twist
#: of each part about its bone and for the head; issue 17) or ``"thesis"`` (every part by the multi-temporal ICP
#: of thesis 6.3).
METHODS = ("chain", "thesis")

#: The long limb segments (for ``twist_only_parts="limbs"``).
LIMB_PARTS = ("l_upper_arm", "l_lower_arm", "r_upper_arm", "r_lower_arm",
              "l_upper_leg", "l_lower_leg", "r_upper_leg", "r_lower_leg")


@dataclass(frozen=True, repr=False)
class TemporalRegistrationOptions(Options):
    """How :func:`~meshlab_filters.registration.register_parts_over_time.register_parts_over_time` registers (6.3).

    The parts of a tracked sequence are registered over time (thesis 6.1-6.3).

    Two methods. ``"chain"`` (default, issue 17): every part's rotation from the
    kinematic chain of the tracked joints first (torso frames from the joint
    triads, each bone's swing, twist inherited down the chain,
    :mod:`~meshlab_filters.registration.kinematic_rotations`); ICP on the curvature
    features then measures only what the chain cannot see: the twist of each
    limb part about its own bone
    (:func:`~meshlab_filters.registration.icp.register_twist`, from the chain's
    prediction, every pair of the window), accepted only where the part's
    features constrain it (``min_twist_conditioning``, ``min_twist_fitness``)
    and fused with the chain's value over the window
    (:func:`~meshlab_filters.registration.twist_fusion.fuse_twists`), and the
    head's full rotation (the thesis's method on the head alone). A part whose
    twist cannot be measured keeps the chain's value: no gaps. ``"thesis"``:
    every part by the multi-temporal ICP of 6.3 (the method until issue 17; its
    knobs are the fields below, and parts that cannot be measured are left out).

    ``record()`` of these options is what a registered folder records (in every
    skeleton JSON and in ``report.json``) and compares on resume.

    Parameters
    ----------
    method : {"chain", "thesis"}
        See above (:data:`METHODS`).
    window : int
        ``t``, the frames on each side used in eq. 6.4 (``t = 1``: consecutive
        frames only; default 2: the accumulated error over a 40-frame turn
        drops by about 90 % against ``t = 1`` on the benchmark heads).
    feature_percentile : float
        Curvature features used as ICP source, in (0, 100]: the lowest
        ``feature_percentile`` percent of eq. 6.1 per part, with one threshold per
        part over the whole sequence so that the value range is the same in every
        matched pair; 100 = all the part's vertices (``--feature-percentile`` of
        ``meshlab-filters register``; ``feature_percentile`` of the pairwise ICP filter).
    parts : tuple of str or None
        Parts to register (default None: every part present in frame 1).
    error : {"normal_weighted", "point_to_point", "point_to_plane"}
        ICP error (:func:`~meshlab_filters.registration.icp.register_icp`; eq. 6.3 by default).
    update : {"svd", "point_to_plane", "symmetric"} or None
        ICP rigid step (None: the default of ``error``).
    normal_scale : float or None
        Weight of the normals in the correspondence search of the ICP (None: its default).
    criteria : ICPCriteria
        When each ICP stops (``max_iterations``, ``relative_error_change``, ...).
    max_link_disagreement : float or None
        Degrees (> 0). Outlier-link rejection: after eq. 6.4 is solved, the
        registration that disagrees most with the solution of all the others
        by more than this is dropped (at most one per frame per round, up to
        ``MAX_REJECTION_ROUNDS`` rounds) and eq. 6.4 solved again; they are
        listed in ``rejected_links``. A registration over ``k >= 2`` frames
        starts from the chain of consecutive ones, and also from the
        skeleton's prediction when it ends farther than this from the chain
        (the chain may run through one failed link). ``None`` keeps every
        link that did not diverge (the thesis imposes no such check; without
        it, windows of 8+ frames of a 9°-per-frame turn break down on the
        benchmark heads). Frames that no accepted chain connects to frame 1
        are ``unmeasured``.
    keep_skeleton_joints : bool
        Use the skeleton's two joints of each part as its first two markers
        in every frame (only the virtual marker comes from eq. 6.4), so that
        the bone direction of the rotation is the tracked one and the
        registration only decides the rotation about the bone. Default:
        all three markers from eq. 6.4, as in the thesis.
    normal_smoothing : int
        Normal-smoothing iterations before eq. 6.1
        (:func:`~meshlab_filters.registration.curvature_features.smooth_vertex_normals`);
        0 = eq. 6.1 as published. Default 20: on visual-hull heads the unsmoothed
        features are facet creases that do not move with the part (per-step error
        1.29° against 1.04° on the procedural body, chosen there; 0.83° against
        0.61° on the MakeHuman body, see ``docs/benchmarks/registration.md``).
    objective_normal_smoothing : int
        Normal-smoothing iterations (1-ring averages) of the normals the ICP
        uses (weights, tangent planes; needs ``faces``); 0 = the given or
        computed vertex normals. The features always use ``normal_smoothing``.
        Default 10 (0 before the follow-up of issue 6).
    refinement_iterations : int
        After the ICP has converged on the part's features, at most this many
        further updates with a larger set of the part's vertices as the source
        (``refinement_percentile``; ``refinement_points`` of
        :func:`~meshlab_filters.registration.icp.register_icp`). Default 1.
        ``0`` together with ``objective_normal_smoothing=0`` is the thesis'
        method (features only, unsmoothed normals), the default before the
        follow-up of issue 6. Measured on the head of ``turn360`` with ``t = 2``
        (ground-truth labels and joints), revision 2 → follow-up defaults:
        per-step error 0.93° → 0.78° (procedural body), 0.51° → 0.47°
        (MakeHuman); accumulated error at frame 40 0.50° → 0.90° and 1.41° →
        0.93° (``docs/benchmarks/registration.md``, "Follow-up").
    refinement_percentile : float
        The refinement source, in (0, 100]: the lowest ``refinement_percentile``
        percent of eq. 6.1 per part (same thresholding as ``feature_percentile``;
        needs ``faces``); 100 = all the part's vertices. Default 50.
    twist_only_parts : tuple of str
        Parts registered with :func:`~meshlab_filters.registration.icp.register_twist`:
        the bone swing and position come from the skeleton and the ICP solves
        only for the rotation about the bone of the target frame (one degree
        of freedom). ``"limbs"`` is read as :data:`LIMB_PARTS`. Default: none (every
        part by the 6-degree-of-freedom ICP, as in the thesis). ``method="thesis"`` only.
    min_twist_conditioning : float
        ``method="chain"``: a pairwise twist is accepted only when the part's
        features constrain it at least this much
        (:func:`~meshlab_filters.registration.twist_fusion.twist_conditioning`, in
        [0, 1]: 0 for a surface of revolution about the bone). Default 0.2.
    min_limb_twist_conditioning : float or None
        ``method="chain"``: the same threshold for the long segments
        (:data:`LIMB_PARTS`: upper and lower arms and legs); None:
        ``min_twist_conditioning``. Default 0.3: their tracked bones are off in
        swing by several degrees on real motion, and a weakly constrained twist
        about a wrong axis absorbs the swing error (the real turn's four leg
        segments were 1.2-1.9° worse than the chain at 0.25 and are no worse at
        0.3); the hands (flat, short bones) keep 0.25, where their twists still gain.
    min_twist_fitness : float
        ``method="chain"``: and only when at least this share of the features
        lies within 5 % of the bone length (or 1.5 vertex spacings) of the target part after ICP. Default 0.6.
    twist_prior_degrees : float
        ``method="chain"``: how far (standard deviation, degrees) the twist may
        be from the chain's inherited value before measurements are needed to
        move it; the weight of the chain in the fusion. Default 15.
    twist_smoothness_degrees : float
        ``method="chain"``: standard deviation of the twist's change from one
        frame to the next (degrees), the smoothing over time, which joins frames without a measurement
        to their neighbours (it also pulls measured changes towards none, by about (1.5 / 10)^2 = 2 % per
        step for a typical link). Default 10.
    max_twist_disagreement : float or None
        ``method="chain"``: degrees (> 0); a pairwise twist farther than this
        from the fused solution is dropped as an outlier (at most one per frame
        per round) and the fusion solved again. Default 5.
    hinge_noise : float or None
        ``method="chain"``: the elbows and knees are hinges, so when bent the
        plane of the upper and lower bone shows the twist of the upper arm (leg)
        from the joints alone; this is the tracked joints' error perpendicular to
        the lower bone as a share of its length, which sets how much that plane
        is trusted (``noise / sin(bend)`` radians). Default 0.15 (the tracked
        straight arms of the synthetic turn show 7-19° of bend); None: no hinge
        measurements.
    chain_only_parts : tuple of str
        ``method="chain"``: parts whose twist is always the chain's (no ICP).
        Default the feet: their tracked bone (ankle to toe) is off by about 5°
        of swing, and a twist measured about that wrong axis made the feet
        worse than the chain on every benchmark sequence, synthetic and real
        (``docs/benchmarks/kinematic_rotations.md``).
    max_axis_disparity_ratio : float or None
        ``method="chain"``: the axis check. Every pairwise twist is also
        registered by the free ICP (all six degrees of freedom) from the same
        start; the twist is accepted only when its eq. 6.3 disparity is at most
        this many times the free one's. Where the tracked bone is not the
        part's axis (a swing error of the joints), the twist about it absorbs the
        error: measured with true joints the twists beat the chain, with
        tracked joints the lower legs lost up to 3° until this check (1.2, about
        the median ratio of the well-tracked parts). None: no check (half the
        ICP time).
    twist_significance : float
        ``method="chain"``: a fused twist correction is shrunk towards the
        chain's value unless it is several of its posterior standard errors
        (:func:`~meshlab_filters.registration.twist_fusion.fuse_twists`,
        ``significance``): 2 keeps half of a 2-sigma correction. Default 2: the
        ICP's twists are noisy to 1-2° per step, and where the chain is already
        right (the MakeHuman hands) they made it worse; with this, procedural
        dance gains 1.6° instead of 2.8° over the chain, MakeHuman walk is no
        longer worse. 0: no shrinking.
    torso_smoothing : int
        ``method="chain"``: half-window (frames) of the local quadratic fit
        (:func:`~meshlab_filters.registration.kinematic_rotations.smooth_rotations`,
        Savitzky-Golay on the rotations) applied to the torso frames of the
        joint triads before the chain is built, so every part inherits the
        smoothed twist. Default 2 (the window ``t``): the triads of tracked
        joints jitter by 1-2° from frame to frame, and a quadratic keeps a turn
        at constant angular acceleration exact. Measured (8,000 vertices, tracked
        joints, ``docs/benchmarks/kinematic_rotations.md``): chest 0.9-3.2° →
        0.7-3.1°, mean over parts lower on all eight benchmark sequences;
        with the TRUE joints of the two real clips it costs 0.4-0.5° on the
        torso (their motion is not quadratic over 5 frames at 10 fps). 0: the triads as they are.
    head_smoothing : int
        ``method="chain"``: half-window (frames) of the same local quadratic fit
        (:func:`~meshlab_filters.registration.kinematic_rotations.smooth_rotations`)
        applied to the rotations the multi-temporal ICP measured for the head
        (and ``icp_rotation_parts``). Default 2. The head's error is per-frame
        noise of the ICP on each frame's visual hull (a link ``n -> n+k`` is
        1.1-1.8° off for every ``k`` from 1 to 8, the residuals of successive
        frames uncorrelated), which no window of eq. 6.4 averages away: the
        frame's own observation is in every link to it. Measured (8,000
        vertices, tracked input, ``docs/benchmarks/kinematic_rotations.md``,
        third round): the head's error per step 1.0-1.7° → 0.5-0.8° on the
        six synthetic motions, 0.99° → 0.68° (CMU walk), 1.36° → 1.09° (CMU
        turn); the truth of the real clips is not quadratic over 5 frames at
        10 fps (smoothing the TRUE head costs 0.5-0.7° per step there), so the
        gain on real motion is smaller. 0: the ICP's rotations as they are.
    icp_window : int or None
        ``method="chain"``: ``t`` of eq. 6.4 for the parts whose whole rotation
        is measured by the multi-temporal ICP (the head, ``icp_rotation_parts``);
        None: ``window``. Default 8: the longer links hold the head to frames
        further back (thesis 6.3), against drift; measured on the eight
        benchmark sequences the head's mean error drops by 5-30 % against
        ``t = 2`` (real turn 1.47° → 1.11°, real walk 1.45° → 1.08°), its error
        per step hardly changes. The limbs keep ``window``: longer twist links made the
        real turn's legs worse.
    icp_rotation_parts : tuple of str
        ``method="chain"``: parts besides the head whose whole rotation is
        measured by the multi-temporal ICP (started from their parent's rotation
        in the chain, the chain's value where not measured), instead of the chain
        plus a twist. Default none: tried on the hands and feet, it was 2-6×
        better than the chain on some sequences (procedural walk and dance
        hands) and 3-14× worse on others (MakeHuman turn hands, a real turn's
        right hand 78°), and no per-frame test against the chain told them apart.
    torso_twist_parts : tuple of str
        ``method="chain"``: torso parts (``"body"``, ``"chest"``) whose roll about
        their axis is also measured by ICP twists and fused with the triad's, as
        for the limbs. Default none: the pelvis is too round about its axis
        (``twist_conditioning`` 0.16-0.25), almost every link is refused and the
        few accepted moved the mean by < 0.03°.

    Examples
    --------
    >>> TemporalRegistrationOptions(window=1, criteria=ICPCriteria(max_iterations=20))
    TemporalRegistrationOptions(window=1, criteria=ICPCriteria(max_iterations=20, relative_error_change=0.001, \
coarse_relative_error_change=None))
    """

    method: str = field(default="chain", metadata={"choices": METHODS})
    window: int = 2
    feature_percentile: float = 20.0
    parts: tuple | None = None
    error: str = field(default="normal_weighted", metadata={"choices": ERRORS})
    update: str | None = field(default=None, metadata={"choices": UPDATES})
    normal_scale: float | None = None
    criteria: ICPCriteria = field(default_factory=ICPCriteria)
    max_link_disagreement: float | None = 10.0
    keep_skeleton_joints: bool = False
    normal_smoothing: int = 20
    objective_normal_smoothing: int = 10
    refinement_iterations: int = 1
    refinement_percentile: float = 50.0
    twist_only_parts: tuple = ()
    min_twist_conditioning: float = 0.25
    min_limb_twist_conditioning: float | None = 0.3
    min_twist_fitness: float = 0.6
    twist_prior_degrees: float = 15.0
    twist_smoothness_degrees: float = 10.0
    max_twist_disagreement: float | None = 5.0
    hinge_noise: float | None = 0.15
    chain_only_parts: tuple = ("l_foot", "r_foot")
    max_axis_disparity_ratio: float | None = 1.2
    twist_significance: float = 2.0
    torso_twist_parts: tuple = ()
    icp_rotation_parts: tuple = ()
    icp_window: int | None = 8
    torso_smoothing: int = 2
    head_smoothing: int = 2

    @classmethod
    def from_keywords(cls, options=None, /, **overrides):
        """:meth:`Options.from_keywords`; ``percentile`` (the name until issue 14) is read as ``feature_percentile``."""
        if "percentile" in overrides:
            warnings.warn("percentile= is deprecated; use feature_percentile= (the same knob)", DeprecationWarning,
                          stacklevel=3)
            overrides["feature_percentile"] = overrides.pop("percentile")
        return super().from_keywords(options, **overrides)

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 - frozen dataclass
        check_choice(self, "method", self.method, METHODS)
        set_("window", check_int(self, "window", self.window, 1))
        for name in ("feature_percentile", "refinement_percentile"):
            set_(name, check_number(self, name, getattr(self, name), 0.0, 100.0, include_low=False))
        set_("parts", check_names(self, "parts", self.parts, PART_NAMES, allow_none=True))
        check_choice(self, "error", self.error, ERRORS)
        check_choice(self, "update", self.update, UPDATES, allow_none=True)
        set_("normal_scale", check_number(self, "normal_scale", self.normal_scale, 0.0, allow_none=True))
        if not isinstance(self.criteria, ICPCriteria):
            raise InvalidParameterError(f"TemporalRegistrationOptions.criteria: expected an ICPCriteria, "
                                       f"got {type(self.criteria).__name__}")
        set_("max_link_disagreement", check_number(self, "max_link_disagreement", self.max_link_disagreement, 0.0,
                                                   include_low=False, allow_none=True))
        set_("keep_skeleton_joints", check_bool(self, "keep_skeleton_joints", self.keep_skeleton_joints))
        for name in ("normal_smoothing", "objective_normal_smoothing", "refinement_iterations"):
            set_(name, check_int(self, name, getattr(self, name), 0))
        twist = LIMB_PARTS if isinstance(self.twist_only_parts, str) and self.twist_only_parts == "limbs" \
            else self.twist_only_parts
        set_("twist_only_parts", check_names(self, "twist_only_parts", twist, PART_NAMES))
        for name in ("min_twist_conditioning", "min_twist_fitness"):
            set_(name, check_number(self, name, getattr(self, name), 0.0, 1.0))
        set_("min_limb_twist_conditioning", check_number(self, "min_limb_twist_conditioning",
                                                         self.min_limb_twist_conditioning, 0.0, 1.0, allow_none=True))
        for name in ("twist_prior_degrees", "twist_smoothness_degrees"):
            set_(name, check_number(self, name, getattr(self, name), 0.0, include_low=False))
        set_("max_axis_disparity_ratio", check_number(self, "max_axis_disparity_ratio", self.max_axis_disparity_ratio,
                                                      1.0, allow_none=True))
        set_("twist_significance", check_number(self, "twist_significance", self.twist_significance, 0.0))
        set_("chain_only_parts", check_names(self, "chain_only_parts", self.chain_only_parts, PART_NAMES))
        set_("icp_rotation_parts", check_names(self, "icp_rotation_parts", self.icp_rotation_parts,
                                               tuple(q for q in PART_NAMES if q not in ("body", "chest"))))
        set_("torso_smoothing", check_int(self, "torso_smoothing", self.torso_smoothing, 0))
        set_("head_smoothing", check_int(self, "head_smoothing", self.head_smoothing, 0))
        if self.icp_window is not None:
            set_("icp_window", check_int(self, "icp_window", self.icp_window, 1))
        set_("torso_twist_parts", check_names(self, "torso_twist_parts", self.torso_twist_parts, ("body", "chest")))
        set_("hinge_noise", check_number(self, "hinge_noise", self.hinge_noise, 0.0, include_low=False,
                                         allow_none=True))
        set_("max_twist_disagreement", check_number(self, "max_twist_disagreement", self.max_twist_disagreement, 0.0,
                                                    include_low=False, allow_none=True))
