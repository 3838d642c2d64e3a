"""The kinematic skeleton: one type, its JSON file format and its validator.

A :class:`Skeleton` holds the 20 joints of the contract body model
(``shared/contracts/README.md``), optional per-part virtual markers and
rotations, and any unknown JSON keys (kept on write).

References
----------
.. [1] N. S. Lee, "Structural and Temporal Analysis for Time-Varying-Meshes",
   Master's thesis, University of Tokyo, 2008, section 3.2.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.io.atomic import atomic_write_text
from meshlab_filters.model.body_model import (BONE_JOINT_INDICES, BONES, JOINT_INDEX, JOINT_NAMES, MAIN_BONE,
                         N_JOINTS, PART_IDS, PART_NAMES, SUBPARTS)
from meshlab_filters.errors import InvalidSkeletonError

FORMAT = "tvm-skeleton"
VERSION = 1
#: Bones whose length stays flexible during tracking (thesis 3.2).
FLEXIBLE_BONES = (("neck", "head_top"), ("pelvis", "chest"))


@dataclass(eq=False)
class Skeleton:
    """A pose of the 20-joint body model.

    Parameters
    ----------
    joints : (20, 3) ndarray of float64
        Joint positions in :data:`~meshlab_filters.body_model.JOINT_NAMES` order,
        in the unit and frame of the mesh it describes.
    markers : dict of str to (3,) ndarray, optional
        Virtual marker per part.
    rotations : dict of str to (3, 3) ndarray, optional
        Rotation of each part relative to the first frame.
    extra : dict
        Unknown JSON keys, kept when written back.
    """

    joints: np.ndarray
    markers: dict = field(default_factory=dict)
    rotations: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.joints = validate_joint_array(self.joints)

    # -- access ---------------------------------------------------------
    def __getitem__(self, joint: str) -> np.ndarray:
        try:
            return self.joints[JOINT_INDEX[joint]]
        except KeyError:
            raise KeyError(f"unknown joint {joint!r}; expected one of {', '.join(JOINT_NAMES)}") from None

    def copy(self) -> "Skeleton":
        return Skeleton(self.joints.copy(), {k: np.array(v, float) for k, v in self.markers.items()},
                        {k: np.array(v, float) for k, v in self.rotations.items()}, json.loads(json.dumps(self.extra)))

    @property
    def joint_names(self) -> tuple[str, ...]:
        return JOINT_NAMES

    @property
    def bones(self) -> tuple[tuple[str, str, str], ...]:
        """``(part, parent_joint, child_joint)`` for the 19 bones."""
        return BONES

    @property
    def parts(self) -> tuple[str, ...]:
        return PART_NAMES

    @property
    def subparts(self) -> dict:
        return SUBPARTS

    def bone_segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(starts (19, 3), ends (19, 3), part_ids (19,))`` of all bones."""
        idx = np.array(BONE_JOINT_INDICES)
        return self.joints[idx[:, 0]], self.joints[idx[:, 1]], np.array([PART_IDS[p] for p, _, _ in BONES])

    def bone_lengths(self) -> dict[tuple[str, str], float]:
        """Length of every bone, keyed by ``(parent_joint, child_joint)``."""
        return {(a, b): float(np.linalg.norm(self[b] - self[a])) for _, a, b in BONES}

    def main_bone(self, part: str) -> tuple[np.ndarray, np.ndarray]:
        a, b = MAIN_BONE[part]
        return self[a], self[b]

    def height(self) -> float:
        """Standing-height estimate: the head-to-ankle chain length plus foot drop.

        Computed along the kinematic chain so it does not depend on the pose or
        on any "up" axis: head_top→neck→chest→pelvis→hip→knee→ankle (mean of
        both legs).
        """
        L = self.bone_lengths()
        trunk = L[("neck", "head_top")] + L[("chest", "neck")] + L[("pelvis", "chest")]
        legs = [L[(f"{s}_hip", f"{s}_knee")] + L[(f"{s}_knee", f"{s}_ankle")] for s in "lr"]
        hips = [np.linalg.norm(self[f"{s}_hip"] - self["pelvis"]) for s in "lr"]
        # the hip offset is mostly sideways; count a third of it vertically.
        return float(trunk + np.mean(legs) + np.mean(hips) / 3.0)

    def graph(self):
        """The kinematic tree as a :class:`networkx.Graph` (joints as nodes).

        Nodes carry ``position``; edges carry ``part`` and ``length``.
        """
        import networkx as nx

        g = nx.Graph()
        for name in JOINT_NAMES:
            g.add_node(name, position=self[name].copy())
        for part, a, b in BONES:
            g.add_edge(a, b, part=part, length=float(np.linalg.norm(self[b] - self[a])))
        return g

    def with_bone_lengths(self, lengths: dict, *, keep_flexible: bool = True) -> "Skeleton":
        """Return a copy whose bones have the given lengths, directions kept.

        Walks the tree from the pelvis; a child joint moves with its parent.
        Bones in :data:`FLEXIBLE_BONES` keep their current length when
        ``keep_flexible`` is true.
        """
        out = self.copy()
        g = self.graph()
        import networkx as nx

        for parent, child in nx.bfs_edges(g, "pelvis"):
            key = (parent, child) if (parent, child) in lengths else (child, parent)
            if key not in lengths or (keep_flexible and (key in FLEXIBLE_BONES)):
                length = np.linalg.norm(self[child] - self[parent])
            else:
                length = float(lengths[key])
            d = self[child] - self[parent]
            n = np.linalg.norm(d)
            d = d / n if n > 0 else d
            out.joints[JOINT_INDEX[child]] = out[parent] + d * length
        return out

    # -- edge mesh --------------------------------------------------------
    def as_edge_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(vertices (20, 3), edges (19, 2))``: joints as vertices, bones as edges."""
        return self.joints.copy(), np.array(BONE_JOINT_INDICES, dtype=np.int64)

    # -- JSON ------------------------------------------------------------
    def to_dict(self) -> dict:
        d = dict(self.extra)
        d["format"] = FORMAT
        d["version"] = VERSION
        d["joints"] = {n: [float(x) for x in self.joints[i]] for i, n in enumerate(JOINT_NAMES)}
        if self.markers:
            d["markers"] = {k: [float(x) for x in np.asarray(v).ravel()] for k, v in self.markers.items()}
        if self.rotations:
            d["rotations"] = {k: np.asarray(v, float).reshape(3, 3).tolist() for k, v in self.rotations.items()}
        return d

    @classmethod
    def from_dict(cls, data, *, source: str | None = None) -> "Skeleton":
        return parse_skeleton_dict(data, source=source)

    def __repr__(self) -> str:
        lo, hi = self.joints.min(axis=0), self.joints.max(axis=0)
        extras = []
        if self.markers:
            extras.append(f"{len(self.markers)} markers")
        if self.rotations:
            extras.append(f"{len(self.rotations)} rotations")
        ext = (", " + ", ".join(extras)) if extras else ""
        return (f"<Skeleton {N_JOINTS} joints, {len(BONES)} bones, {len(PART_NAMES)} parts, "
                f"height≈{self.height():.4g}, bbox [{lo[0]:.3g} {lo[1]:.3g} {lo[2]:.3g}]–"
                f"[{hi[0]:.3g} {hi[1]:.3g} {hi[2]:.3g}]{ext}>")


# ---------------------------------------------------------------------------
def validate_joint_array(joints, *, source: str | None = None) -> np.ndarray:
    """Return joints as ``(20, 3)`` float64, or raise :class:`InvalidSkeletonError`."""
    where = f"{source}: " if source else ""
    try:
        j = np.array(joints, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidSkeletonError(f"{where}expected joints as a (20, 3) array of numbers, got {type(joints).__name__}") from None
    if j.shape != (N_JOINTS, 3):
        raise InvalidSkeletonError(f"{where}expected joints of shape (20, 3), got {j.shape}")
    bad = ~np.isfinite(j).all(axis=1)
    if bad.any():
        raise InvalidSkeletonError(f"{where}joint '{JOINT_NAMES[int(np.flatnonzero(bad)[0])]}': expected finite [x, y, z], found NaN/Inf")
    for part, a, b in BONES:
        if np.linalg.norm(j[JOINT_INDEX[a]] - j[JOINT_INDEX[b]]) == 0.0:
            raise InvalidSkeletonError(f"{where}bone {a} → {b} ({part}) has zero length: joints '{a}' and '{b}' coincide")
    return j


def _vector3(value, *, where: str, what: str) -> np.ndarray:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
        raise InvalidSkeletonError(f"{where}{what}: expected a list [x, y, z] of 3 numbers, got {type(value).__name__} {value!r:.60}")
    if len(value) != 3:
        raise InvalidSkeletonError(f"{where}{what}: expected [x, y, z] (3 numbers), got {len(value)} values")
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise InvalidSkeletonError(f"{where}{what}: expected numbers, got {type(x).__name__} {x!r:.40}")
        if not math.isfinite(x):
            raise InvalidSkeletonError(f"{where}{what}: expected finite numbers, found {x}")
    return np.array(value, dtype=np.float64)


def parse_skeleton_dict(data, *, source: str | None = None) -> Skeleton:
    """Validate a decoded skeleton JSON object and build a :class:`Skeleton`.

    Raises
    ------
    InvalidSkeletonError
        Naming the source, the joint (or key) and what was expected.
    """
    where = f"{source}: " if source else ""
    if not isinstance(data, dict):
        raise InvalidSkeletonError(f"{where}expected a JSON object, got {type(data).__name__}")
    if data.get("format", FORMAT) != FORMAT:
        raise InvalidSkeletonError(f"{where}expected \"format\": \"{FORMAT}\", found {data.get('format')!r}")
    version = data.get("version", VERSION)
    if version != VERSION:
        raise InvalidSkeletonError(f"{where}expected \"version\": {VERSION}, found {version!r}")
    joints = data.get("joints")
    if not isinstance(joints, dict):
        raise InvalidSkeletonError(f"{where}expected \"joints\": an object of {N_JOINTS} joints, found {type(joints).__name__ if joints is not None else 'nothing'}")
    missing = [n for n in JOINT_NAMES if n not in joints]
    if missing:
        raise InvalidSkeletonError(f"{where}joint '{missing[0]}' is missing" + (f" (and {len(missing) - 1} more: {', '.join(missing[1:])})" if len(missing) > 1 else "")
                                   + f"; expected all of {', '.join(JOINT_NAMES)}")
    unknown = [n for n in joints if n not in JOINT_INDEX]
    if unknown:
        raise InvalidSkeletonError(f"{where}unknown joint '{unknown[0]}'; expected only {', '.join(JOINT_NAMES)}")
    arr = np.stack([_vector3(joints[n], where=where, what=f"joint '{n}'") for n in JOINT_NAMES])
    markers = {}
    if "markers" in data:
        if not isinstance(data["markers"], dict):
            raise InvalidSkeletonError(f"{where}expected \"markers\" to be an object part -> [x, y, z]")
        for k, v in data["markers"].items():
            if k not in PART_IDS:
                raise InvalidSkeletonError(f"{where}marker of unknown part '{k}'; expected one of {', '.join(PART_NAMES)}")
            markers[k] = _vector3(v, where=where, what=f"marker '{k}'")
    rotations = {}
    if "rotations" in data:
        if not isinstance(data["rotations"], dict):
            raise InvalidSkeletonError(f"{where}expected \"rotations\" to be an object part -> 3×3 list")
        for k, v in data["rotations"].items():
            if k not in PART_IDS:
                raise InvalidSkeletonError(f"{where}rotation of unknown part '{k}'; expected one of {', '.join(PART_NAMES)}")
            if not isinstance(v, list) or len(v) != 3:
                raise InvalidSkeletonError(f"{where}rotation '{k}': expected a 3×3 row-major list, got {v!r:.60}")
            R = np.stack([_vector3(row, where=where, what=f"rotation '{k}' row") for row in v])
            if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
                raise InvalidSkeletonError(f"{where}rotation '{k}': expected a proper rotation matrix (R Rᵀ = I, det = +1)")
            rotations[k] = R
    extra = {k: v for k, v in data.items() if k not in ("format", "version", "joints", "markers", "rotations")}
    try:
        return Skeleton(arr, markers, rotations, extra)
    except InvalidSkeletonError as exc:
        raise InvalidSkeletonError(f"{where}{exc}") from None


def read_skeleton(path) -> Skeleton:
    """Read a contract skeleton JSON file.

    Raises
    ------
    InvalidSkeletonError
        Unreadable file, bad JSON, or a skeleton that breaks the contract; the
        message names the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidSkeletonError(f"{path}: cannot read skeleton file: {exc.strerror or exc}") from None
    try:
        data = json.loads(text, parse_constant=lambda c: float(c))
    except json.JSONDecodeError as exc:
        raise InvalidSkeletonError(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None
    return parse_skeleton_dict(data, source=str(path))


def write_skeleton(path, skeleton: Skeleton) -> None:
    """Write ``skeleton`` to ``path`` as contract JSON, atomically."""
    atomic_write_text(path, json.dumps(skeleton.to_dict(), indent=1, allow_nan=False) + "\n")


def skeleton_distance(a: Skeleton, b: Skeleton) -> np.ndarray:
    """Per-joint Euclidean distance ``(20,)`` between two skeletons."""
    return np.linalg.norm(a.joints - b.joints, axis=1)


def write_skeleton_ply(path, skeleton: Skeleton) -> None:
    """Write ``skeleton`` as a PLY edge mesh (joints as vertices, bones as edges), atomically.

    Vertices are in :data:`~meshlab_filters.body_model.JOINT_NAMES` order; each
    edge ``(parent, child)`` carries its part's colour
    (:data:`~meshlab_filters.body_model.PART_COLORS`). MeshLab opens the file
    and draws the bones over the mesh.
    """
    from meshlab_filters.model.body_model import PART_COLORS

    lines = ["ply", "format ascii 1.0", "comment tvm-skeleton joints and bones",
             f"element vertex {N_JOINTS}", "property double x", "property double y", "property double z",
             f"element edge {len(BONES)}", "property int vertex1", "property int vertex2",
             "property uchar red", "property uchar green", "property uchar blue", "end_header"]
    lines += [" ".join(repr(float(x)) for x in p) for p in skeleton.joints]
    for (part, a, b), (i, k) in zip(BONES, BONE_JOINT_INDICES):
        r, g, bl = PART_COLORS[PART_IDS[part] - 1]
        lines.append(f"{i} {k} {r} {g} {bl}")
    atomic_write_text(path, "\n".join(lines) + "\n")
