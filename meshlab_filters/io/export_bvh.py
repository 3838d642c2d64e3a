"""Motion export: a tracked skeleton sequence as a BVH file.

The hierarchy is the contract's kinematic tree rooted at the pelvis. The
hand tips, toes and head top are End Sites, and an End Site closes only a
joint without other children: the head top, which hangs off the neck beside
the two shoulders, gets a joint of its own, ``head``, at the neck (offset 0),
which carries the head's rotation. The file thus has 16 joints with channels
(the 15 contract joints that have children, plus ``head``) and 5 End Sites.

The rest pose (the OFFSETs) is frame 1. Each frame stores the pelvis position
and, for every joint, its rotation relative to its parent in ``ZXY`` Euler
angles (degrees), the order Blender and most BVH readers expect. The angles
are continuous over time: each channel gets the multiple of 360° (and, where
that is closer, the equivalent triple ``(z + 180, 180 - x, y + 180)``) that
keeps it within 180° of the previous frame, so a body turning round does not
jump from +180° to -180°; every frame still composes the same rotation.

A joint with one child bone gets the rotation that carries the bone from its
frame-1 direction to its current one. Where the registration stage measured
the part's rotation about its own bone (``rotations`` in the skeleton JSON),
that rotation is used, corrected by the smallest rotation that puts the bone
exactly on its tracked direction, so the limb's twist is kept. A joint with
several children (pelvis, neck) gets the least-squares rotation (Kabsch) of
the bones of its part that meet there: pelvis → chest and the hips for the
pelvis, chest → neck and the shoulders for the neck.

Units: BVH files carry no unit. Offsets and positions are written in the
meshes' own unit unless a ``unit`` is asked for; then the meshes' unit
(``mesh_unit``, or guessed from the body height: a person is 1-2.5 m tall) is
converted. :data:`UNITS` lists the units known.

References
----------
.. [1] M. Meredith and S. Maddock, "Motion capture file formats explained",
   University of Sheffield, 2001 (the BVH format).
.. [2] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, Fig. 5.3 (motion transfer).
"""
from __future__ import annotations

import io
import logging
from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.model.body_model import BONES, JOINT_NAMES
from meshlab_filters.errors import InvalidSkeletonError, MeshlabFiltersError
from meshlab_filters.model.geometry import best_rotation, rotation_between
from meshlab_filters.model.skeleton import Skeleton

log = logging.getLogger(__name__)

ROOT = "pelvis"

#: Length units known to ``unit``/``mesh_unit``: name -> metres.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}
#: Body heights (in metres) taken as a person's when the mesh unit is guessed.
HUMAN_HEIGHT_M = (1.0, 2.5)


class BVHExportError(MeshlabFiltersError, ValueError):
    """A BVH export was asked for with options that do not fit."""


# ---------------------------------------------------------------------------
# hierarchy
_CHILDREN = {j: [b for _, a, b in BONES if a == j] for j in JOINT_NAMES}
_BONE_PART = {(a, b): part for part, a, b in BONES}


def _hierarchy():
    at, parent, children, end_site = {}, {}, {}, {}

    def add(j, p):
        at[j], parent[j], children[j] = j, p, []
        kids = _CHILDREN[j]
        for c in kids:
            if _CHILDREN[c]:
                children[j].append(c)
                add(c, j)
            elif len(kids) == 1:
                end_site[j] = c
            else:  # a leaf beside other children: its own joint at j, named after the part of its bone
                name = _BONE_PART[(j, c)]
                assert name not in JOINT_NAMES
                at[name], parent[name], children[name], end_site[name] = j, j, [], c
                children[j].append(name)

    add(ROOT, None)
    order = []

    def visit(j):
        order.append(j)
        for c in children[j]:
            visit(c)

    visit(ROOT)
    return at, parent, children, end_site, order


#: BVH joint -> the contract joint it sits at (``head`` sits at ``neck``).
JOINT_AT, PARENT, CHILDREN, END_SITE, CHANNEL_JOINTS = _hierarchy()
#: Joints in file order (every joint has channels; End Sites are in :data:`END_SITE`).
DFS_ORDER = CHANNEL_JOINTS


def _drivers():
    """For each joint: ``("bone", part, contract child)`` or ``("kabsch", [(a, b), ...])``."""
    out = {}
    for j in CHANNEL_JOINTS:
        a = JOINT_AT[j]
        targets = [JOINT_AT[c] for c in CHILDREN[j] if JOINT_AT[c] != a]
        if j in END_SITE:
            targets.append(END_SITE[j])
        if len(targets) == 1:
            out[j] = ("bone", _BONE_PART[(a, targets[0])], targets[0])
        else:
            parts = {_BONE_PART[(a, t)] for t in targets}
            assert len(parts) == 1, (j, parts)
            part = parts.pop()
            out[j] = ("kabsch", [(a, b if x == a else x) for p, x, b in BONES if p == part and a in (x, b)])
    return out


_DRIVERS = _drivers()
#: Part whose measured rotation drives a joint with one child bone.
JOINT_PART = {j: d[1] for j, d in _DRIVERS.items() if d[0] == "bone"}


def global_rotations(rest: Skeleton, pose: Skeleton) -> dict:
    """Each joint's rotation (world frame) from the rest pose to ``pose``."""
    G = {}
    for j, d in _DRIVERS.items():
        a = JOINT_AT[j]
        if d[0] == "bone":
            _, part, b = d
            p, q = rest[b] - rest[a], pose[b] - pose[a]
            R_part = pose.rotations.get(part)
            if R_part is not None:
                R_part = np.asarray(R_part, float)
                G[j] = rotation_between(R_part @ p, q) @ R_part
            else:
                G[j] = rotation_between(p, q)
        else:
            P = np.array([rest[y] - rest[x] for x, y in d[1]])
            Q = np.array([pose[y] - pose[x] for x, y in d[1]])
            G[j] = best_rotation(P, Q)                  # Kabsch on the bone vectors, no centring
    return G


def _euler_zxy(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_euler("ZXY", degrees=True)


def unwrap_euler_zxy(angles) -> np.ndarray:
    """Make one joint's ``(n_frames, 3)`` ZXY Euler angles (degrees) continuous over time.

    Frame by frame, each angle is moved by a multiple of 360°, and the triple
    may be replaced by its twin ``(z + 180, 180 - x, y + 180)`` (the same
    rotation), whichever keeps the largest change from the previous frame
    smallest; afterwards no channel changes by more than 180° between frames.
    """
    a = np.array(angles, float)
    out = a.copy()
    for k in range(1, len(a)):
        prev = out[k - 1]
        best = None
        for cand in (a[k], np.array([a[k, 0] + 180.0, 180.0 - a[k, 1], a[k, 2] + 180.0])):
            cand = cand + 360.0 * np.round((prev - cand) / 360.0)
            if best is None or np.abs(cand - prev).max() < np.abs(best - prev).max() - 1e-9:
                best = cand
        out[k] = best
    return out


# ---------------------------------------------------------------------------
# units
def guess_mesh_unit(height: float) -> str | None:
    """The unit in which a person's body ``height`` lies in 1-2.5 (m), 100-250 (cm) or 1000-2500 (mm), else None."""
    lo, hi = HUMAN_HEIGHT_M
    for name in ("m", "cm", "mm"):
        h = height * UNITS[name]
        if lo <= h <= hi:
            return name
    return None


def unit_scale(unit: str | None, mesh_unit: str | None, *, height: float | None = None) -> tuple[float, str | None, str | None]:
    """Factor from mesh units to ``unit``; returns ``(factor, unit, mesh_unit)``.

    ``unit`` None: no conversion (factor 1, offsets in the meshes' unit).
    ``mesh_unit`` None: guessed from ``height`` (see :func:`guess_mesh_unit`).

    Raises
    ------
    BVHExportError
        An unknown unit, or a mesh unit that cannot be guessed.
    """
    for what, u in (("unit", unit), ("mesh unit", mesh_unit)):
        if u is not None and u not in UNITS:
            raise BVHExportError(f"expected a {what} among {', '.join(UNITS)}, got {u!r}")
    if unit is None:
        return 1.0, None, mesh_unit
    if mesh_unit is None:
        mesh_unit = guess_mesh_unit(height) if height is not None else None
        if mesh_unit is None:
            raise BVHExportError(f"cannot tell the meshes' unit from the body height {height:.4g} (not 1-2.5 m, "
                                 "100-250 cm or 1000-2500 mm): give it with --mesh-unit"
                                 if height is not None else "expected the meshes' unit (--mesh-unit) to convert to "
                                 f"{unit}, got none")
        log.info("meshes taken to be in %s (body height %.4g); give --mesh-unit to say otherwise", mesh_unit, height)
    return UNITS[mesh_unit] / UNITS[unit], unit, mesh_unit


# ---------------------------------------------------------------------------
@dataclass
class BVHMotion:
    """A BVH file's content: rest offsets and per-frame channel values.

    Attributes
    ----------
    offsets : dict
        Joint -> offset from its parent joint (the root's: its rest position), in the file's unit.
    end_sites : dict
        Joint -> offset of its End Site (the contract leaf :data:`END_SITE` names).
    frames : (n_frames, 3 + 3 * n_joints) ndarray
        Root position, then ``Zrotation Xrotation Yrotation`` of each joint in :data:`CHANNEL_JOINTS` order.
    frame_time : float
        Seconds per frame.
    scale : float
        Factor applied to the skeletons' coordinates (1 = the meshes' unit).
    unit, mesh_unit : str or None
        The file's unit and the meshes' unit, when known.
    """

    offsets: dict
    end_sites: dict
    frames: np.ndarray
    frame_time: float
    scale: float = 1.0
    unit: str | None = None
    mesh_unit: str | None = None
    stems: list = field(default_factory=list)

    def __repr__(self) -> str:
        unit = self.unit or (f"{self.mesh_unit} (meshes' unit)" if self.mesh_unit else "the meshes' unit")
        return (f"<BVHMotion {len(CHANNEL_JOINTS)} joints, {len(self.end_sites)} end sites, {self.frames.shape[0]} "
                f"frames at {1 / self.frame_time:.3g} fps, in {unit}>")


def skeletons_to_bvh(skeletons, *, fps: float = 10.0, scale: float = 1.0) -> BVHMotion:
    """Convert a sequence of :class:`Skeleton` (frame 1 first) to BVH channels.

    Parameters
    ----------
    skeletons : sequence of Skeleton
    fps : float
        Frame rate of the sequence.
    scale : float
        Factor applied to every offset and position (unit conversion).

    Returns
    -------
    BVHMotion
    """
    skeletons = list(skeletons)
    if not skeletons:
        raise InvalidSkeletonError("expected at least one skeleton to export, got none")
    if not np.isfinite(fps) or not fps > 0:
        raise BVHExportError(f"expected a frame rate > 0, got {fps}")
    if not np.isfinite(scale) or not scale > 0:
        raise BVHExportError(f"expected a scale factor > 0, got {scale}")
    rest = skeletons[0]
    offsets = {j: scale * (rest[JOINT_AT[j]] - rest[JOINT_AT[PARENT[j]]]) if j != ROOT else scale * rest[JOINT_AT[j]]
               for j in CHANNEL_JOINTS}
    end_sites = {j: scale * (rest[e] - rest[JOINT_AT[j]]) for j, e in END_SITE.items()}
    positions, angles = [], []
    for sk in skeletons:
        G = global_rotations(rest, sk)
        positions.append(scale * sk[JOINT_AT[ROOT]])
        angles.append([_euler_zxy(G[j] if j == ROOT else G[PARENT[j]].T @ G[j]) for j in CHANNEL_JOINTS])
    angles = np.array(angles)  # (n_frames, n_joints, 3)
    for k in range(len(CHANNEL_JOINTS)):
        angles[:, k] = unwrap_euler_zxy(angles[:, k])
    frames = np.hstack([np.array(positions), angles.reshape(len(skeletons), -1)])
    return BVHMotion(offsets, end_sites, frames, 1.0 / fps, scale)


def bvh_text(motion: BVHMotion) -> str:
    """Serialise :class:`BVHMotion` as BVH text."""
    out = io.StringIO()
    out.write("HIERARCHY\n")

    def fmt(v):
        return " ".join(f"{x:.6f}" for x in v)

    def write(j, depth):
        pad = "\t" * depth
        kw = "ROOT" if j == ROOT else "JOINT"
        out.write(f"{pad}{kw} {j}\n{pad}{{\n")
        out.write(f"{pad}\tOFFSET {fmt(motion.offsets[j] if j != ROOT else np.zeros(3))}\n")
        ch = "Xposition Yposition Zposition Zrotation Xrotation Yrotation" if j == ROOT else "Zrotation Xrotation Yrotation"
        out.write(f"{pad}\tCHANNELS {6 if j == ROOT else 3} {ch}\n")
        for c in CHILDREN[j]:
            write(c, depth + 1)
        if j in END_SITE:
            out.write(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET {fmt(motion.end_sites[j])}\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    write(ROOT, 0)
    out.write(f"MOTION\nFrames: {motion.frames.shape[0]}\nFrame Time: {motion.frame_time:.6f}\n")
    for row in motion.frames:
        out.write(fmt(row) + "\n")
    return out.getvalue()


def write_bvh(path, skeletons, *, fps: float = 10.0, scale: float = 1.0) -> BVHMotion:
    """Write the skeleton sequence as BVH to ``path`` (atomically); return the motion."""
    motion = skeletons_to_bvh(skeletons, fps=fps, scale=scale)
    atomic_write_text(path, bvh_text(motion))
    return motion


def export_run_bvh(out_dir, path, *, fps: float | None = None, unit: str | None = None,
                   mesh_unit: str | None = None) -> BVHMotion:
    """Export a tracked run's ``skeletons/*.json`` (natural order) to BVH.

    Parameters
    ----------
    out_dir : path
        The run's output folder.
    path : path
        The BVH file to write.
    fps : float, optional
        Frame rate; default the run's recorded one, else 10.
    unit : str, optional
        Unit of the file's offsets and positions (a key of :data:`UNITS`);
        default: the meshes' own unit, no conversion.
    mesh_unit : str, optional
        Unit of the meshes (and skeletons); default guessed from the body
        height when ``unit`` is given.

    Raises
    ------
    BVHExportError
        Unknown unit, a mesh unit that cannot be guessed, or a bad frame rate;
        nothing is written.
    """
    import time

    from meshlab_filters.io.run_data import load_run

    t_start = time.perf_counter()
    for what, u in (("unit", unit), ("mesh unit", mesh_unit)):
        if u is not None and u not in UNITS:
            raise BVHExportError(f"expected a {what} among {', '.join(UNITS)}, got {u!r}")
    if fps is not None and (not np.isfinite(fps) or not fps > 0):
        raise BVHExportError(f"expected a frame rate > 0, got {fps}")
    run = load_run(out_dir)
    stems = run.stems_with_skeletons(left_out="left out of the BVH")
    if not stems:
        raise InvalidSkeletonError(f"{out_dir}: no readable skeletons/*.json to export")
    skeletons = [run.skeletons[s] for s in stems]
    if fps is None:
        fps = 10.0
        for params in run.parameters.values():
            if isinstance(params, dict) and params.get("fps"):
                fps = float(params["fps"])
    scale, unit, mesh_unit = unit_scale(unit, mesh_unit, height=skeletons[0].height())
    motion = write_bvh(path, skeletons, fps=fps, scale=scale)
    motion.unit, motion.mesh_unit, motion.stems = unit, mesh_unit, stems
    log.info("wrote %s: %d frames, %d joints, %s", path, len(skeletons), len(CHANNEL_JOINTS),
             f"offsets in {unit} (meshes in {mesh_unit}, x{scale:g})" if unit else "offsets in the meshes' unit")
    from meshlab_filters.io.run_folder import record_stage

    left_out = [s for s in run.stems if s not in run.skeletons]
    record_stage(out_dir, "export-bvh", parameters={"frame_rate": fps, "unit": unit, "mesh_unit": mesh_unit},
                 seconds=time.perf_counter() - t_start, summary={"frames": len(stems), "left_out": left_out},
                 outputs=[path])
    return motion


def bvh_forward_kinematics(motion: BVHMotion, frame: int) -> dict:
    """Positions of one frame of :class:`BVHMotion`, by contract joint name, in the file's unit (for checks).

    Every contract joint is given: a joint's position, or the End Site's for
    the head top, hand tips and toes. (``head`` sits at ``neck``.)
    """
    from scipy.spatial.transform import Rotation

    row = motion.frames[frame]
    pos = {ROOT: row[:3].copy()}
    G = {}
    k = 3
    out = {}
    for j in CHANNEL_JOINTS:
        L = Rotation.from_euler("ZXY", row[k:k + 3], degrees=True).as_matrix()
        k += 3
        if j == ROOT:
            G[j] = L
        else:
            G[j] = G[PARENT[j]] @ L
            pos[j] = pos[PARENT[j]] + G[PARENT[j]] @ motion.offsets[j]
        out.setdefault(JOINT_AT[j], pos[j])
        if j in END_SITE:
            out[END_SITE[j]] = pos[j] + G[j] @ motion.end_sites[j]
    return out
