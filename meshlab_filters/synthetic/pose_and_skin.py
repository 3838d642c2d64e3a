"""Forward kinematics of the 15-part body model and linear blend skinning.

A :class:`RiggedBody` is a rest-pose skin mesh with one weight per vertex and
part, a ground-truth part label per vertex and the 20 rest joints.  A
:class:`Pose` gives every part a rotation relative to its parent part (in the
rest frame) plus a root rotation and translation; :func:`forward_kinematics`
turns it into one rigid transform per part, :func:`pose_joints` and
:func:`skin_vertices` apply them.

Canonical frame of every body (before ``scale`` / ``up`` are applied by the
generator): metres-like units with the standing height of the body, +y up,
the subject faces +z, the subject's left is +x.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2 (kinetic model).
.. [2] J. P. Lewis, M. Cordner, N. Fong, "Pose space deformation", SIGGRAPH
   2000 (linear blend skinning, the "skeleton subspace deformation").
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from meshlab_filters.model.body_model import (JOINT_INDEX, JOINT_NAMES, N_PARTS, PART_IDS, PART_NAMES,  # noqa: F401
                                              PART_ORDER, PART_PARENT)
from meshlab_filters.errors import InvalidSkeletonError
from meshlab_filters.model.geometry import rotation_angle_degrees, rotation_between
from meshlab_filters.model.validation import validate_mesh, validate_per_vertex

#: Joint a part rotates about (the start of its main bone).
PART_PIVOT: dict[str, str] = {
    "body": "pelvis", "chest": "chest", "head": "neck",
    "l_upper_arm": "l_shoulder", "l_lower_arm": "l_elbow", "l_hand": "l_wrist",
    "r_upper_arm": "r_shoulder", "r_lower_arm": "r_elbow", "r_hand": "r_wrist",
    "l_upper_leg": "l_hip", "l_lower_leg": "l_knee", "l_foot": "l_ankle",
    "r_upper_leg": "r_hip", "r_lower_leg": "r_knee", "r_foot": "r_ankle",
}
#: Part whose transform moves each joint (the part of the bone ending there).
JOINT_OWNER: dict[str, str] = {
    "head_top": "head", "neck": "chest", "chest": "body", "pelvis": "body",
    "l_shoulder": "chest", "l_elbow": "l_upper_arm", "l_wrist": "l_lower_arm", "l_hand_tip": "l_hand",
    "r_shoulder": "chest", "r_elbow": "r_upper_arm", "r_wrist": "r_lower_arm", "r_hand_tip": "r_hand",
    "l_hip": "body", "l_knee": "l_upper_leg", "l_ankle": "l_lower_leg", "l_toe": "l_foot",
    "r_hip": "body", "r_knee": "r_upper_leg", "r_ankle": "r_lower_leg", "r_toe": "r_foot",
}
_OWNER_INDEX = np.array([PART_IDS[JOINT_OWNER[j]] - 1 for j in JOINT_NAMES])

#: Colour regions of the skin ("clothing"), index = region id.
REGION_NAMES: tuple[str, ...] = ("skin", "hair", "shirt", "trousers", "shoes")
#: Base RGB colour of every region, in [0, 1].
REGION_COLORS = np.array([(0.87, 0.68, 0.56), (0.22, 0.14, 0.09), (0.18, 0.33, 0.68),
                          (0.28, 0.27, 0.33), (0.09, 0.08, 0.08)])


@dataclass(eq=False)
class RiggedBody:
    """A skinned body in its rest pose (canonical frame, +y up, facing +z).

    Attributes
    ----------
    name : str
        ``"procedural"`` or ``"makehuman"``.
    vertices : (n, 3) ndarray of float64
        Rest-pose skin vertices.
    faces : (m, 3) ndarray of int64
        Skin triangles (a closed surface for the procedural body).
    weights : (n, 15) ndarray of float64
        Skinning weight of each vertex for each part (column ``id - 1``), rows sum to 1.
    labels : (n,) ndarray of int64
        Ground-truth part id (1..15) of every skin vertex.
    regions : (n,) ndarray of int64
        Colour region of every skin vertex (index into :data:`REGION_NAMES`).
    joints : (20, 3) ndarray of float64
        Rest joints in contract order.
    markers : (15, 3) ndarray of float64
        Rest virtual marker of every part (row ``id - 1``), inside the body.
    height : float
        Standing height of the body (sole to crown) in its units.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    labels: np.ndarray
    regions: np.ndarray
    joints: np.ndarray
    markers: np.ndarray
    height: float
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.vertices, self.faces = validate_mesh(self.vertices, self.faces, name=f"{self.name} body")
        n = len(self.vertices)
        self.weights = np.asarray(validate_per_vertex(self.weights, n, what="skinning weights", columns=N_PARTS), np.float64)
        self.labels = np.asarray(validate_per_vertex(self.labels, n, what="part labels"), np.int64)
        self.regions = np.asarray(validate_per_vertex(self.regions, n, what="colour regions"), np.int64)
        self.joints = np.asarray(self.joints, np.float64).reshape(20, 3)
        self.markers = np.asarray(self.markers, np.float64).reshape(N_PARTS, 3)

    def __repr__(self) -> str:
        return (f"<RiggedBody {self.name}: {len(self.vertices)} vertices, {len(self.faces)} faces, "
                f"height {self.height:.3g}, {len(np.unique(self.labels))} labelled parts>")


@dataclass(eq=False)
class Pose:
    """Local part rotations plus the root motion of one frame.

    Attributes
    ----------
    local_rotations : (15, 3, 3) ndarray of float64
        Rotation of each part (row ``id - 1``) relative to its parent part,
        expressed in the rest frame; identity everywhere = rest pose.
    root_rotation : (3, 3) ndarray of float64
        Rotation of the whole body about the rest pelvis.
    root_translation : (3,) ndarray of float64
        Translation of the pelvis from its rest position (units of the body).
    """

    local_rotations: np.ndarray
    root_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    root_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def rest(cls) -> "Pose":
        return cls(np.tile(np.eye(3), (N_PARTS, 1, 1)))

    def __repr__(self) -> str:
        ang = rotation_angle_degrees(self.local_rotations)
        return (f"<Pose max local angle {ang.max():.1f}° ({PART_NAMES[int(ang.argmax())]}), "
                f"root translation {np.round(self.root_translation, 3).tolist()}>")


def reference_rest_corrections(joints, *, arm_angle: float = 15.0, leg_angle: float = 3.0) -> dict:
    """Local rotations that bring a body's rest pose to the reference rest pose of the motions.

    Reference (the procedural body's rest pose): upper arms ``arm_angle`` and
    upper legs ``leg_angle`` degrees from the vertical in the frontal plane,
    elbows and knees straight.  Returns ``{part: (3, 3) rotation}`` to be
    applied before the motion's own local rotation (see :func:`apply_rest_corrections`).
    """
    J = np.asarray(joints, np.float64)
    g = lambda n: J[JOINT_INDEX[n]]  # noqa: E731
    out = {}
    for s, sx in (("l", 1.0), ("r", -1.0)):
        a, l = np.radians(arm_angle), np.radians(leg_angle)
        ua = g(f"{s}_elbow") - g(f"{s}_shoulder")
        fa = g(f"{s}_wrist") - g(f"{s}_elbow")
        th = g(f"{s}_knee") - g(f"{s}_hip")
        sh = g(f"{s}_ankle") - g(f"{s}_knee")
        out[f"{s}_upper_arm"] = rotation_between(ua, (sx * np.sin(a), -np.cos(a), 0.0))
        out[f"{s}_lower_arm"] = rotation_between(fa, ua)
        out[f"{s}_upper_leg"] = rotation_between(th, (sx * np.sin(l), -np.cos(l), 0.0))
        out[f"{s}_lower_leg"] = rotation_between(sh, th)
    return out


def apply_rest_corrections(pose: Pose, corrections: dict | None) -> Pose:
    """Pose with ``local[p] = local[p] @ corrections[p]`` (correction first, then the motion)."""
    if not corrections:
        return pose
    L = np.array(pose.local_rotations, np.float64, copy=True)
    for part, C in corrections.items():
        i = PART_IDS[part] - 1
        L[i] = L[i] @ np.asarray(C, np.float64)
    return Pose(L, pose.root_rotation, pose.root_translation)


def forward_kinematics(joints, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """World rigid transform of every part: ``x' = R[p] @ x + t[p]``.

    Parameters
    ----------
    joints : (20, 3) array_like of float
        Rest joints.
    pose : Pose

    Returns
    -------
    rotations : (15, 3, 3) ndarray of float64
    translations : (15, 3) ndarray of float64
    """
    J = np.asarray(joints, np.float64)
    if J.shape != (20, 3):
        raise InvalidSkeletonError(f"expected rest joints of shape (20, 3), got {J.shape}")
    L = np.asarray(pose.local_rotations, np.float64)
    if L.shape != (N_PARTS, 3, 3):
        raise InvalidSkeletonError(f"expected local rotations of shape (15, 3, 3), got {L.shape}")
    R = np.zeros((N_PARTS, 3, 3))
    t = np.zeros((N_PARTS, 3))
    for part in PART_ORDER:
        i = PART_IDS[part] - 1
        pivot = J[JOINT_INDEX[PART_PIVOT[part]]]
        parent = PART_PARENT[part]
        if parent is None:
            R[i] = np.asarray(pose.root_rotation, float) @ L[i]
            pivot_posed = pivot + np.asarray(pose.root_translation, float)
        else:
            k = PART_IDS[parent] - 1
            R[i] = R[k] @ L[i]
            pivot_posed = R[k] @ pivot + t[k]
        t[i] = pivot_posed - R[i] @ pivot
    return R, t


def pose_joints(joints, rotations, translations) -> np.ndarray:
    """Posed ``(20, 3)`` joints: each joint moves with the part of the bone ending at it."""
    J = np.asarray(joints, np.float64)
    Ri, ti = rotations[_OWNER_INDEX], translations[_OWNER_INDEX]
    return np.einsum("jab,jb->ja", Ri, J) + ti


def pose_points(points, part_index, rotations, translations) -> np.ndarray:
    """Move points rigidly with their part (``part_index`` = part id - 1 per point)."""
    P = np.asarray(points, np.float64)
    idx = np.asarray(part_index, np.int64)
    return np.einsum("nab,nb->na", rotations[idx], P) + translations[idx]


def skin_vertices(vertices, weights, rotations, translations) -> np.ndarray:
    """Linear blend skinning: ``v' = sum_p w[v, p] (R[p] v + t[p])``.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    weights : (n, 15) ndarray of float64
    rotations : (15, 3, 3) ndarray of float64
    translations : (15, 3) ndarray of float64

    Returns
    -------
    (n, 3) ndarray of float64
    """
    V = np.asarray(vertices, np.float64)
    W = np.asarray(weights, np.float64)
    used = np.flatnonzero(W.max(axis=0) > 0)
    out = np.zeros_like(V)
    for p in used:  # loop over <= 15 parts, vectorised over vertices
        w = W[:, p]
        nz = np.flatnonzero(w)
        out[nz] += w[nz, None] * (V[nz] @ rotations[p].T + translations[p])
    return out


def joint_blend_weights(vertices, labels, joints, *, blend_width: float, blend_radius: dict | float) -> np.ndarray:
    """Skinning weights from hard part labels, blended across each joint.

    A vertex of part ``p`` near the pivot joint ``J`` shared with an adjacent
    part ``q`` (parent or child) gets weight ``S(s)`` for the child part and
    ``1 - S(s)`` for the parent, where ``s`` is the signed distance of the
    vertex from ``J`` along the child's main bone and ``S`` a smoothstep from
    ``-blend_width`` to ``+blend_width``; vertices farther than
    ``blend_radius`` from every such joint keep weight 1 on their own part.

    Parameters
    ----------
    vertices : (n, 3) ndarray of float64
    labels : (n,) ndarray of int
        Part id 1..15 per vertex.
    joints : (20, 3) ndarray of float64
    blend_width : float
        Half width of the blend zone along the bone (units of the body).
    blend_radius : float or dict of joint name to float
        How far from the joint the blending reaches.

    Returns
    -------
    (n, 15) ndarray of float64
    """
    V = np.asarray(vertices, np.float64)
    lab = np.asarray(labels, np.int64)
    n = len(V)
    W = np.zeros((n, N_PARTS))
    W[np.arange(n), lab - 1] = 1.0
    best = np.full(n, np.inf)
    child_w = np.zeros(n)
    pair = np.full((n, 2), -1)
    J = np.asarray(joints, np.float64)
    from meshlab_filters.model.body_model import MAIN_BONE
    for child, parent in PART_PARENT.items():
        if parent is None:
            continue
        a, b = MAIN_BONE[child]
        ja, jb = J[JOINT_INDEX[a]], J[JOINT_INDEX[b]]
        d = (jb - ja) / np.linalg.norm(jb - ja)
        rad = blend_radius if isinstance(blend_radius, (int, float)) else blend_radius.get(a, 0.0)
        mine = (lab == PART_IDS[child]) | (lab == PART_IDS[parent])
        dist = np.linalg.norm(V - ja, axis=1)
        take = mine & (dist < rad) & (dist < best)
        s = (V[take] - ja) @ d
        x = np.clip((s + blend_width) / (2 * blend_width), 0.0, 1.0)
        child_w[take] = x * x * (3 - 2 * x)
        pair[take] = (PART_IDS[child] - 1, PART_IDS[parent] - 1)
        best[take] = dist[take]
    sel = pair[:, 0] >= 0
    idx = np.flatnonzero(sel)
    W[idx] = 0.0
    W[idx, pair[idx, 0]] = child_w[idx]
    W[idx, pair[idx, 1]] += 1.0 - child_w[idx]
    return W
