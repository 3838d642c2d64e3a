"""The numpy mesh reader and writer (issue 15) give exactly what pymeshlab gives, or leave the file to it.

``io/read_mesh.py`` must give the arrays :func:`adapter.load_frame` gives with pymeshlab (same vertices,
order, dtype, faces, colours, quality, normals when the file has them) for the layouts it handles, return
None for the others (pymeshlab reads them), and refuse a truncated or malformed file with a message naming
the file and what was expected. ``io/write_mesh.py`` must write the bytes pymeshlab writes. ``track``
without a preset then runs with pymeshlab blocked. About 15 s in all.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshlab_filters.errors import InvalidMeshError
from meshlab_filters.io.read_mesh import read_mesh_arrays
from meshlab_filters.io.write_mesh import can_write, ply_bytes
from meshlab_filters.meshlab import adapter
from meshlab_filters.model.mesh_data import MeshData

pymeshlab = pytest.importorskip("pymeshlab")


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    """Two synthetic frames (procedural body, 1,500 vertices), as ``synth`` writes them."""
    from meshlab_filters.synthetic.generate_sequence import generate_sequence

    out = tmp_path_factory.mktemp("seq") / "seq"
    generate_sequence(out, motion="turn360", frames=2, vertices=1500, progress=False)
    return out


@pytest.fixture(scope="module")
def frame(sequence):
    return sorted((sequence / "frames").glob("*.ply"))[0]


def _pymeshlab_arrays(path):
    """What the pipeline got from pymeshlab: load_frame's arrays and the MeshSet's quality and normals."""
    ms, v, f, c = adapter.load_frame(path)
    data = adapter.current_data(ms)
    return v, f, c, data.vertex_quality, data.vertex_normals


def _assert_same_as_pymeshlab(path):
    got = read_mesh_arrays(path)
    assert got is not None, f"{path.name}: expected the numpy reader to read it"
    v, f, c, q, n = _pymeshlab_arrays(path)
    assert got.vertices.dtype == v.dtype == np.float64 and got.faces.dtype == f.dtype == np.int64
    np.testing.assert_array_equal(got.vertices, v)
    np.testing.assert_array_equal(got.faces, f)
    if c is None:
        assert got.vertex_colors is None
    else:
        np.testing.assert_array_equal(got.vertex_colors, c)
    if q is None:
        assert got.vertex_quality is None
    else:
        np.testing.assert_array_equal(got.vertex_quality, q)
    if got.vertex_normals is not None:  # only when the file has them: then pymeshlab's are the file's
        np.testing.assert_array_equal(got.vertex_normals, n)
    return got


def _save_with_pymeshlab(path, data, **kw):
    ms = pymeshlab.MeshSet()
    ms.add_mesh(adapter.data_to_mesh(data), "m")
    with adapter.kept_working_directory():
        ms.save_current_mesh(str(path), **kw)


def test_synthetic_frames_and_tracked_meshes_read_as_pymeshlab_reads_them(sequence, tmp_path):
    for f in sorted((sequence / "frames").glob("*.ply")):
        _assert_same_as_pymeshlab(f)   # binary PLY, double coordinates, RGBA
    data = adapter.load_mesh(sorted((sequence / "frames").glob("*.ply"))[0])
    labels = np.arange(data.n_vertices) % 16
    from meshlab_filters.segmentation.segment_by_skeleton import part_colors

    tracked = MeshData(data.vertices, data.faces, vertex_colors=part_colors(labels), vertex_quality=labels * 1.0)
    _save_with_pymeshlab(tmp_path / "tracked.ply", tracked, save_vertex_quality=True)
    got = _assert_same_as_pymeshlab(tmp_path / "tracked.ply")
    np.testing.assert_array_equal(got.vertex_quality, labels)


@pytest.mark.parametrize("name, kw", [("ascii.ply", dict(binary=False)),
                                      ("normals.ply", dict(save_vertex_normal=True)),
                                      ("ascii_normals.ply", dict(binary=False, save_vertex_normal=True)),
                                      ("no_colour.ply", dict(save_vertex_color=False)),
                                      ("plain.obj", dict(save_vertex_color=False, save_vertex_normal=False)),
                                      ("plain.off", dict(save_vertex_color=False, save_vertex_normal=False))])
def test_layouts_pymeshlab_writes_read_the_same(frame, tmp_path, name, kw):
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(frame))
    ms.save_current_mesh(str(tmp_path / name), **kw)
    _assert_same_as_pymeshlab(tmp_path / name)


@pytest.mark.parametrize("order, fmt", [("<", "binary_little_endian"), (">", "binary_big_endian")])
def test_float32_rgb_ply_of_either_byte_order(frame, tmp_path, order, fmt):
    """A studio's layout: float coordinates, RGB without alpha, uint indices; coordinates widened exactly."""
    data = adapter.load_mesh(frame)
    n, m = data.n_vertices, data.n_faces
    hdr = (f"ply\nformat {fmt} 1.0\ncomment written by a studio\nelement vertex {n}\nproperty float x\n"
           "property float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
           f"element face {m}\nproperty list uchar uint vertex_indices\nend_header\n").encode()
    vd = np.zeros(n, [("x", order + "f4"), ("y", order + "f4"), ("z", order + "f4"), ("rgb", "u1", (3,))])
    vd["x"], vd["y"], vd["z"] = data.vertices.T
    vd["rgb"] = np.stack([np.arange(n) % 256, np.full(n, 7), np.full(n, 255)], 1)
    fd = np.zeros(m, [("n", "u1"), ("i", order + "u4", (3,))])
    fd["n"], fd["i"] = 3, data.faces
    p = tmp_path / "studio.ply"
    p.write_bytes(hdr + vd.tobytes() + fd.tobytes())
    got = _assert_same_as_pymeshlab(p)
    np.testing.assert_array_equal(got.vertex_colors[:, 3], 1.0)


def test_obj_with_slashes_negative_indices_and_ignored_statements(frame, tmp_path):
    data = adapter.load_mesh(frame)
    lines = ["# hand-written", "o body", "g part"] + ["v %.17g %.17g %.17g" % tuple(r) for r in data.vertices]
    lines += ["vt 0.5 0.5", "vn 0 0 1", "s off"]
    lines += ["f %d/1/1 %d//1 %d" % tuple(t + 1) for t in data.faces[:-1]]
    lines += ["f -1 -2 -3"]
    (tmp_path / "hand.obj").write_text("\n".join(lines) + "\n")
    got = _assert_same_as_pymeshlab(tmp_path / "hand.obj")
    n = data.n_vertices
    np.testing.assert_array_equal(got.faces[-1], [n - 1, n - 2, n - 3])


def test_nan_vertices_are_kept_in_file_order_as_load_frame_restores_them(frame, tmp_path):
    data = adapter.load_mesh(frame)
    v = data.vertices.copy()
    v[[3, 10]] = np.nan
    p = tmp_path / "nan.ply"
    p.write_bytes(ply_bytes(v, data.faces, vertex_colors=data.vertex_colors))
    got = _assert_same_as_pymeshlab(p)
    assert np.isnan(got.vertices[[3, 10]]).all() and len(got.vertices) == data.n_vertices


def test_layouts_it_does_not_handle_are_left_to_pymeshlab(frame, tmp_path):
    data = adapter.load_mesh(frame)
    v, f = data.vertices, data.faces
    quads = tmp_path / "quads.ply"  # a quad and a triangle: pymeshlab triangulates, the reader does not
    hdr = (f"ply\nformat ascii 1.0\nelement vertex 5\nproperty double x\nproperty double y\nproperty double z\n"
           "element face 2\nproperty list uchar int vertex_indices\nend_header\n")
    quads.write_text(hdr + "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 0\n4 0 1 2 3\n3 1 4 2\n")
    flags = tmp_path / "flags.ply"
    flags.write_text(hdr.replace("property double z\n", "property double z\nproperty int flags\n")
                     .replace("element face 2", "element face 1")
                     + "0 0 0 0\n1 0 0 0\n1 1 0 0\n0 1 0 0\n2 2 0 0\n3 1 4 2\n")
    stl = tmp_path / "m.stl"
    _save_with_pymeshlab(stl, MeshData(v, f))
    coloured_obj = tmp_path / "colour.obj"
    _save_with_pymeshlab(coloured_obj, data)  # 'v x y z r g b' lines
    for p in (quads, flags, stl, coloured_obj):
        assert read_mesh_arrays(p) is None, p.name
        source, rv, rf, _ = adapter.load_frame(p, meshset=False)
        assert hasattr(source, "current_mesh"), f"{p.name}: expected pymeshlab to read it"
        ms, pv, pf, _ = adapter.load_frame(p)
        np.testing.assert_array_equal(rv, pv)
        np.testing.assert_array_equal(rf, pf)
    assert adapter.load_frame(quads, meshset=False)[2].shape == (3, 3)


def test_truncated_or_malformed_files_are_refused_naming_the_file_and_what_was_expected(frame, tmp_path):
    blob = frame.read_bytes()
    body = blob.index(b"end_header\n") + len(b"end_header\n")
    cases = {"short_vertices.ply": (blob[:body + 100], "expected 1"),
             "short_faces.ply": (blob[:len(blob) - 7], "triangles"),
             "no_end_header.ply": (blob[:body - 15], "end_header")}
    n = read_mesh_arrays(frame).vertices.shape[0]
    for name, (content, expected) in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(InvalidMeshError) as err:
            read_mesh_arrays(p)
        text = str(err.value)
        assert name in text and "truncated PLY" in text and expected in text, text
    assert f"expected {n} vertices" in _error(tmp_path / "short_vertices.ply")
    p = tmp_path / "text.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                 "end_header\n0 0 zero\n1 0 0\n0 1 0\n")
    assert "text.ply" in _error(p) and "expected numbers" in _error(p)
    p = tmp_path / "index.ply"
    p.write_bytes(ply_bytes(np.eye(3), np.array([[0, 1, 5]])))
    assert "index.ply" in _error(p) and "expected face vertex indices in 0..2, found 5" in _error(p)
    # the adapter gives the same kind of error for both readers (a missing file, an empty one)
    for reader in (lambda q: adapter.load_frame(q, meshset=False), adapter.load_frame):
        with pytest.raises(InvalidMeshError, match="no such file"):
            reader(tmp_path / "missing.ply")
        (tmp_path / "empty.ply").write_bytes(b"")
        with pytest.raises(InvalidMeshError, match="empty file"):
            reader(tmp_path / "empty.ply")


#: a finder that refuses pymeshlab (as tests/meshlab/test_pymeshlab_fence.py's)
_BLOCK = """
import importlib.abc, sys
class _Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "pymeshlab" or name.startswith("pymeshlab."):
            raise ImportError(f"{name} is blocked")
sys.meta_path.insert(0, _Block())
"""


def _error(path) -> str:
    with pytest.raises(InvalidMeshError) as err:
        read_mesh_arrays(path)
    return str(err.value)


def test_writer_writes_the_bytes_pymeshlab_writes(frame, tmp_path):
    rng = np.random.default_rng(3)
    data = adapter.load_mesh(frame)
    v, f, n = data.vertices, data.faces, data.n_vertices
    from meshlab_filters.segmentation.segment_by_skeleton import part_colors

    labels = rng.integers(0, 16, n)
    cases = {"tracked": MeshData(v, f, vertex_colors=part_colors(labels), vertex_quality=labels * 1.0),
             "synth": MeshData(v, f, vertex_colors=data.vertex_colors),
             # colours outside [0, 1] and not multiples of 1/255: clipped and floored as pymeshlab does
             "odd_colours": MeshData(v, f, vertex_colors=rng.random((n, 4)) * 1.2 - 0.1,
                                     vertex_quality=rng.normal(size=n)),
             "rgb": MeshData(v, f, vertex_colors=rng.random((n, 3))),
             "plain": MeshData(v, f), "quality": MeshData(v, f, vertex_quality=rng.normal(size=n)),
             "cloud": MeshData(v, np.zeros((0, 3), np.int64))}
    for name, d in cases.items():
        ref = tmp_path / f"{name}_pymeshlab.ply"
        _save_with_pymeshlab(ref, d, binary=True, save_vertex_color=d.vertex_colors is not None,
                             save_vertex_quality=d.vertex_quality is not None)
        assert can_write(tmp_path / f"{name}.ply", d)
        adapter.save_mesh(tmp_path / f"{name}.ply", d)
        assert (tmp_path / f"{name}.ply").read_bytes() == ref.read_bytes(), name


def test_save_mesh_uses_pymeshlab_for_what_the_writer_does_not_hold(frame, tmp_path):
    data = adapter.load_mesh(frame)      # with pymeshlab's normals: pymeshlab's save leaves them out too
    assert data.vertex_normals is not None and can_write(tmp_path / "n.ply", data)
    _save_with_pymeshlab(tmp_path / "n_pymeshlab.ply", data, binary=True, save_vertex_color=True,
                         save_vertex_quality=False)
    adapter.save_mesh(tmp_path / "n.ply", data)
    assert (tmp_path / "n.ply").read_bytes() == (tmp_path / "n_pymeshlab.ply").read_bytes()
    plain = MeshData(data.vertices, data.faces)
    attributed = MeshData(data.vertices, data.faces, vertex_attributes={"part": np.ones(data.n_vertices)})
    assert not can_write(tmp_path / "m.obj", plain) and not can_write(tmp_path / "a.ply", attributed)
    assert not can_write(tmp_path / "ascii.ply", plain, binary=False)
    adapter.save_mesh(tmp_path / "m.obj", plain)
    np.testing.assert_array_equal(adapter.load_frame(tmp_path / "m.obj", meshset=False)[2], data.faces)
    adapter.save_mesh(tmp_path / "ascii.ply", plain, binary=False)
    assert b"format ascii" in (tmp_path / "ascii.ply").read_bytes()[:100]


def test_load_mesh_without_normals_reads_with_numpy_the_same_arrays(frame):
    a, b = adapter.load_mesh(frame), adapter.load_mesh(frame, normals=False)
    for k in ("vertices", "faces", "vertex_colors"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert b.vertex_quality is None and a.vertex_quality is None and b.vertex_normals is None and a.name == b.name


def test_track_without_a_preset_never_imports_pymeshlab(sequence, tmp_path):
    """The whole ``track`` of two frames with pymeshlab blocked: it reads, tracks and saves with numpy."""
    code = _BLOCK + (
        "import sys\nfrom meshlab_filters.pipeline.track_folder import track_folder\n"
        f"s = track_folder({str(sequence / 'frames')!r}, {str(tmp_path / 'out')!r}, "
        f"skeleton={str(sequence / 'gt' / 'skeletons' / 'frame_0001.json')!r}, progress=False)\n"
        "assert len(s.done) == 2 and 'pymeshlab' not in sys.modules, (s, sys.modules.get('pymeshlab'))\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    # what it wrote reads back (with pymeshlab) as the contract says: colour = part colour, quality = part id
    m = adapter.load_mesh(tmp_path / "out" / "meshes" / "frame_0001.ply")
    labels = np.load(tmp_path / "out" / "labels" / "frame_0001.npy")
    np.testing.assert_array_equal(m.vertex_quality, labels)
    assert len(np.unique(labels)) >= 10


def test_a_repaired_frame_gives_the_tracker_the_working_mesh_pymeshlab_gave(frame, tmp_path):
    """NaN vertices, an unused vertex, duplicate faces, inside-out faces: ``prepare_frame`` without a preset
    gives the same working mesh from the numpy read as from pymeshlab's MeshSet (as before this change)."""
    from meshlab_filters.pipeline.track_folder import prepare_frame

    data = adapter.load_mesh(frame)
    v = np.vstack([data.vertices, [[0.0, 0.0, 0.0]]])        # an unused vertex
    v[[5, 17]] = np.nan
    f = np.vstack([data.faces, data.faces[:30]])[:, [0, 2, 1]]  # duplicates, inside out
    c = np.vstack([data.vertex_colors, [[1.0, 0.0, 0.0, 1.0]]])
    p = tmp_path / "broken.ply"
    p.write_bytes(ply_bytes(v, f, vertex_colors=c))
    numpy_read = adapter.load_frame(p, meshset=False)
    assert not hasattr(numpy_read[0], "current_mesh")
    raw_a, check_a, a, _ = prepare_frame(p, None, None, loaded=numpy_read)
    raw_b, check_b, b, _ = prepare_frame(p, None, None, loaded=adapter.load_frame(p))
    assert check_a.repairs == check_b.repairs and len(check_a.repairs) >= 3
    np.testing.assert_array_equal(raw_a, raw_b)
    for k in ("vertices", "faces", "vertex_colors", "vertex_quality"):
        x, y = getattr(a, k), getattr(b, k)
        assert (x is None) == (y is None), k
        if x is not None:
            assert x.dtype == y.dtype, k
            np.testing.assert_array_equal(x, y, err_msg=k)
    assert a.name == b.name


def test_a_repaired_frame_without_colours_likewise(frame, tmp_path):
    from meshlab_filters.pipeline.track_folder import prepare_frame

    data = adapter.load_mesh(frame)
    p = tmp_path / "plain_duplicates.ply"
    p.write_bytes(ply_bytes(data.vertices, np.vstack([data.faces, data.faces[:5]])))
    _, check, a, _ = prepare_frame(p, None, None, loaded=adapter.load_frame(p, meshset=False))
    _, _, b, _ = prepare_frame(p, None, None, loaded=adapter.load_frame(p))
    assert check.repairs
    for k in ("vertices", "faces", "vertex_colors", "vertex_quality"):
        x, y = getattr(a, k), getattr(b, k)
        assert (x is None) == (y is None), k
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=k)


def test_a_resumed_colour_run_gives_what_it_gave_with_pymeshlab_reads(sequence, tmp_path, monkeypatch):
    """With the colour model on, a resumed run feeds it frame 1's colours read back from the input file:
    read with numpy, the outputs are those of the same resumed run with every file read by pymeshlab.
    (A resumed colour run differs from a straight one, at 168e009 too: that is the tracker's.)"""
    import shutil

    from meshlab_filters.pipeline.track_folder import track_folder
    from meshlab_filters.tracking.options import TrackingOptions

    skeleton = sequence / "gt" / "skeletons" / "frame_0001.json"
    frames = sorted((sequence / "frames").glob("*.ply"))
    opts = TrackingOptions(color=True)

    def resumed(name):
        part = tmp_path / f"{name}_frames"
        part.mkdir()
        shutil.copy(frames[0], part / frames[0].name)
        track_folder(part, tmp_path / name, skeleton=skeleton, options=opts, progress=False)
        shutil.copy(frames[1], part / frames[1].name)
        summary = track_folder(part, tmp_path / name, skeleton=skeleton, options=opts, progress=False)
        assert summary.done == [frames[1].stem]
        return tmp_path / name

    numpy_run = resumed("numpy")
    monkeypatch.setattr(adapter, "read_mesh_arrays", lambda path: None)  # every file to pymeshlab
    pymeshlab_run = resumed("pymeshlab")
    for sub in ("labels", "skeletons", "meshes"):
        for f in sorted((pymeshlab_run / sub).iterdir()):
            assert f.read_bytes() == (numpy_run / sub / f.name).read_bytes(), f"{sub}/{f.name}"
