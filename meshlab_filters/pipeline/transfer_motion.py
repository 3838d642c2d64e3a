"""Motion transfer (thesis 5.3): the tracked motion of a run replayed on a synthetic body.

``transfer_motion(OUT, DIR, body="procedural")`` reads the run folder ``OUT``
(:func:`~meshlab_filters.io.run_data.load_run`: the joints and the part
``rotations`` of every skeleton JSON), poses and skins one of the generator's
rigged bodies (:mod:`meshlab_filters.synthetic.pose_and_skin`) in every frame,
and writes into the new folder ``DIR``:

- ``meshes/<stem>.ply``: the replayed body (vertex colour = part colour,
  quality = part id), in the run's own unit and frame, where the input was;
- ``skeletons/<stem>.json``: its skeleton (contract format), with the part
  rotations the body was posed with and, per part, where each came from
  (``rotation_source``, see :data:`SOURCE_KEY`);
- ``animation/<stem>.png`` and ``animation.gif`` (or ``.mp4``): the input frame
  (the run's segmented mesh) and the replayed body side by side, same camera;
- ``motion.bvh``: the replayed motion (:mod:`meshlab_filters.io.export_bvh`);
- ``report.json``: parameters and per-frame status; a killed transfer resumes
  where it stopped (every file is written atomically), a finished one is not
  redone unless the run or the parameters changed.

How the body follows the run
----------------------------
1. **Size.** The body's rest pose is scaled uniformly by the least-squares
   ratio of the run's frame-1 bone lengths to the body's.
2. **Frame 1.** Each part's rotation from the body's rest pose onto the run's
   first skeleton comes from the kinematic chain
   (:func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations`
   of the two skeletons): torso frames from the joint triads, every other
   bone swung onto its direction, twist inherited down the chain.
3. **Every frame.** Part ``p``'s rotation ``R[k, p]`` (frame 1 -> frame ``k``),
   consistent with the run's joints (:func:`fill_rotations`): the torso
   (``body``, ``chest``), whose whole rotation its joints see, gets the
   kinematic chain's joint-triad frames. Every other part gets the run's
   rotation where the skeleton JSON has it (not NaN, a rotation, not listed in
   ``unmeasured_rotations``), corrected by the smallest rotation that puts its
   bone exactly on its tracked direction (as the BVH export does), so the
   run's twist about the bone is kept; where it is absent, the kinematic
   chain's value: the parent's rotation followed by the smallest rotation
   carrying the bone (twist inherited down the chain), so the motion has no
   gaps. (With no rotation at all this is exactly
   :func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations`.)
   How far the run's own rotations were from these is logged and recorded.
4. **Placement.** Part ``p`` moves rigidly by ``x -> G x + t`` with
   ``G = R[k, p] @ G1[p]`` and ``t`` chosen so that the part's pivot joint (the
   start of its main bone) lands on the run's joint. Every joint with a child
   part is therefore exactly the run's joint; the five end joints (head top,
   hand tips, toes) keep the body's bone lengths along the run's bone
   directions. Linear blend skinning with the body's weights blends the parts
   across the joints; where the run's bone lengths differ from the body's,
   those blend zones stretch or squeeze (the largest mismatch is logged and
   recorded).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 5.3 and Fig. 5.3
   (motion transfer from TVM sequences to a synthetic model).
.. [2] J. P. Lewis, M. Cordner, N. Fong, "Pose space deformation", SIGGRAPH
   2000 (linear blend skinning).
.. [3] Issue 17: motion transfer, and the kinematic chain as the fallback
   for part rotations.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.errors import InvalidParameterError, MeshlabFiltersError
from meshlab_filters.model.body_model import (BONES, JOINT_INDEX, MAIN_BONE, N_PARTS, PART_IDS, PART_NAMES,
                                              PART_ORDER, PART_PARENT, part_color_table)
from meshlab_filters.model.geometry import rotation_between
from meshlab_filters.synthetic.pose_and_skin import PART_PIVOT as _PIVOT

log = logging.getLogger(__name__)

__all__ = ["TransferError", "TransferSummary", "BODIES", "ANIMATION_FORMATS", "UNMEASURED_KEY", "run_rotations",
           "fill_rotations", "retarget_to_run", "replayed_joints", "transfer_motion"]

#: Bodies the generator rigs (:func:`meshlab_filters.synthetic.generate_sequence.get_body`).
BODIES = ("procedural", "makehuman")
#: Animation containers: GIF through Pillow; MP4 through imageio with imageio-ffmpeg (optional).
ANIMATION_FORMATS = ("gif", "mp4")
#: Skeleton JSON key (run folder format) listing the parts whose rotation was not measured in a frame.
UNMEASURED_KEY = "unmeasured_rotations"
#: Skeleton JSON key (run folder format, issue 17's ``register``) listing the parts whose rotation the
#: run wrote with the kinematic chain's twist; such a rotation is used, and said so in ``rotation_source``.
TWIST_FROM_CHAIN_KEY = "twist_from_chain"
#: Skeleton JSON key of a replayed frame: part -> ``"run"``, ``"run, twist from the chain"`` (the run
#: said so), ``"chain"`` (filled in here) or, for the torso, ``"joints"``.
SOURCE_KEY = "rotation_source"
#: A 3x3 matrix is taken as a rotation when ``|R^T R - I|`` and ``|det R - 1|`` are below this.
ROTATION_TOLERANCE = 1e-4
#: Stage name in ``report.json`` (of DIR, and of the run it was made from).
STAGE = "transfer"
#: Folders of DIR.
MESHES, SKELETONS, FRAMES_PNG = "meshes", "skeletons", "animation"
#: Camera: degrees about the body's up axis from straight in front (a little from the side shows depth).
VIEW_AZIMUTH = 25.0
#: Random samples per face of the renderer (besides its centre and corners), as the previews: fewer
#: leave pin holes on the MakeHuman body's larger faces for a few per cent less time.
RENDER_SAMPLES = 6

class TransferError(MeshlabFiltersError, ValueError):
    """A motion transfer was asked for with arguments that do not fit (nothing is written)."""


# ---------------------------------------------------------------------------------------------------------
# arrays in, arrays out
def _is_rotation(R) -> bool:
    R = np.asarray(R, np.float64)
    return (R.shape == (3, 3) and bool(np.isfinite(R).all())
            and float(np.abs(R.T @ R - np.eye(3)).max()) < ROTATION_TOLERANCE
            and abs(float(np.linalg.det(R)) - 1.0) < ROTATION_TOLERANCE)


def run_rotations(skeletons) -> np.ndarray:
    """The part rotations a run's skeletons hold, NaN where a part has none (or it is marked unmeasured).

    Parameters
    ----------
    skeletons : sequence of Skeleton
        One per frame, frame 1 first (the rotations are relative to frame 1).

    Returns
    -------
    (n_frames, 15, 3, 3) ndarray of float64
        Row ``id - 1`` per part; NaN for a part absent from ``rotations``, not a
        proper rotation (orthonormality or determinant off by more than
        :data:`ROTATION_TOLERANCE`), or listed under :data:`UNMEASURED_KEY`.
    """
    out = np.full((len(skeletons), N_PARTS, 3, 3), np.nan)
    for k, sk in enumerate(skeletons):
        unmeasured = set(sk.extra.get(UNMEASURED_KEY) or ())
        for part, R in sk.rotations.items():
            if part in PART_IDS and part not in unmeasured and _is_rotation(R):
                out[k, PART_IDS[part] - 1] = np.asarray(R, np.float64)
    return out


#: The parts whose whole rotation the joints see (their joint triads: ``kinematic_rotations.TORSO_TRIADS``).
TORSO = ("body", "chest")


def fill_rotations(joints, rotations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Part rotations with no gaps: the run's where present, the kinematic chain's elsewhere.

    Parameters
    ----------
    joints : (n_frames, 20, 3) array_like of float
        The run's joints (finite), frame 1 first.
    rotations : (n_frames, 15, 3, 3) array_like of float
        The run's part rotations relative to frame 1, NaN where absent (:func:`run_rotations`).

    Returns
    -------
    filled : (n_frames, 15, 3, 3) ndarray of float64
        Every part in every frame, consistent with the joints:

        - ``body`` and ``chest`` (whose whole rotation the joints see): the
          kinematic chain's joint-triad frames ``F_k @ F_1.T`` (main bone exact,
          roll from the hips or shoulders). A run's own torso rotation is not
          used: it can only disagree with its joints (the disagreement is
          returned);
        - any other part with a rotation ``R`` from the run:
          ``rotation_between(R @ d_1, d_k) @ R`` (``d`` its main bone), so the
          bone lies exactly on its tracked direction and the run's twist is kept;
        - any other part without one: ``rotation_between(P @ d_1, d_k) @ P`` with
          ``P`` its parent's filled rotation (the kinematic chain: twist
          inherited down the chain).

        With no rotation at all this equals
        :func:`~meshlab_filters.registration.kinematic_rotations.kinematic_rotations`.
    from_run : (n_frames, 15) ndarray of bool
        Where a part's twist is the run's (False for the torso, and where the chain filled in).
    disagreement : (n_frames, 15) ndarray of float64
        Degrees between the run's rotation and the filled one (NaN where the run had none): the
        correction onto the tracked bones (for the torso, all of the run's error).

    Raises
    ------
    InvalidSkeletonError
        Joints of the wrong shape, NaN, a zero-length bone or a degenerate torso triad.
    InvalidParameterError
        ``rotations`` of a shape that does not match the joints.

    References
    ----------
    .. [1] Issue 17 (the kinematic baseline); Lee 2008, section 3.2.
    """
    from meshlab_filters.model.geometry import rotation_angle_degrees
    from meshlab_filters.registration.kinematic_rotations import torso_frames

    J = np.asarray(joints, np.float64)
    frames = torso_frames(J)                      # validates the joints (shape, NaN, bones, triads)
    n = len(J)
    given = np.asarray(rotations, np.float64)
    if given.shape != (n, N_PARTS, 3, 3):
        raise InvalidParameterError(f"expected rotations of shape ({n}, 15, 3, 3) for {n} frames of joints, "
                                    f"got {given.shape}")
    present = np.isfinite(given).all(axis=(2, 3))
    R = np.zeros((n, N_PARTS, 3, 3))
    for part in PART_ORDER:
        i = PART_IDS[part] - 1
        if part in TORSO:
            R[:, i] = frames[part] @ frames[part][0].T
            continue
        a, b = JOINT_INDEX[MAIN_BONE[part][0]], JOINT_INDEX[MAIN_BONE[part][1]]
        bone = J[:, b] - J[:, a]
        q = PART_IDS[PART_PARENT[part]] - 1
        for k in range(n):
            base = given[k, i] if present[k, i] else R[k, q]
            R[k, i] = rotation_between(base @ bone[0], bone[k]) @ base
    disagreement = np.full((n, N_PARTS), np.nan)
    if present.any():
        disagreement[present] = rotation_angle_degrees(np.einsum("nab,ncb->nac", given[present], R[present]))
    from_run = present.copy()
    from_run[:, [PART_IDS[p] - 1 for p in TORSO]] = False
    return R, from_run, disagreement


def _least_squares_scale(body_joints, run_joints) -> tuple[float, np.ndarray, np.ndarray]:
    Lb = np.array([np.linalg.norm(body_joints[JOINT_INDEX[b]] - body_joints[JOINT_INDEX[a]]) for _, a, b in BONES])
    Lr = np.array([np.linalg.norm(run_joints[JOINT_INDEX[b]] - run_joints[JOINT_INDEX[a]]) for _, a, b in BONES])
    return float(Lb @ Lr / (Lb @ Lb)), Lb, Lr


def retarget_to_run(body_joints, joints, rotations) -> tuple[float, np.ndarray, np.ndarray, float]:
    """Per-frame rigid transforms that put a body's parts where a run's are.

    Parameters
    ----------
    body_joints : (20, 3) array_like of float
        The body's rest joints (any unit, any frame).
    joints : (n_frames, 20, 3) array_like of float
        The run's joints.
    rotations : (n_frames, 15, 3, 3) array_like of float
        Filled part rotations relative to frame 1 (:func:`fill_rotations`).

    Returns
    -------
    scale : float
        Factor applied to the body (least squares over the bone lengths of frame 1).
    G : (n_frames, 15, 3, 3) ndarray of float64
        World rotation of each part from the scaled rest body to frame ``k``:
        ``rotations[k, p] @ G1[p]``, ``G1`` the kinematic chain's rotations from
        the scaled rest joints onto the run's frame-1 joints.
    t : (n_frames, 15, 3) ndarray of float64
        Translations, so that ``G @ (scale * pivot) + t`` is the run's joint at the part's pivot.
    mismatch : float
        Largest relative difference between a scaled body bone and the run's frame-1 bone.
    """
    from meshlab_filters.registration.kinematic_rotations import kinematic_rotations

    Jb = np.asarray(body_joints, np.float64)
    J = np.asarray(joints, np.float64)
    s, Lb, Lr = _least_squares_scale(Jb, J[0])
    Js = s * Jb
    G1 = kinematic_rotations(np.stack([Js, J[0]]))[1]
    G = np.einsum("kpab,pbc->kpac", np.asarray(rotations, np.float64), G1)
    pivots = np.array([JOINT_INDEX[_PIVOT[p]] for p in PART_NAMES])
    t = J[:, pivots] - np.einsum("kpab,pb->kpa", G, Js[pivots])
    mismatch = float(np.max(np.abs(s * Lb - Lr) / np.maximum(Lr, 1e-300)))
    return s, G, t, mismatch


#: Joints that are some part's pivot (placed on the run's joint); the others are end joints.
_PIVOT_JOINTS = frozenset(_PIVOT.values())
#: The part whose bone ends at each end joint.
_END_OWNER = {b: part for part, a, b in BONES if b not in _PIVOT_JOINTS}


def replayed_joints(scaled_body_joints, joints, G, t) -> np.ndarray:
    """The replayed body's ``(n_frames, 20, 3)`` joints.

    A pivot joint is the run's; an end joint (head top, hand tips, toes) moves
    with the part of its bone: ``G[k, p] @ J + t[k, p]``.
    """
    Js = np.asarray(scaled_body_joints, np.float64)
    out = np.array(joints, np.float64, copy=True)
    for j, part in _END_OWNER.items():
        i, p = JOINT_INDEX[j], PART_IDS[part] - 1
        out[:, i] = np.einsum("kab,b->ka", G[:, p], Js[i]) + t[:, p]
    return out


# ---------------------------------------------------------------------------------------------------------
# pictures
def _camera(skeleton) -> np.ndarray:
    """Rows: screen-right, screen-up, towards the viewer; in front of the subject of ``skeleton``, turned a little."""
    up = skeleton["neck"] - skeleton["pelvis"]
    up = up / np.linalg.norm(up)
    left = skeleton["l_shoulder"] - skeleton["r_shoulder"]
    left = left - up * (left @ up)
    left = left / np.linalg.norm(left)
    facing = np.cross(left, up)
    a = np.radians(VIEW_AZIMUTH)
    toward = np.cos(a) * facing + np.sin(a) * left
    right = np.cross(up, toward)
    return np.stack([right, up, toward])


def _bounds(view, joints, height) -> tuple:
    p = np.asarray(joints, np.float64).reshape(-1, 3) @ view.T
    pad = 0.12 * height
    lo, hi = p[:, :2].min(0) - pad, p[:, :2].max(0) + pad
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))


def _panel(vertices, faces, labels, view, bounds, size, caption):
    from PIL import Image, ImageDraw

    from meshlab_filters.io.render_previews import render_view

    x0, x1, y0, y1 = bounds
    width = int(np.ceil((x1 - x0) * size / (y1 - y0)))
    if vertices is None:
        img = np.full((size, width, 3), 255, np.uint8)
    else:
        colors = part_color_table()[np.clip(np.asarray(labels, np.int64), 0, N_PARTS)]
        img, _ = render_view(vertices, faces, colors, view=view, size=size, bounds=bounds, samples=RENDER_SAMPLES)
    pil = Image.fromarray(img)
    ImageDraw.Draw(pil).text((6, 4), caption, fill=(0, 0, 0))
    return pil


# ---------------------------------------------------------------------------------------------------------
@dataclass
class TransferSummary:
    """What :func:`transfer_motion` wrote.

    Attributes
    ----------
    dest : Path
        The folder written.
    stems : list of str
        The frames replayed (those of the run with a skeleton), in order.
    body : str
    scale : float
        Factor the body was scaled by.
    from_run : (n_frames, 15) ndarray of bool
        Where a part's twist is the run's (else the kinematic chain's; the torso's always its joints').
    rotations : (n_frames, 15, 3, 3) ndarray of float64
        The rotations the body was posed with (relative to frame 1).
    joints : (n_frames, 20, 3) ndarray of float64
        The replayed body's joints.
    written, skipped : int
        Frames written now, and frames found done by an earlier transfer.
    bvh, animation : Path
    bone_mismatch : float
        Largest relative difference between a (scaled) body bone and the run's frame-1 bone.
    run_disagreement : dict
        part -> largest angle (degrees) between the run's rotation and the one the body was posed with.
    seconds : float
    frame_seconds : dict
        stem -> seconds for the frames written now.
    """

    dest: Path
    stems: list
    body: str
    scale: float
    from_run: np.ndarray
    rotations: np.ndarray
    joints: np.ndarray
    written: int
    skipped: int
    bvh: Path
    animation: Path
    bone_mismatch: float = 0.0
    run_disagreement: dict = field(default_factory=dict)
    seconds: float = 0.0
    frame_seconds: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        limbs = np.delete(self.from_run, [PART_IDS[p] - 1 for p in TORSO], axis=1)
        return (f"<TransferSummary {len(self.stems)} frames on the {self.body} body (x{self.scale:.4g}) in {self.dest}: "
                f"{self.written} written, {self.skipped} already done; {int(limbs.sum())} of {limbs.size} limb and "
                "head rotations from the run, the others from the kinematic chain, the torso from its joints>")


def _check_dest(run, dest: Path) -> Path:
    from meshlab_filters.io.run_folder import LABELS_DIR, MESHES_DIR, SKELETONS_DIR, RunLayout, is_inside

    real = Path(os.path.realpath(dest))
    inp = run.input_dir
    if inp is not None and is_inside(real, Path(os.path.realpath(inp))):
        raise TransferError(f"{dest}: inside the run's input folder {inp}; expected a folder elsewhere "
                            "(inputs are never written to)")
    real_run = Path(os.path.realpath(run.path))
    if real == real_run:
        raise TransferError(f"{dest}: that is the run folder itself; expected a folder of its own (e.g. {run.path}/transfer)")
    for sub in (MESHES_DIR, LABELS_DIR, SKELETONS_DIR):
        if is_inside(real, real_run / sub):
            raise TransferError(f"{dest}: inside the run's own {sub}/ folder; expected a folder of its own")
    if is_inside(real_run, real):
        raise TransferError(f"{dest}: holds the run folder {run.path}; expected a new folder (not one of its parents)")
    if dest.exists():
        if not dest.is_dir():
            raise TransferError(f"{dest}: expected a folder to write into, found a file")
        own = {MESHES, SKELETONS, FRAMES_PNG, RunLayout(dest).report_json.name, "motion.bvh",
               *(f"animation.{f}" for f in ANIMATION_FORMATS)}
        others = [p.name for p in dest.iterdir() if p.name not in own and not p.name.startswith(".")]
        if others:
            raise TransferError(f"{dest}: expected a new folder (or one an earlier transfer wrote), found other "
                                f"files in it ({', '.join(sorted(others)[:3])}{', ...' if len(others) > 3 else ''})")
    return dest


def _run_fingerprint(stems, joints, rotations, run_chain) -> str:
    h = hashlib.sha256(json.dumps([list(stems), [sorted(c) for c in run_chain]]).encode())
    h.update(np.ascontiguousarray(joints).tobytes())
    h.update(np.ascontiguousarray(np.nan_to_num(rotations, nan=9.0)).tobytes())
    return h.hexdigest()[:16]


def _mp4_writer_module():
    """``imageio.v2`` with its ffmpeg plugin (imported on first use), or a TransferError saying how to install it."""
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg
    except ImportError:
        raise TransferError("MP4 needs imageio and imageio-ffmpeg (pip install 'meshlab_filters[video]'); "
                            "or ask for a GIF (--animation gif)") from None
    del imageio_ffmpeg  # only its ffmpeg binary is needed, found by imageio
    return imageio


def _write_animation(path: Path, images, fps: float, fmt: str) -> None:
    from meshlab_filters.io.atomic import atomic_path

    if fmt == "gif":
        with atomic_path(path) as tmp:
            first, *rest = images
            first.save(tmp, format="GIF", save_all=True, append_images=rest, duration=int(round(1000.0 / fps)),
                       loop=0, optimize=False, disposal=1)
        return
    imageio = _mp4_writer_module()
    w, h = images[0].size
    W, H = w + (-w) % 16, h + (-h) % 16            # H.264 wants sizes in multiples of 16 (even at least)
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", quality=8, macro_block_size=1,
                                    ffmpeg_log_level="error")
        try:
            for im in images:
                canvas = np.full((H, W, 3), 255, np.uint8)
                canvas[:h, :w] = np.asarray(im.convert("RGB"))
                writer.append_data(canvas)
        finally:
            writer.close()


def transfer_motion(out_dir, dest, *, body: str = "procedural", animation: str = "gif", fps: float | None = None,
                    size: int = 360, force: bool = False, progress: bool | None = None) -> TransferSummary:
    """Replay the tracked motion of run ``out_dir`` on a synthetic body; write meshes, animation and BVH to ``dest``.

    Parameters
    ----------
    out_dir : path
        The output folder of a ``track`` (and ``register``) run.
    dest : path
        A new folder (or one an earlier transfer wrote, which is resumed);
        never the run's input folder, the run folder itself or its
        ``meshes/``/``labels/``/``skeletons/``.
    body : {"procedural", "makehuman"}
        The generator's body to replay the motion on (``makehuman`` needs the
        data files of ``anny``: ``pip install --no-deps anny``).
    animation : {"gif", "mp4"}
        Container of the side-by-side animation (MP4 needs imageio-ffmpeg).
    fps : float, optional
        Frame rate of the animation and the BVH (default: the run's recorded one, else 10).
    size : int
        Height in pixels of the animation (each of its two panels).
    force : bool
        Redo frames an earlier transfer with the same run and parameters finished.
    progress : bool, optional
        False: no progress display.

    Returns
    -------
    TransferSummary

    Raises
    ------
    meshlab_filters.io.run_data.RunFolderError
        ``out_dir`` is not a run folder.
    TransferError
        An unknown body or animation format, a bad frame rate or size, a
        destination that is not allowed, or a run without any skeleton; checked
        before anything is written.

    References
    ----------
    .. [1] Lee 2008, section 5.3 (motion transfer); see the module.
    """
    from meshlab_filters.io.atomic import atomic_path
    from meshlab_filters.io.export_bvh import write_bvh
    from meshlab_filters.io.run_data import load_run
    from meshlab_filters.io.run_folder import RunFolder, record_stage
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import Skeleton, write_skeleton
    from meshlab_filters.progress import progress_bar
    from meshlab_filters.synthetic.pose_and_skin import pose_points, skin_vertices

    t_start = time.perf_counter()
    if body not in BODIES:
        raise TransferError(f"expected a body among {', '.join(BODIES)}, got {body!r}")
    if animation not in ANIMATION_FORMATS:
        raise TransferError(f"expected an animation format among {', '.join(ANIMATION_FORMATS)}, got {animation!r}")
    if animation == "mp4":
        _mp4_writer_module()
    if fps is not None and (not np.isfinite(fps) or not fps > 0):
        raise TransferError(f"expected a frame rate > 0, got {fps}")
    try:
        size_ok = int(size) == size and 32 <= int(size) <= 4096
    except (TypeError, ValueError):
        size_ok = False
    if not size_ok:
        raise TransferError(f"expected an animation height in pixels in [32, 4096], got {size!r}")
    size = int(size)
    run = load_run(out_dir)
    dest = _check_dest(run, Path(dest).absolute())
    stems = run.stems_with_skeletons(left_out="not replayed")
    if not stems:
        raise TransferError(f"{run.path}: no readable skeletons/*.json; expected a run with tracked frames")
    if stems[0] != run.stems[0]:
        log.warning("the run's first frame %s has no skeleton: the motion is replayed from %s, and the run's "
                    "rotations (relative to its first frame) may not fit", run.stems[0], stems[0])
    if fps is None:
        fps = 10.0
        for params in run.parameters.values():
            if isinstance(params, dict) and params.get("fps"):
                fps = float(params["fps"])
    skeletons = [run.skeletons[s] for s in stems]
    J = np.stack([sk.joints for sk in skeletons])
    given = run_rotations(skeletons)
    run_chain = [set(sk.extra.get(TWIST_FROM_CHAIN_KEY) or ()) for sk in skeletons]
    R, from_run, disagreement = fill_rotations(J, given)
    torso = np.isin(np.arange(N_PARTS), [PART_IDS[p] - 1 for p in TORSO])
    n_chain = int((~from_run[:, ~torso]).sum())
    if n_chain:
        log.info("%d of %d limb and head rotations taken from the kinematic chain (absent or unmeasured in the "
                 "run); the torso's from its joints", n_chain, from_run[:, ~torso].size)
    worst = {p: float(np.nanmax(disagreement[:, i])) for i, p in enumerate(PART_NAMES)
             if np.isfinite(disagreement[:, i]).any()}
    if worst and max(worst.values()) > 10.0:
        part = max(worst, key=worst.get)
        log.warning("the run's %s rotation disagrees with its own joints by up to %.0f degrees: the body follows "
                    "the joints (the twist about the bone is the run's)", part, worst[part])

    from meshlab_filters.synthetic.generate_sequence import get_body

    try:
        rig = get_body(body)
    except (ImportError, FileNotFoundError, OSError) as exc:
        raise TransferError(f"the {body} body cannot be built here: {exc}") from None
    scale, G, t, mismatch = retarget_to_run(rig.joints, J, R)
    if mismatch > 0.25:
        log.warning("the run's bones differ from the %s body's by up to %.0f%% of their length (after scaling "
                    "by %.4g): the body stretches at its joints", body, 100 * mismatch, scale)
    Js = scale * rig.joints
    Vs = scale * rig.vertices
    JR = replayed_joints(Js, J, G, t)
    view = _camera(skeletons[0])
    bounds = _bounds(view, np.concatenate([J.reshape(-1, 3), JR.reshape(-1, 3)]), float(rig.height * scale))

    parameters = {"run": str(run.path), "run_fingerprint": _run_fingerprint(stems, J, given, run_chain), "body": body,
                  "scale": round(scale, 10), "size": size, "view_azimuth": VIEW_AZIMUTH}
    written, skipped, frame_seconds = 0, 0, {}
    colours = np.hstack([part_color_table()[rig.labels] / 255.0, np.ones((len(rig.labels), 1))])
    with RunFolder(dest, command=STAGE, parameters=parameters) as folder:
        for d in (MESHES, SKELETONS, FRAMES_PNG):
            folder.subdir(d)
        outputs = lambda s: (f"{MESHES}/{s}.ply", f"{SKELETONS}/{s}.json", f"{FRAMES_PNG}/{s}.png")  # noqa: E731
        for k, stem in enumerate(progress_bar(stems, desc="transfer", unit="frame", enabled=progress)):
            if not force and folder.is_done(stem, outputs(stem)):
                skipped += 1
                continue
            t0 = time.perf_counter()
            V = skin_vertices(Vs, rig.weights, G[k], t[k])
            adapter.save_mesh(dest / MESHES / f"{stem}.ply",
                              MeshData(V, rig.faces, vertex_colors=colours, vertex_quality=rig.labels.astype(float)))
            markers = pose_points(scale * rig.markers, np.arange(N_PARTS), G[k], t[k])
            sk = Skeleton(JR[k], markers={p: markers[i] for i, p in enumerate(PART_NAMES)},
                          rotations={p: R[k, i] for i, p in enumerate(PART_NAMES)},
                          extra={SOURCE_KEY: {p: ("joints" if torso[i] else "chain" if not from_run[k, i] else
                                                  "run, twist from the chain" if p in run_chain[k] else "run")
                                             for i, p in enumerate(PART_NAMES)},
                                 "transfer": {"body": body, "scale": scale, "run": str(run.path), "frame": stem}})
            write_skeleton(dest / SKELETONS / f"{stem}.json", sk)
            frame = run[stem]
            try:
                left = _panel(frame.vertices, frame.faces, frame.mesh_labels, view, bounds, size, f"input {stem}")
            except MeshlabFiltersError as exc:
                log.warning("frame %s: no input mesh to show (%s)", stem, exc)
                left = _panel(None, None, None, view, bounds, size, f"input {stem}: no mesh")
            frame.unload()
            right = _panel(V, rig.faces, rig.labels, view, bounds, size, f"replayed on the {body} body")
            from PIL import Image

            both = Image.new("RGB", (left.width + right.width, size), (255, 255, 255))
            both.paste(left, (0, 0))
            both.paste(right, (left.width, 0))
            with atomic_path(dest / FRAMES_PNG / f"{stem}.png") as tmp:
                both.save(tmp, format="PNG")
            secs = time.perf_counter() - t0
            frame_seconds[stem] = secs
            folder.record(stem, "done", seconds=round(secs, 4),
                          chain_parts=[p for i, p in enumerate(PART_NAMES) if not (from_run[k, i] or torso[i])])
            written += 1

        from PIL import Image

        images = []
        for stem in stems:
            with Image.open(dest / FRAMES_PNG / f"{stem}.png") as im:
                images.append(im.convert("RGB"))
        anim_path = dest / f"animation.{animation}"
        _write_animation(anim_path, images, fps, animation)
        replayed = [Skeleton(JR[k], rotations={p: R[k, i] for i, p in enumerate(PART_NAMES)}) for k in range(len(stems))]
        bvh_path = dest / "motion.bvh"
        write_bvh(bvh_path, replayed, fps=fps)
        folder.report["stages"][STAGE]["summary_transfer"] = {
            "frames": len(stems), "body": body, "scale": scale, "fps": fps, "bone_mismatch": round(mismatch, 4),
            "rotations_from_run": int(from_run.sum()), "rotations_from_chain": n_chain,
            "run_disagreement_deg": {p: round(v, 3) for p, v in worst.items()},
            "animation": anim_path.name, "bvh": bvh_path.name}
        folder.save_report()
    seconds = time.perf_counter() - t_start
    record_stage(run.path, STAGE, parameters={"body": body, "animation": animation, "fps": fps, "size": size,
                                              "out": str(dest)},
                 seconds=seconds, summary={"frames": len(stems), "written": written, "skipped": skipped,
                                           "rotations_from_chain": n_chain, "scale": scale},
                 outputs=[dest])
    log.info("transfer: %d frames replayed on the %s body in %s (%d written, %d already done; %.1f s)",
             len(stems), body, dest, written, skipped, seconds)
    return TransferSummary(dest, stems, body, scale, from_run, R, JR, written, skipped, bvh_path, anim_path,
                           mismatch, worst, seconds, frame_seconds)
