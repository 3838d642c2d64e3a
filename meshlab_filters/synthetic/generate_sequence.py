"""Generate synthetic Time-Varying-Mesh frames and sequences with exact ground truth.

One frame = pose the rigged body (forward kinematics + linear blend skinning),
reconstruct it like a multi-view studio (silhouettes of K cameras, visual
hull, marching cubes, light smoothing, decimation, optional noise), colour it
by clothing region, and record the ground truth: a part label per output
vertex, the 20 joints, each part's rotation relative to frame 1 and a virtual
marker per part.

Ground-truth label of an output vertex
    the part of the nearest vertex of the posed, skinned body surface (the
    "skin", a closed mesh of about 20,000 vertices, i.e. about 1 cm spacing),
    when that vertex is within ``PHANTOM_DISTANCE * height`` (2 % of the body
    height, 3.5 cm on a 1.75 m body); otherwise 0: the output vertex lies on
    phantom visual-hull volume far from the true skin (between fused limbs,
    in concavities no camera sees into).  Labels are computed before the
    optional noise is added.

Coordinates
    The body is posed and reconstructed in its canonical frame (+y up, height
    1.75 for the procedural body); ``scale`` multiplies every output coordinate
    (mesh, joints, markers) and ``up`` rotates the whole world so that the
    body's up axis becomes +x, +y or +z.  Nothing else depends on them
    (``noise`` is relative to the body height).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, chapters 2-3 and 7.
.. [2] A. Laurentini, "The visual hull concept for silhouette-based image
   understanding", IEEE TPAMI 16(2), 1994.
"""
from __future__ import annotations

from meshlab_filters.errors import InvalidParameterError

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import N_PARTS, PART_NAMES
from meshlab_filters.model.skeleton import Skeleton
from meshlab_filters.synthetic.motions import MOTIONS, motion_pose
from meshlab_filters.synthetic.pose_and_skin import (REGION_COLORS, RiggedBody, apply_rest_corrections, forward_kinematics, pose_joints,
                            pose_points, skin_vertices)
from meshlab_filters.model.geometry import vertex_normals
from meshlab_filters.synthetic.reconstruct_visual_hull import reconstruct_visual_hull, topology

log = logging.getLogger(__name__)

#: Phantom threshold: output vertices farther than this fraction of the body
#: height from the posed skin get label 0.
PHANTOM_DISTANCE = 0.02
#: Standard deviation of the per-vertex colour noise (RGB in [0, 1]).
COLOR_NOISE = 0.03
BODIES = ("procedural", "makehuman")
#: The motion name that takes a BVH motion-capture file (``bvh=``) instead of a preset.
BVH_MOTION = "bvh"
UP_AXES = ("x", "y", "z")
#: Marching cubes gives about this many vertices per (surface area / voxel²).
_MC_VERTICES_PER_CELL = 1.15
#: Reconstruct at this multiple of the target vertex count, then decimate.
_OVERSAMPLE = 1.6
GENERATOR_VERSION = 3


def get_body(body: str = "procedural") -> RiggedBody:
    """The rigged body called ``body`` (``"procedural"`` or ``"makehuman"``), cached."""
    if body == "procedural":
        from meshlab_filters.synthetic.procedural_body import build_procedural_body

        return build_procedural_body()
    if body == "makehuman":
        from meshlab_filters.synthetic.makehuman_body import build_makehuman_body

        return build_makehuman_body()
    raise InvalidParameterError(f"unknown body {body!r}; expected one of {', '.join(BODIES)}")


def up_rotation(up: str) -> np.ndarray:
    """Rotation taking the canonical +y up axis to ``+up`` (right-handed, det +1)."""
    if up == "y":
        return np.eye(3)
    if up == "z":   # y -> z, z -> -y
        return np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    if up == "x":   # y -> x, x -> -y
        return np.array([[0, 1.0, 0], [-1.0, 0, 0], [0, 0, 1.0]])
    raise InvalidParameterError(f"unknown up axis {up!r}; expected one of x, y, z")


def frame_stem(index: int) -> str:
    """File stem of frame ``index`` (1-based): ``frame_0001``."""
    return f"frame_{index:04d}"


@dataclass(eq=False)
class SyntheticFrame:
    """One synthetic TVM frame and its ground truth (output coordinates).

    Attributes
    ----------
    index : int
        Frame number (1-based).
    vertices : (n, 3) ndarray of float64
    faces : (m, 3) ndarray of int64
    vertex_colors : (n, 4) ndarray of float64
        RGBA in [0, 1]: clothing colours with noise.
    labels : (n,) ndarray of int64
        Ground-truth part id per vertex (0 = phantom hull volume).
    skeleton : Skeleton
        The 20 joints, a marker and a rotation (relative to frame 1) per part.
    genus, n_components : int
        Topology of the output mesh.
    distance_to_skin : (n,) ndarray of float64
        Distance of each vertex to the nearest posed skin vertex (output units).
    skin_vertices : (k, 3) ndarray of float64
        The posed body surface (output coordinates), parallel to ``skin_labels``.
    skin_faces : (l, 3) ndarray of int64
    skin_labels : (k,) ndarray of int64
    height : float
        Body height in output units.
    timings : dict
        Seconds spent per stage.
    params : dict
        The generator options that made this frame.
    """

    index: int
    vertices: np.ndarray
    faces: np.ndarray
    vertex_colors: np.ndarray
    labels: np.ndarray
    skeleton: Skeleton
    genus: int
    n_components: int
    distance_to_skin: np.ndarray
    skin_vertices: np.ndarray
    skin_faces: np.ndarray
    skin_labels: np.ndarray
    height: float
    timings: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)

    @property
    def stem(self) -> str:
        return frame_stem(self.index)

    @property
    def phantom_fraction(self) -> float:
        """Fraction of vertices labelled 0 (phantom hull volume)."""
        return float(np.mean(self.labels == 0))

    def record(self) -> dict:
        """The per-frame entry of ``gt/meta.json``."""
        return {"stem": self.stem, "index": self.index, "vertices": int(len(self.vertices)),
                "faces": int(len(self.faces)), "genus": int(self.genus), "components": int(self.n_components),
                "phantom_fraction": round(self.phantom_fraction, 6),
                "timings": {k: round(v, 4) for k, v in self.timings.items()}}

    def __repr__(self) -> str:
        p = self.params
        return (f"<SyntheticFrame {self.stem} {p.get('motion')}/{p.get('body')}: {len(self.vertices)} vertices, "
                f"{len(self.faces)} faces, genus {self.genus}, {self.n_components} component(s), "
                f"phantom {100 * self.phantom_fraction:.1f}%, height {self.height:.4g}>")


def _check_options(motion, frames, body, vertices, cameras, noise, scale, up, fps, bvh=None, start=0.0,
                   bvh_mapping=None):
    if motion not in MOTIONS and motion != BVH_MOTION:
        raise InvalidParameterError(f"unknown motion {motion!r}; expected one of {', '.join(MOTIONS + (BVH_MOTION,))}")
    if motion == BVH_MOTION and bvh is None:
        raise InvalidParameterError("expected a BVH file with motion 'bvh' (--bvh FILE), found none")
    if motion != BVH_MOTION and (bvh is not None or bvh_mapping is not None or float(start) != 0.0):
        raise InvalidParameterError(f"expected --bvh, --bvh-mapping and --start only with --motion bvh, found motion {motion!r}")
    if not (np.isfinite(float(start)) and float(start) >= 0):
        raise InvalidParameterError(f"expected --start >= 0 seconds, got {start}")
    if body not in BODIES:
        raise InvalidParameterError(f"unknown body {body!r}; expected one of {', '.join(BODIES)}")
    if int(frames) < 1:
        raise InvalidParameterError(f"expected frames >= 1, got {frames}")
    if int(vertices) < 500:
        raise InvalidParameterError(f"expected a target of at least 500 vertices, got {vertices}")
    if int(cameras) < 3:
        raise InvalidParameterError(f"expected at least 3 cameras for a visual hull, got {cameras}")
    if not (np.isfinite(noise) and noise >= 0):
        raise InvalidParameterError(f"expected noise >= 0 (fraction of the body height), got {noise}")
    if not (np.isfinite(scale) and scale > 0):
        raise InvalidParameterError(f"expected a positive scale, got {scale}")
    if up not in UP_AXES:
        raise InvalidParameterError(f"unknown up axis {up!r}; expected one of x, y, z")
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidParameterError(f"expected fps > 0, got {fps}")


def generate_frame(index: int = 1, *, motion: str = "turn360", frames: int = 40, body: str = "procedural",
                   vertices: int = 30000, cameras: int = 12, noise: float = 0.0, scale: float = 1.0,
                   up: str = "y", seed: int = 7, fps: float = 10.0, bvh=None, start: float = 0.0,
                   bvh_mapping=None) -> SyntheticFrame:
    """Make frame ``index`` (1-based) of a synthetic sequence in memory.

    Parameters
    ----------
    index : int
        Frame number, 1 ... ``frames``.
    motion : str
        Motion preset, one of ``arm_swing, walk, run, turn360, touch, dance``, or
        ``bvh`` to follow the motion-capture file ``bvh``.
    frames : int
        Sequence length (``turn360`` turns once over it; ``touch`` is timed over it).
    body : str
        ``"procedural"`` or ``"makehuman"`` (needs the ``[makehuman]`` extra).
    vertices : int
        Target vertex count after decimation (the result is within a few %).
    cameras : int
        Number of virtual cameras carving the visual hull.
    noise : float
        Standard deviation of the vertex displacement along the normal, as a
        fraction of the body height (0.002 = 3.5 mm on a 1.75 m body).
    scale : float
        Multiplies every output coordinate.
    up : str
        Axis (``"x"``, ``"y"``, ``"z"``) the body's up direction is mapped to.
    seed : int
        Seeds the colour and geometry noise and the ``dance`` motion.
    fps : float
        Frame rate the motions are timed with.
    bvh : str or Path, optional
        BVH file driving the body when ``motion="bvh"`` (see
        :mod:`~meshlab_filters.synthetic.retarget_bvh`): frame ``k`` shows the clip at
        ``start + (k - 1) / fps`` seconds.
    start : float
        Clip time (seconds after its first captured frame) of frame 1.
    bvh_mapping : str or Path, optional
        JSON file mapping our joints to the clip's joint names (default: recognised from the names).

    Returns
    -------
    SyntheticFrame
    """
    _check_options(motion, frames, body, vertices, cameras, noise, scale, up, fps, bvh, start, bvh_mapping)
    index = int(index)
    if not 1 <= index <= int(frames):
        raise InvalidParameterError(f"expected 1 <= index <= frames ({frames}), got {index}")
    from scipy.spatial import cKDTree

    timings = {}
    t0 = time.perf_counter()
    rig = get_body(body)
    H = rig.height
    if motion == BVH_MOTION:
        from meshlab_filters.synthetic.retarget_bvh import bvh_window

        # the body's own rest pose is mapped onto the clip's: no rest corrections
        window = bvh_window(bvh, body=body, start=start, fps=fps, frames=frames, mapping=bvh_mapping)
        R, t = forward_kinematics(rig.joints, window.poses[index - 1])
        R1, _ = forward_kinematics(rig.joints, window.poses[0])
    else:
        corr = rig.info.get("rest_corrections")
        pose = apply_rest_corrections(motion_pose(motion, index, frames=frames, fps=fps, seed=seed, height=H), corr)
        R, t = forward_kinematics(rig.joints, pose)
        R1, _ = forward_kinematics(rig.joints, apply_rest_corrections(
            motion_pose(motion, 1, frames=frames, fps=fps, seed=seed, height=H), corr))
    skin = skin_vertices(rig.vertices, rig.weights, R, t)
    joints = pose_joints(rig.joints, R, t)
    markers = pose_points(rig.markers, np.arange(N_PARTS), R, t)
    timings["pose_and_skin"] = time.perf_counter() - t0

    area = float(rig.info.get("area") or _area(rig.vertices, rig.faces))
    voxel = float(np.sqrt(_MC_VERTICES_PER_CELL * area / (_OVERSAMPLE * int(vertices))))
    hull = reconstruct_visual_hull(skin, rig.faces, n_cameras=int(cameras), voxel_size=voxel,
                                   target_vertices=int(vertices))
    timings.update(hull.timings)

    t0 = time.perf_counter()
    V, F = hull.vertices, hull.faces
    rng = np.random.default_rng([int(seed), index])
    dist, nearest = cKDTree(skin).query(V, workers=1)
    labels = rig.labels[nearest].copy()
    labels[dist > PHANTOM_DISTANCE * H] = 0
    colors = REGION_COLORS[rig.regions[nearest]] + rng.normal(0.0, COLOR_NOISE, (len(V), 3))
    colors = np.hstack([np.clip(colors, 0.0, 1.0), np.ones((len(V), 1))])
    if noise > 0:
        V = V + vertex_normals(V, F) * rng.normal(0.0, noise * H, (len(V), 1))
    n_comp, genus = topology(V, F)
    timings["ground_truth"] = time.perf_counter() - t0

    Q = up_rotation(up) * 1.0
    s = float(scale)
    out = lambda P: (np.asarray(P) @ Q.T) * s  # noqa: E731
    rotations = {part: Q @ (R[i] @ R1[i].T) @ Q.T for i, part in enumerate(PART_NAMES)}
    skel = Skeleton(out(joints), markers={part: out(markers[i]) for i, part in enumerate(PART_NAMES)},
                    rotations=rotations)
    params = dict(motion=motion, frames=int(frames), body=body, vertices=int(vertices), cameras=int(cameras),
                  noise=float(noise), scale=s, up=up, seed=int(seed), fps=float(fps))
    if motion == BVH_MOTION:
        params.update(bvh=str(bvh), start=float(start), bvh_mapping=None if bvh_mapping is None else str(bvh_mapping))
    return SyntheticFrame(index, out(V), F, colors, labels, skel, genus, n_comp, dist * s, out(skin), rig.faces,
                          rig.labels, H * s, timings, params)


def _area(V, F) -> float:
    return float(np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum() / 2)


def _meta_params(motion, frames, body, vertices, cameras, noise, scale, up, seed, fps, bvh=None, start=0.0,
                 bvh_mapping=None) -> dict:
    out = dict(motion=motion, frames=int(frames), body=body, vertices=int(vertices), cameras=int(cameras),
               noise=float(noise), scale=float(scale), up=up, seed=int(seed), fps=float(fps))
    if motion == BVH_MOTION:   # the clip's identity (content hash) and window, not its path
        from meshlab_filters.synthetic.retarget_bvh import bvh_identity

        out.update(bvh_identity(bvh, bvh_mapping), start=float(start))
    return out


def generate_sequence(out_dir, *, motion: str = "turn360", frames: int = 40, body: str = "procedural",
                      vertices: int = 30000, cameras: int = 12, noise: float = 0.0, scale: float = 1.0,
                      up: str = "y", seed: int = 7, fps: float = 10.0, progress: bool | None = True, bvh=None,
                      start: float = 0.0, bvh_mapping=None) -> Path:
    """Write a synthetic TVM sequence with its ground truth to ``out_dir``.

    Layout::

        out_dir/frames/frame_0001.ply          mesh with vertex colours
        out_dir/gt/labels/frame_0001.npy       (n,) int64 part id per vertex (0 = phantom)
        out_dir/gt/skeletons/frame_0001.json   contract skeleton with rotations and markers
        out_dir/gt/meta.json                   generator parameters and per-frame records

    Every file is written atomically.  Re-running with the same arguments over
    an existing folder only makes the frames that are missing; a folder made
    with different arguments is refused.  With ``motion="bvh"`` the clip is
    read, mapped and retargeted (and every error in it or in the window
    reported) before anything is written; ``gt/meta.json`` then also records
    the file, its SHA-256, the window and the joint mapping (``"bvh"``), and
    the parameters that must match on a re-run include the file's SHA-256,
    the mapping and ``start``.

    Parameters
    ----------
    out_dir : str or Path
    progress : bool or None
        Show progress (:func:`meshlab_filters.progress.progress_bar`): a bar on
        stderr when it is a terminal, else a log line per frame; ``False``: none.
    (other parameters as :func:`generate_frame`)

    Returns
    -------
    Path
        ``out_dir``.
    """
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.io.atomic import atomic_save_npy, atomic_write_text, remove_stale_temporaries
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import write_skeleton

    _check_options(motion, frames, body, vertices, cameras, noise, scale, up, fps, bvh, start, bvh_mapping)
    out = Path(out_dir)
    params = _meta_params(motion, frames, body, vertices, cameras, noise, scale, up, seed, fps, bvh, start, bvh_mapping)
    window = None
    if motion == BVH_MOTION:   # read, map and retarget first: a bad file or window writes nothing
        from meshlab_filters.synthetic.retarget_bvh import bvh_window

        window = bvh_window(bvh, body=body, start=start, fps=fps, frames=frames, mapping=bvh_mapping)
    meta_path = out / "gt" / "meta.json"
    records: dict = {}
    if meta_path.exists():
        old = json.loads(meta_path.read_text(encoding="utf-8"))
        if old.get("generator_version") != GENERATOR_VERSION:
            raise FileExistsError(
                f"{out}: holds a synthetic sequence of generator version {old.get('generator_version')}, "
                f"this is version {GENERATOR_VERSION}; frames would not match. Choose another folder.")
        if old.get("parameters") != params:
            raise FileExistsError(
                f"{out}: holds a synthetic sequence made with different parameters "
                f"({old.get('parameters')}); expected {params}. Choose another folder.")
        records = {r["stem"]: r for r in old.get("frames", [])}
        remove_stale_temporaries(out)
    rig = get_body(body)
    meta = {
        "generator": "meshlab_filters.synthetic", "generator_version": GENERATOR_VERSION,
        "parameters": params,
        "conventions": {
            "canonical_frame": "+y up, subject faces +z, subject's left +x, before scale/up",
            "up_axis": up, "scale": float(scale),
            "body_height": rig.height * float(scale),
            "phantom_distance": PHANTOM_DISTANCE * rig.height * float(scale),
            "phantom_rule": f"label 0 when farther than {PHANTOM_DISTANCE} x body height from the posed skin",
            "label_rule": "part id of the nearest vertex of the posed skinned body surface",
            "noise_unit": "fraction of body height, along vertex normals",
            "rotations": "per part, rotation in this frame relative to frame 1",
            "markers": "virtual marker per part, moving rigidly with the part",
        },
        "body": {"name": rig.name, "skin_vertices": int(len(rig.vertices)), **{k: v for k, v in rig.info.items()
                                                                             if isinstance(v, (int, float, str))}},
        "frames": [],
    }
    if window is not None:
        meta["bvh"] = {**window.record, "file": str(Path(bvh).resolve()),
                       "times": [round(float(x), 6) for x in window.times]}
    from meshlab_filters.progress import progress_bar

    it = progress_bar(range(1, int(frames) + 1), desc=f"synth {motion}/{body}", unit="frame",
                      enabled=False if progress is False else None)
    for i in it:
        stem = frame_stem(i)
        paths = (out / "frames" / f"{stem}.ply", out / "gt" / "labels" / f"{stem}.npy",
                 out / "gt" / "skeletons" / f"{stem}.json")
        if stem in records and all(p.exists() for p in paths):
            continue
        fr = generate_frame(i, motion=motion, frames=frames, body=body, vertices=vertices, cameras=cameras,
                            noise=noise, scale=scale, up=up, seed=seed, fps=fps,
                            **({"bvh": bvh, "start": start, "bvh_mapping": bvh_mapping} if window is not None else {}))
        adapter.save_mesh(paths[0], MeshData(fr.vertices, fr.faces, vertex_colors=fr.vertex_colors, name=stem))
        atomic_save_npy(paths[1], fr.labels.astype(np.int64))
        write_skeleton(paths[2], fr.skeleton)
        records[stem] = fr.record()
        meta["frames"] = [records[k] for k in sorted(records)]
        atomic_write_text(meta_path, json.dumps(meta, indent=1) + "\n")
        log.debug("%r", fr)
    meta["frames"] = [records[k] for k in sorted(records)]
    atomic_write_text(meta_path, json.dumps(meta, indent=1) + "\n")
    return out
