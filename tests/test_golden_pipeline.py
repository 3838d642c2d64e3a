"""Golden guard of the whole pipeline: synth -> track -> register -> report -> export-bvh -> export-mlp.

A fixed set of short sequences (both bodies, a fused-limb motion, a z-up millimetre one) runs through
every stage by the command line, and what the stages write is compared with ``tests/golden/pipeline.npz``:
input meshes, labels, skeleton joints, part rotations and the BVH's numbers.

Two levels:

- **same machine** (the golden file was recorded on a machine with the same CPU model and numpy/BLAS
  build, see :func:`machine_fingerprint`): bit for bit. This is the guard of refactors that must not
  change any result (issue 14: the redesign).
- **any other machine**: BLAS kernels and summation orders differ from CPU to CPU, and the tracker's
  argmin decisions can turn a 1e-15 difference into a relabelled vertex. The comparison is then loose,
  at the accuracy of the methods: >= 99 % of labels equal, joints within 0.5 % of the body height,
  rotations within 1 degree, the BVH's structure equal.

Record anew (only when a change is *meant* to change results, say which in the commit)::

    python tests/test_golden_pipeline.py --record
"""
from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "golden" / "pipeline.npz"

#: (name, synth options): both bodies, a fused-limb motion, other units and up axis.
SEQUENCES = (
    ("turn_procedural", ["--motion", "turn360", "--frames", "4", "--vertices", "4000"]),
    ("touch_procedural", ["--motion", "touch", "--frames", "4", "--vertices", "4000"]),
    ("touch_makehuman", ["--motion", "touch", "--frames", "4", "--vertices", "4000", "--body", "makehuman"]),
    ("walk_zup_mm", ["--motion", "walk", "--frames", "4", "--vertices", "4000", "--scale", "1000", "--up", "z"]),
)


def machine_fingerprint() -> str:
    """CPU model, numpy version and BLAS build, and the versions of the computing packages: results are
    bit-identical only within one fingerprint."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    except Exception:  # noqa: BLE001 - older numpy: the version alone
        blas = {}
    from importlib import metadata

    versions = {}
    for dist in ("scipy", "pymeshlab", "fast-simplification", "networkx", "anny"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    # the packages the pipeline computes with: on 2026-12-24 a new machine with the same CPU, numpy and
    # BLAS gave other last bits on the touch sequences than the recording (cause not found; the packages
    # installed that day are the likeliest), so their versions are part of "the same machine"
    return json.dumps({"cpu": cpu, "numpy": np.__version__, "blas": blas, "python": platform.python_version(),
                       "packages": versions}, sort_keys=True)


def _bvh_numbers(path: Path) -> tuple[str, np.ndarray]:
    """The BVH's hierarchy text (structure and offsets) and its motion numbers."""
    text = path.read_text(encoding="utf-8")
    head, motion = text.split("MOTION", 1)
    rows = [line.split() for line in motion.splitlines()[3:] if line.strip()]
    return head, np.array(rows, dtype=np.float64)


def run_pipeline(work: Path) -> dict:
    """Run every stage on every golden sequence under ``work``; return the arrays to compare."""
    from meshlab_filters.cli.main import main
    from meshlab_filters.model.skeleton import read_skeleton

    out: dict = {}
    for name, opts in SEQUENCES:
        if "makehuman" in opts:
            from meshlab_filters.synthetic.makehuman_body import makehuman_data_dir

            try:
                makehuman_data_dir()
            except ImportError as exc:
                pytest.skip(str(exc))
        synth, run = work / name / "synth", work / name / "run"
        assert main(["--no-progress", "synth", *opts, "--out", str(synth)]) == 0
        init = synth / "gt" / "skeletons" / "frame_0001.json"
        assert main(["--no-progress", "track", str(synth / "frames"), "--out", str(run), "--skeleton", str(init)]) == 0
        assert main(["--no-progress", "register", str(run)]) == 0
        assert main(["--no-progress", "report", str(run), "--gt", str(synth / "gt")]) == 0
        assert main(["--no-progress", "export-bvh", str(run), "--out", str(work / name / "motion.bvh")]) == 0
        assert main(["--no-progress", "export-mlp", str(run)]) == 0
        stems = sorted(p.stem for p in (synth / "frames").glob("*.ply"))
        from meshlab_filters.meshlab import adapter

        for stem in stems:
            v = adapter.load_mesh(synth / "frames" / f"{stem}.ply").vertices
            out[f"{name}/{stem}/input_vertices"] = np.asarray(v, np.float64)
            out[f"{name}/{stem}/labels"] = np.load(run / "labels" / f"{stem}.npy")
            sk = read_skeleton(run / "skeletons" / f"{stem}.json")
            out[f"{name}/{stem}/joints"] = np.asarray(sk.joints, np.float64)
            rot = np.full((15, 3, 3), np.nan)
            from meshlab_filters.model.body_model import PART_NAMES

            for i, part in enumerate(PART_NAMES):
                if part in (sk.rotations or {}):
                    rot[i] = np.asarray(sk.rotations[part], np.float64)
            out[f"{name}/{stem}/rotations"] = rot
        head, motion = _bvh_numbers(work / name / "motion.bvh")
        out[f"{name}/bvh_hierarchy"] = np.array(head)
        out[f"{name}/bvh_motion"] = motion
        out[f"{name}/height"] = np.array(float(json.loads((synth / "gt" / "meta.json").read_text())
                                               ["conventions"]["body_height"]))
        mlps = sorted((run / "projects").glob("*.mlp")) if (run / "projects").is_dir() else []
        out[f"{name}/n_projects"] = np.array(len(mlps))
    return out


#: Every how many-th input vertex is kept for the loose comparison (all of them enter the digest).
VERTEX_STRIDE = 25


def compact(key: str, value: np.ndarray) -> np.ndarray:
    """What the golden file keeps of an output for the loose comparison (its digest keeps it all)."""
    kind = key.rsplit("/", 1)[-1]
    if kind == "input_vertices":
        return np.asarray(value)[::VERTEX_STRIDE]
    if kind == "labels":
        return np.asarray(value).astype(np.int8)
    return np.asarray(value)


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(a.tobytes() + str(a.dtype).encode() + str(a.shape).encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def produced(tmp_path_factory):
    return run_pipeline(tmp_path_factory.mktemp("golden"))


@pytest.fixture(scope="module")
def golden():
    if not GOLDEN.exists():
        pytest.fail(f"{GOLDEN} is missing: record it with 'python {Path(__file__).name} --record'")
    with np.load(GOLDEN, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    return data


def test_same_keys(produced, golden):
    keys = {k for k in golden if not k.startswith("_")}
    assert set(produced) == keys, f"outputs differ in kind: {sorted(set(produced) ^ keys)[:10]}"


def test_outputs_match_the_golden_run(produced, golden):
    same_machine = str(golden["_fingerprint"]) == machine_fingerprint()
    problems = compare(produced, golden, same_machine=same_machine)
    assert not problems, ("same machine: " if same_machine else "another machine: ") + "; ".join(problems[:12])


def test_the_loose_comparison_accepts_this_run_and_refuses_a_changed_one(produced, golden):
    """The other-machine level, exercised here too: it passes this run and catches a real change."""
    assert compare(produced, golden, same_machine=False) == []
    changed = dict(produced)
    key = next(k for k in sorted(changed) if k.endswith("/labels"))
    changed[key] = np.where(changed[key] == 1, 2, changed[key])  # the head labelled chest
    height_key = key.split("/")[0] + "/height"
    jkey = key.replace("/labels", "/joints")
    changed[jkey] = changed[jkey] + 0.01 * float(golden[height_key])
    problems = compare(changed, golden, same_machine=False)
    assert any(p.startswith(jkey) for p in problems), problems
    assert any(p.startswith(key) for p in problems), problems  # the head is far more than 1 % of a body


def compare(produced: dict, golden: dict, *, same_machine: bool) -> list:
    """Problems found comparing a run with the golden file (empty: they agree)."""
    problems = []
    for key, want in sorted(golden.items()):
        if key.startswith("_") or key not in produced:
            continue
        got = produced[key]
        name = key.split("/")[0]
        height = float(golden[f"{name}/height"])
        if same_machine:
            if _digest(np.asarray(got)) != str(golden["_digest/" + key]):
                problems.append(f"{key}: not bit-identical")
            continue
        got = compact(key, got)
        # another CPU / BLAS: at the methods' accuracy
        kind = key.rsplit("/", 1)[-1]
        if kind == "labels":
            if got.shape != want.shape or np.mean(got == want) < 0.99:
                problems.append(f"{key}: {np.mean(got == want) if got.shape == want.shape else 'shape'} equal")
        elif kind in ("input_vertices", "joints"):
            if got.shape != want.shape or np.abs(got - want).max() > 0.005 * height:
                problems.append(f"{key}: off by more than 0.5 % of the height")
        elif kind == "rotations":
            both = ~np.isnan(got[:, 0, 0]) & ~np.isnan(want[:, 0, 0])
            d = np.einsum("pij,pkj->pik", got[both], want[both])
            ang = np.degrees(np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1)))
            if ang.size and ang.max() > 1.0:
                problems.append(f"{key}: a rotation differs by {ang.max():.2f} degrees")
        elif kind == "bvh_hierarchy":
            strip = lambda t: [w for w in str(t).split() if not w[0].isdigit() and w[0] != "-"]  # noqa: E731
            if strip(got) != strip(want):
                problems.append(f"{key}: another joint structure")
        elif kind == "bvh_motion":
            if got.shape != want.shape:
                problems.append(f"{key}: shape {got.shape} != {want.shape}")
        elif kind == "n_projects":
            if int(got) != int(want):
                problems.append(f"{key}: {int(got)} != {int(want)}")
    return problems


def main(argv=None) -> int:
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(description="record or check the golden pipeline outputs")
    parser.add_argument("--record", action="store_true", help="write tests/golden/pipeline.npz anew")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        data = run_pipeline(Path(tmp))
    if args.record:
        GOLDEN.parent.mkdir(exist_ok=True)
        stored = {"_fingerprint": np.array(machine_fingerprint())}
        for k, v in data.items():
            stored[k] = compact(k, v)
            stored["_digest/" + k] = np.array(_digest(np.asarray(v)))
        tmpfile = GOLDEN.with_suffix(".tmp.npz")
        np.savez_compressed(tmpfile, **stored)
        tmpfile.replace(GOLDEN)
        print(f"recorded {len(data)} outputs into {GOLDEN} ({GOLDEN.stat().st_size} bytes)")
    for k in sorted(data):
        if not k.startswith("_"):
            print(k, _digest(np.asarray(data[k])))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    raise SystemExit(main())
