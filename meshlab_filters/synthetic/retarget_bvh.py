"""Retarget real motion capture (BVH) onto the synthetic bodies: joint rotations, not positions.

A clip's joint names say which of the three conventions of the public CMU
conversions it follows (:data:`CONVENTIONS`, recognised by
:func:`recognise_convention`); a convention, or a JSON mapping file, maps
every contract joint to a point of the clip and every contract part to a
clip segment (:func:`resolve_mapping`).  :func:`retarget_window` then turns
the clip's pose at the sequence's sample times into one :class:`Pose` of the
body per frame:

* **Time**: frame ``k`` (1-based) shows the clip at ``start + (k - 1) / fps``
  seconds, where clip time 0 is the first captured frame (a synthetic
  T-pose frame 0, as the CMU conversions add, is skipped).  Between two clip
  frames every joint's local rotation is slerped and translations are
  interpolated linearly.
* **Axes**: the clip's up axis (pelvis to head in its rest pose) and left
  axis (right hip to left hip), snapped to the nearest file axes, become the
  canonical +y and +x (so the subject faces +z); a Y-up or Z-up file works.
* **Rotations**: every part ``p`` of the body gets the world rotation
  ``G_p = M_p @ W_T @ C_p``: ``W_T`` is the world rotation (relative to the
  clip's rest pose) of the part's clip segment ``T``; ``C_p`` is the
  smallest rotation taking the body's rest main bone onto the clip's rest
  main bone (the two rest poses differ: T-pose against arms down, legs
  apart, bent elbows ...); ``M_p`` is the smallest rotation putting the
  result exactly onto the clip's posed main bone (identity when the segment
  alone moves that bone; it matters where several clip segments make one
  part, such as neck + head).  The knee and elbow angles of the body are
  therefore the clip's, and each part keeps the clip segment's twist.
* **Bone lengths** are the body's own; the pelvis path is the clip's scaled
  by the ratio of the body's leg length (hip-knee-ankle) to the clip's.
* **Floor and studio**: a floor that is not level in the clip's frame is
  levelled under the path (:func:`floor_slope`, a plane through the lower
  envelope of the feet; 07_06 climbs 1.1 deg); the window's path is centred
  horizontally on the origin (mid-range of the pelvis positions); the body
  is moved vertically so that its lowest foot-skin point over the window
  touches the floor (``y = 0``), so a jump leaves the floor.  A window whose joints would leave the capture area (a floor
  disc of :data:`CAPTURE_RADIUS` body heights around the origin) is refused.

Finger and toe joints (every joint below the hand and foot segments) are
held at their rest pose: the body model's hands and feet are rigid.

References
----------
.. [1] M. Gleicher, "Retargetting motion to new characters", SIGGRAPH 1998.
.. [2] B. Hahne, CMU motion-capture database, BVH conversion releases
   (MotionBuilder-friendly 2010, 3dsMax-friendly 2009, Daz/Poser-friendly
   2010), cgspeed.com; data from mocap.cs.cmu.edu.
"""
from __future__ import annotations

import functools
import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import JOINT_INDEX, JOINT_NAMES, MAIN_BONE, PART_IDS, PART_NAMES
from meshlab_filters.errors import InvalidMotionError
from meshlab_filters.model.geometry import rotation_between
from meshlab_filters.synthetic.pose_and_skin import PART_ORDER, PART_PARENT, Pose, RiggedBody, forward_kinematics, pose_joints
from meshlab_filters.synthetic.read_bvh import BvhClip, read_bvh

log = logging.getLogger(__name__)

#: Radius of the studio's capture area (floor disc around the origin), in body heights.
CAPTURE_RADIUS = 1.5
#: A sample time within this fraction of a clip frame of a frame uses that frame (``Frame Time`` is
#: rounded in the files: ``.0083333`` for 1/120 s drifts by 0.01 frame over 22 s).
SNAP = 0.02


def _sided(left: dict, right_of) -> dict:
    out = dict(left)
    for k, v in left.items():
        if k.startswith("l_"):
            out["r_" + k[2:]] = [right_of(x) for x in v] if isinstance(v, list) else right_of(v)
    return out


def _lr_names(name: str) -> str:
    for a, b in (("Left", "Right"), ("LHip", "RHip"), ("LThumb", "RThumb")):
        if name.startswith(a):
            return b + name[len(a):]
    if name[:1] == "l" and name[1:2].isupper():
        return "r" + name[1:]
    return name


#: The three conventions of the public CMU conversions.  ``signature``: the names that recognise it;
#: ``joints``: contract joint -> clip point (a joint name, ``NAME/end`` for its End Site, or a list of
#: alternatives, first present wins); ``parts``: part -> clip segment whose rotation the part follows
#: (default: the joint at the start of the part's main bone).
CONVENTIONS: dict[str, dict] = {
    "motionbuilder": {
        "title": "MotionBuilder-style (CMU, cgspeed 2010)",
        "signature": ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint",
                      "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1",
                      "Neck", "Neck1", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
                      "RightShoulder", "RightArm", "RightForeArm", "RightHand"],
        "joints": _sided({"pelvis": "Hips", "chest": "Spine", "neck": "Spine1", "head_top": "Head/end",
                          "l_shoulder": "LeftArm", "l_elbow": "LeftForeArm", "l_wrist": "LeftHand",
                          "l_hand_tip": ["LeftHandIndex1", "LeftFingerBase/end", "LeftHand/end"],
                          "l_hip": "LeftUpLeg", "l_knee": "LeftLeg", "l_ankle": "LeftFoot",
                          "l_toe": ["LeftToeBase", "LeftFoot/end"]}, _lr_names),
        "parts": {"head": "Head"},
    },
    "3dsmax": {
        "title": "3dsMax-style (CMU, cgspeed 2009)",
        "signature": ["Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "RHipJoint", "RightHip",
                      "RightKnee", "RightAnkle", "RightToe", "lowerback", "Chest", "Chest2", "lowerneck", "Neck",
                      "Head", "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "RightCollar",
                      "RightShoulder", "RightElbow", "RightWrist"],
        "joints": _sided({"pelvis": "Hips", "chest": "Chest", "neck": "Chest2", "head_top": "Head/end",
                          "l_shoulder": "LeftShoulder", "l_elbow": "LeftElbow", "l_wrist": "LeftWrist",
                          "l_hand_tip": ["LeftWrist/end", "LeftHandIndex1", "LeftFingerBase/end"],
                          "l_hip": "LeftHip", "l_knee": "LeftKnee", "l_ankle": "LeftAnkle",
                          "l_toe": ["LeftToe", "LeftAnkle/end"]}, _lr_names),
        "parts": {"head": "Head"},
    },
    "daz": {
        "title": "Daz/Poser-style (CMU, cgspeed 2010)",
        "signature": ["hip", "abdomen", "chest", "neck", "head", "lCollar", "lShldr", "lForeArm", "lHand",
                      "rCollar", "rShldr", "rForeArm", "rHand", "lButtock", "lThigh", "lShin", "lFoot",
                      "rButtock", "rThigh", "rShin", "rFoot"],
        "joints": _sided({"pelvis": "hip", "chest": "chest", "neck": "neck", "head_top": "head/end",
                          "l_shoulder": "lShldr", "l_elbow": "lForeArm", "l_wrist": "lHand",
                          "l_hand_tip": ["lHand/end", "lMid1", "lIndex1"],
                          "l_hip": "lThigh", "l_knee": "lShin", "l_ankle": "lFoot",
                          "l_toe": ["lFoot/end", "lToe"]}, _lr_names),
        "parts": {"head": "head"},
    },
}


@dataclass(eq=False)
class BvhMapping:
    """Contract joints and parts resolved to a clip's joints.

    Attributes
    ----------
    convention : str
        ``motionbuilder``, ``3dsmax``, ``daz`` or ``file``.
    points : dict
        Contract joint -> ``(clip joint index, End Site index or -1)``.
    segments : dict
        Part -> clip joint index whose world rotation the part follows.
    held : tuple of int
        Clip joints kept at their rest pose (fingers, toes).
    source : str
        The mapping file, or "" for a built-in convention.
    sha256 : str
        SHA-256 of the mapping file ("" for a built-in convention).
    """

    convention: str
    points: dict
    segments: dict
    held: tuple
    source: str = ""
    sha256: str = ""
    names: dict = field(default_factory=dict)

    def record(self) -> dict:
        """JSON-able description (``gt/meta.json``)."""
        out = {"convention": self.convention, "joints": self.names["joints"], "parts": self.names["parts"],
               "held_at_rest": self.names["held"]}
        if self.convention in CONVENTIONS:
            out["title"] = CONVENTIONS[self.convention]["title"]
        if self.source:
            out.update(file=self.source, sha256=self.sha256)
        return out


def recognise_convention(names) -> tuple[str | None, float]:
    """The convention whose signature names are the most present in ``names`` (case-insensitive), and that fraction."""
    have = {n.lower() for n in names}
    best, score = None, 0.0
    for key, conv in CONVENTIONS.items():
        s = float(np.mean([n.lower() in have for n in conv["signature"]]))
        if s > score:
            best, score = key, s
    return best, score


def _resolve_point(clip: BvhClip, spec):
    """``(joint, end)`` for a point spec, or None when no alternative is present."""
    for alt in ([spec] if isinstance(spec, str) else list(spec)):
        name, _, end = str(alt).partition("/")
        try:
            k = clip.index(name)
        except KeyError:
            continue
        if end:
            if end != "end":
                raise InvalidMotionError(f"expected a clip point 'JOINT' or 'JOINT/end', found {alt!r}")
            if not clip.joints[k].end_sites:
                continue
            return k, 0
        return k, -1
    return None


def _spec_names(spec) -> str:
    return spec if isinstance(spec, str) else " or ".join(spec)


def resolve_mapping(clip: BvhClip, mapping_file=None) -> BvhMapping:
    """Map ``clip`` with the convention its joint names show, or with the JSON ``mapping_file``.

    The JSON file holds ``{"joints": {contract joint: clip point, ...}, "parts": {part: clip joint, ...}}``
    with all 20 contract joints (a clip point is a joint name or ``NAME/end`` for its End Site, or a
    list of alternatives); ``parts`` is optional (default: the joint at the start of each part's main
    bone; for ``head``, the joint carrying ``head_top``).

    Raises
    ------
    InvalidMotionError
        The names match no convention, the recognised convention's joints are missing (named), or the
        mapping file is unreadable or incomplete.
    """
    sha = ""
    if mapping_file is not None:
        p = Path(mapping_file)
        try:
            raw = p.read_bytes()
            spec = json.loads(raw.decode("utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InvalidMotionError(f"{p}: expected a JSON joint mapping ({{\"joints\": {{...}}}}), "
                                     f"found an unreadable file ({exc})") from None
        if not isinstance(spec, dict) or not isinstance(spec.get("joints"), dict):
            raise InvalidMotionError(f"{p}: expected a JSON object with a \"joints\" object mapping our 20 joints "
                                     f"to the file's joint names, found {type(spec).__name__}")
        absent = [j for j in JOINT_NAMES if j not in spec["joints"]]
        unknown = sorted(set(spec["joints"]) - set(JOINT_NAMES)) + sorted(set(spec.get("parts") or {}) - set(PART_NAMES))
        if absent or unknown:
            raise InvalidMotionError(f"{p}: expected every contract joint ({', '.join(JOINT_NAMES)}) mapped, "
                                     f"found {'missing ' + ', '.join(absent) if absent else ''}"
                                     f"{'; unknown ' + ', '.join(unknown) if unknown else ''}")
        conv, source, sha = "file", str(p), hashlib.sha256(raw).hexdigest()
        what = f"the mapping {p}"
    else:
        conv, score = recognise_convention(clip.names)
        if conv is None or score < 0.5:
            raise InvalidMotionError(
                f"{clip.source}: expected joint names of a MotionBuilder-, 3dsMax- or Daz/Poser-style CMU "
                f"conversion, found {', '.join(clip.names[:8])}{' ...' if len(clip.names) > 8 else ''}; "
                f"give a mapping of our 20 joints to the file's joint names with --bvh-mapping FILE")
        spec, source = CONVENTIONS[conv], ""
        what = f"the {spec['title']} convention (recognised from {round(100 * score)}% of its joint names)"
    points, missing = {}, []
    for j in JOINT_NAMES:
        r = _resolve_point(clip, spec["joints"][j])
        if r is None:
            missing.append(_spec_names(spec["joints"][j]))
        points[j] = r
    segments = {}
    parts = dict(spec.get("parts") or {})
    for part in PART_NAMES:
        if part in parts:
            try:
                segments[part] = clip.index(parts[part])
            except KeyError:
                missing.append(parts[part])
        elif points.get(MAIN_BONE[part][0]) is not None:
            if part == "head" and points["head_top"] is not None:
                k, e = points["head_top"]
                segments[part] = k if e >= 0 else max(clip.joints[k].parent, 0)
            else:
                segments[part] = points[MAIN_BONE[part][0]][0]
    if missing:
        raise InvalidMotionError(
            f"{clip.source}: expected the joint{'s' if len(set(missing)) > 1 else ''} "
            f"{', '.join(dict.fromkeys(missing))} for {what}, found {'them' if len(set(missing)) > 1 else 'it'} missing; "
            f"give a mapping of our 20 joints to the file's joint names with --bvh-mapping FILE (see docs/SYNTHETIC.md)")
    held = sorted({d for part in ("l_hand", "r_hand", "l_foot", "r_foot") for d in clip.descendants(segments[part])})
    names = {
        "joints": {j: clip.joints[k].name + ("/end" if e >= 0 else "") for j, (k, e) in points.items()},
        "parts": {p: clip.joints[k].name for p, k in segments.items()},
        "held": [clip.joints[k].name for k in held],
    }
    return BvhMapping(conv, points, segments, tuple(held), source, sha, names)


def has_rest_frame(clip: BvhClip) -> bool:
    """Whether frame 0 is a synthetic rest/T-pose frame (as the CMU conversions add) rather than capture.

    True when frame 0 keeps frame 1's position channels exactly while its rotation channels are all whole
    degrees (within 1e-4) and differ from frame 1's.
    """
    if clip.n_frames < 2:
        return False
    pos = [j.first_channel + c for j in clip.joints for c, n in enumerate(j.channels) if n.endswith("position")]
    rot = [j.first_channel + c for j in clip.joints for c, n in enumerate(j.channels) if n.endswith("rotation")]
    m = clip.motion
    same_pos = np.allclose(m[0, pos], m[1, pos], rtol=0, atol=1e-9) if pos else True
    whole = np.allclose(m[0, rot], np.round(m[0, rot]), rtol=0, atol=1e-4)
    moved = np.abs(m[0, rot] - m[1, rot]).max() > 1e-3 if rot else False
    return bool(same_pos and whole and moved)


def clip_axes(clip: BvhClip, mapping: BvhMapping) -> np.ndarray:
    """Rotation (a signed axis permutation) taking clip vectors to the canonical frame (+y up, left +x, facing +z)."""
    X0 = _rest_points(clip, mapping)
    up = X0["head_top"] - X0["pelvis"]
    left = X0["l_hip"] - X0["r_hip"]
    if np.linalg.norm(left) < 1e-9 * max(np.linalg.norm(up), 1.0):
        left = X0["l_shoulder"] - X0["r_shoulder"]
    iu = int(np.argmax(np.abs(up)))
    e_up = np.zeros(3)
    e_up[iu] = np.sign(up[iu])
    rest = [i for i in range(3) if i != iu]
    il = rest[int(np.argmax(np.abs(left[rest])))]
    e_left = np.zeros(3)
    e_left[il] = np.sign(left[il]) or 1.0
    return np.stack([e_left, e_up, np.cross(e_left, e_up)])


def _point(clip, W, X, jk):
    k, e = jk
    if e < 0:
        return X[..., k, :]
    return X[..., k, :] + np.einsum("...ab,b->...a", W[..., k, :, :], clip.joints[k].end_sites[e])


def _rest_points(clip, mapping) -> dict:
    X0 = clip.rest_positions()
    W0 = np.tile(np.eye(3), (len(clip.joints), 1, 1))
    return {j: _point(clip, W0, X0, mapping.points[j]) for j in JOINT_NAMES}


def _leg_length(P: dict) -> float:
    return float(np.mean([np.linalg.norm(P[f"{s}_knee"] - P[f"{s}_hip"]) + np.linalg.norm(P[f"{s}_ankle"] - P[f"{s}_knee"])
                          for s in "lr"]))


def clip_duration(clip: BvhClip) -> tuple[float, int]:
    """Seconds of captured motion and the index of the frame at clip time 0 (1 after a rest frame)."""
    first = 1 if has_rest_frame(clip) else 0
    return (clip.n_frames - 1 - first) * clip.frame_time, first


def sample_clip(clip: BvhClip, times, *, held=(), first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """World rotations ``(n, J, 3, 3)`` and positions ``(n, J, 3)`` at clip ``times`` (seconds after frame ``first``).

    Between two clip frames every joint's local rotation is slerped and translations are interpolated linearly.
    """
    from scipy.spatial.transform import Rotation

    x = first + np.asarray(times, np.float64) / clip.frame_time
    near = np.abs(x - np.round(x)) <= SNAP   # on a clip frame, up to the rounding of Frame Time
    x = np.where(near, np.round(x), x)
    i0 = np.clip(np.floor(x).astype(np.int64), 0, clip.n_frames - 1)
    u = np.clip(x - i0, 0.0, 1.0)
    i1 = np.minimum(i0 + 1, clip.n_frames - 1)
    L0, T0 = clip.local_transforms(i0, held=held)
    L1, T1 = clip.local_transforms(i1, held=held)
    n, J = L0.shape[:2]
    r0 = Rotation.from_matrix(L0.reshape(-1, 3, 3))
    r1 = Rotation.from_matrix(L1.reshape(-1, 3, 3))
    step = (r0.inv() * r1).as_rotvec() * np.repeat(u, J)[:, None]
    L = (r0 * Rotation.from_rotvec(step)).as_matrix().reshape(n, J, 3, 3)
    # exact where no interpolation is needed (keeps clip frames bit-for-bit)
    L[u == 0] = L0[u == 0]
    T = T0 + u[:, None, None] * (T1 - T0)
    return clip.forward_kinematics(L, T)


@dataclass(eq=False)
class RetargetedWindow:
    """The body's poses over a window of a clip.

    Attributes
    ----------
    poses : list of Pose
        One per sequence frame (frame ``k`` is ``poses[k - 1]``).
    times : (n,) ndarray of float64
        Clip time of each frame (seconds after the first captured frame).
    record : dict
        What ``gt/meta.json`` records (file, sha256, window, mapping, scale, offsets).
    """

    poses: list
    times: np.ndarray
    record: dict


def retarget_window(clip: BvhClip, mapping: BvhMapping, body: RiggedBody, *, start: float, fps: float,
                    frames: int, capture_radius: float = CAPTURE_RADIUS) -> RetargetedWindow:
    """Poses of ``body`` following ``clip`` at ``start + (k - 1) / fps`` for ``k = 1 ... frames`` (see module doc).

    Raises
    ------
    InvalidMotionError
        ``start`` is past the end of the clip, the window is longer than the clip (the message says how
        many frames fit), or the body would leave the capture area.
    """
    duration, first = clip_duration(clip)
    start, fps, frames = float(start), float(fps), int(frames)
    if not (np.isfinite(start) and start >= 0):
        raise InvalidMotionError(f"expected --start >= 0 seconds, found {start}")
    if not (np.isfinite(fps) and fps > 0) or frames < 1:
        raise InvalidMotionError(f"expected fps > 0 and at least one frame, found fps {fps:g} and {frames} frames")
    tol = SNAP * clip.frame_time
    if start > duration + tol:
        raise InvalidMotionError(f"{clip.source}: expected --start within the clip's {duration:.3f} s of motion, "
                                 f"found {start:g} s (past the end)")
    times = start + np.arange(frames) / fps
    if times[-1] > duration + tol:
        fit = int(np.floor((duration + tol - start) * fps)) + 1
        raise InvalidMotionError(
            f"{clip.source}: expected a window inside the clip's {duration:.3f} s of motion, found {frames} frames at "
            f"{fps:g} fps from {start:g} s needing {times[-1]:.3f} s; at most {fit} frames fit")
    W, X = sample_clip(clip, times, held=mapping.held, first=first)
    A = clip_axes(clip, mapping)
    W = np.einsum("ab,fjbc,dc->fjad", A, W, A)
    X = X @ A.T
    rest = {j: A @ p for j, p in _rest_points(clip, mapping).items()}
    posed = {j: _point(clip, W, X, mapping.points[j]) for j in JOINT_NAMES}
    J = body.joints
    g = lambda n: J[JOINT_INDEX[n]]  # noqa: E731
    n = len(times)
    G = {}
    for part in PART_NAMES:
        a, b = MAIN_BONE[part]
        d_body, d_clip = g(b) - g(a), rest[b] - rest[a]
        if np.linalg.norm(d_clip) < 1e-9 * max(_leg_length(rest), 1e-300):
            raise InvalidMotionError(f"{clip.source}: expected the clip's {a} and {b} points "
                                     f"({mapping.names['joints'][a]}, {mapping.names['joints'][b]}) apart, found them "
                                     f"at the same place; give another mapping with --bvh-mapping FILE")
        C = rotation_between(d_body, d_clip)
        WT = W[:, mapping.segments[part]]
        now = posed[b] - posed[a]
        G[part] = np.stack([rotation_between(WT[f] @ d_clip, now[f]) @ WT[f] @ C for f in range(n)])
    ratio = _leg_length({k: g(k) for k in JOINT_NAMES}) / _leg_length(rest)
    slope = floor_slope(clip, mapping, A, start=start, end=float(times[-1]), first=first)
    pelvis = ratio * posed["pelvis"]
    pelvis[:, 1] -= ratio * (posed["pelvis"][:, [0, 2]] @ slope)   # level the clip's floor under the path
    lo, hi = pelvis[:, [0, 2]].min(0), pelvis[:, [0, 2]].max(0)
    centre = np.array([(lo[0] + hi[0]) / 2, 0.0, (lo[1] + hi[1]) / 2])
    pelvis = pelvis - centre
    poses = [_pose(G, f, pelvis[f] - g("pelvis")) for f in range(n)]
    feet = np.isin(body.labels, [PART_IDS["l_foot"], PART_IDS["r_foot"]])
    from meshlab_filters.synthetic.pose_and_skin import skin_vertices

    low = min(float(skin_vertices(body.vertices[feet], body.weights[feet], *forward_kinematics(J, p))[:, 1].min())
              for p in poses)
    lift = np.array([0.0, -low, 0.0])
    poses = [Pose(p.local_rotations, p.root_rotation, p.root_translation + lift) for p in poses]
    H = body.height
    reach = max(float(np.linalg.norm(pose_joints(J, *forward_kinematics(J, p))[:, [0, 2]], axis=1).max()) for p in poses)
    if reach > capture_radius * H:
        span = float(np.linalg.norm(hi - lo))
        raise InvalidMotionError(
            f"{clip.source}: expected the body to stay within the capture area ({capture_radius:g} body heights = "
            f"{capture_radius * H:.2f} m around the centre), found the window's path spanning {span:.2f} m "
            f"(a joint {reach:.2f} m from the centre); choose a shorter window (fewer --frames or a higher --fps)")
    record = {
        "file": clip.source, "sha256": clip.sha256, "frames_in_file": clip.n_frames,
        "frame_time": clip.frame_time, "rest_frame_skipped": bool(first),
        "duration": round(duration, 6),
        "window": {"start": start, "end": float(times[-1]), "fps": fps, "frames": frames,
                   "rule": "frame k shows the clip at start + (k - 1) / fps seconds after its first captured frame; "
                           "joint rotations slerped between clip frames, translations interpolated linearly"},
        "mapping": mapping.record(),
        "clip_to_canonical_axes": A.astype(int).tolist(),
        "leg_length_ratio": ratio,
        "floor_slope_degrees": float(np.degrees(np.arctan(np.linalg.norm(slope)))),
        "path_centre_in_clip_units": (centre / ratio).tolist(),
        "floor_lift": float(-low),
        "capture_radius": capture_radius * H,
        "max_joint_distance_from_centre": reach,
    }
    log.debug("retargeted %s [%g s, %g s] onto %s: leg ratio %.4g, lift %.4g, reach %.3g", clip.source, start,
              times[-1], body.name, ratio, -low, reach)
    return RetargetedWindow(poses, times, record)


def floor_slope(clip: BvhClip, mapping: BvhMapping, axes, *, start: float, end: float, first: int) -> np.ndarray:
    """Gradient ``(d height / dx, d height / dz)`` of the floor the clip's feet stand on over a window.

    Some captures' floors are not level in the file's frame (07_06 climbs 1.1 deg: 8 cm over its 4.3 m
    walk).  The floor is the plane through the lower envelope of the lowest foot point (ankles, toes)
    of every clip frame in the window: fitted by least squares, then refitted five times to the points
    less than 2 % of a leg length above it, so that lifted feet and jumps do not count.  A window whose
    contact points span less than one leg length horizontally gets a level floor (zero); only the
    horizontal directions the contact points span by a leg length or more are tilted (a straight walk
    says nothing about the slope across it).
    """
    i0 = first + int(np.floor(start / clip.frame_time))
    i1 = min(clip.n_frames - 1, first + int(np.ceil(end / clip.frame_time)))
    W, X = clip.forward_kinematics(*clip.local_transforms(np.arange(i0, i1 + 1), held=mapping.held))
    feet = np.stack([_point(clip, W, X, mapping.points[j]) for j in ("l_ankle", "r_ankle", "l_toe", "r_toe")], 1)
    feet = feet @ np.asarray(axes).T
    P = feet[np.arange(len(feet)), feet[:, :, 1].argmin(1)]          # the lowest foot point of each frame
    rest = _rest_points(clip, mapping)
    leg = _leg_length(rest)
    keep = np.ones(len(P), bool)
    Hz = P[:, [0, 2]]
    grad = np.zeros(2)
    for _ in range(6):
        Q = Hz[keep] - Hz[keep].mean(0)
        if keep.sum() < 3:
            return np.zeros(2)
        axes_h = np.linalg.svd(Q, full_matrices=False)[2]           # principal horizontal directions
        along = [u for u in axes_h if np.ptp(Q @ u) >= leg]        # only directions the path covers
        if not along:
            return np.zeros(2)
        U = np.array(along)
        M = np.column_stack([np.ones(len(P)), (Hz - Hz[keep].mean(0)) @ U.T])
        coef = np.linalg.lstsq(M[keep], P[keep, 1], rcond=None)[0]
        grad = U.T @ coef[1:]
        keep = P[:, 1] - M @ coef < 0.02 * leg
    return grad


def _pose(G: dict, f: int, translation) -> Pose:
    L = np.tile(np.eye(3), (len(PART_NAMES), 1, 1))
    for part in PART_ORDER:
        parent = PART_PARENT[part]
        if parent is not None:
            L[PART_IDS[part] - 1] = G[parent][f].T @ G[part][f]
    return Pose(L, G["body"][f], np.asarray(translation, np.float64))


@functools.lru_cache(maxsize=8)
def _window_cached(path: str, sha: str, mapping_path: str | None, mapping_sha: str, body: str, start: float,
                   fps: float, frames: int) -> tuple[RetargetedWindow, BvhMapping]:
    from meshlab_filters.synthetic.generate_sequence import get_body

    clip = _clip_cached(path, sha)
    mapping = resolve_mapping(clip, mapping_path)
    return retarget_window(clip, mapping, get_body(body), start=start, fps=fps, frames=frames), mapping


@functools.lru_cache(maxsize=4)
def _clip_cached(path: str, sha: str) -> BvhClip:
    clip = read_bvh(path)
    if clip.sha256 != sha:  # pragma: no cover - the file changed between hashing and reading
        raise InvalidMotionError(f"{path}: expected the file unchanged while reading, found it modified")
    return clip


def file_sha256(path) -> str:
    """SHA-256 of a file's bytes (raises InvalidMotionError when unreadable)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise InvalidMotionError(f"{path}: expected a readable file, found {exc.strerror or exc}") from None


def bvh_window(path, *, body: str, start: float, fps: float, frames: int, mapping=None) -> RetargetedWindow:
    """The retargeted window of the BVH file ``path`` onto the named body (cached by file content)."""
    sha = file_sha256(path)
    msha = file_sha256(mapping) if mapping is not None else ""
    win, _ = _window_cached(str(path), sha, None if mapping is None else str(mapping), msha, body, float(start),
                            float(fps), int(frames))
    return win


def bvh_identity(path, mapping=None) -> dict:
    """What identifies a BVH input in the generator's parameters: file and mapping hashes."""
    out = {"bvh_sha256": file_sha256(path)}
    out["bvh_mapping"] = f"file:{file_sha256(mapping)}" if mapping is not None else "auto"
    return out
