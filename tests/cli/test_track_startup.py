"""Start-up of ``track`` (issue 15): ``track --help`` and everything ``track`` imports before it reads
its first frame load neither pymeshlab nor scipy (they come with the first frame that needs them)."""
from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("pymeshlab", "scipy", "scipy.spatial", "scipy.sparse")


def _modules_after(code: str) -> dict:
    probe = (f"import sys, json\n{code}\n"
             f"print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_track_help_loads_neither_pymeshlab_nor_scipy():
    loaded = _modules_after("from meshlab_filters.cli.main import main\n"
                            "try:\n    main(['track', '--help'])\nexcept SystemExit:\n    pass")
    assert not any(loaded.values()), loaded


def test_what_track_imports_before_its_first_frame_loads_neither_pymeshlab_nor_scipy():
    loaded = _modules_after("import meshlab_filters.cli.main, meshlab_filters.cli.track\n"
                            "import meshlab_filters.pipeline.track_folder")
    assert not any(loaded.values()), loaded


def test_a_command_built_alone_has_its_options_and_the_others_are_still_listed():
    from meshlab_filters.cli.main import COMMANDS, build_parser

    parser = build_parser(only="track")
    args = parser.parse_args(["track", "F", "--out", "O", "--follow", "--idle", "2"])
    assert args.follow and args.idle == 2.0 and args.settle == 0.2
    names = set(parser._subparsers._group_actions[0].choices)
    assert names == {name for name, _, _ in COMMANDS}
