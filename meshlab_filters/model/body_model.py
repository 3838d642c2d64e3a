"""The fixed body model of the data contract: 15 parts, 20 joints, 19 bones.

Everything here is plain data (tuples and dicts) so that any module, including
those run inside the MeshLab GUI process, can import it.

The tables follow ``shared/contracts/README.md`` exactly; part ids are what is
stored wherever a label is stored (0 = unassigned).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2 (kinetic model).
"""
from __future__ import annotations

UNASSIGNED = 0

#: Part names in id order: ``PART_NAMES[i - 1]`` has id ``i``.
PART_NAMES: tuple[str, ...] = (
    "head", "chest", "body",
    "l_upper_arm", "l_lower_arm", "l_hand",
    "r_upper_arm", "r_lower_arm", "r_hand",
    "l_upper_leg", "l_lower_leg", "l_foot",
    "r_upper_leg", "r_lower_leg", "r_foot",
)
PART_IDS: dict[str, int] = {name: i + 1 for i, name in enumerate(PART_NAMES)}
N_PARTS = len(PART_NAMES)

#: The 20 joints, in the order used for ``(20, 3)`` joint arrays.
JOINT_NAMES: tuple[str, ...] = (
    "head_top", "neck", "chest", "pelvis",
    "l_shoulder", "l_elbow", "l_wrist", "l_hand_tip",
    "r_shoulder", "r_elbow", "r_wrist", "r_hand_tip",
    "l_hip", "l_knee", "l_ankle", "l_toe",
    "r_hip", "r_knee", "r_ankle", "r_toe",
)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}
N_JOINTS = len(JOINT_NAMES)

#: Bones as ``(part, parent_joint, child_joint)``; the first bone listed for a
#: part is its *main* bone (the one a part's rotation is measured about).
BONES: tuple[tuple[str, str, str], ...] = (
    ("head", "neck", "head_top"),
    ("chest", "chest", "neck"),
    ("chest", "neck", "l_shoulder"),
    ("chest", "neck", "r_shoulder"),
    ("body", "pelvis", "chest"),
    ("body", "pelvis", "l_hip"),
    ("body", "pelvis", "r_hip"),
    ("l_upper_arm", "l_shoulder", "l_elbow"),
    ("l_lower_arm", "l_elbow", "l_wrist"),
    ("l_hand", "l_wrist", "l_hand_tip"),
    ("r_upper_arm", "r_shoulder", "r_elbow"),
    ("r_lower_arm", "r_elbow", "r_wrist"),
    ("r_hand", "r_wrist", "r_hand_tip"),
    ("l_upper_leg", "l_hip", "l_knee"),
    ("l_lower_leg", "l_knee", "l_ankle"),
    ("l_foot", "l_ankle", "l_toe"),
    ("r_upper_leg", "r_hip", "r_knee"),
    ("r_lower_leg", "r_knee", "r_ankle"),
    ("r_foot", "r_ankle", "r_toe"),
)
#: Bones as ``(n_bones, 2)`` joint-index pairs, parallel to :data:`BONES`.
BONE_JOINT_INDICES: tuple[tuple[int, int], ...] = tuple(
    (JOINT_INDEX[a], JOINT_INDEX[b]) for _, a, b in BONES)
#: Part id of every bone, parallel to :data:`BONES`.
BONE_PART_IDS: tuple[int, ...] = tuple(PART_IDS[p] for p, _, _ in BONES)

#: The main bone of each part, ``part -> (parent_joint, child_joint)``.
MAIN_BONE: dict[str, tuple[str, str]] = {}
for _part, _a, _b in BONES:
    MAIN_BONE.setdefault(_part, (_a, _b))
del _part, _a, _b

#: Parent part of every part in the kinematic tree (``body`` is the root; the
#: chain of :mod:`meshlab_filters.synthetic.pose_and_skin` and of
#: :mod:`meshlab_filters.registration.kinematic_rotations`).
PART_PARENT: dict[str, str | None] = {
    "body": None, "chest": "body", "head": "chest",
    "l_upper_arm": "chest", "l_lower_arm": "l_upper_arm", "l_hand": "l_lower_arm",
    "r_upper_arm": "chest", "r_lower_arm": "r_upper_arm", "r_hand": "r_lower_arm",
    "l_upper_leg": "body", "l_lower_leg": "l_upper_leg", "l_foot": "l_lower_leg",
    "r_upper_leg": "body", "r_lower_leg": "r_upper_leg", "r_foot": "r_lower_leg",
}
#: Parts in an order where every parent comes before its children.
PART_ORDER: tuple[str, ...] = (
    "body", "chest", "head", "l_upper_arm", "l_lower_arm", "l_hand", "r_upper_arm", "r_lower_arm",
    "r_hand", "l_upper_leg", "l_lower_leg", "l_foot", "r_upper_leg", "r_lower_leg", "r_foot")

#: First level of the segmentation hierarchy.
SUBPARTS: dict[str, tuple[str, ...]] = {
    "head": ("head",),
    "torso": ("chest", "body"),
    "l_arm": ("l_upper_arm", "l_lower_arm", "l_hand"),
    "r_arm": ("r_upper_arm", "r_lower_arm", "r_hand"),
    "l_leg": ("l_upper_leg", "l_lower_leg", "l_foot"),
    "r_leg": ("r_upper_leg", "r_lower_leg", "r_foot"),
}
SUBPART_OF: dict[str, str] = {p: s for s, parts in SUBPARTS.items() for p in parts}

#: Parts joined in the kinematic tree (they share a joint).
ADJACENT_PARTS: frozenset[frozenset[str]] = frozenset(
    frozenset((p, q))
    for p, a1, b1 in BONES for q, a2, b2 in BONES
    if p != q and ({a1, b1} & {a2, b2}))

#: One distinct display colour per part (RGB, 0-255), index ``id - 1``.
#: Chosen so that every two parts differ by a CIEDE2000 colour difference of at
#: least 24 (the previous palette had pairs at 14-15: body/r_hand,
#: l_upper_leg/l_foot), every part and the unassigned grey or the white page by
#: at least 20, and parts that share a joint by at least 54. Selected by a
#: max-min search over the sRGB grid of step 17 (lightness 35-88, chroma > 30),
#: then assigned to parts to keep neighbours and left/right pairs far apart.
PART_COLORS: tuple[tuple[int, int, int], ...] = (
    (153, 51, 17), (204, 221, 0), (255, 102, 136),
    (0, 102, 221), (255, 204, 153), (221, 51, 255),
    (255, 204, 255), (136, 102, 0), (153, 187, 255),
    (0, 187, 119), (170, 0, 85), (0, 136, 153),
    (0, 102, 51), (255, 102, 34), (0, 238, 255),
)
UNASSIGNED_COLOR = (128, 128, 128)


def part_color_table():
    """Return a ``(16, 3)`` uint8 table of colours indexed by part id (0 = grey)."""
    import numpy as np

    return np.array((UNASSIGNED_COLOR,) + PART_COLORS, dtype=np.uint8)


def parts_adjacent(part_a: str, part_b: str) -> bool:
    """Return True when two parts share a joint in the kinematic tree."""
    return frozenset((part_a, part_b)) in ADJACENT_PARTS
