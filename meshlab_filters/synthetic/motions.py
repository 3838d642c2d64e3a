"""Named parametric motions: smooth joint-angle curves turned into :class:`Pose` objects.

Every motion is a pure function of the frame index, the sequence length, the
frame rate and a seed, so a sequence is reproducible frame by frame.
Angles are anatomical (degrees, in the canonical frame: +y up, facing +z):
flexion swings a limb forward (knees: backward), abduction moves it away
from the body's midline, ``nod`` tips the head forward.

Presets
-------
``arm_swing``  arms swing forward and back in opposition, elbows flexing.
``walk``       walking gait (hip/knee/arm cycle, pelvis bob) moving forward.
``run``        running gait with bent arms and forward lean.
``turn360``    the body turns 360° about its vertical axis over the sequence
               (thesis section 7, head-tracking experiment), the head nodding.
``touch``      hands come onto the thighs, arms against the torso and the legs
               together, so that limbs merge in the visual hull.
``dance``      seeded smooth random motion within joint limits.

Real captured motion is not a preset here: ``motion="bvh"`` with a BVH file
is retargeted onto the body by :mod:`meshlab_filters.synthetic.retarget_bvh`.

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 7 (turning sequence).
"""
from __future__ import annotations

from meshlab_filters.errors import InvalidParameterError

import numpy as np

from meshlab_filters.model.body_model import N_PARTS, PART_IDS
from meshlab_filters.synthetic.pose_and_skin import Pose

MOTIONS: tuple[str, ...] = ("arm_swing", "walk", "run", "turn360", "touch", "dance")

#: Joint limits (degrees) applied to every motion.
JOINT_LIMITS = {
    "shoulder_flex": (-60.0, 150.0), "shoulder_abd": (-20.0, 150.0), "elbow_flex": (0.0, 145.0),
    "hip_flex": (-30.0, 110.0), "hip_abd": (-10.0, 45.0), "knee_flex": (0.0, 140.0),
    "ankle_flex": (-30.0, 30.0), "knee_abd": (-10.0, 10.0),
    "head_nod": (-40.0, 50.0), "head_turn": (-70.0, 70.0), "chest_twist": (-40.0, 40.0),
    "chest_bend": (-20.0, 40.0), "body_lean": (-15.0, 45.0), "body_side": (-20.0, 20.0),
}


def _rot(axis: int, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose_from_angles(angles: dict, *, yaw: float = 0.0, translation=(0.0, 0.0, 0.0),
                     rest_offsets: dict | None = None) -> Pose:
    """Build a :class:`Pose` from anatomical angles (degrees).

    Keys (``s`` = ``l`` or ``r``; missing keys are 0 = rest pose):
    ``s_shoulder_flex, s_shoulder_abd, s_elbow_flex, s_hip_flex, s_hip_abd,
    s_knee_flex, s_knee_abd, s_ankle_flex, head_nod, head_turn, chest_twist,
    chest_bend, body_lean, body_side``.  ``yaw`` turns the whole body about the
    vertical axis through the pelvis, ``translation`` moves the pelvis.
    ``rest_offsets`` (same keys, degrees) are added after the joint limits.
    """
    offsets = rest_offsets or {}

    def g(key):
        v = float(angles.get(key, 0.0))
        lim = JOINT_LIMITS.get(key[2:] if key[:2] in ("l_", "r_") else key)
        return (float(np.clip(v, *lim)) if lim else v) + float(offsets.get(key, 0.0))

    L = np.tile(np.eye(3), (N_PARTS, 1, 1))

    def put(part, R):
        L[PART_IDS[part] - 1] = R

    put("body", _rot(0, g("body_lean")) @ _rot(2, g("body_side")))
    put("chest", _rot(1, g("chest_twist")) @ _rot(0, g("chest_bend")))
    put("head", _rot(1, g("head_turn")) @ _rot(0, g("head_nod")))
    for s, sign in (("l", 1.0), ("r", -1.0)):
        put(f"{s}_upper_arm", _rot(0, -g(f"{s}_shoulder_flex")) @ _rot(2, sign * g(f"{s}_shoulder_abd")))
        put(f"{s}_lower_arm", _rot(0, -g(f"{s}_elbow_flex")))
        put(f"{s}_upper_leg", _rot(0, -g(f"{s}_hip_flex")) @ _rot(2, sign * g(f"{s}_hip_abd")))
        put(f"{s}_lower_leg", _rot(0, g(f"{s}_knee_flex")) @ _rot(2, sign * g(f"{s}_knee_abd")))
        put(f"{s}_foot", _rot(0, -g(f"{s}_ankle_flex")))
    return Pose(L, _rot(1, yaw), np.asarray(translation, np.float64))


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def motion_angles(motion: str, index: int, *, frames: int, fps: float = 10.0, seed: int = 7,
                  height: float = 1.75) -> tuple[dict, float, np.ndarray]:
    """Anatomical angles, yaw (degrees) and pelvis translation of frame ``index`` (1-based).

    Parameters
    ----------
    motion : str
        One of :data:`MOTIONS`.
    index : int
        Frame number, 1 ... ``frames``.
    frames : int
        Sequence length (``turn360`` and ``touch`` are timed over it).
    fps : float
        Frames per second (the other motions are timed in seconds).
    seed : int
        Seed of ``dance``.
    height : float
        Body height (translations scale with it).
    """
    if motion not in MOTIONS:
        raise InvalidParameterError(f"unknown motion {motion!r}; expected one of {', '.join(MOTIONS)}")
    if frames < 1 or not (1 <= index <= frames):
        raise InvalidParameterError(f"expected 1 <= index <= frames, got index {index} of {frames} frames")
    t = (index - 1) / float(fps)
    phase = (index - 1) / float(frames)
    H = height
    a: dict = {}
    yaw = 0.0
    tr = np.zeros(3)
    if motion == "arm_swing":
        w = 2 * np.pi * t / 1.6
        s = np.sin(w)
        a.update(l_shoulder_flex=55 * s, r_shoulder_flex=-55 * s,
                 l_shoulder_abd=5.0, r_shoulder_abd=5.0,
                 l_elbow_flex=15 + 35 * max(s, 0.0), r_elbow_flex=15 + 35 * max(-s, 0.0),
                 head_nod=4 * np.sin(2 * w))
    elif motion in ("walk", "run"):
        run = motion == "run"
        period = 0.8 if run else 1.1
        w = 2 * np.pi * t / period
        hip, knee0, knee1 = (35, 15, 70) if run else (24, 6, 40)
        for s, ph in (("l", 0.0), ("r", np.pi)):
            x = w + ph
            a[f"{s}_hip_flex"] = hip * np.sin(x) + (8 if run else 2)
            a[f"{s}_knee_flex"] = knee0 + knee1 * max(np.cos(x - 0.3), 0.0) ** 1.5
            a[f"{s}_ankle_flex"] = 8 * np.sin(x)
            a[f"{s}_shoulder_flex"] = -(35 if run else 20) * np.sin(x)
            a[f"{s}_shoulder_abd"] = 8.0
            a[f"{s}_elbow_flex"] = (85 if run else 15) + (15 if run else 10) * np.sin(x)
        a["body_lean"] = 10.0 if run else 2.0
        a["chest_twist"] = (8 if run else 5) * np.sin(w)
        speed = (1.2 if run else 0.7) * H / 1.75
        tr = np.array([0.0, (0.03 if run else 0.012) * H / 1.75 * np.cos(2 * w) - (0.04 if run else 0.01) * H / 1.75,
                       speed * t])
    elif motion == "turn360":
        yaw = 360.0 * phase
        a.update(head_nod=12 * np.sin(2 * np.pi * 2 * phase), l_elbow_flex=10.0, r_elbow_flex=10.0,
                 l_shoulder_abd=5.0, r_shoulder_abd=5.0)
    elif motion == "touch":
        r = float(_smoothstep(phase / 0.45))
        for s in "lr":
            a[f"{s}_shoulder_abd"] = -20.0 * r
            a[f"{s}_shoulder_flex"] = 8.0 * r
            a[f"{s}_elbow_flex"] = 4.0 * r
            a[f"{s}_hip_abd"] = 4.0 - 9.5 * r
            a[f"{s}_knee_abd"] = 5.5 * r
        a["head_nod"] = 6 * np.sin(2 * np.pi * phase)
    elif motion == "dance":
        rng = np.random.default_rng(seed)
        spec = {  # key: (centre, amplitude)
            "shoulder_flex": (25, 55), "shoulder_abd": (35, 35), "elbow_flex": (45, 40),
            "hip_flex": (12, 22), "hip_abd": (6, 8), "knee_flex": (20, 20), "ankle_flex": (0, 8),
        }
        def curve(centre, amp):
            f = rng.uniform(0.15, 0.7, 3)
            p = rng.uniform(0, 2 * np.pi, 3)
            wts = rng.dirichlet(np.ones(3))
            return centre + amp * float(np.sum(wts * np.sin(2 * np.pi * f * t + p)))
        for key, (c, amp) in spec.items():
            for s in "lr":
                a[f"{s}_{key}"] = curve(c, amp)
        a["head_nod"] = curve(0, 15)
        a["head_turn"] = curve(0, 30)
        a["chest_twist"] = curve(0, 20)
        a["chest_bend"] = curve(3, 8)
        a["body_lean"] = curve(2, 6)
        a["body_side"] = curve(0, 8)
        yaw = curve(0, 70)
        tr = np.array([curve(0, 0.08) * H / 1.75, -abs(curve(0, 0.02)) * H / 1.75, curve(0, 0.08) * H / 1.75])
    return a, yaw, tr


def motion_pose(motion: str, index: int, *, frames: int, fps: float = 10.0, seed: int = 7,
                height: float = 1.75) -> Pose:
    """The :class:`Pose` of frame ``index`` (1-based) of a named motion (see :func:`motion_angles`)."""
    a, yaw, tr = motion_angles(motion, index, frames=frames, fps=fps, seed=seed, height=height)
    return pose_from_angles(a, yaw=yaw, translation=tr)
