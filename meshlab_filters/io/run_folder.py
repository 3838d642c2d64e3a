"""The output folder of a sequence run: its layout, ``report.json``, resuming and locking.

A sequence is a folder of mesh files (any format pymeshlab reads), taken in
natural order of file name (``f2.ply`` before ``f10.ply``). A run writes into
an output folder laid out as in ``shared/contracts/README.md`` and never into
the input folder::

    skeletons/<stem>.json   labels/<stem>.npy   meshes/<stem>.ply   areas.csv   report.json

:class:`RunLayout` says where each file lives (paths only, reading nothing:
for readers such as :func:`meshlab_filters.io.run_data.load_run` and the
exports); :class:`RunFolder` adds what a run that writes needs: the folder's
lock, ``report.json`` with each frame's status, timings and error, and
resuming (a frame finished with the same parameters is not redone). Every
file is written atomically, so a killed run resumes where it stopped and a
frame that fails does not stop the others. Stages run on a whole output folder
afterwards (``register``, ``report``, the exports) add their own entry with
:func:`record_stage`. This module and :mod:`meshlab_filters.io.run_data` are
the only ones that spell the folder names (the constants below).

The loop over the frames of a run is :mod:`meshlab_filters.pipeline.run_frames`.
"""
from __future__ import annotations

import datetime as _dt
import fcntl
import hashlib
import json
import logging
import os
import platform
import re
import time
from pathlib import Path
from typing import Iterable

from meshlab_filters.io.atomic import atomic_write_text, remove_stale_temporaries
from meshlab_filters.errors import MeshlabFiltersError

log = logging.getLogger(__name__)

__all__ = ["FRAME_EXTENSIONS", "SKELETONS_DIR", "LABELS_DIR", "MESHES_DIR", "AREAS_CSV", "REPORT_NAME", "REPORT_DIR",
           "PROJECTS_DIR", "SKELETON_LAYERS_DIR", "PREVIEWS_DIR", "LABELLED_DIR", "LOCK_NAME", "SequenceError",
           "RunLockedError", "natural_key", "list_frames", "versions", "parameters_hash", "RunLayout", "RunFolder",
           "record_stage", "is_inside"]

#: Extensions taken as frames (formats pymeshlab reads; JSON is left out: skeletons live beside frames).
FRAME_EXTENSIONS = (".ply", ".obj", ".off", ".stl", ".vmi", ".ptx", ".gltf", ".glb", ".3ds", ".dae", ".wrl",
                    ".x3d", ".x3dv", ".ctm", ".e57", ".pts", ".apts", ".xyz", ".asc", ".tri", ".bre", ".gts", ".nxs", ".nxz")

# -- the layout of the data contract ("Output folder of a sequence run") -------------------------------
#: ``skeletons/<stem>.json``: the frame's skeleton.
SKELETONS_DIR = "skeletons"
#: ``labels/<stem>.npy``: one part id per vertex of the input file, in its vertex order.
LABELS_DIR = "labels"
#: ``meshes/<stem>.ply``: the segmented working mesh (colour = part colour, quality = part id).
MESHES_DIR = "meshes"
#: One row per frame: frame, total area, then the area ratio of each part.
AREAS_CSV = "areas.csv"
#: Run parameters, versions, per-frame status and timings of every stage.
REPORT_NAME = "report.json"
# -- written by the later stages ----------------------------------------------------------------------
#: ``report/index.html`` and its pictures (``meshlab-filters report``).
REPORT_DIR = "report"
#: MeshLab projects (``meshlab-filters export-mlp``).
PROJECTS_DIR = "projects"
#: The skeleton of each frame as a PLY layer of the projects.
SKELETON_LAYERS_DIR = "skeleton_layers"
#: Preview pictures, one PNG per frame.
PREVIEWS_DIR = "previews"
#: The input meshes written back with their part labels (``meshlab-filters export-labelled``).
LABELLED_DIR = "labelled"
#: The folder's lock file (holds the pid of the run that has it).
LOCK_NAME = ".lock"

#: Output folders whose lock this process holds (resolved path -> the RunFolder holding it).
_HELD_LOCKS: dict = {}


class SequenceError(MeshlabFiltersError):
    """A sequence or an output folder cannot be used as asked."""


class RunLockedError(SequenceError):
    """Another run holds the output folder's lock."""


def natural_key(name: str):
    """Sort key: digit runs compare as numbers (``f2`` < ``f10``)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def list_frames(folder) -> list[Path]:
    """Mesh files of ``folder`` in natural order of name, as absolute paths.

    The paths do not depend on the working directory afterwards (a relative
    ``folder`` is taken from the working directory of this call).

    Raises
    ------
    SequenceError
        The folder does not exist or holds no mesh file.
    """
    given = Path(folder)
    folder = given.absolute()
    if not folder.is_dir():
        raise SequenceError(f"{given}: not a folder of frames")
    frames = [p for p in folder.iterdir()
              if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in FRAME_EXTENSIONS]
    if not frames:
        raise SequenceError(f"{given}: no mesh files found (looked for {', '.join(FRAME_EXTENSIONS[:6])}, ...)")
    return sorted(frames, key=lambda p: natural_key(p.name))


def versions() -> dict:
    """Versions of the software that matters for reproducing a run."""
    import numpy
    import scipy

    from meshlab_filters import __version__

    out = {"meshlab_filters": __version__, "python": platform.python_version(), "numpy": numpy.__version__,
           "scipy": scipy.__version__}
    try:
        from importlib.metadata import version

        out["pymeshlab"] = version("pymeshlab")
        out["fast_simplification"] = version("fast-simplification")
    except Exception:  # pragma: no cover - metadata missing
        pass
    return out


def parameters_hash(parameters: dict) -> str:
    return hashlib.sha256(json.dumps(parameters, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def is_inside(child: Path, parent: Path) -> bool:
    """Whether path ``child`` is ``parent`` or lies below it (lexically: resolve links first if they matter)."""
    try:
        child.relative_to(parent)
        return True
    except ValueError:
        return False


class RunLayout:
    """Where each file of a run's output folder lives (the data contract); reads and writes nothing.

    Parameters
    ----------
    path : path
        The output folder (taken as given; it need not exist).

    Examples
    --------
    >>> layout = RunLayout("out")
    >>> layout.skeleton_path("frame_0001").as_posix()
    'out/skeletons/frame_0001.json'
    >>> RunLayout.frame_outputs("f1")
    ('skeletons/f1.json', 'labels/f1.npy', 'meshes/f1.ply')
    """

    def __init__(self, path):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.path}>"

    # -- folders -------------------------------------------------------------
    @property
    def skeletons_dir(self) -> Path:
        return self.path / SKELETONS_DIR

    @property
    def labels_dir(self) -> Path:
        return self.path / LABELS_DIR

    @property
    def meshes_dir(self) -> Path:
        return self.path / MESHES_DIR

    @property
    def report_dir(self) -> Path:
        return self.path / REPORT_DIR

    @property
    def projects_dir(self) -> Path:
        return self.path / PROJECTS_DIR

    @property
    def skeleton_layers_dir(self) -> Path:
        return self.path / SKELETON_LAYERS_DIR

    @property
    def previews_dir(self) -> Path:
        return self.path / PREVIEWS_DIR

    @property
    def labelled_dir(self) -> Path:
        return self.path / LABELLED_DIR

    # -- files ---------------------------------------------------------------
    @property
    def areas_csv(self) -> Path:
        return self.path / AREAS_CSV

    @property
    def report_json(self) -> Path:
        return self.path / REPORT_NAME

    @property
    def lock_path(self) -> Path:
        return self.path / LOCK_NAME

    def skeleton_path(self, stem: str) -> Path:
        """``skeletons/<stem>.json``."""
        return self.skeletons_dir / f"{stem}.json"

    def labels_path(self, stem: str) -> Path:
        """``labels/<stem>.npy``."""
        return self.labels_dir / f"{stem}.npy"

    def mesh_path(self, stem: str) -> Path:
        """``meshes/<stem>.ply``."""
        return self.meshes_dir / f"{stem}.ply"

    @staticmethod
    def frame_outputs(stem: str) -> tuple[str, ...]:
        """The files a tracked frame has, relative to the folder: skeleton, labels, mesh."""
        return (f"{SKELETONS_DIR}/{stem}.json", f"{LABELS_DIR}/{stem}.npy", f"{MESHES_DIR}/{stem}.ply")

    @staticmethod
    def mesh_output(stem: str) -> tuple[str, ...]:
        """The file a frame of ``run-preset`` has, relative to the folder: its mesh."""
        return (f"{MESHES_DIR}/{stem}.ply",)

    # -- what is there ---------------------------------------------------------
    def skeleton_stems(self) -> list[str]:
        """Stems of ``skeletons/*.json`` in natural order (hidden files, e.g. temporaries, left out)."""
        return _stems(self.skeletons_dir, "*.json")

    def mesh_stems(self) -> list[str]:
        """Stems of ``meshes/*.ply`` in natural order (hidden files, e.g. temporaries, left out)."""
        return _stems(self.meshes_dir, "*.ply")


def _stems(folder: Path, pattern: str) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted((p.stem for p in folder.glob(pattern) if not p.name.startswith(".")), key=natural_key)


class RunFolder(RunLayout):
    """The output folder of a sequence run, with its ``report.json`` and lock.

    Parameters
    ----------
    path : path
        Output folder (created).
    input_dir : path, optional
        The input folder; refused as output, and so is any folder inside it.
    command : str
        Name of the stage (``"run-preset"``, ``"track"``, ...): each stage keeps
        its own section of the report.
    parameters : dict
        The stage's parameters; a frame finished with other parameters is
        redone.
    lock : bool
        Take the folder's lock (a second run on the same folder is refused).

    Use it as a context manager to hold the lock for the run.
    """

    def __init__(self, path, *, input_dir=None, command: str, parameters: dict | None = None, lock: bool = True):
        super().__init__(Path(path).resolve())
        self.input_dir = Path(input_dir).resolve() if input_dir is not None else None
        if self.input_dir is not None and is_inside(self.path, self.input_dir):
            raise SequenceError(f"output folder {self.path} is inside the input folder {self.input_dir}; "
                                "the input folder is never written to: choose another --out")
        self.command = command
        self.parameters = dict(parameters or {})
        self.parameters_hash = parameters_hash(self.parameters)
        self._lock_wanted = lock
        self._lock_fd = None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SequenceError(f"cannot create output folder {self.path}: {exc.strerror or exc}") from None
        if not os.access(self.path, os.W_OK):
            raise SequenceError(f"output folder {self.path} is not writable")
        self.report = self._load_report()

    # -- lock -------------------------------------------------------------
    def __enter__(self):
        if self._lock_wanted:
            self.acquire_lock()
        removed = remove_stale_temporaries(self.path)
        if removed:
            log.info("removed %d half-written temporary files left by an interrupted run", removed)
        return self

    def __exit__(self, *exc):
        self.release_lock()
        return False

    def acquire_lock(self) -> None:
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 64, 0).decode(errors="replace").strip()
            os.close(fd)
            raise RunLockedError(f"another run is using {self.path} (pid {other or '?'}); wait for it to finish") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        self._lock_fd = fd
        _HELD_LOCKS[self.path] = self  # record_stage writes through this object while it holds the lock

    def release_lock(self) -> None:
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None
            if _HELD_LOCKS.get(self.path) is self:
                del _HELD_LOCKS[self.path]

    # -- report -----------------------------------------------------------
    def _load_report(self) -> dict:
        p = self.report_json
        if p.exists():
            try:
                report = json.loads(p.read_text(encoding="utf-8"))
                if isinstance(report, dict):
                    report.setdefault("stages", {})
                    return report
            except (OSError, json.JSONDecodeError):
                log.warning("%s is unreadable; starting a new report", p)
        return {"format": "meshlab-filters-report", "version": 1, "stages": {}}

    @property
    def stage(self) -> dict:
        st = self.report["stages"].setdefault(self.command, {"frames": {}})
        return st

    def save_report(self) -> None:
        self.report["versions"] = versions()
        self.report["updated"] = _now()
        st = self.stage
        st["parameters"] = self.parameters
        if self.input_dir is not None:
            st["input"] = str(self.input_dir)
        frames = st["frames"].values()
        st["summary"] = {"frames": len(st["frames"]), "done": sum(f.get("status") == "done" for f in frames),
                         "failed": sum(f.get("status") == "failed" for f in frames)}
        if any("converged" in f for f in frames):  # tracking: the frames whose recursion hit its budget
            st["summary"]["not_converged"] = [s for s, f in st["frames"].items() if f.get("converged") is False]
        st["seconds"] = round(sum(float(f.get("seconds") or 0.0) for f in frames), 4)
        st["versions"] = self.report["versions"]
        atomic_write_text(self.report_json, json.dumps(self.report, indent=1, sort_keys=False, default=str) + "\n")

    def frame_entry(self, stem: str) -> dict | None:
        return self.stage["frames"].get(stem)

    def is_done(self, stem: str, outputs: Iterable = ()) -> bool:
        """Whether ``stem`` was finished by this stage with the same parameters and its outputs exist."""
        e = self.frame_entry(stem)
        if not e or e.get("status") != "done" or e.get("parameters_hash") != self.parameters_hash:
            return False
        return all((self.path / o).exists() for o in outputs)

    def record(self, stem: str, status: str, **info) -> None:
        """Record a frame's status (``"done"`` or ``"failed"``) and details; saves the report."""
        e = {"status": status, "parameters_hash": self.parameters_hash, "finished": _now()}
        e.update(info)
        self.stage["frames"][stem] = e
        self.save_report()

    def subdir(self, name: str) -> Path:
        """Create the folder ``name`` (one of the layout's folder names) inside the run; return its path."""
        d = self.path / name
        d.mkdir(parents=True, exist_ok=True)
        return d

    def make_frame_dirs(self) -> None:
        """Create ``skeletons/``, ``labels/`` and ``meshes/``."""
        for name in (SKELETONS_DIR, LABELS_DIR, MESHES_DIR):
            self.subdir(name)


def record_stage(out_dir, name: str, *, parameters: dict, seconds: float | None = None, timings: dict | None = None,
                 frames: dict | None = None, summary: dict | None = None, outputs: Iterable = (),
                 wait: float = 5.0) -> dict | None:
    """Record a stage run on a whole output folder (``register``, ``report``, an export) in its ``report.json``.

    The stage's entry ``report.json["stages"][name]`` is replaced; every other
    key of the file is kept. The file is read, changed and written back
    atomically under the folder's lock: the lock an open :class:`RunFolder`
    of this process holds (its in-memory report is updated, so its next save
    keeps the entry), else the lock is taken for the write.

    Parameters
    ----------
    out_dir : path
        A run's output folder (must exist).
    name : str
        Stage name, e.g. ``"register"``, ``"report"``, ``"export-bvh"``.
    parameters : dict
        What the stage was asked to do (JSON-serialisable; other values are written as text).
    seconds : float, optional
        Wall time of the whole stage.
    timings : dict of str to float, optional
        Wall time of the stage's steps.
    frames : dict, optional
        Per-frame records (``stem -> dict``), e.g. the parts whose rotation was not measured.
    summary : dict, optional
        Counts and findings (e.g. ICP registrations that did not converge).
    outputs : iterable of path, optional
        Files or folders the stage wrote (written relative to ``out_dir`` when inside it).
    wait : float
        Seconds to wait for the lock when another process holds it.

    Returns
    -------
    dict or None
        The entry written; None when another run held the lock for longer than
        ``wait`` (a warning says so; that run rewrites ``report.json`` itself).
    """
    path = Path(out_dir).resolve()
    if not path.is_dir():
        raise SequenceError(f"{out_dir}: no such output folder; expected the folder of a run to record stage {name!r} in")
    entry = {"parameters": dict(parameters), "versions": versions(), "finished": _now()}
    if seconds is not None:
        entry["seconds"] = round(float(seconds), 4)
    if timings:
        entry["timings"] = {k: round(float(v), 4) for k, v in timings.items()}
    if summary is not None:
        entry["summary"] = dict(summary)
    if frames is not None:
        entry["frames"] = dict(frames)
    outs = []
    for o in outputs:
        o = Path(o).resolve()
        outs.append(str(o.relative_to(path)) if is_inside(o, path) else str(o))
    if outs:
        entry["outputs"] = outs
    entry = json.loads(json.dumps(entry, default=str))
    held = _HELD_LOCKS.get(path)
    try:
        if held is not None:
            held.report.setdefault("stages", {})[name] = entry
            held.save_report()
            return entry
        return _write_stage_entry(path, name, entry, wait)
    except OSError as exc:  # a read-only run folder: the stage's own outputs are written, only the record is not
        log.warning("%s not updated (stage %r not recorded): %s", RunLayout(path).report_json, name, exc.strerror or exc)
        return None


def _write_stage_entry(path: Path, name: str, entry: dict, wait: float) -> dict | None:
    """Read-modify-write ``report.json`` under the folder's lock (see :func:`record_stage`)."""
    layout = RunLayout(path)
    fd = os.open(layout.lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    other = os.pread(fd, 64, 0).decode(errors="replace").strip()
                    log.warning("%s not updated: another run (pid %s) is using %s; stage %r is not recorded",
                                REPORT_NAME, other or "?", path, name)
                    return None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        report = None
        p = layout.report_json
        if p.exists():
            try:
                report = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError):
                log.warning("%s is unreadable; starting a new report", p)
        if not isinstance(report, dict):
            report = {"format": "meshlab-filters-report", "version": 1, "stages": {}}
        if not isinstance(report.get("stages"), dict):
            report["stages"] = {}
        report["stages"][name] = entry
        report["updated"] = entry["finished"]
        atomic_write_text(p, json.dumps(report, indent=1, sort_keys=False, default=str) + "\n")
    finally:
        os.close(fd)  # closing the descriptor releases the lock
    return entry
