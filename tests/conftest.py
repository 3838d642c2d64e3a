"""Shared fixtures: small frames made by the package itself (no downloads)."""
from __future__ import annotations

import numpy as np
import pytest


def make_frame(seed: int, *, subdiv: int = 4, floater: bool = True, duplicate: bool = True):
    """A noisy coloured blob (+ a tiny floating piece and duplicated faces) as MeshData."""
    import pymeshlab

    from meshlab_filters.model.mesh_data import MeshData

    rng = np.random.default_rng(seed)
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=subdiv)
    m = ms.current_mesh()
    v, f = m.vertex_matrix(), m.face_matrix().astype(np.int64)
    v = v * (1.0 + 0.15 * np.sin(3 * v[:, [1]] + seed)) + rng.normal(0, 0.003, v.shape)
    if floater:
        ms2 = pymeshlab.MeshSet()
        ms2.create_sphere(subdiv=1)
        fv = ms2.current_mesh().vertex_matrix() * 0.01 + np.array([1.6, 0, 0])
        ff = ms2.current_mesh().face_matrix().astype(np.int64) + len(v)
        v, f = np.vstack([v, fv]), np.vstack([f, ff])
    if duplicate:
        f = np.vstack([f, f[:25]])
    colors = np.hstack([rng.random((len(v), 3)), np.ones((len(v), 1))])
    return MeshData(v, f, vertex_colors=colors, name=f"frame{seed}")


def unit_sphere(n: int):
    """``n`` Fibonacci points on the unit sphere and their convex-hull faces, oriented outwards."""
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    phi, th = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    u = np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]
    f = ConvexHull(u).simplices
    nrm = np.cross(u[f[:, 1]] - u[f[:, 0]], u[f[:, 2]] - u[f[:, 0]])
    flip = (nrm * u[f].mean(1)).sum(1) < 0
    f[flip] = f[flip][:, ::-1]
    return u, f


# Angles for tests of exact properties. ``arccos`` of a cosine near 1 turns one rounding error (1e-16)
# into 1e-8 rad ~ 1e-6 degrees (arccos(1 - 2.2e-16) = 1.2e-6°), so ``arccos`` cannot check an angle
# of zero below ~1e-5 degrees. These use atan2(sin, cos), accurate to round-off (~1e-14°) at every angle.
def precise_angle_deg(a, b) -> float:
    """Angle in degrees between two 3-vectors (any length), accurate near 0° and 180°."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def precise_rotation_angle_deg(R) -> float:
    """Angle in degrees of a 3×3 rotation matrix (e.g. ``R_a @ R_b.T``), accurate near 0° and 180°."""
    R = np.asarray(R, np.float64)[:3, :3]
    sin = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return float(np.degrees(np.arctan2(sin, 0.5 * (np.trace(R) - 1.0))))


@pytest.fixture(scope="session")
def frames_dir(tmp_path_factory):
    """A read-only folder of 20 frames, named so that natural order matters (f2 before f10)."""
    from meshlab_filters.meshlab import adapter

    d = tmp_path_factory.mktemp("frames")
    for i in range(1, 21):
        adapter.save_mesh(d / f"f{i}.ply", make_frame(i, subdiv=3))
    d.chmod(0o555)
    yield d
    d.chmod(0o755)


def ground_truth_run(seq, run, *, edit_skeleton=None, edit_labels=None, areas: bool = True):
    """Write a 'track' output folder ``run`` from a synthetic sequence's ground truth (a perfect tracker).

    ``skeletons/``, ``labels/``, ``meshes/`` (vertex colour = part colour, quality = part id) and, with
    ``areas``, ``areas.csv``. ``edit_skeleton(stem, skeleton_dict)`` and ``edit_labels(stem, labels)``
    return what is written instead (to put known defects in).
    """
    import csv
    import json
    import shutil

    from meshlab_filters.io.run_folder import natural_key
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.body_model import PART_IDS, PART_NAMES, part_color_table
    from meshlab_filters.model.mesh_data import MeshData

    for d in ("skeletons", "labels", "meshes"):
        (run / d).mkdir(parents=True, exist_ok=True)
    rows = []
    for f in sorted((seq / "frames").glob("*.ply"), key=lambda p: natural_key(p.name)):
        s = f.stem
        gt_skeleton = seq / "gt" / "skeletons" / f"{s}.json"
        if edit_skeleton is None:
            shutil.copy(gt_skeleton, run / "skeletons" / f"{s}.json")
        else:
            sk = edit_skeleton(s, json.loads(gt_skeleton.read_text()))
            (run / "skeletons" / f"{s}.json").write_text(json.dumps(sk))
        labels = np.load(seq / "gt" / "labels" / f"{s}.npy")
        if edit_labels is not None:
            labels = edit_labels(s, labels)
        np.save(run / "labels" / f"{s}.npy", labels)
        m = adapter.load_mesh(f)
        adapter.save_mesh(run / "meshes" / f"{s}.ply", MeshData(m.vertices, m.faces,
                                                              vertex_colors=part_color_table()[labels] / 255.0,
                                                              vertex_quality=labels.astype(float)))
        tri = m.vertices[m.faces]
        fa = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        fl = labels[m.faces[:, 0]]
        total = fa.sum()
        rows.append([s, total] + [fa[fl == PART_IDS[p]].sum() / total for p in PART_NAMES])
    if areas:
        with open(run / "areas.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "total_area", *PART_NAMES])
            w.writerows(rows)
    return run
