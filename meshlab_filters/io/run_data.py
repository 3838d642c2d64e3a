"""A run's output folder as arrays: one line to take results into Open3D, trimesh or numpy.

``load_run(OUT)`` reads the folder a ``track`` (and ``register``) run wrote
(layout in ``shared/contracts/README.md``) and returns a :class:`Run`: the
frames in natural order, each a :class:`Frame` with its skeleton, status and
area row, and, read from disk only when first asked for, its segmented
working mesh and its labels::

    import meshlab_filters
    run = meshlab_filters.load_run("demo_out/run")
    run.joints.shape                 # (n_frames, 20, 3), NaN where a frame has no skeleton
    f = run[0]                       # or run["frame_0001"]
    f.vertices, f.faces, f.colors    # working mesh (meshes/<stem>.ply) and its part colours
    f.labels                         # part id per vertex of the INPUT file (labels/<stem>.npy)

    import open3d as o3d
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(f.vertices), o3d.utility.Vector3iVector(f.faces))
    import trimesh
    m = trimesh.Trimesh(f.vertices, f.faces, vertex_colors=f.colors, process=False)

Two vertex sets, on purpose: ``vertices``/``faces``/``mesh_labels``/``colors``
are those of the working mesh (after cleanup or decimation, what tracking
saw); ``labels`` follows the contract, one part id per vertex of the input
file in its order (see :mod:`meshlab_filters.export_labelled` to write the
input meshes back with them).

This module reads plain files (JSON, CSV, ``.npy``); pymeshlab is imported
only when a mesh is first asked for.
"""
from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshlab_filters.model.body_model import JOINT_NAMES, N_PARTS, PART_NAMES, part_color_table
from meshlab_filters.errors import MeshlabFiltersError
from meshlab_filters.io.run_folder import RunLayout, natural_key
from meshlab_filters.model.skeleton import Skeleton, read_skeleton

log = logging.getLogger(__name__)

__all__ = ["Frame", "Run", "RunData", "RunFolderError", "load_run"]

#: Stage of ``report.json`` whose per-frame status is a frame's :attr:`Frame.status`, in order of preference.
STATUS_STAGES = ("track", "run-preset")


class RunFolderError(MeshlabFiltersError, ValueError):
    """A folder is not (or no longer) the output folder of a run."""


@dataclass(eq=False, repr=False)
class Frame:
    """One frame of a run.

    Attributes
    ----------
    run : Run
        The run it belongs to.
    index : int
        0-based position in the run (natural order of file name).
    stem : str
        File name of the frame without extension.
    skeleton : Skeleton or None
        ``skeletons/<stem>.json``; None when the frame has none (e.g. it failed).
    area : dict or None
        The frame's row of ``areas.csv``: ``total_area`` and the area ratio of each part.
    status : str or None
        The frame's status in ``report.json`` (``"done"``, ``"failed"``), from the
        ``track`` stage (else ``run-preset``); None when no stage recorded the frame.
    entry : dict
        The frame's record in that stage of ``report.json`` (input file, timings,
        ``converged``, ``error``, ...), empty when there is none.
    """

    run: "Run"
    index: int
    stem: str
    skeleton: Skeleton | None = None
    area: dict | None = None
    status: str | None = None
    entry: dict = field(default_factory=dict)
    _mesh: object = field(default=None, init=False)
    _labels: np.ndarray | None = field(default=None, init=False)

    # -- files -------------------------------------------------------------
    @property
    def mesh_path(self) -> Path:
        """``meshes/<stem>.ply``: the segmented working mesh."""
        return self.run.layout.mesh_path(self.stem)

    @property
    def labels_path(self) -> Path:
        """``labels/<stem>.npy``: part id per input vertex."""
        return self.run.layout.labels_path(self.stem)

    @property
    def input_path(self) -> Path | None:
        """The input mesh file, when ``report.json`` names it and its folder (it may have moved since)."""
        name = self.entry.get("file")
        if name and self.run.input_dir is not None:
            return self.run.input_dir / name
        return None

    # -- skeleton ----------------------------------------------------------
    @property
    def joints(self) -> np.ndarray:
        """``(20, 3)`` joints (order of ``body_model.JOINT_NAMES``); NaN without a skeleton."""
        if self.skeleton is None:
            return np.full((len(JOINT_NAMES), 3), np.nan)
        return self.skeleton.joints.copy()

    @property
    def rotations(self) -> np.ndarray:
        """``(15, 3, 3)`` rotation of each part (row ``id - 1``) relative to frame 1, from ``register``.

        NaN for a part whose rotation was not measured (or before ``register`` ran).
        """
        out = np.full((N_PARTS, 3, 3), np.nan)
        if self.skeleton is not None:
            for i, part in enumerate(PART_NAMES):
                R = self.skeleton.rotations.get(part)
                if R is not None:
                    out[i] = np.asarray(R, float)
        return out

    @property
    def converged(self) -> bool | None:
        """Whether tracking converged on this frame (None when not recorded)."""
        c = self.entry.get("converged")
        return None if c is None else bool(c)

    @property
    def error(self) -> str | None:
        """Why the frame failed, as recorded (None when it did not)."""
        return self.entry.get("error")

    # -- mesh (read on first access) ---------------------------------------
    @property
    def mesh(self):
        """The working mesh as :class:`~meshlab_filters.mesh_data.MeshData` (read once, then kept).

        Raises
        ------
        RunFolderError
            The frame has no ``meshes/<stem>.ply``.
        """
        if self._mesh is None:
            if not self.mesh_path.is_file():
                raise RunFolderError(f"{self.mesh_path}: no such file; expected the segmented mesh of frame "
                                     f"{self.stem} (did the frame fail?)")
            from meshlab_filters.meshlab import adapter  # pymeshlab, on first use only

            self._mesh = adapter.load_mesh(self.mesh_path)
        return self._mesh

    @property
    def vertices(self) -> np.ndarray:
        """``(n, 3)`` float64 vertices of the working mesh."""
        return self.mesh.vertices

    @property
    def faces(self) -> np.ndarray:
        """``(m, 3)`` int64 triangles of the working mesh."""
        return self.mesh.faces

    @property
    def mesh_labels(self) -> np.ndarray:
        """``(n,)`` part id per working-mesh vertex (its vertex quality)."""
        q = self.mesh.vertex_quality
        if q is None:
            raise RunFolderError(f"{self.mesh_path}: expected vertex quality = part id, found no quality")
        return np.rint(q).astype(np.int64)

    @property
    def colors(self) -> np.ndarray:
        """``(n, 3)`` uint8 part colour per working-mesh vertex (grey = unassigned)."""
        return part_color_table()[np.clip(self.mesh_labels, 0, N_PARTS)]

    @property
    def labels(self) -> np.ndarray:
        """``(n_input,)`` part id per vertex of the input file, in its vertex order (read once).

        Raises
        ------
        RunFolderError
            The frame has no ``labels/<stem>.npy``.
        """
        if self._labels is None:
            if not self.labels_path.is_file():
                raise RunFolderError(f"{self.labels_path}: no such file; expected the labels of frame {self.stem} "
                                     "(did the frame fail?)")
            self._labels = np.load(self.labels_path, allow_pickle=False)
        return self._labels

    def unload(self) -> None:
        """Forget the mesh and labels read so far (they are read again when asked for)."""
        self._mesh = None
        self._labels = None

    def __repr__(self) -> str:
        bits = [f"status {self.status}" if self.status else "no status recorded"]
        if self.skeleton is not None:
            bits.append(f"skeleton ({len(self.skeleton.rotations)} part rotations)")
        else:
            bits.append("no skeleton")
        bits.append("mesh " + ("loaded" if self._mesh is not None else ("on disk" if self.mesh_path.is_file() else "missing")))
        return f"<Frame {self.index + 1}/{len(self.run)} {self.stem}: {', '.join(bits)}>"


@dataclass(eq=False, repr=False)
class Run:
    """What a run's output folder holds, frame by frame (natural order of file name).

    Index it by position or stem (``run[0]``, ``run["frame_0001"]``), iterate
    over its :class:`Frame` objects, or take whole-run arrays (:attr:`joints`,
    :attr:`rotations`, :attr:`area_ratios`).

    Attributes
    ----------
    path : Path
        The output folder.
    stems : list of str
        Every frame the folder knows of (skeleton, ``areas.csv`` row or
        ``report.json`` record), in natural order.
    skeletons : dict of str to Skeleton
    areas : dict of str to dict
        ``areas.csv``: stem -> ``{"total_area": a, part: ratio, ...}``.
    timings : dict
        stage -> {stem: seconds}, from ``report.json``.
    failed : dict
        stage -> {stem: error}, from ``report.json``.
    parameters : dict
        stage -> parameters, from ``report.json``.
    report : dict
        ``report.json`` as read (empty when there is none).
    """

    path: Path
    stems: list
    skeletons: dict = field(default_factory=dict)
    areas: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    failed: dict = field(default_factory=dict)
    parameters: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)
    _frames: list | None = field(default=None, init=False)

    @property
    def layout(self) -> RunLayout:
        """Where the folder's files are (:class:`~meshlab_filters.io.run_folder.RunLayout`)."""
        return RunLayout(self.path)

    # -- frames --------------------------------------------------------------
    @property
    def frames(self) -> list:
        """The :class:`Frame` of every stem, in order."""
        if self._frames is None:
            stage = self._status_stage()
            entries = self.report.get("stages", {}).get(stage, {}).get("frames", {}) if stage else {}
            self._frames = [Frame(self, i, s, self.skeletons.get(s), self.areas.get(s),
                                  entries.get(s, {}).get("status"), dict(entries.get(s, {})))
                            for i, s in enumerate(self.stems)]
        return self._frames

    def _status_stage(self) -> str | None:
        stages = self.report.get("stages", {})
        return next((s for s in STATUS_STAGES if s in stages), None)

    def __len__(self) -> int:
        return len(self.stems)

    def __iter__(self):
        return iter(self.frames)

    def __getitem__(self, key) -> Frame:
        if isinstance(key, str):
            try:
                return self.frames[self.stems.index(key)]
            except ValueError:
                raise KeyError(f"no frame {key!r} in {self.path} (frames: {', '.join(self.stems[:3])}"
                               f"{', ...' if len(self.stems) > 3 else ''})") from None
        return self.frames[key]

    def stems_with_skeletons(self, *, left_out: str | None = None) -> list:
        """The stems that have a skeleton, in order; with ``left_out`` (``"left out of the BVH"``), the
        frames without one, when others have one, are said in a warning ("3 frames have no skeleton and
        are <left_out>: ...")."""
        stems = [s for s in self.stems if s in self.skeletons]
        missing = [s for s in self.stems if s not in self.skeletons]
        if missing and stems and left_out:
            log.warning("%d frames have no skeleton and are %s: %s", len(missing), left_out,
                        ", ".join(missing[:5]) + (", ..." if len(missing) > 5 else ""))
        return stems

    @property
    def input_dir(self) -> Path | None:
        """The folder of input frames ``report.json`` names (track or run-preset stage), if any."""
        stage = self._status_stage()
        inp = self.report.get("stages", {}).get(stage, {}).get("input") if stage else None
        return Path(inp) if inp else None

    @property
    def status(self) -> dict:
        """stem -> status (``"done"``, ``"failed"`` or None when not recorded)."""
        return {f.stem: f.status for f in self.frames}

    # -- whole-run arrays ----------------------------------------------------
    @property
    def joints(self) -> np.ndarray:
        """``(n_frames, 20, 3)`` joints; NaN for a frame without skeleton."""
        return np.stack([f.joints for f in self.frames]) if self.stems else np.zeros((0, len(JOINT_NAMES), 3))

    @property
    def rotations(self) -> np.ndarray:
        """``(n_frames, 15, 3, 3)`` part rotations relative to frame 1; NaN where not measured."""
        return np.stack([f.rotations for f in self.frames]) if self.stems else np.zeros((0, N_PARTS, 3, 3))

    @property
    def total_area(self) -> np.ndarray:
        """``(n_frames,)`` surface area of each frame (``areas.csv``); NaN where missing."""
        return np.array([self.areas[s].get("total_area", np.nan) if s in self.areas else np.nan for s in self.stems])

    @property
    def area_ratios(self) -> np.ndarray:
        """``(n_frames, 15)`` share of the surface area of each part (column ``id - 1``); NaN where missing."""
        return np.array([[self.areas[s].get(p, np.nan) if s in self.areas else np.nan for p in PART_NAMES]
                         for s in self.stems]).reshape(len(self.stems), N_PARTS)

    def __repr__(self) -> str:
        st = self.status
        counts = {}
        for v in st.values():
            counts[v or "unrecorded"] = counts.get(v or "unrecorded", 0) + 1
        status = ", ".join(f"{n} {k}" for k, n in sorted(counts.items())) or "none"
        not_converged = sum(f.converged is False for f in self.frames)
        if not_converged:
            status += f"; tracking did not converge on {not_converged}"
        n_rot = sum(len(sk.rotations) for sk in self.skeletons.values())
        stages = sorted(self.report.get("stages", {})) or sorted(self.timings)
        return (f"<Run {self.path}: {len(self.stems)} frames ({status}), {len(self.skeletons)} skeletons, "
                f"{n_rot} of {N_PARTS * len(self.stems)} part rotations, {len(self.areas)} area rows, "
                f"stages {', '.join(stages) or 'none recorded'}>")


#: The name :mod:`meshlab_filters.write_report` used (same class).
RunData = Run


def load_run(out_dir) -> Run:
    """Read a run's output folder (skeletons, ``areas.csv``, ``report.json``; meshes and labels on access).

    Parameters
    ----------
    out_dir : path
        The output folder of a ``track`` run (and possibly ``register``).

    Returns
    -------
    Run

    Raises
    ------
    RunFolderError
        The folder does not exist, or holds neither skeletons nor ``areas.csv``.
    """
    out = Path(out_dir).absolute()
    if not out.is_dir():
        raise RunFolderError(f"{out_dir}: no such folder; expected the output folder of a 'track' run")
    layout = RunLayout(out)
    skel_files = [layout.skeleton_path(s) for s in layout.skeleton_stems()]
    areas = {}
    if layout.areas_csv.is_file():
        try:
            with open(layout.areas_csv, newline="", encoding="utf-8") as fh:
                for row in csv.DictReader(fh):
                    areas[row["frame"]] = {k: float(v) for k, v in row.items() if k != "frame"}
        except (KeyError, ValueError, TypeError) as exc:
            raise RunFolderError(f"{layout.areas_csv}: expected a 'frame' column and numbers, found a row that "
                                 f"does not fit ({exc})") from None
    if not skel_files and not areas:
        raise RunFolderError(f"{out_dir}: no skeletons/*.json and no areas.csv: is this the output folder of a "
                             "'track' run?")
    skeletons = {}
    for p in skel_files:
        try:
            skeletons[p.stem] = read_skeleton(p)
        except MeshlabFiltersError as exc:
            log.warning("skipping %s", exc)
    report = {}
    rep = layout.report_json
    if rep.is_file():
        try:
            report = json.loads(rep.read_text(encoding="utf-8"))
            if not isinstance(report, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            log.warning("%s unreadable: %s", rep, exc)
            report = {}
    stems = {p.stem for p in skel_files} | set(areas)
    run = Run(out, [], skeletons, areas, report=report)
    for stage, st in report.get("stages", {}).items():
        if not isinstance(st, dict):
            continue
        frames = st.get("frames", {}) if isinstance(st.get("frames"), dict) else {}
        run.timings[stage] = {s: e.get("seconds") for s, e in frames.items() if e.get("seconds") is not None}
        run.failed[stage] = {s: e.get("error") for s, e in frames.items() if e.get("status") == "failed"}
        run.parameters[stage] = st.get("parameters", {})
        if stage in STATUS_STAGES:
            stems |= set(frames)
    run.stems = sorted(stems, key=natural_key)
    return run
