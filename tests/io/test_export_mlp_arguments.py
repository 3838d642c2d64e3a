"""``export-mlp``: every argument is checked against the run before anything is written; previews show progress."""
from __future__ import annotations

import logging

import numpy as np
import pytest

from meshlab_filters.cli.main import main

N_FRAMES = 5


@pytest.fixture
def run(tmp_path):
    """A small run folder: five segmented meshes (a labelled sphere) with skeletons."""
    import pymeshlab

    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.body_model import part_color_table
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.model.skeleton import Skeleton, write_skeleton
    from meshlab_filters.synthetic.procedural_body import rest_joints

    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=2)
    v, f = ms.current_mesh().vertex_matrix() * 0.3 + [0, 1.0, 0], ms.current_mesh().face_matrix()
    labels = 1 + (np.arange(len(v)) % 15)
    out = tmp_path / "run"
    for i in range(1, N_FRAMES + 1):
        stem = f"frame_{i:04d}"
        adapter.save_mesh(out / "meshes" / f"{stem}.ply",
                          MeshData(v, f, vertex_colors=part_color_table()[labels] / 255.0, vertex_quality=labels.astype(float)))
        write_skeleton(out / "skeletons" / f"{stem}.json", Skeleton(rest_joints()))
    return out


def written(out):
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                  if p.is_file() and p.parts[len(out.parts)] not in ("meshes", "skeletons", "labels"))


@pytest.mark.parametrize("rng", ["5-50", "4-2", "0-3", "6-6"])
def test_a_range_outside_the_run_is_refused_before_anything_is_written(run, capsys, rng):
    before = written(run)
    assert main(["export-mlp", str(run), "--range", rng, "--previews"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and rng in err and f"1-{N_FRAMES}" in err
    assert written(run) == before == []
    assert not (run / "projects").exists() and not (run / "skeleton_layers").exists()


def test_a_range_that_is_not_a_range_is_a_usage_error(run, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["export-mlp", str(run), "--range", "5"])
    assert exc.value.code == 2 and "expected a frame range like 1-10" in capsys.readouterr().err
    assert written(run) == []


def test_previews_without_any_skeleton_are_refused_before_the_projects_are_written(run, capsys):
    for p in (run / "skeletons").glob("*.json"):
        p.unlink()
    assert main(["export-mlp", str(run), "--previews"]) == 2
    assert "skeleton" in capsys.readouterr().err
    assert written(run) == []
    # without previews the same run exports its projects (mesh layers only)
    assert main(["export-mlp", str(run)]) == 0
    assert len(list((run / "projects").glob("*.mlp"))) == N_FRAMES


def test_an_unreadable_skeleton_stops_the_export_before_it_writes(run, capsys):
    (run / "skeletons" / f"frame_{N_FRAMES:04d}.json").write_text("{ not json")
    assert main(["export-mlp", str(run)]) == 2
    assert f"frame_{N_FRAMES:04d}.json" in capsys.readouterr().err
    assert written(run) == []


def test_not_a_run_folder(tmp_path, capsys):
    assert main(["export-mlp", str(tmp_path / "nowhere")]) == 2
    assert main(["export-mlp", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such folder" in err[0] and "meshes/" in err[1]


def test_previews_report_progress_frame_by_frame(run, caplog):
    caplog.set_level(logging.INFO, logger="meshlab_filters")
    assert main(["export-mlp", str(run), "--range", "2-4", "--previews"]) == 0
    assert len(list((run / "previews").glob("*.png"))) == N_FRAMES
    lines = [r.getMessage() for r in caplog.records if r.name == "meshlab_filters.progress"]
    # without a terminal: a line per step (at most one a second), always one for the last
    assert lines and lines[-1].startswith(f"previews: {N_FRAMES}/{N_FRAMES} frames")


def test_projects_written_elsewhere_name_their_layers_by_absolute_path(run, tmp_path):
    import pymeshlab

    dest = tmp_path / "elsewhere" / "projects"
    assert main(["export-mlp", str(run), "--out", str(dest), "--range", "1-2"]) == 0
    assert not (run / "projects").exists()
    ms = pymeshlab.MeshSet()
    ms.load_project(str(dest / "frames_1-2.mlp"))
    assert ms.mesh_number() == 4
    ms = pymeshlab.MeshSet()
    ms.load_project(str(dest / "frame_0003.mlp"))
    assert ms.mesh_number() == 2
