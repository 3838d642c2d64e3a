"""Many sequences: a local process pool and a real Dask cluster on loopback give the same outputs."""
from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from meshlab_filters.pipeline.run_batch import BatchError, find_sequences, run_batch


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    from meshlab_filters.synthetic import generate_sequence

    root = tmp_path_factory.mktemp("sequences")
    for motion in ("arm_swing", "walk"):
        seq = generate_sequence(root / motion, motion=motion, frames=3, vertices=6000, cameras=8, seed=2, progress=False)
        shutil.copy(seq / "gt" / "skeletons" / "frame_0001.json", seq / "init_skeleton.json")
        shutil.rmtree(seq / "gt")  # a batch sees only what a studio would have
    return root


def _skeletons(out: Path) -> dict:
    return {str(p.relative_to(out)): json.loads(p.read_text()) for p in sorted(out.glob("*/skeletons/*.json"))}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_find_sequences(sequences, tmp_path):
    assert list(find_sequences(sequences)) == ["arm_swing", "walk"]
    with pytest.raises(BatchError, match="no sequences found"):
        find_sequences(tmp_path)


def test_process_pool_and_dask_cluster_agree(sequences, tmp_path):
    pytest.importorskip("distributed")
    local = run_batch(sequences, tmp_path / "local", workers=2, register=False, progress=False)
    assert local.ok, local.results
    port = _free_port()
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                                       "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        cluster = run_batch(sequences, tmp_path / "dask", scheduler=f"tcp://127.0.0.1:{port}", register=False, progress=False)
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    assert cluster.ok, cluster.results
    assert cluster.backend == "dask"
    a, b = _skeletons(tmp_path / "local"), _skeletons(tmp_path / "dask")
    assert len(a) == 6 and a == b
    report = json.loads((tmp_path / "dask" / "batch_report.json").read_text())
    assert set(report["sequences"]) == {"arm_swing", "walk"}


def test_unreachable_scheduler_is_a_clear_error(sequences, tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(BatchError, match="cannot reach the Dask scheduler"):
        run_batch(sequences, tmp_path / "x", scheduler=f"tcp://127.0.0.1:{_free_port()}", register=False, progress=False,
                  connect_timeout=2)
