"""The numpy reader and writer against pymeshlab on real frames (issue 15): same arrays, same bytes.

For every mesh file given (folders are searched for ``*.ply``, ``*.obj``, ``*.off``): the arrays of
``io/read_mesh.read_mesh_arrays`` against ``adapter.load_frame`` (pymeshlab: vertices, faces, colours,
dtypes) and the file's quality against the MeshSet's; then the bytes of ``io/write_mesh.ply_bytes`` of a
tracked-like mesh (the frame with part colours and a part id as quality) against pymeshlab's save of the
same mesh. Prints one line per folder and a summary; exits 1 on any difference.

    python benchmarks/check_mesh_io_equivalence.py /tmp/rm/*/frames
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def check(path: Path, tmp: Path) -> list[str]:
    """The differences found for one file (empty: none)."""
    import pymeshlab

    from meshlab_filters.io.read_mesh import read_mesh_arrays
    from meshlab_filters.io.write_mesh import ply_bytes
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData

    got = read_mesh_arrays(path)
    if got is None:
        return ["left to pymeshlab"]
    ms, v, f, c = adapter.load_frame(path)
    q = adapter.current_data(ms).vertex_quality
    bad = [k for k, x, y in (("vertices", got.vertices, v), ("faces", got.faces, f), ("colours", got.vertex_colors, c),
                             ("quality", got.vertex_quality, q)) if not _same(x, y)]
    if np.isfinite(v).all():
        labels = np.arange(len(v)) % 16
        from meshlab_filters.segmentation.segment_by_skeleton import part_colors

        data = MeshData(v, f, vertex_colors=part_colors(labels), vertex_quality=labels.astype(np.float64))
        out = pymeshlab.MeshSet()
        out.add_mesh(adapter.data_to_mesh(data), "m")
        ref = tmp / "pymeshlab.ply"
        out.save_current_mesh(str(ref), binary=True, save_vertex_color=True, save_vertex_quality=True)
        if ref.read_bytes() != ply_bytes(data.vertices, data.faces, vertex_colors=data.vertex_colors,
                                         vertex_quality=data.vertex_quality):
            bad.append("written bytes")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", type=Path, help="mesh files or folders of them")
    args = ap.parse_args(argv)
    total, failed = 0, 0
    with tempfile.TemporaryDirectory() as t:
        for p in args.paths:
            files = sorted(x for ext in ("ply", "obj", "off") for x in p.glob(f"*.{ext}")) if p.is_dir() else [p]
            problems = {}
            for f in files:
                bad = check(f, Path(t))
                if bad:
                    problems[f.name] = bad
            total += len(files)
            failed += len(problems)
            print(f"{p}: {len(files)} files, {len(files) - len(problems)} identical"
                  + (f"; differences: {dict(list(problems.items())[:3])}" if problems else ""))
    print(f"{total} files, {total - failed} read as pymeshlab reads them and written as it writes them")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
