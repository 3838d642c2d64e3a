"""A smooth procedural human: blended round cones and ellipsoids on the 20-joint skeleton.

The body is an implicit surface (smooth union of primitives, each owned by one
part of the contract body model), meshed once in its rest pose by marching
cubes and then skinned to the skeleton.  Proportions follow the Vitruvian
ratios the thesis uses for its skeleton [1]_: the head (neck to crown) is
1/7 of the height, the arm span (finger tip to finger tip) equals the
height, the pelvis is at half height, midway between the feet and the neck
joint's level in the Vitruvian canon.  Head (with a nose, so that its turning
is visible), hands (flat, wider than the wrist) and feet (pointing forward)
are distinct shapes.

Canonical frame: height 1.75 units, +y up, facing +z, subject's left +x.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2 (Vitruvian ratios).
.. [2] W. E. Lorensen, H. E. Cline, "Marching cubes", SIGGRAPH 1987.
"""
from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES, N_PARTS, PART_IDS, PART_NAMES
from meshlab_filters.synthetic.pose_and_skin import RiggedBody, joint_blend_weights

log = logging.getLogger(__name__)

HEIGHT = 1.75
#: Angle of the arms from the vertical in the rest pose (degrees).
REST_ARM_ANGLE = 15.0
#: Angle of the legs from the vertical in the rest pose (degrees).
REST_LEG_ANGLE = 3.0


def rest_joints() -> np.ndarray:
    """The 20 rest joints of the procedural body, ``(20, 3)`` in contract order."""
    H = HEIGHT
    j = {}
    j["head_top"] = (0.0, H - 0.05, 0.01)
    j["neck"] = (0.0, H * 6 / 7, 0.0)          # head = 1/7 of the height
    j["chest"] = (0.0, 1.30, 0.0)
    j["pelvis"] = (0.0, H / 2 + 0.02, 0.0)     # half height (Vitruvian)
    a = np.radians(REST_ARM_ANGLE)
    for s, sx in (("l", 1.0), ("r", -1.0)):
        sh = np.array([0.19 * sx, 1.45, 0.0])
        d = np.array([np.sin(a) * sx, -np.cos(a), 0.0])
        j[f"{s}_shoulder"] = sh
        j[f"{s}_elbow"] = sh + 0.28 * d
        j[f"{s}_wrist"] = sh + 0.53 * d
        j[f"{s}_hand_tip"] = sh + 0.65 * d       # inside the hand, 0.12 from the wrist
        hip = np.array([0.09 * sx, H / 2 - 0.015, 0.0])
        b = np.radians(REST_LEG_ANGLE)
        dl = np.array([np.sin(b) * sx, -np.cos(b), 0.0])
        knee = hip + 0.39 * dl + np.array([0, 0, 0.01])
        ankle = knee + (knee[1] - 0.085) / np.cos(b) * dl + np.array([0, 0, -0.02])
        j[f"{s}_hip"] = hip
        j[f"{s}_knee"] = knee
        j[f"{s}_ankle"] = ankle
        j[f"{s}_toe"] = np.array([ankle[0], 0.035, 0.13])
    return np.array([j[n] for n in JOINT_NAMES], dtype=np.float64)


@dataclass(frozen=True)
class _Primitive:
    kind: str            # "cone" (round cone a->b) or "ellipsoid"
    part: str            # owning part, or "torso" / "neck" (split at a joint plane)
    a: tuple
    b: tuple = (0, 0, 0)
    ra: float = 0.0
    rb: float = 0.0
    axes: tuple = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
    radii: tuple = (1, 1, 1)


def _primitives(J: np.ndarray) -> list[_Primitive]:
    g = lambda n: tuple(J[JOINT_INDEX[n]])  # noqa: E731
    P = [
        _Primitive("ellipsoid", "head", (0.0, 1.636, 0.012), radii=(0.080, 0.113, 0.098)),
        _Primitive("ellipsoid", "head", (0.0, 1.618, 0.108), radii=(0.016, 0.026, 0.022)),   # nose
        _Primitive("ellipsoid", "head", (0.0, 1.560, 0.050), radii=(0.050, 0.030, 0.045)),   # chin
        _Primitive("cone", "neck", (0.0, 1.42, -0.01), (0.0, 1.575, 0.0), 0.055, 0.048),
        _Primitive("ellipsoid", "torso", (0.0, 1.30, 0.0), radii=(0.165, 0.165, 0.105)),
        _Primitive("cone", "torso", (0.165, 1.42, -0.01), (-0.165, 1.42, -0.01), 0.058, 0.058),
        _Primitive("ellipsoid", "torso", (0.0, 1.09, 0.0), radii=(0.140, 0.175, 0.100)),
        _Primitive("ellipsoid", "torso", (0.0, 0.91, -0.005), radii=(0.165, 0.120, 0.105)),
    ]
    a = np.radians(REST_ARM_ANGLE)
    for s, sx in (("l", 1.0), ("r", -1.0)):
        d = np.array([np.sin(a) * sx, -np.cos(a), 0.0])
        across = np.cross(d, (0, 0, 1.0))
        P += [
            _Primitive("cone", f"{s}_upper_arm", g(f"{s}_shoulder"), g(f"{s}_elbow"), 0.050, 0.038),
            _Primitive("cone", f"{s}_lower_arm", g(f"{s}_elbow"), g(f"{s}_wrist"), 0.037, 0.027),
            _Primitive("ellipsoid", f"{s}_hand", tuple(J[JOINT_INDEX[f"{s}_wrist"]] + 0.085 * d),
                       axes=(tuple(d), (0, 0, 1), tuple(across)), radii=(0.092, 0.047, 0.019)),
            _Primitive("ellipsoid", f"{s}_hand", tuple(J[JOINT_INDEX[f"{s}_wrist"]] + 0.045 * d + np.array([0, 0, 0.045])),
                       axes=(tuple(d), (0, 0, 1), tuple(across)), radii=(0.045, 0.018, 0.015)),   # thumb
            _Primitive("cone", f"{s}_upper_leg", g(f"{s}_hip"), g(f"{s}_knee"), 0.088, 0.056),
            _Primitive("cone", f"{s}_lower_leg", g(f"{s}_knee"), g(f"{s}_ankle"), 0.053, 0.035),
            _Primitive("ellipsoid", f"{s}_foot", (J[JOINT_INDEX[f"{s}_ankle"]][0], 0.045, 0.05),
                       radii=(0.046, 0.045, 0.128)),
        ]
    return P


def _sdf(p: _Primitive, X: np.ndarray) -> np.ndarray:
    """Approximate signed distance of points ``X (..., 3)`` to one primitive."""
    if p.kind == "cone":
        a, b = np.asarray(p.a), np.asarray(p.b)
        ab = b - a
        h = np.clip(((X - a) @ ab) / (ab @ ab), 0.0, 1.0)
        q = a + h[..., None] * ab
        return np.linalg.norm(X - q, axis=-1) - (p.ra + h * (p.rb - p.ra))
    A = np.asarray(p.axes, float)
    A = A / np.linalg.norm(A, axis=1, keepdims=True)
    local = (X - np.asarray(p.a)) @ A.T / np.asarray(p.radii)
    return (np.linalg.norm(local, axis=-1) - 1.0) * min(p.radii)


def _bbox(p: _Primitive, margin: float) -> tuple[np.ndarray, np.ndarray]:
    if p.kind == "cone":
        a, b = np.asarray(p.a), np.asarray(p.b)
        r = max(p.ra, p.rb)
        return np.minimum(a, b) - r - margin, np.maximum(a, b) + r + margin
    r = max(p.radii)
    return np.asarray(p.a) - r - margin, np.asarray(p.a) + r + margin


def _smooth_min(a, b, k):
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _owner_labels(points: np.ndarray, J: np.ndarray, prims: list[_Primitive]) -> np.ndarray:
    """Part id of the primitive nearest to each surface point (torso/neck split at joint planes)."""
    D = np.stack([_sdf(p, points) for p in prims], axis=1)
    k = D.argmin(axis=1)
    lab = np.zeros(len(points), np.int64)
    chest_y = J[JOINT_INDEX["chest"], 1]
    neck_y = J[JOINT_INDEX["neck"], 1]
    for i, p in enumerate(prims):
        m = k == i
        if p.part == "torso":
            lab[m] = np.where(points[m, 1] >= chest_y, PART_IDS["chest"], PART_IDS["body"])
        elif p.part == "neck":
            lab[m] = np.where(points[m, 1] >= neck_y, PART_IDS["head"], PART_IDS["chest"])
        else:
            lab[m] = PART_IDS[p.part]
    return lab


def _regions(points: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Clothing region per rest vertex: skin, hair, shirt (short sleeves), trousers, shoes."""
    y, z = points[:, 1], points[:, 2]
    name = np.array(PART_NAMES)[labels - 1]
    reg = np.zeros(len(points), np.int64)                     # skin
    head = name == "head"
    hair = head & ((y > 1.69) | ((y > 1.585) & (z < -0.02)) | ((y > 1.655) & (np.abs(points[:, 0]) > 0.06) & (z < 0.05)))
    reg[hair] = 1
    shirt = (((name == "chest") & (y < 1.487)) | ((name == "body") & (y >= 0.97))
             | np.isin(name, ["l_upper_arm", "r_upper_arm"]))
    reg[shirt] = 2
    trousers = ((name == "body") & (y < 0.97)) | np.isin(name, ["l_upper_leg", "r_upper_leg", "l_lower_leg", "r_lower_leg"])
    reg[trousers] = 3
    shoes = np.isin(name, ["l_foot", "r_foot"]) | (trousers & (y < 0.12))
    reg[shoes] = 4
    return reg


def rest_markers(J: np.ndarray) -> np.ndarray:
    """Virtual marker of each part in the rest pose, ``(15, 3)``.

    The marker sits off the part's main bone (at 60 % of the bone, displaced
    towards the front of the body by about half the limb radius) so that the
    part's rotation about its own bone is observable; it is inside the body.
    """
    from meshlab_filters.model.body_model import MAIN_BONE

    out = np.zeros((N_PARTS, 3))
    front = {"head": 0.05, "chest": 0.06, "body": 0.06}
    for part in PART_NAMES:
        a, b = MAIN_BONE[part]
        p = J[JOINT_INDEX[a]] + 0.6 * (J[JOINT_INDEX[b]] - J[JOINT_INDEX[a]])
        if part.endswith("foot"):
            p = p + np.array([0.0, 0.0, 0.0])
            p[1] += 0.015
            p[0] += 0.02 * (1 if part.startswith("l") else -1)
        elif part.endswith("hand"):
            p = p + np.array([0.0, 0.0, 0.02])
        else:
            r = front.get(part, 0.02)
            p = p + np.array([0.0, 0.0, r])
        out[PART_IDS[part] - 1] = p
    return out


def sample_sdf(points: np.ndarray, *, smoothness: float = 0.015) -> np.ndarray:
    """Signed distance (approximate, negative inside) of the rest body at ``points (n, 3)``."""
    J = rest_joints()
    d = None
    for p in _primitives(J):
        s = _sdf(p, points)
        d = s if d is None else _smooth_min(d, s, smoothness)
    return d


@functools.lru_cache(maxsize=4)
def build_procedural_body(*, voxel_size: float = 0.006, target_vertices: int = 20000,
                          smoothness: float = 0.015) -> RiggedBody:
    """Mesh, label and rig the procedural body in its rest pose (cached).

    Parameters
    ----------
    voxel_size : float
        Grid step of the rest-pose marching cubes (body units; height 1.75).
    target_vertices : int
        Vertex count of the rest skin after decimation.
    smoothness : float
        Blend radius of the smooth union of primitives.

    Returns
    -------
    RiggedBody
    """
    from skimage.measure import marching_cubes

    J = rest_joints()
    prims = _primitives(J)
    lo = np.array([-0.5, -0.03, -0.2])
    hi = np.array([0.5, HEIGHT + 0.03, 0.25])
    shape = np.ceil((hi - lo) / voxel_size).astype(int) + 1
    axes = [lo[i] + voxel_size * np.arange(shape[i]) for i in range(3)]
    D = np.full(shape, 0.05, dtype=np.float64)
    for p in prims:
        blo, bhi = _bbox(p, 2 * smoothness)
        i0 = np.clip(np.floor((blo - lo) / voxel_size).astype(int), 0, shape - 1)
        i1 = np.clip(np.ceil((bhi - lo) / voxel_size).astype(int) + 1, 0, shape)
        sub = np.stack(np.meshgrid(axes[0][i0[0]:i1[0]], axes[1][i0[1]:i1[1]], axes[2][i0[2]:i1[2]],
                                   indexing="ij"), axis=-1)
        s = np.minimum(_sdf(p, sub), 0.05)
        view = D[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]]
        D[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] = _smooth_min(view, s, smoothness)
    verts, faces, _, _ = marching_cubes(D, level=0.0, spacing=(voxel_size,) * 3)
    verts = verts + lo
    faces = faces.astype(np.int64)  # outward for a negative-inside field
    from meshlab_filters.synthetic.reconstruct_visual_hull import decimate
    verts, faces = decimate(verts, faces, target_vertices=target_vertices)
    labels = _owner_labels(verts, J, prims)
    regions = _regions(verts, labels)
    weights = joint_blend_weights(
        verts, labels, J, blend_width=0.035,
        blend_radius={"pelvis": 0.0, "chest": 0.30, "neck": 0.12, "l_shoulder": 0.13, "r_shoulder": 0.13,
                      "l_elbow": 0.09, "r_elbow": 0.09, "l_wrist": 0.07, "r_wrist": 0.07,
                      "l_hip": 0.17, "r_hip": 0.17, "l_knee": 0.11, "r_knee": 0.11,
                      "l_ankle": 0.08, "r_ankle": 0.08})
    body = RiggedBody("procedural", verts, faces, weights, labels, regions, J, rest_markers(J), HEIGHT,
                      info={"voxel_size": voxel_size, "smoothness": smoothness, "n_primitives": len(prims)})
    log.debug("built %r", body)
    return body
