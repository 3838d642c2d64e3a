"""The GUI screenshots script applies our segmentation from MeshLab's menu (issue 13, item 7).

``meshlab_plugin/screenshots.sh`` drives MeshLab 2020.09 under Xvfb. It must
find the menu entry of the filter by name (a fixed screen position opened
"Select by Face Quality" once a ninth filter shifted the menu) and check every
step. Skipped, with the reason, without MeshLab, the installed bridge plugin,
xdotool, ImageMagick or the accessibility tools (not installed by ``.ci/run``).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshlab_filters.meshlab import plugin_build as mpc

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "meshlab_plugin" / "screenshots.sh"
SHOTS = ("meshlab_gui_filters_menu.png", "meshlab_gui_parameters.png", "meshlab_gui_segmented.png")


def _missing() -> list[str]:
    tools = ("meshlab", "Xvfb", "xdotool", "import", "compare", "dbus-run-session")
    missing = [t for t in tools if not shutil.which(t)]
    if not Path("/usr/libexec/at-spi-bus-launcher").is_file():
        missing.append("at-spi2-core")
    if subprocess.run(["/usr/bin/python3", "-c", "import pyatspi"], capture_output=True).returncode != 0:
        missing.append("python3-pyatspi")
    if not (mpc.DEBIAN_PLUGIN_DIR / mpc.PLUGIN_FILE).is_file():
        missing.append("the installed bridge plugin (meshlab-filters meshlab-plugin install)")
    return missing


pytestmark = pytest.mark.skipif(bool(_missing()), reason=f"GUI screenshots need: {', '.join(_missing())}")


@pytest.fixture(scope="module")
def frame(tmp_path_factory) -> Path:
    """The documented frame: ``meshlab-filters synth --motion arm_swing --frames 1 --vertices 8000``."""
    from meshlab_filters.meshlab import adapter
    from meshlab_filters.model.mesh_data import MeshData
    from meshlab_filters.synthetic import generate_frame

    fr = generate_frame(1, motion="arm_swing", frames=1, vertices=8000)
    path = tmp_path_factory.mktemp("frame") / "frame_0001.ply"
    adapter.save_mesh(path, MeshData(fr.vertices, fr.faces))
    return path


def _picture(path: Path) -> np.ndarray:
    import matplotlib.image

    return np.asarray(matplotlib.image.imread(str(path)))[..., :3]


def test_the_screenshots_script_applies_the_segmentation_from_the_menu(frame, tmp_path):
    out = tmp_path / "docs"
    env = dict(os.environ, PYTHON=sys.executable)
    proc = subprocess.run(["bash", str(SCRIPT), str(frame), str(out)], capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert sorted(p.name for p in out.iterdir()) == sorted(SHOTS)  # and nothing else (no temporary folder left)
    # every registry filter was found in the submenu of its category
    assert "Filters > Quality Measure and Computations: Segmentation: Hierarchical Skeleton-based" in proc.stdout
    assert "Filters > Remeshing, Simplification and Reconstruction: Align: Normal-Weighted ICP" in proc.stdout
    menu, params, segmented = (_picture(out / name) for name in SHOTS)
    assert menu.shape == params.shape == segmented.shape == (860, 1280, 3)
    # the filter ran: the segmented picture is not the parameter one (the issue: identical warnings)
    changed = np.any(np.abs(params - segmented) > 0.05, axis=-1)
    assert changed.mean() > 0.02
    # ... in the 3D view right of the dialog, where the body is recoloured (measured: 16 % of that region)
    assert changed[75:720, 370:855].mean() > 0.08
    # ... and the dialog itself did not change (it is the filter's, left open after Apply)
    assert changed[:490, :360].mean() < 0.01


def test_a_frame_that_is_not_there_is_refused_before_meshlab_starts(tmp_path):
    proc = subprocess.run(["bash", str(SCRIPT), str(tmp_path / "nope.ply"), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "expected a mesh file, found no file" in proc.stderr
    assert not (tmp_path / "out").exists()
