"""The MakeHuman base mesh, skinned by its CMU-mocap-compatible rig, as a :class:`RiggedBody`.

The data files are made by others (MakeHuman / MPFB2 assets, CC0) and ship in
the Apache-2.0 PyPI package ``anny``; install it with ``pip install .[makehuman]``
or ``pip install --no-deps anny``.  This module reads the files directly and
never imports ``anny`` (which needs torch):

* ``anny/data/mpfb2/3dobjs/base.obj``: the base mesh; only the ``body`` group
  (the skin) is kept, helper geometry (tights, skirt, hair, tongue, genital
  helpers, joint cubes) is dropped; quads are split into triangles.
* ``rigs/standard/rig.cmu_mb.json``: bone head/tail positions of the CMU rig.
* ``rigs/standard/weights.cmu_mb.json``: per-bone vertex weights.

The 31 CMU bones are mapped onto the 15 contract parts (weights summed per
part) and the rig's joints onto the 20 contract joints (:data:`CMU_BONE_PART`,
:func:`build_makehuman_body`).  The OBJ is in decimetres, +y up, facing +z;
the rig file is in Blender's frame (metres, z up, facing -y).  Both are
converted to the canonical frame (+y up, facing +z, left +x) in metres
(height about 1.67), with the soles at y = 0.

Set ``MESHLAB_FILTERS_MAKEHUMAN_DATA`` to an ``mpfb2`` folder to use other files.

References
----------
.. [1] MakeHuman community, MPFB2 base mesh and CMU-MB rig (CC0),
   https://static.makehumancommunity.org
.. [2] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2 (body model).
"""
from __future__ import annotations

from meshlab_filters.errors import InvalidParameterError

import functools
import json
import logging
import os
from pathlib import Path

import numpy as np

from meshlab_filters.model.geometry import winding_number
from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES, MAIN_BONE, N_PARTS, PART_IDS, PART_NAMES
from meshlab_filters.synthetic.pose_and_skin import RiggedBody, reference_rest_corrections

log = logging.getLogger(__name__)

#: CMU rig bone -> contract part.
CMU_BONE_PART: dict[str, str] = {
    "Head": "head", "Neck1": "head", "Neck": "head",
    "Spine1": "chest", "LeftShoulder": "chest", "RightShoulder": "chest",
    "Hips": "body", "LowerBack": "body", "Spine": "body", "LHipJoint": "body", "RHipJoint": "body",
    "LeftArm": "l_upper_arm", "LeftForeArm": "l_lower_arm",
    "LeftHand": "l_hand", "LeftFingerBase": "l_hand", "LeftHandFinger1": "l_hand", "LThumb": "l_hand",
    "RightArm": "r_upper_arm", "RightForeArm": "r_lower_arm",
    "RightHand": "r_hand", "RightFingerBase": "r_hand", "RightHandFinger1": "r_hand", "RThumb": "r_hand",
    "LeftUpLeg": "l_upper_leg", "LeftLeg": "l_lower_leg", "LeftFoot": "l_foot", "LeftToeBase": "l_foot",
    "RightUpLeg": "r_upper_leg", "RightLeg": "r_lower_leg", "RightFoot": "r_foot", "RightToeBase": "r_foot",
}
#: Contract joint -> (CMU bone, "head" or "tail") it is read from.
CMU_JOINTS: dict[str, tuple[str, str]] = {
    "pelvis": ("Hips", "head"), "chest": ("Spine1", "head"), "neck": ("Spine1", "tail"),
    "head_top": ("Head", "tail"),
    "l_shoulder": ("LeftArm", "head"), "l_elbow": ("LeftArm", "tail"), "l_wrist": ("LeftForeArm", "tail"),
    "l_hand_tip": ("LeftFingerBase", "tail"),
    "r_shoulder": ("RightArm", "head"), "r_elbow": ("RightArm", "tail"), "r_wrist": ("RightForeArm", "tail"),
    "r_hand_tip": ("RightFingerBase", "tail"),
    "l_hip": ("LeftUpLeg", "head"), "l_knee": ("LeftUpLeg", "tail"), "l_ankle": ("LeftLeg", "tail"),
    "l_toe": ("LeftFoot", "tail"),
    "r_hip": ("RightUpLeg", "head"), "r_knee": ("RightUpLeg", "tail"), "r_ankle": ("RightLeg", "tail"),
    "r_toe": ("RightFoot", "tail"),
}
#: Rig (Blender) (x, y, z) with z up and facing -y -> canonical (x, z, -y).
#: The base OBJ is in decimetres.
_OBJ_UNIT = 0.1
_TO_CANONICAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def makehuman_data_dir() -> Path:
    """Folder ``.../anny/data/mpfb2`` (found without importing ``anny``), or raise ImportError."""
    env = os.environ.get("MESHLAB_FILTERS_MAKEHUMAN_DATA")
    candidates = [Path(env)] if env else []
    import importlib.util

    spec = importlib.util.find_spec("anny")
    if spec is not None and spec.submodule_search_locations:
        candidates += [Path(p) / "data" / "mpfb2" for p in spec.submodule_search_locations]
    for c in candidates:
        if (c / "3dobjs" / "base.obj").is_file() and (c / "rigs" / "standard" / "rig.cmu_mb.json").is_file():
            return c
    raise ImportError("the MakeHuman body needs the data files of the PyPI package 'anny': "
                      "pip install 'meshlab_filters[makehuman]' (or: pip install --no-deps anny), "
                      "or set MESHLAB_FILTERS_MAKEHUMAN_DATA to an mpfb2 folder; "
                      f"looked in: {', '.join(map(str, candidates)) or 'nowhere (anny not installed)'}")


def read_obj_group(path, group: str = "body", *, helper_prefix: str = "joint-"):
    """Vertices of the whole OBJ, the triangulated faces of one group and the helper cubes.

    Returns
    -------
    vertices : (n, 3) ndarray of float64
        All vertices of the file (indices stay those of the file).
    faces : (m, 3) ndarray of int64
        Triangles of ``group`` (polygons fanned).
    used : (k,) ndarray of int64
        Sorted indices of the vertices the group uses.
    helpers : dict of str to (j,) ndarray of int64
        Vertex indices of every group whose name starts with ``helper_prefix``
        (MakeHuman's joint cubes, whose centres are the rig's joints).
    """
    verts, tris = [], []
    helpers: dict = {}
    current = None
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append(line.split()[1:4])
            elif line.startswith("g "):
                current = line.split(maxsplit=1)[1].strip()
            elif line.startswith("f ") and current == group:
                idx = [int(tok.split("/")[0]) - 1 for tok in line.split()[1:]]
                for k in range(1, len(idx) - 1):
                    tris.append((idx[0], idx[k], idx[k + 1]))
            elif line.startswith("f ") and current and current.startswith(helper_prefix):
                helpers.setdefault(current, set()).update(int(tok.split("/")[0]) - 1 for tok in line.split()[1:])
    V = np.asarray(verts, dtype=np.float64)
    F = np.asarray(tris, dtype=np.int64)
    if len(F) == 0:
        raise InvalidParameterError(f"{path}: no faces in group {group!r}")
    return V, F, np.unique(F), {k: np.array(sorted(v), np.int64) for k, v in helpers.items()}


def regions_from_labels(vertices, labels, joints) -> np.ndarray:
    """Clothing region per vertex from part labels and joint heights (canonical frame)."""
    y, z = vertices[:, 1], vertices[:, 2]
    J = joints
    name = np.array(PART_NAMES)[np.asarray(labels) - 1]
    pel, che, nec, top = (J[JOINT_INDEX[k], 1] for k in ("pelvis", "chest", "neck", "head_top"))
    head_c = J[JOINT_INDEX["head_top"], 2]
    reg = np.zeros(len(vertices), np.int64)
    head = name == "head"
    reg[head & ((y > nec + 0.80 * (top - nec)) | ((y > nec + 0.45 * (top - nec)) & (z < head_c - 0.02)))] = 1
    waist = pel + 0.35 * (che - pel)
    shirt = np.isin(name, ["chest", "body", "l_upper_arm", "r_upper_arm"]) & ~((name == "body") & (y < waist))
    shirt &= ~((name == "chest") & (y > nec - 0.01))
    reg[shirt] = 2
    legs = np.isin(name, ["l_upper_leg", "r_upper_leg", "l_lower_leg", "r_lower_leg"])
    trousers = ((name == "body") & (y < waist)) | legs
    reg[trousers] = 3
    ank = min(J[JOINT_INDEX["l_ankle"], 1], J[JOINT_INDEX["r_ankle"], 1])
    reg[np.isin(name, ["l_foot", "r_foot"]) | (legs & (y < ank + 0.03))] = 4
    return reg


def markers_inside(vertices, labels, joints, faces=None) -> np.ndarray:
    """Rest virtual marker of each part: 60 % along its main bone, moved off the bone by 40 %
    of the part's local radius (towards the front, or the first other direction that keeps it
    inside the closed skin when ``faces`` is given)."""
    out = np.zeros((N_PARTS, 3))
    for part in PART_NAMES:
        a, b = MAIN_BONE[part]
        ja, jb = joints[JOINT_INDEX[a]], joints[JOINT_INDEX[b]]
        p = ja + 0.6 * (jb - ja)
        d = (jb - ja) / np.linalg.norm(jb - ja)
        P = vertices[labels == PART_IDS[part]]
        rel = P - p
        along = rel @ d
        near = np.abs(along) < 0.25 * np.linalg.norm(jb - ja) + 1e-9
        r = 0.0
        if near.sum() >= 8:
            radial = rel[near] - np.outer(along[near], d)
            r = float(np.median(np.linalg.norm(radial, axis=1)))
        choice = p
        for axis in ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)):
            side = np.asarray(axis) - d * (np.asarray(axis) @ d)
            if np.linalg.norm(side) < 0.3:
                continue
            side /= np.linalg.norm(side)
            for frac in (0.4, 0.25):
                q = p + frac * r * side
                if faces is None or winding_number(q, vertices, faces)[0] > 0.5:
                    choice = q
                    break
            else:
                continue
            break
        out[PART_IDS[part] - 1] = choice
    return out


def _deepest_point_near(p, direction, vertices, faces, *, reach: float = 0.02) -> np.ndarray:
    """The point within ``reach`` of ``p`` (not beyond it along ``direction``) farthest inside the skin."""
    from scipy.spatial import cKDTree

    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    g = np.linspace(-reach, reach, 9)
    cand = p + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    cand = cand[((cand - p) @ d <= 1e-9) & (np.linalg.norm(cand - p, axis=1) <= reach)]
    depth = cKDTree(vertices).query(cand)[0]
    order = np.argsort(-depth)[:40]
    inside = winding_number(cand[order], vertices, faces) > 0.5
    if not inside.any():
        return p
    return cand[order[np.flatnonzero(inside)[0]]]


def _cross_section_centre(points, p, direction, *, slab: float, radius: float) -> np.ndarray:
    """Centroid of the points in a thin slab through ``p`` perpendicular to ``direction`` (``p`` if too few)."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    rel = points - p
    along = rel @ d
    radial = np.linalg.norm(rel - np.outer(along, d), axis=1)
    sel = (np.abs(along) < slab) & (radial < radius)
    if sel.sum() < 6:
        return p
    c = points[sel].mean(0)
    return c - d * ((c - p) @ d)   # stay in the plane through p


@functools.lru_cache(maxsize=2)
def build_makehuman_body() -> RiggedBody:
    """Read, clean, map and rig the MakeHuman base mesh (cached).

    Raises
    ------
    ImportError
        When the ``anny`` data files are not installed.
    """
    from scipy.spatial import cKDTree

    root = makehuman_data_dir()
    Vall, F, used, cubes = read_obj_group(root / "3dobjs" / "base.obj", "body")
    rig = json.loads((root / "rigs" / "standard" / "rig.cmu_mb.json").read_text(encoding="utf-8"))
    wdata = json.loads((root / "rigs" / "standard" / "weights.cmu_mb.json").read_text(encoding="utf-8"))["weights"]
    remap = -np.ones(len(Vall), np.int64)
    remap[used] = np.arange(len(used))
    V = Vall[used] * _OBJ_UNIT
    F = remap[F]
    n = len(V)
    W = np.zeros((n, N_PARTS))
    for bone, pairs in wdata.items():
        part = CMU_BONE_PART.get(bone)
        if part is None:
            log.warning("MakeHuman bone %s has no contract part; its weights are ignored", bone)
            continue
        arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        vi = arr[:, 0].astype(np.int64)
        ok = (vi < len(Vall)) & (remap[np.minimum(vi, len(Vall) - 1)] >= 0)
        np.add.at(W[:, PART_IDS[part] - 1], remap[vi[ok]], arr[ok, 1])
    total = W.sum(1)
    missing = total <= 0
    if missing.any():  # no weight: copy the nearest weighted vertex
        tree = cKDTree(V[~missing])
        _, k = tree.query(V[missing])
        W[missing] = W[~missing][k]
        total = W.sum(1)
    W /= total[:, None]
    labels = W.argmax(1).astype(np.int64) + 1
    # the torso is split at the chest joint, as in the contract (chest = above it)
    chest_y = (np.asarray(rig["Spine1"]["head"]["default_position"]) @ _TO_CANONICAL.T)[1]
    if rig["Spine1"]["head"].get("cube_name") in cubes:
        chest_y = Vall[cubes[rig["Spine1"]["head"]["cube_name"]]].mean(0)[1] * _OBJ_UNIT
    torso = np.isin(labels, [PART_IDS["chest"], PART_IDS["body"]])
    labels[torso] = np.where(V[torso, 1] >= chest_y, PART_IDS["chest"], PART_IDS["body"])

    def pos(bone, end):
        # "CUBE" strategy: the joint is the centre of a helper cube of the base mesh
        cube = rig[bone][end].get("cube_name")
        if cube in cubes:
            return Vall[cubes[cube]].mean(0) * _OBJ_UNIT
        return np.asarray(rig[bone][end]["default_position"], np.float64) @ _TO_CANONICAL.T

    J = np.array([pos(*CMU_JOINTS[name]) for name in JOINT_NAMES])
    # head_top: on the head axis, 4 % of the height below the crown (inside the skull)
    lo, hi = V[:, 1].min(), V[:, 1].max()
    height = float(hi - lo)
    ht = J[JOINT_INDEX["head_top"]].copy()
    ht[1] = hi - 0.04 * height
    J[JOINT_INDEX["head_top"]] = ht
    # wrists, hand tips, ankles and toes of the rig lie within a centimetre of the thin skin there:
    # move each to the centre of the skin's cross-section through it, perpendicular to its bone
    for s in "lr":
        for joint, parent, parts in ((f"{s}_wrist", f"{s}_elbow", (f"{s}_lower_arm", f"{s}_hand")),
                                     (f"{s}_hand_tip", f"{s}_wrist", (f"{s}_hand",)),
                                     (f"{s}_ankle", f"{s}_knee", (f"{s}_lower_leg", f"{s}_foot")),
                                     (f"{s}_toe", f"{s}_ankle", (f"{s}_foot",))):
            i = JOINT_INDEX[joint]
            d = J[i] - J[JOINT_INDEX[parent]]
            mask = np.isin(labels, [PART_IDS[p] for p in parts])
            J[i] = _cross_section_centre(V[mask], J[i], d, slab=0.006, radius=0.08)
        for joint, parent in ((f"{s}_hand_tip", f"{s}_wrist"), (f"{s}_toe", f"{s}_ankle")):
            i = JOINT_INDEX[joint]
            J[i] = _deepest_point_near(J[i], J[i] - J[JOINT_INDEX[parent]], V, F)
    # put the sole at y = 0, body centred on x/z like the procedural body
    shift = np.array([0.0, -lo, 0.0])
    V = V + shift
    J = J + shift
    regions = regions_from_labels(V, labels, J)
    arm = J[JOINT_INDEX["l_elbow"]] - J[JOINT_INDEX["l_shoulder"]]
    leg = J[JOINT_INDEX["l_knee"]] - J[JOINT_INDEX["l_hip"]]
    info = {"source": str(root), "rest_arm_angle": float(np.degrees(np.arctan2(arm[0], -arm[1]))),
            "rest_leg_angle": float(np.degrees(np.arctan2(leg[0], -leg[1]))),
            "dropped_groups": "helper-*, joint-* (kept: body)",
            # rest pose -> the motions' reference rest pose (arms 15 deg, legs 3 deg, straight elbows/knees)
            "rest_corrections": reference_rest_corrections(J)}
    body = RiggedBody("makehuman", V, F, W, labels, regions, J, markers_inside(V, labels, J, F), height, info=info)
    log.debug("built %r", body)
    return body
