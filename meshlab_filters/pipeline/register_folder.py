"""Register the parts of a tracked output folder over time (``meshlab-filters register``).

Reads every frame's ``meshes/<stem>.ply`` (vertex quality = part id) and
``skeletons/<stem>.json`` from the :class:`~meshlab_filters.io.run_folder.RunLayout`,
runs :func:`~meshlab_filters.registration.register_parts_over_time.register_parts_over_time`
(thesis 6.3, arrays only) and writes ``markers`` and ``rotations`` back into
every skeleton JSON, atomically, with the parameters under ``"registration"``
(the resume record) and a ``register`` stage in ``report.json``.
"""
from __future__ import annotations

import json
import logging
import time

import numpy as np

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.io.run_folder import RunLayout, record_stage
from meshlab_filters.meshlab import adapter
from meshlab_filters.model.body_model import PART_NAMES
from meshlab_filters.model.skeleton import read_skeleton, write_skeleton
from meshlab_filters.progress import progress_bar
from meshlab_filters.registration.options import TemporalRegistrationOptions
from meshlab_filters.registration.register_parts_over_time import (REGISTRATION_KEY, ROTATION_CONFIDENCE_KEY,
                                                                   TWIST_FROM_CHAIN_KEY, UNMEASURED_KEY,
                                                                   TemporalRegistration, register_parts_over_time)

log = logging.getLogger(__name__)

__all__ = ["register_tracked_folder"]


#: What the record says besides the options, per method; ``version`` 6: the record is
#: ``TemporalRegistrationOptions.record()`` (with ``method``) under these keys; 7 (chain): torso frames smoothed,
#: the head's own window, the long segments' conditioning threshold; 8 (chain): the head's rotations smoothed.
_METHOD = {"chain": {"description": "kinematic chain; ICP for limb twists and the head (issue 17)", "version": 8},
           "thesis": {"description": "normal-weighted ICP, multi-temporal (thesis 6.3)", "version": 6}}


def _params_record(options: TemporalRegistrationOptions) -> dict:
    """The resume record of a registration: the method and every option (JSON values)."""
    return {**_METHOD[options.method], **options.record()}


def _record_registration(layout: RunLayout, record: dict, reg: TemporalRegistration, stems: list,
                         summary: dict) -> None:
    """The ``register`` stage in ``report.json``: parameters, time, and per frame what was not measured or did not converge."""
    not_converged = sorted(((p, n, m) for (p, n, m), r in reg.pair_results.items() if not r.converged),
                           key=lambda k: (k[1], k[2], PART_NAMES.index(k[0])))
    frames = {}
    for f, s in enumerate(stems):
        icp = sorted({p for p, n, m in not_converged if f in (n, m)}, key=PART_NAMES.index)
        frames[s] = {"status": "done", "unmeasured": sorted(reg.unmeasured[f], key=PART_NAMES.index),
                     "icp_not_converged": icp,
                     "rejected_links": sum(1 for _, n, m in reg.rejected_links if f in (n, m))}
        if reg.method == "chain":
            frames[s]["twist_from_chain"] = sorted(reg.twist_from_chain[f], key=PART_NAMES.index)
            frames[s]["uncertain_parts"] = reg.uncertain(f)
    extra = {}
    if reg.method == "chain":
        extra = {"frames_uncertain": [s for f, s in enumerate(stems) if reg.uncertain(f)]}
    record_stage(layout.path, "register", parameters=record,
                 seconds=summary["seconds"], frames=frames,
                 summary={**summary, "not_converged": [f"{p}: {stems[n]} -> {stems[m]}" for p, n, m in not_converged],
                          "frames_with_unmeasured_parts": [s for f, s in enumerate(stems) if reg.unmeasured[f]],
                          **extra},
                 outputs=[layout.skeletons_dir])


def register_tracked_folder(out_dir, *, options: TemporalRegistrationOptions | None = None, force: bool = False,
                            progress: bool | None = None, **overrides) -> dict:
    """Run :func:`register_parts_over_time` on a tracked output folder and update its skeletons.

    Reads ``meshes/<stem>.ply`` (vertex quality = part id) and
    ``skeletons/<stem>.json`` for every frame (natural order of stems), and
    writes ``markers`` (virtual marker per part) and ``rotations`` (per part,
    relative to the first frame) into every skeleton JSON, atomically, keeping
    all other keys. With ``method="chain"`` (the default) every part has a
    rotation in every frame; the parts whose twist about the bone is the
    kinematic chain's are listed under ``twist_from_chain`` and each part's
    confidence in [0, 1] under ``rotation_confidence`` (the contract's
    ``confidence`` is the tracker's and is left as it is); with
    ``method="thesis"`` parts that could not be measured are listed under
    ``unmeasured_rotations`` and have no rotation. The method and every option (``options.record()``) are
    recorded under ``"registration"`` and as the ``register`` stage's
    ``parameters`` in ``report.json``; a frame whose record already matches is
    not written again, and when every frame matches nothing is computed (unless
    ``force``): resuming with other options redoes every frame.

    Parameters
    ----------
    out_dir : path
        A sequence run's output folder (contract layout).
    options : TemporalRegistrationOptions, optional
        Every knob of the registration (default: ``TemporalRegistrationOptions()``).
    force : bool
        Recompute and rewrite every frame.
    progress : bool or None
        Progress over the frames read and the registered pairs
        (:func:`meshlab_filters.progress.progress_bar`): ``None`` (default) a
        bar on a terminal, log lines otherwise; ``False`` none.
    **overrides
        Fields of :class:`TemporalRegistrationOptions` (or, by name, of its ``criteria``)
        replacing those of ``options``: ``register_tracked_folder(OUT, window=1)``.

    Returns
    -------
    dict
        ``frames``, ``written``, ``skipped``, ``seconds`` and the mean ICP
        iterations.
    """
    opts = TemporalRegistrationOptions.from_keywords(options, **overrides)
    layout = RunLayout(out_dir)
    out = layout.path
    sk_dir, mesh_dir = layout.skeletons_dir, layout.meshes_dir
    if not sk_dir.is_dir() or not mesh_dir.is_dir():
        raise InvalidMeshError(f"{out}: expected a tracked output folder with skeletons/ and meshes/, found "
                               f"{'no skeletons/' if not sk_dir.is_dir() else 'no meshes/'}")
    record = _params_record(opts)
    stems = layout.skeleton_stems()
    if not stems:
        raise InvalidMeshError(f"{sk_dir}: no skeleton files")
    missing = [s for s in stems if not layout.mesh_path(s).is_file()]
    if missing:
        raise InvalidMeshError(f"{mesh_dir}: no mesh for frame(s) {', '.join(missing[:5])}")
    skeletons = [read_skeleton(layout.skeleton_path(s)) for s in stems]
    done = [sk.extra.get(REGISTRATION_KEY) == record for sk in skeletons]
    t0 = time.perf_counter()
    if all(done) and not force:
        log.info("%s: all %d frames already registered with these parameters; nothing to do", out, len(stems))
        return {"frames": len(stems), "written": 0, "skipped": len(stems), "seconds": 0.0}
    V, Fc, L = [], [], []
    for s in progress_bar(stems, desc="register: read", unit="frame", enabled=progress):
        data = adapter.load_mesh(layout.mesh_path(s))
        if data.vertex_quality is None:
            raise InvalidMeshError(f"{layout.mesh_path(s)}: expected vertex quality = part id, found no quality")
        V.append(data.vertices)
        Fc.append(data.faces)
        L.append(np.rint(data.vertex_quality).astype(np.int64))
    reg = register_parts_over_time(V, None, L, skeletons, faces=Fc, options=opts, progress=progress)
    written = 0
    for f, (s, sk) in enumerate(zip(stems, skeletons)):
        if done[f] and not force:
            continue
        sk.markers = reg.virtual_markers(f)
        sk.rotations = {p: reg.rotations[f][p].copy() for p in PART_NAMES if p in reg.rotations[f]}
        # parts whose rotation could not be measured are said so, not written as identity
        if reg.unmeasured[f]:
            sk.extra[UNMEASURED_KEY] = sorted(reg.unmeasured[f], key=PART_NAMES.index)
        else:
            sk.extra.pop(UNMEASURED_KEY, None)
        # method "chain": every part has a rotation; the parts whose twist is the chain's, and the confidence
        if reg.method == "chain":
            sk.extra[TWIST_FROM_CHAIN_KEY] = sorted(reg.twist_from_chain[f], key=PART_NAMES.index)
            sk.extra[ROTATION_CONFIDENCE_KEY] = {p: round(float(c), 4) for p, c in reg.confidence[f].items()}
        else:
            sk.extra.pop(TWIST_FROM_CHAIN_KEY, None)
            sk.extra.pop(ROTATION_CONFIDENCE_KEY, None)
        sk.extra[REGISTRATION_KEY] = json.loads(json.dumps(record))
        write_skeleton(layout.skeleton_path(s), sk)
        written += 1
    res = list(reg.pair_results.values())
    summary = {"frames": len(stems), "written": written, "skipped": len(stems) - written,
               "seconds": round(time.perf_counter() - t0, 3),
               "registrations": len(res),
               "mean_iterations": float(np.mean([r.n_iterations for r in res])) if res else 0.0,
               "converged": int(sum(r.converged for r in res)),
               "rejected_links": len(reg.rejected_links),
               "unmeasured_part_frames": int(sum(len(u) for u in reg.unmeasured)),
               "method": reg.method}
    if reg.method == "chain":
        summary["twist_from_chain_part_frames"] = int(sum(len(u) for u in reg.twist_from_chain))
        summary["uncertain_part_frames"] = int(sum(len(reg.uncertain(f)) for f in range(len(stems))))
    log.info("%s: registration written for %d of %d frames", out, written, len(stems))
    _record_registration(layout, record, reg, stems, summary)
    return summary
