"""The MeshLab plugin's menus and its documentation agree with the code (issue 13, item 7).

Each filter shows in MeshLab's Filters submenu of its registry category; the
install instructions, ``.ci/run`` and the prerequisite errors name the same
Debian packages; the docs state no filter or test counts that the code does not.
"""
from __future__ import annotations

import logging
import re
from pathlib import Path

import pytest

from meshlab_filters.meshlab import plugin_build as mpc
from meshlab_filters.meshlab import plugin_bridge
from meshlab_filters.meshlab.registry import filter_specs

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "MESHLAB_PLUGIN.md"


def test_every_filter_shows_in_the_meshlab_menu_of_its_category():
    menus = set(plugin_bridge.MESHLAB_MENU.values())
    for spec in filter_specs():
        assert spec.category.strip().lower() in plugin_bridge._CATEGORY_CLASS, spec.category  # no silent fallback
        if spec.category in menus:  # a MeshLab menu title: that very menu
            assert plugin_bridge.meshlab_menu(spec.category) == spec.category, spec.name
    align = next(s for s in filter_specs() if s.name == "compute_matrix_by_normal_weighted_icp")
    assert align.category == "Alignment and Registration"
    # MeshLab has no alignment menu; MeshLab 2025.07 files its own ICP filters under Remeshing
    assert plugin_bridge.meshlab_menu(align.category) == "Remeshing, Simplification and Reconstruction"
    described = {d["name"]: d for d in plugin_bridge.describe_filters()}
    assert described[align.name]["filter_class"] == "Remeshing"
    assert described[align.name]["class_bits"] == plugin_bridge.FILTER_CLASS_BITS["Remeshing"]


def test_a_category_meshlab_has_no_menu_for_goes_to_quality_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING, logger="meshlab_filters.meshlab.plugin_bridge"):
        assert plugin_bridge.meshlab_filter_class("Motion Capture (test)") == "Quality"
    assert "'Motion Capture (test)' is not one of MeshLab's Filters menus" in caplog.text


def _apt_packages(text: str) -> set[str]:
    """The packages of the first ``apt-get install`` command in ``text`` (with its continuation lines)."""
    m = re.search(r"apt-get\b[^\n]*?\binstall\b((?:[^\n]*\\\n)*[^\n]*)", text)
    assert m, "no apt-get install line"
    words = m.group(1).replace("\\\n", " ").split()
    return {w for w in words if re.fullmatch(r"[a-z0-9][a-z0-9.+-]+", w) and w not in ("-y", "-q", "-qq")}


def test_the_docs_ci_and_errors_name_the_same_debian_packages(monkeypatch):
    build_section = DOC.read_text(encoding="utf-8").split("## Build and install", 1)[1]
    documented = _apt_packages(build_section)
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    ci_meshlab = _apt_packages(ci[ci.index("DEBIAN_FRONTEND=noninteractive apt-get install -y -qq meshlab"):])
    assert documented == ci_meshlab
    assert {"dpkg-dev", "libqt5opengl5-dev", "python3-dev", "meshlab", "cmake"} <= documented
    # the error for missing Qt development files names packages the docs install
    monkeypatch.delenv("Qt5_DIR", raising=False)
    monkeypatch.setattr(mpc, "_which", lambda tool, hint: f"/usr/bin/{tool}")
    real_is_file = Path.is_file
    monkeypatch.setattr(Path, "is_file", lambda self: False if self.name == "Qt5Config.cmake" else real_is_file(self))
    with pytest.raises(mpc.PrerequisiteError, match="Qt 5 development files not found") as err:
        mpc.check_prerequisites("meshlab")
    named = set(re.search(r"apt-get install ([a-z0-9 .+-]+)", str(err.value)).group(1).split())
    assert named and named <= documented, named - documented


def test_the_docs_state_no_stale_counts_and_no_unwired_subcommand():
    from meshlab_filters.cli.main import build_parser

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    plugin_section = readme[readme.index("## In the MeshLab GUI"):readme.index("## Layout")]
    for text in (DOC.read_text(encoding="utf-8"), plugin_section):
        for n in re.findall(r"\b(\d+) (?:registry |custom )?filters\b", text):
            assert int(n) == len(filter_specs()), f"the docs say {n} filters, the registry has {len(filter_specs())}"
        assert not re.search(r"\(\d+ tests\)", text), "a test count in the docs goes stale: state none"
        assert "needs the subcommand wired" not in text
    args = build_parser().parse_args(["meshlab-plugin", "status"])
    assert args.plugin_command == "status"
