"""A small reader of BVH motion-capture files (hierarchy, offsets, channels, motion) with forward kinematics.

BVH [1]_ is a text format: a ``HIERARCHY`` section (a tree of ``ROOT`` /
``JOINT`` blocks, each with an ``OFFSET`` from its parent and a ``CHANNELS``
list, and ``End Site`` blocks that end a chain), then a ``MOTION`` section
(``Frames:``, ``Frame Time:`` and one line of channel values per frame).

This reader is ours (plain numpy, about 200 lines) rather than a library's:
it has to check every error a user can make with one sentence (the PyPI
``bvh`` package accepts a data line with missing values or NaN silently, an
``IndexError`` coming only when the missing channel is read, and answers a
file that is no BVH with "number of frames not found"), it needs vectorised forward kinematics over
thousands of frames, and it must handle any rotation order per joint,
position channels on any joint and several End Sites.  The ``bvh`` package
is used in the tests as the independent parser to check this one.

Conventions
-----------
* A joint's local rotation is the product of its rotation channels in the
  order they are listed: ``Zrotation Xrotation Yrotation`` means
  ``R = Rz @ Rx @ Ry`` (degrees), the reading of every common BVH tool.
* Position channels, where present, give the joint's translation from its
  parent (the root's: its position in the file's world frame) and replace
  its ``OFFSET`` in animated frames (Blender's reading); the ``OFFSET`` alone
  defines the rest pose.
* World rotation of a joint ``W = W_parent @ R``; its position
  ``X = X_parent + W_parent @ translation``; an End Site is at
  ``X + W @ offset``.

References
----------
.. [1] M. Meredith and S. Maddock, "Motion capture file formats explained",
   University of Sheffield, 2001.
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.errors import InvalidMotionError

log = logging.getLogger(__name__)

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(eq=False)
class BvhJoint:
    """One joint of a BVH hierarchy.

    Attributes
    ----------
    name : str
    parent : int
        Index of the parent joint, -1 for the root.
    offset : (3,) ndarray of float64
        Rest translation from the parent (file units).
    channels : tuple of str
        Channel names in file order (``Xposition`` ... ``Zrotation``).
    first_channel : int
        Column of the joint's first channel in the motion data.
    end_sites : list of (3,) ndarray of float64
        Offsets of the End Sites under this joint (usually none or one).
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple
    first_channel: int
    end_sites: list = field(default_factory=list)


@dataclass(eq=False)
class BvhClip:
    """A parsed BVH file.

    Attributes
    ----------
    joints : list of BvhJoint
        In file order (every parent before its children).
    motion : (n_frames, n_channels) ndarray of float64
        Channel values, one row per frame.
    frame_time : float
        Seconds per frame.
    source : str
        File name (for messages).
    sha256 : str
        SHA-256 of the file's bytes ("" when parsed from a string).
    """

    joints: list
    motion: np.ndarray
    frame_time: float
    source: str = "<string>"
    sha256: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def names(self) -> list:
        return [j.name for j in self.joints]

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (exact, then case-insensitive)."""
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        low = name.lower()
        for i, j in enumerate(self.joints):
            if j.name.lower() == low:
                return i
        raise KeyError(name)

    def children(self, i: int) -> list:
        return [k for k, j in enumerate(self.joints) if j.parent == i]

    def descendants(self, i: int) -> list:
        out, todo = [], self.children(i)
        while todo:
            k = todo.pop()
            out.append(k)
            todo += self.children(k)
        return out

    def local_transforms(self, frames=None, *, held=()) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations ``(f, J, 3, 3)`` and translations ``(f, J, 3)`` of ``frames`` (all by default).

        Joints listed in ``held`` (indices) keep their rest pose (identity rotation, OFFSET).
        """
        data = self.motion if frames is None else self.motion[np.asarray(frames, np.int64)]
        n = len(data)
        R = np.tile(np.eye(3), (n, len(self.joints), 1, 1))
        T = np.tile(np.stack([j.offset for j in self.joints]), (n, 1, 1))
        held = set(held)
        for k, j in enumerate(self.joints):
            if k in held:
                continue
            pos = {}
            Rk = None
            for c, name in enumerate(j.channels):
                v = data[:, j.first_channel + c]
                axis = "XYZ".index(name[0])
                if name.endswith("position"):
                    pos[axis] = v
                    continue
                E = _axis_rotation(axis, np.radians(v))
                Rk = E if Rk is None else Rk @ E
            if Rk is not None:
                R[:, k] = Rk
            for axis, v in pos.items():
                T[:, k, axis] = v
        return R, T

    def forward_kinematics(self, local_rotations, local_translations) -> tuple[np.ndarray, np.ndarray]:
        """World rotations ``(f, J, 3, 3)`` and positions ``(f, J, 3)`` from local transforms."""
        L, T = np.asarray(local_rotations), np.asarray(local_translations)
        W = np.empty_like(L)
        X = np.empty_like(T)
        for k, j in enumerate(self.joints):
            if j.parent < 0:
                W[:, k] = L[:, k]
                X[:, k] = T[:, k]
            else:
                p = j.parent
                W[:, k] = W[:, p] @ L[:, k]
                X[:, k] = X[:, p] + np.einsum("fab,fb->fa", W[:, p], T[:, k])
        return W, X

    def rest_positions(self) -> np.ndarray:
        """``(J, 3)`` joint positions of the rest pose (OFFSETs only, every rotation zero)."""
        X = np.zeros((len(self.joints), 3))
        for k, j in enumerate(self.joints):
            X[k] = j.offset if j.parent < 0 else X[j.parent] + j.offset
        return X

    def __repr__(self) -> str:
        return (f"<BvhClip {self.source}: {len(self.joints)} joints, {self.n_frames} frames at "
                f"{1.0 / self.frame_time:.4g} fps>")


def _axis_rotation(axis: int, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    if axis == 0:
        M = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == 1:
        M = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        M = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.moveaxis(np.array(M, dtype=np.float64), (0, 1), (-2, -1))


def _number(tok: str, where: str) -> float:
    try:
        return float(tok)
    except ValueError:
        raise InvalidMotionError(f"{where}: expected a number, found {tok!r}") from None


def parse_bvh(text: str, *, source: str = "<string>", sha256: str = "") -> BvhClip:
    """Parse BVH ``text``; raise :class:`~meshlab_filters.errors.InvalidMotionError` on any defect.

    Parameters
    ----------
    text : str
    source : str
        Name used in messages.
    sha256 : str
        Recorded on the clip.

    Returns
    -------
    BvhClip
    """
    body = text.lstrip("\ufeff")
    head, sep, motion_text = _split_motion(body, source)
    toks = head.split()
    if not toks or toks[0] != "HIERARCHY":
        found = toks[0][:40] if toks else "an empty file"
        raise InvalidMotionError(f"{source}: expected a BVH file starting with HIERARCHY, found {found!r}")
    if not sep:
        raise InvalidMotionError(f"{source}: expected a MOTION section after the HIERARCHY, found none")
    joints: list[BvhJoint] = []
    stack: list[int] = []        # open blocks: joint index, or -2 for an End Site
    pending: str | None = None   # "joint" or "end" whose "{" is expected next
    ncols = 0
    i = 1
    n = len(toks)
    where = f"{source} (HIERARCHY)"
    while i < n:
        t = toks[i]
        if pending is not None and t != "{":
            what = f"joint {joints[-1].name!r}" if pending == "joint" else "End Site"
            raise InvalidMotionError(f"{where}: expected '{{' after {what}, found {t!r}")
        if t in ("ROOT", "JOINT"):
            if i + 1 >= n:
                raise InvalidMotionError(f"{where}: expected a joint name after {t}, found the end of the section")
            if (t == "ROOT") != (not stack) or (t == "ROOT" and joints):
                raise InvalidMotionError(f"{where}: expected one ROOT enclosing every JOINT, found {t} "
                                         f"{toks[i + 1]!r} {'inside a joint' if stack else 'at the top level'}")
            if stack and stack[-1] == -2:
                raise InvalidMotionError(f"{where}: expected no joint inside an End Site, found JOINT {toks[i + 1]!r}")
            name = toks[i + 1]
            if any(j.name == name for j in joints):
                raise InvalidMotionError(f"{where}: expected unique joint names, found {name!r} twice")
            joints.append(BvhJoint(name, stack[-1] if stack else -1, np.zeros(3), (), ncols))
            pending = "joint"
            i += 2
        elif t == "End":
            if i + 1 >= n or toks[i + 1] != "Site" or not stack or stack[-1] < 0:
                raise InvalidMotionError(f"{where}: expected 'End Site' inside a joint")
            pending = "end"
            i += 2
        elif t == "{":
            if pending is None:
                raise InvalidMotionError(f"{where}: expected '{{' only after ROOT, JOINT or End Site")
            if pending == "joint":
                stack.append(len(joints) - 1)
            else:
                joints[stack[-1]].end_sites.append(np.zeros(3))
                stack.append(-2)
            pending = None
            i += 1
        elif t == "}":
            if not stack:
                raise InvalidMotionError(f"{where}: expected balanced braces, found an extra '}}'")
            stack.pop()
            i += 1
        elif t == "OFFSET":
            if not stack:
                raise InvalidMotionError(f"{where}: expected OFFSET inside a joint or End Site")
            vals = np.array([_number(x, f"{where}, OFFSET") for x in toks[i + 1:i + 4]])
            if len(vals) != 3 or not np.isfinite(vals).all():
                raise InvalidMotionError(f"{where}: expected OFFSET with 3 finite numbers, found {toks[i + 1:i + 4]}")
            if stack[-1] == -2:
                joints[_open_joint(stack)].end_sites[-1] = vals
            else:
                joints[stack[-1]].offset = vals
            i += 4
        elif t == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise InvalidMotionError(f"{where}: expected CHANNELS inside a joint")
            j = joints[stack[-1]]
            try:
                k = int(toks[i + 1])
            except (IndexError, ValueError):
                raise InvalidMotionError(f"{where}: expected a channel count after CHANNELS of {j.name!r}") from None
            names = tuple(toks[i + 2:i + 2 + k])
            bad = [c for c in names if c not in _CHANNELS]
            if len(names) != k or bad or len(set(names)) != k:
                raise InvalidMotionError(f"{where}: expected {k} distinct channels of {', '.join(_CHANNELS)} for "
                                         f"joint {j.name!r}, found {list(names)}")
            j.channels, j.first_channel = names, ncols
            ncols += k
            i += 2 + k
        else:
            raise InvalidMotionError(f"{where}: expected ROOT, JOINT, End Site, OFFSET, CHANNELS or a brace, "
                                     f"found {t!r}")
    if stack or pending:
        raise InvalidMotionError(f"{where}: expected balanced braces, found {len(stack)} block(s) left open")
    if not joints:
        raise InvalidMotionError(f"{where}: expected a ROOT joint, found none")
    motion, frame_time = _parse_motion(motion_text, ncols, source)
    return BvhClip(joints, motion, frame_time, source, sha256)


def _open_joint(stack) -> int:
    return next(k for k in reversed(stack) if k >= 0)


def _split_motion(text: str, source: str):
    import re

    m = re.search(r"(?m)^\s*MOTION\s*$", text)
    if m is None:
        return text, "", ""
    return text[:m.start()], "MOTION", text[m.end():]


def _parse_motion(text: str, ncols: int, source: str) -> tuple[np.ndarray, float]:
    lines = [ln for ln in text.splitlines() if ln.strip()]
    where = f"{source} (MOTION)"
    if len(lines) < 2 or not lines[0].split()[:1] == ["Frames:"]:
        raise InvalidMotionError(f"{where}: expected 'Frames: N' after MOTION, found "
                                 f"{lines[0].strip()[:40]!r}" if lines else f"{where}: expected 'Frames: N', found nothing")
    try:
        nframes = int(lines[0].split()[1])
    except (IndexError, ValueError):
        raise InvalidMotionError(f"{where}: expected 'Frames: N' with a whole number N, found {lines[0].strip()!r}") from None
    ft = lines[1].replace(":", " : ", 1).split()
    if ft[:3] != ["Frame", "Time", ":"] or len(ft) != 4:
        raise InvalidMotionError(f"{where}: expected 'Frame Time: SECONDS' on the line after Frames, found {lines[1].strip()!r}")
    frame_time = _number(ft[3], f"{where}, Frame Time")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InvalidMotionError(f"{where}: expected a positive Frame Time, found {ft[3]}")
    rows = lines[2:]
    if nframes <= 0 or not rows:
        raise InvalidMotionError(f"{where}: expected at least one frame of motion, found Frames: {nframes} "
                                 f"and {len(rows)} data line(s)")
    if len(rows) != nframes:
        raise InvalidMotionError(f"{where}: expected {nframes} data lines (Frames: {nframes}), found {len(rows)}")
    counts = np.fromiter((len(r.split()) for r in rows), np.int64, len(rows))
    bad = np.flatnonzero(counts != ncols)
    if len(bad):
        k = int(bad[0])
        raise InvalidMotionError(f"{where}: expected {ncols} values per frame (the channels the hierarchy declares), "
                                 f"found {counts[k]} on frame {k} (and {len(bad) - 1} other frame(s))")
    try:
        data = np.array(" ".join(rows).split(), dtype=np.float64).reshape(nframes, ncols)
    except ValueError:
        for k, r in enumerate(rows):
            for tok in r.split():
                _number(tok, f"{where}, frame {k}")
        raise
    if not np.isfinite(data).all():
        f, c = (int(x[0]) for x in np.nonzero(~np.isfinite(data)))
        raise InvalidMotionError(f"{where}: expected finite channel values, found {data[f, c]} in frame {f}, column {c}")
    return data, frame_time


def read_bvh(path) -> BvhClip:
    """Read and check a BVH file (see :func:`parse_bvh`); the clip records the file's SHA-256."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InvalidMotionError(f"{p}: expected a readable BVH file, found {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = raw.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes any bytes
            raise InvalidMotionError(f"{p}: expected a text BVH file, found binary data") from None
    if "\x00" in text[:4096]:
        raise InvalidMotionError(f"{p}: expected a text BVH file starting with HIERARCHY, found binary data")
    clip = parse_bvh(text, source=str(p), sha256=hashlib.sha256(raw).hexdigest())
    log.debug("read %r", clip)
    return clip


#: Short trimmed CMU clips shipped with the package (origin and terms: ``synthetic/data/README.md``).
SHIPPED_CLIPS: dict[str, str] = {"walk": "cmu_07_06_walk.bvh", "wash": "cmu_02_10_wash.bvh"}


def shipped_clip(name: str = "walk") -> Path:
    """Path of a BVH clip shipped with the package: ``walk`` (CMU 07_06, 2.5 s) or ``wash`` (CMU 02_10, 3 s)."""
    from importlib.resources import files

    if name not in SHIPPED_CLIPS:
        raise InvalidMotionError(f"expected a shipped clip name ({', '.join(SHIPPED_CLIPS)}), found {name!r}")
    return Path(str(files("meshlab_filters.synthetic").joinpath("data", SHIPPED_CLIPS[name])))
