"""Choose the frame a sequence is initialised on: the best-defined one (issue 18, item 4).

Tracking without a given skeleton starts from an automatic initialisation
(:func:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton`,
thesis 4.1), which needs a *well-defined* frame: five extremities apart, no
loop of contact, feet that tell front from back. The first frame of a
capture often is not (a hand on the chest, hands clasped, a crouch). So a
subsample of the sequence's frames is tried (cheap: every ``step``-th frame,
at most ``max_candidates``), each fitted skeleton is scored by its
well-definedness (:attr:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.InitialisationResult.score`),
and the best-scored frame is returned with its skeleton. The tracker then runs
forwards and backwards from it.

When no candidate is well defined (score below ``good_score``), the frames
halfway between the candidates are tried too, then the refused ones are fitted
again *through contact* (the band graph's loop cut at its thinnest place, or
the limbs apart fitted first, ``through_contact=True``), and the best-scored
fit of all is returned; when none at all can be initialised, every other frame
is tried in order and the first that can be is returned (``exhaustive``); only
when every frame fails is the sequence refused.

Arrays only, no pymeshlab: frames come from a loader callable ``k -> (vertices, faces)``.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 4.1 (initialisation from
   one well-defined frame).
.. [2] R. Tadano, T. Yamasaki, K. Aizawa, ICME 2007 (geodesic-distance skeleton fitting).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.errors import InvalidParameterError, MeshlabFiltersError, SkeletonInitialisationError

__all__ = ["choose_initial_frame", "InitialFrameChoice", "candidate_frames"]

log = logging.getLogger(__name__)


@dataclass(eq=False, repr=False)
class InitialFrameChoice:
    """Outcome of :func:`choose_initial_frame`.

    Attributes
    ----------
    index : int
        The chosen frame (0-based, as given to the loader).
    result : InitialisationResult
        Its initialisation (skeleton, score, actions taken through contact).
    scores : dict of int to float or None
        Well-definedness of every frame tried (None: refused); when a frame was
        tried both plainly and through contact, the better of the two.
    reasons : dict of int to str
        For every frame that was refused (or could not be loaded), why.
    through_contact : bool
        True when the chosen frame's skeleton was fitted through contact (a cut
        of the band graph's loop or an arm placed from the other: see
        ``result.actions``), which happens only when no candidate was well defined.
    candidates : list of int
        The frames tried, in order.
    """

    index: int
    result: object
    scores: dict = field(default_factory=dict)
    reasons: dict = field(default_factory=dict)
    through_contact: bool = False
    candidates: list = field(default_factory=list)

    @property
    def skeleton(self):
        """The chosen frame's skeleton."""
        return self.result.skeleton

    @property
    def score(self) -> float:
        """The chosen frame's well-definedness."""
        return self.result.score

    def record(self) -> dict:
        """JSON values: chosen frame, its score and actions, every candidate's score or refusal."""
        return {"index": int(self.index), "score": round(float(self.score), 4),
                "through_contact": bool(self.through_contact), "actions": list(self.result.actions),
                "candidates": [int(k) for k in self.candidates],
                "scores": {str(k): (None if s is None else round(float(s), 4)) for k, s in self.scores.items()},
                "reasons": {str(k): r for k, r in self.reasons.items()}}

    def __repr__(self) -> str:
        ok = sum(s is not None for s in self.scores.values())
        return (f"<InitialFrameChoice frame {self.index}, score {self.score:.2f}"
                f"{' (through contact)' if self.through_contact else ''}; {ok} of {len(self.scores)} candidates "
                f"initialised>")


def _ranges(frames) -> str:
    """``[0, 1, 2, 5, 7, 8]`` -> ``"0-2, 5, 7-8"``."""
    out, ks = [], sorted(set(int(k) for k in frames))
    for k in ks:
        if out and k == out[-1][1] + 1:
            out[-1][1] = k
        else:
            out.append([k, k])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)


def candidate_frames(n_frames: int, *, step: int = 5, max_candidates: int = 10) -> list[int]:
    """The frames :func:`choose_initial_frame` tries: 0, step, 2·step, ... (0-based), at most ``max_candidates``.

    When the sequence holds more than ``max_candidates × step`` frames, the
    candidates are spread evenly over all of it instead (first and last
    included), so that a long capture is sampled end to end.

    Parameters
    ----------
    n_frames : int
        Frames in the sequence (>= 1).
    step : int
        Spacing of the candidates (>= 1).
    max_candidates : int
        Largest number of candidates (>= 1).

    Returns
    -------
    list of int
        Increasing frame indices, the first always 0.

    Examples
    --------
    >>> candidate_frames(12, step=5)
    [0, 5, 10]
    >>> candidate_frames(1000, step=5, max_candidates=4)
    [0, 333, 666, 999]
    """
    for name, value, low in (("n_frames", n_frames, 1), ("step", step, 1), ("max_candidates", max_candidates, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise InvalidParameterError(f"{name}: expected an integer >= {low}, got {value!r}")
    regular = list(range(0, int(n_frames), int(step)))
    if len(regular) <= max_candidates:
        return regular
    if max_candidates == 1:
        return [0]
    return sorted({int(round(x)) for x in np.linspace(0, n_frames - 1, int(max_candidates))})


def choose_initial_frame(load_frame, n_frames: int, *, step: int = 5, max_candidates: int = 10,
                         candidates=None, options=None, through_contact: bool = True, good_score: float = 0.8,
                         exhaustive: bool = True, **keywords) -> InitialFrameChoice:
    """Initialise the skeleton on the best-defined of a subsample of a sequence's frames.

    Parameters
    ----------
    load_frame : callable
        ``load_frame(k) -> (vertices, faces)`` for a frame index ``k`` in
        ``0 ... n_frames - 1``: (n, 3) float and (m, 3) int arrays (or a mesh
        object with ``vertices`` and ``faces`` attributes).
    n_frames : int
        Frames in the sequence (>= 1).
    step, max_candidates : int
        The candidates (:func:`candidate_frames`), unless ``candidates`` is given.
    candidates : sequence of int, optional
        The frames to try, instead of the regular subsample.
    options : InitialisationOptions, optional
        Options of the initialisation (``through_contact`` is set by this function).
    through_contact : bool
        When no candidate scores ``good_score``, fit the refused ones again
        through contact (``InitialisationOptions.through_contact``; at most
        ``max_candidates`` frames) and keep the best-scored fit of all.
    good_score : float
        When no candidate scores at least this (in [0, 1]), the frames halfway
        between the candidates (``step // 2`` later; at most ``max_candidates``
        more) are tried too before going through contact. On the real-motion
        benchmark about 90 % of the fits scoring 0.8 or more are within the
        issue-4 accuracy, against 43 % of those below (docs/benchmarks/skeleton_init.md).
    exhaustive : bool
        When no candidate can be initialised at all (not even through
        contact), try every other frame in order (plainly, then through
        contact) and take the first that can be; ignored with ``candidates``.
    **keywords
        Other fields of :class:`~meshlab_filters.skeleton.options.InitialisationOptions`.

    Returns
    -------
    InitialFrameChoice
        The chosen frame (highest well-definedness score; ties go to the
        earlier frame), its initialisation, and the score or refusal of every
        frame tried.

    Raises
    ------
    InvalidParameterError
        ``load_frame`` not callable, ``n_frames``/``step``/``max_candidates``
        not positive integers, or a candidate outside the sequence.
    SkeletonInitialisationError
        No candidate could be initialised, even through contact (reason
        ``"no_initial_frame"``; the message lists every candidate's reason).

    Notes
    -----
    Each candidate costs one initialisation (about 0.1–0.3 s at 30,000 vertices)
    plus its loading; through contact, up to ``max_attempts`` fits more for the
    frames that need it; the exhaustive pass (only when nothing else worked)
    loads and fits every remaining frame until one succeeds. The score is that of
    :func:`~meshlab_filters.skeleton.initialise_from_geodesic_bands.initialise_skeleton`
    (halved per cut), so a frame fitted without any cut wins over one that needed a cut.

    References
    ----------
    .. [1] N. S. Lee, thesis (2008), section 4.1.
    """
    from meshlab_filters.skeleton.initialise_from_geodesic_bands import initialise_skeleton
    from meshlab_filters.skeleton.options import InitialisationOptions

    if not callable(load_frame):
        raise InvalidParameterError(f"load_frame: expected a callable k -> (vertices, faces), got "
                                    f"{type(load_frame).__name__}")
    if candidates is None:
        cands = candidate_frames(n_frames, step=step, max_candidates=max_candidates)
    else:
        candidate_frames(n_frames)  # checks n_frames
        cands = [int(k) for k in candidates]
        bad = [k for k in cands if not 0 <= k < n_frames]
        if not cands or bad:
            raise InvalidParameterError(f"candidates: expected frame indices in 0 ... {n_frames - 1}, got "
                                        f"{list(candidates)!r}")
    if isinstance(good_score, bool) or not isinstance(good_score, (int, float)) or not 0.0 <= good_score <= 1.0:
        raise InvalidParameterError(f"good_score: expected a number in [0, 1], got {good_score!r}")
    opts = InitialisationOptions.from_keywords(options, **keywords)
    plain = opts.replace(through_contact=False)
    meshes, scores, reasons, results = {}, {}, {}, {}
    tried = list(cands)

    def try_plain(k):
        try:
            mesh = load_frame(k)
            v, f = (mesh.vertices, mesh.faces) if hasattr(mesh, "vertices") else mesh
        except (OSError, MeshlabFiltersError, ValueError) as exc:
            scores[k], reasons[k] = None, f"not loaded: {exc}"
            log.warning("choose_initial_frame: frame %d not loaded: %s", k, exc)
            return
        try:
            res = initialise_skeleton(v, f, options=plain)
        except SkeletonInitialisationError as exc:
            scores[k], reasons[k] = None, getattr(exc, "reason", "refused")
            meshes[k] = (v, f)
            return
        scores[k], results[k] = res.score, res

    for k in cands:
        try_plain(k)
    if candidates is None and step > 1 and not any(r.score >= good_score for r in results.values()):
        more = [k + step // 2 for k in cands if k + step // 2 < n_frames and k + step // 2 not in scores]
        for k in more[:max_candidates]:
            try_plain(k)
            tried.append(k)
    if through_contact and not any(r.score >= good_score for r in results.values()):
        log.info("choose_initial_frame: no well-defined frame among %s; trying through contact", tried)
        for k in [k for k in tried if k in meshes][:max_candidates]:
            v, f = meshes.pop(k)
            try:
                res = initialise_skeleton(v, f, options=opts.replace(through_contact=True))
            except SkeletonInitialisationError as exc:
                reasons[k] = f"{reasons[k]}; through contact: {getattr(exc, 'reason', 'refused')}"
                continue
            scores[k], results[k] = res.score, res
            reasons.pop(k, None)
    if not results and exhaustive and candidates is None:
        # the last resort: every other frame in order, the first that can be initialised
        log.info("choose_initial_frame: none of %d candidates initialised; trying every other frame", len(tried))
        for k in range(n_frames):
            if k not in scores:
                tried.append(k)
                try_plain(k)
            if k not in results and through_contact and k in meshes:  # not tried through contact yet
                v, f = meshes.pop(k)
                try:
                    res = initialise_skeleton(v, f, options=opts.replace(through_contact=True))
                except SkeletonInitialisationError as exc:
                    reasons[k] = f"{reasons[k]}; through contact: {getattr(exc, 'reason', 'refused')}"
                else:
                    scores[k], results[k] = res.score, res
                    reasons.pop(k, None)
            meshes.pop(k, None)
            if k in results:
                break
    if not results:
        listed = list(reasons.items())[:12]
        more = len(reasons) - len(listed)
        exc = SkeletonInitialisationError(
            f"cannot initialise the skeleton (no_initial_frame): none of the {len(tried)} frames tried "
            f"({_ranges(tried)}) could be initialised" + (" (even through contact)" if through_contact else "") + ": "
            + "; ".join(f"frame {k}: {r}" for k, r in listed) + (f"; and {more} more" if more else "")
            + "; pass a skeleton JSON file instead")
        exc.reason = "no_initial_frame"
        raise exc
    best = max(results, key=lambda k: (results[k].score, -k))
    contact = bool(results[best].cuts) or any("along the body" in a for a in results[best].actions)
    log.info("choose_initial_frame: frame %d (score %.2f%s) of %d candidates (%d initialised)", best,
             results[best].score, ", through contact" if contact else "", len(tried), len(results))
    return InitialFrameChoice(index=best, result=results[best], scores=scores, reasons=reasons,
                              through_contact=contact, candidates=tried)
