"""Motion export: a tracked skeleton sequence as a BVH file.

The hierarchy is the contract's kinematic tree rooted at the pelvis (our 20
joints; head top, hand tips and toes are End Sites). The rest pose (the
OFFSETs) is frame 1. Each frame stores the pelvis position and, for every
joint, its rotation relative to its parent in ``ZXY`` Euler angles, the order
Blender and most BVH readers expect.

A joint with one child bone gets the rotation that carries the bone from its
frame-1 direction to its current one. Where the registration stage measured
the part's rotation about its own bone (``rotations`` in the skeleton JSON),
that rotation is used, corrected by the smallest rotation that puts the bone
exactly on its tracked direction, so the limb's twist is kept. A joint with
several children (pelvis, neck) gets the least-squares rotation of its child
offsets (Kabsch).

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
from dataclasses import dataclass

import numpy as np

from ._atomic import atomic_write_text
from .body_model import BONES, JOINT_NAMES
from .errors import InvalidSkeletonError
from .geometry import rotation_between
from .skeleton import Skeleton

log = logging.getLogger(__name__)

ROOT = "pelvis"


def _children() -> dict:
    ch = {j: [] for j in JOINT_NAMES}
    for _, a, b in BONES:
        ch[a].append(b)
    return ch


CHILDREN = _children()
PARENT = {b: a for _, a, b in BONES}
#: part whose rotation drives a joint with one child (the part of that bone)
JOINT_PART = {a: part for part, a, b in BONES if len(CHILDREN[a]) == 1}


def _order() -> list:
    out, stack = [], [ROOT]
    while stack:
        j = stack.pop(0)
        out.append(j)
        stack = [c for c in CHILDREN[j]] + stack
    return out


#: Joints in depth-first file order.
DFS_ORDER = _order()
#: Joints that have channels (End Sites excluded).
CHANNEL_JOINTS = [j for j in DFS_ORDER if CHILDREN[j]]


def _kabsch(P, Q) -> np.ndarray:
    """Rotation R minimising ``sum |R p - q|^2`` over rows of P, Q (vectors, no centring)."""
    H = P.T @ Q
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    return Vt.T @ np.diag([1, 1, d]) @ U.T


def global_rotations(rest: Skeleton, pose: Skeleton) -> dict:
    """Each channel joint's rotation (world frame) from the rest pose to ``pose``."""
    G = {}
    for j in CHANNEL_JOINTS:
        kids = CHILDREN[j]
        P = np.array([rest[c] - rest[j] for c in kids])
        Q = np.array([pose[c] - pose[j] for c in kids])
        if len(kids) == 1:
            part = JOINT_PART.get(j)
            R_part = pose.rotations.get(part) if part else None
            if R_part is not None:
                R_part = np.asarray(R_part, float)
                G[j] = rotation_between(R_part @ P[0], Q[0]) @ R_part
            else:
                G[j] = rotation_between(P[0], Q[0])
        else:
            G[j] = _kabsch(P, Q)
    return G


def _euler_zxy(R) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_euler("ZXY", degrees=True)


@dataclass
class BVHMotion:
    """A BVH file's content: rest offsets and per-frame channel values."""

    offsets: dict    # channel joint -> offset from its parent (root: rest position)
    end_sites: dict  # end joint (head_top, hand tips, toes) -> offset from its parent
    frames: np.ndarray  # (n_frames, n_channels)
    frame_time: float

    def __repr__(self) -> str:
        return f"<BVHMotion {len(CHANNEL_JOINTS)} joints, {self.frames.shape[0]} frames at {1 / self.frame_time:.3g} fps>"


def skeletons_to_bvh(skeletons, *, fps: float = 10.0) -> BVHMotion:
    """Convert a sequence of :class:`Skeleton` (frame 1 first) to BVH channels.

    Parameters
    ----------
    skeletons : sequence of Skeleton
    fps : float
        Frame rate of the sequence.

    Returns
    -------
    BVHMotion
    """
    skeletons = list(skeletons)
    if not skeletons:
        raise InvalidSkeletonError("expected at least one skeleton to export, got none")
    if not fps > 0:
        raise ValueError(f"expected fps > 0, got {fps}")
    rest = skeletons[0]
    offsets = {j: (rest[j] - rest[PARENT[j]]) if j != ROOT else rest[j].copy() for j in CHANNEL_JOINTS}
    end_sites = {e: rest[e] - rest[PARENT[e]] for e in JOINT_NAMES if not CHILDREN[e]}
    rows = []
    for sk in skeletons:
        G = global_rotations(rest, sk)
        vals = list(sk[ROOT])
        for j in CHANNEL_JOINTS:
            L = G[j] if j == ROOT else G[PARENT[j]].T @ G[j]
            vals.extend(_euler_zxy(L))
        rows.append(vals)
    return BVHMotion(offsets, end_sites, np.array(rows), 1.0 / fps)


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
            if CHILDREN[c]:
                write(c, depth + 1)
            else:
                out.write(f"{pad}\tEnd Site\n{pad}\t{{\n{pad}\t\tOFFSET {fmt(motion.end_sites[c])}\n{pad}\t}}\n")
        out.write(f"{pad}}}\n")

    write(ROOT, 0)
    out.write(f"MOTION\nFrames: {motion.frames.shape[0]}\nFrame Time: {motion.frame_time:.6f}\n")
    for row in motion.frames:
        out.write(fmt(row) + "\n")
    return out.getvalue()


def write_bvh(path, skeletons, *, fps: float = 10.0) -> BVHMotion:
    """Write the skeleton sequence as BVH to ``path`` (atomically); return the motion."""
    motion = skeletons_to_bvh(skeletons, fps=fps)
    atomic_write_text(path, bvh_text(motion))
    return motion


def export_run_bvh(out_dir, path, *, fps: float | None = None) -> BVHMotion:
    """Export a tracked run's ``skeletons/*.json`` (natural order) to BVH.

    ``fps`` defaults to the run's recorded frame rate, else 10.
    """
    from .write_report import load_run

    run = load_run(out_dir)
    skeletons = [run.skeletons[s] for s in run.stems if s in run.skeletons]
    if fps is None:
        fps = 10.0
        for params in run.parameters.values():
            if isinstance(params, dict) and params.get("fps"):
                fps = float(params["fps"])
    motion = write_bvh(path, skeletons, fps=fps)
    log.info("wrote %s: %d frames, %d joints", path, len(skeletons), len(CHANNEL_JOINTS))
    return motion


def bvh_forward_kinematics(motion: BVHMotion, frame: int) -> dict:
    """Joint positions of one frame of :class:`BVHMotion` (for checks)."""
    from scipy.spatial.transform import Rotation

    row = motion.frames[frame]
    pos = {ROOT: row[:3].copy()}
    G = {}
    k = 3
    for j in CHANNEL_JOINTS:
        L = Rotation.from_euler("ZXY", row[k:k + 3], degrees=True).as_matrix()
        k += 3
        if j == ROOT:
            G[j] = L
        else:
            G[j] = G[PARENT[j]] @ L
            pos[j] = pos[PARENT[j]] + G[PARENT[j]] @ motion.offsets[j]
        for c in CHILDREN[j]:
            if not CHILDREN[c]:
                pos[c] = pos[j] + G[j] @ motion.end_sites[c]
    return pos
