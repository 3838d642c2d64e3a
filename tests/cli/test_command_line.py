"""The command line fits a person's habits: one output option, --version, help without arguments, a quiet
end on a closed pipe, counts said right, progress on all long work (bars that log lines do not break,
a line per step without a terminal), and the demo's own folders ignored by git."""
from __future__ import annotations

import importlib
import io
import json
import logging
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from meshlab_filters.cli.main import build_parser, main
from meshlab_filters.io.run_folder import natural_key
from meshlab_filters.pipeline.run_frames import RunSummary

from conftest import ground_truth_run

REPO = Path(__file__).resolve().parents[2]

#: subcommands that write files: each names its destination --out
WRITING_COMMANDS = ("run-preset", "demo", "synth", "init-skeleton", "track", "report", "export-bvh", "export-mlp",
                    "batch", "transfer")


def _subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return parser, action.choices


def _shown_options(subparser) -> set:
    return {o for a in subparser._actions if a.help != "==SUPPRESS==" for o in a.option_strings}


@pytest.fixture(scope="module")
def gt_run(tmp_path_factory):
    """A small synthetic sequence and a 'track' output folder made from its ground truth."""
    from meshlab_filters.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("cli_run")
    seq = generate_sequence(base / "seq", motion="arm_swing", frames=5, vertices=3000, cameras=8, seed=3, progress=False)
    return seq, ground_truth_run(seq, base / "run", areas=False)


def _copy_run(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest)
    return dest


class _TerminalStream(io.StringIO):
    """Standard error as a terminal: tqdm draws its bar, and log handlers write to the same stream."""

    def isatty(self):
        return True


@pytest.fixture
def terminal(monkeypatch, caplog):
    """``terminal()``: from now on stderr is a terminal with a console log handler on it (as ``basicConfig`` in
    the command line makes). Called in the test itself: pytest sets its own sys.stderr when the test starts."""
    stream = _TerminalStream()
    handler = logging.StreamHandler(stream)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    root = logging.getLogger()
    caplog.set_level(logging.INFO)

    def activate() -> _TerminalStream:
        monkeypatch.setattr(sys, "stderr", stream)
        root.addHandler(handler)
        return stream
    yield activate
    root.removeHandler(handler)


def _log_lines_start_clean(text: str, needle: str) -> list:
    """Lines holding ``needle`` whose visible text (after the last carriage return) does not start with it."""
    bad = []
    for line in text.split("\n"):
        if needle in line:
            visible = line.rsplit("\r", 1)[-1]
            if not visible.startswith(needle):
                bad.append(line[-120:])
    return bad


# ---------------------------------------------------------------------------------------------------------
# 8. one output option, --version, help, closed pipes, wording

def test_every_command_that_writes_names_its_destination_out_and_the_help_shows_one_way():
    _, commands = _subparsers()
    for name in WRITING_COMMANDS:
        assert "--out" in _shown_options(commands[name]), f"{name} has no --out"
    for name, sub in commands.items():
        shown = _shown_options(sub)
        assert "--output" not in shown, f"{name} --help still shows --output"
        assert "--out" in sub.format_help() or name not in WRITING_COMMANDS


def test_report_output_still_works_as_a_hidden_deprecated_alias(caplog):
    parser, commands = _subparsers()
    assert "--output" not in commands["report"].format_help()
    assert parser.parse_args(["report", "RUNDIR", "--out", "A"]).output == "A"
    caplog.set_level(logging.WARNING)
    args = parser.parse_args(["report", "RUNDIR", "--output", "B"])
    assert args.output == "B"
    assert any("--output is deprecated" in r.getMessage() and "--out" in r.getMessage() for r in caplog.records)


def test_export_bvh_writes_into_the_run_without_out_and_elsewhere_with_it(gt_run, tmp_path):
    _, run = gt_run
    run = _copy_run(run, tmp_path / "run")
    assert main(["export-bvh", str(run)]) == 0
    assert (run / "motion.bvh").read_text().startswith("HIERARCHY")
    assert main(["export-bvh", str(run), "--out", str(tmp_path / "m.bvh")]) == 0
    assert (tmp_path / "m.bvh").read_text().startswith("HIERARCHY")


def test_export_mlp_out_puts_the_projects_where_asked(gt_run, tmp_path):
    import pymeshlab

    _, run = gt_run
    run = _copy_run(run, tmp_path / "run")
    dest = tmp_path / "projects_elsewhere"
    assert main(["export-mlp", str(run), "--out", str(dest)]) == 0
    stems = sorted((p.stem for p in (run / "meshes").glob("*.ply")), key=natural_key)
    assert sorted(p.stem for p in dest.glob("*.mlp")) == sorted(stems)
    ms = pymeshlab.MeshSet()
    ms.load_project(str(dest / f"{stems[0]}.mlp"))      # the layers resolve from the new place
    assert ms.mesh_number() == 2 and ms.mesh(0).vertex_number() > 1000


def test_version_prints_the_installed_package_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"meshlab-filters {version('meshlab_filters')}\n"


def test_no_arguments_prints_the_help_and_exits_2(capsys):
    assert main([]) == 2
    out = capsys.readouterr().out
    assert out.startswith("usage: meshlab-filters")
    for name in ("demo", "track", "register", "report", "export-mlp"):
        assert name in out


def _run_into_closed_pipe(*argv) -> subprocess.CompletedProcess:
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written: every write fails with EPIPE
    try:
        proc = subprocess.run([sys.executable, "-m", "meshlab_filters.cli.main", *argv], stdout=w, stderr=subprocess.PIPE,
                              text=True, timeout=120, cwd=REPO)
    finally:
        os.close(w)
    return proc


def test_a_closed_pipe_ends_quietly():
    from meshlab_filters.meshlab.registry import filter_specs

    name = filter_specs()[0].name
    for argv in (["filters"], ["filters", name], ["presets"], ["track", "--help"]):
        proc = _run_into_closed_pipe(*argv)
        assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, (argv, proc.stderr[-800:])
        # 141 = 128 + SIGPIPE, as a shell reports for `yes | head`; argparse's help swallows the error itself
        assert proc.returncode == (0 if "--help" in argv else 141), (argv, proc.returncode, proc.stderr[-400:])


def test_a_closed_pipe_in_process_returns_141(monkeypatch):
    class Closed(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", Closed())
    assert main(["presets"]) == 141


def test_counts_are_said_right_whether_or_not_other_frames_succeeded():
    from meshlab_filters.cli.types import failures_summary, frames_summary, plural

    assert plural(1, "frame") == "1 frame" and plural(0, "frame") == "0 frames" and plural(2, "frame") == "2 frames"
    only = RunSummary(failed={"f1": "bad"})
    assert failures_summary(only, "tracked") == "no frame could be tracked: the only frame failed"
    assert failures_summary(RunSummary(failed={"a": "x", "b": "y"}), "tracked") == \
        "no frame could be tracked: all 2 frames failed"
    one_of_two = RunSummary(done=["f2"], failed={"f1": "bad"})
    assert failures_summary(one_of_two, "tracked") == "1 frame failed; the other 1 was tracked"
    many = RunSummary(done=["a", "b"], skipped=["c"], failed={"d": "x", "e": "y"})
    assert failures_summary(many, "tracked") == "2 frames failed; the other 3 were tracked"
    assert failures_summary(RunSummary(done=["a"]), "tracked") is None
    assert frames_summary(many, "tracked") == "5 frames: 2 tracked, 1 already done, 2 failed"
    assert frames_summary(RunSummary(done=["a"]), "tracked") == "1 frame: 1 tracked"


def _garbage_frames(folder: Path, n: int) -> Path:
    folder.mkdir()
    for i in range(1, n + 1):
        (folder / f"frame_{i:04d}.ply").write_text("not a mesh\n")
    return folder


@pytest.mark.parametrize("n", [1, 2])
def test_track_where_every_frame_fails_says_no_frame_could_be_tracked(tmp_path, caplog, n):
    caplog.set_level(logging.INFO)
    frames = _garbage_frames(tmp_path / "frames", n)
    assert main(["track", str(frames), "--out", str(tmp_path / "out")]) == 1
    text = "\n".join(r.getMessage() for r in caplog.records)
    expected = "the only frame failed" if n == 1 else f"all {n} frames failed"
    assert f"no frame could be tracked: {expected}" in text
    assert "the others were tracked" not in text and "1 frames" not in text


def test_run_preset_with_one_bad_frame_counts_the_other_right(tmp_path, caplog):
    from meshlab_filters.meshlab import adapter
    from tests.conftest import make_frame

    caplog.set_level(logging.INFO)
    frames = tmp_path / "frames"
    frames.mkdir()
    adapter.save_mesh(frames / "f1.ply", make_frame(1, subdiv=2))
    (frames / "f2.ply").write_text("not a mesh\n")
    assert main(["run-preset", "cleanup", str(frames), "--out", str(tmp_path / "out")]) == 0
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "2 frames: 1 processed, 1 failed" in text
    assert "1 frame failed; the other 1 was processed" in text
    assert "1 frames" not in text


# ---------------------------------------------------------------------------------------------------------
# 9. progress on all long work

def test_register_prints_a_summary_line_and_json_only_when_asked(gt_run, tmp_path, capsys, caplog):
    _, run = gt_run
    run = _copy_run(run, tmp_path / "run")
    caplog.set_level(logging.INFO)
    assert main(["register", str(run), "--window", "1", "--features", "20"]) == 0
    assert capsys.readouterr().out == ""                       # no raw JSON dump
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("register: 5 frames:")]
    assert len(lines) == 1 and "5 registered" in lines[0] and str(run / "skeletons") in lines[0]
    assert main(["register", str(run), "--window", "1", "--features", "20", "--force", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and json.loads(out[0])["frames"] == 5 and json.loads(out[0])["written"] == 5


def test_register_shows_progress_over_frames_and_pairs_without_a_terminal(gt_run, tmp_path, caplog, monkeypatch):
    from meshlab_filters import progress

    monkeypatch.setattr(progress, "MIN_LINE_SECONDS", 0.0)
    monkeypatch.setattr(sys, "stderr", io.StringIO())           # not a terminal
    _, run = gt_run
    run = _copy_run(run, tmp_path / "run")
    caplog.set_level(logging.INFO)
    assert main(["register", str(run), "--window", "2", "--features", "20"]) == 0
    text = [r.getMessage() for r in caplog.records if r.name == "meshlab_filters.progress"]
    assert "register: read: 5/5 frames" in [t.split(",")[0] for t in text]
    assert "register: features: 5/5 frames" in [t.split(",")[0] for t in text]
    counts = [tuple(map(int, m.groups())) for m in (re.match(r"register: (\d+)/(\d+) pairs", t) for t in text) if m]
    pairs = counts[-1][1]
    # 5 frames: the twists with t = 2 (4 + 3 pairs per part), the head with its icp_window 8 (4 + 3 + 2 + 1)
    assert counts[-1] == (pairs, pairs) and (pairs - 10) % 7 == 0 and 1 <= (pairs - 10) // 7 <= 15
    assert [k for k, _ in counts] == list(range(10, pairs, 10)) + [pairs]              # > 30 steps: one per 10
    assert main(["--no-progress", "register", str(run), "--window", "2", "--features", "20", "--force"]) == 0
    assert len([r for r in caplog.records if r.name == "meshlab_filters.progress"]) == len(text)


def test_no_progress_is_one_global_option_that_synth_keeps_too():
    parser = build_parser()
    assert parser.parse_args(["--no-progress", "synth", "--out", "x"]).no_progress is True
    assert parser.parse_args(["synth", "--out", "x", "--no-progress"]).no_progress is True
    assert parser.parse_args(["synth", "--out", "x"]).no_progress is False
    assert parser.parse_args(["--no-progress", "register", "RUNDIR"]).no_progress is True


def test_progress_without_a_terminal_is_a_line_per_step_or_per_ten(caplog, monkeypatch):
    from meshlab_filters import progress
    from meshlab_filters.progress import progress_bar

    monkeypatch.setattr(progress, "MIN_LINE_SECONDS", 0.0)
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    caplog.set_level(logging.INFO, logger="meshlab_filters.progress")
    assert list(progress_bar(range(3), desc="track")) == [0, 1, 2]
    with progress_bar(total=45, desc="register", unit="pair") as bar:
        for _ in range(45):
            bar.update(1)
    for _ in progress_bar(range(5), desc="quiet", enabled=False):
        pass
    heads = [r.getMessage().split(",")[0] for r in caplog.records]
    assert heads == ["track: 1/3 frames", "track: 2/3 frames", "track: 3/3 frames",
                     "register: 10/45 pairs", "register: 20/45 pairs", "register: 30/45 pairs", "register: 40/45 pairs",
                     "register: 45/45 pairs"]
    assert "s left" in caplog.records[0].getMessage() and "left" not in caplog.records[2].getMessage()


def test_progress_lines_are_at_most_one_a_second_but_the_last_is_always_said(caplog, monkeypatch):
    from meshlab_filters.progress import progress_bar

    monkeypatch.setattr(sys, "stderr", io.StringIO())
    caplog.set_level(logging.INFO, logger="meshlab_filters.progress")
    for _ in progress_bar(range(20), desc="fast"):
        pass
    assert [r.getMessage().split(",")[0] for r in caplog.records] == ["fast: 20/20 frames"]


def test_log_lines_do_not_break_into_the_bar_of_a_sequence_run(terminal, tmp_path):
    from meshlab_filters.io.run_folder import RunFolder
    from meshlab_filters.pipeline.run_frames import run_frames

    terminal = terminal()
    root_handlers = list(logging.getLogger().handlers)

    frames = []
    for i in range(1, 4):
        (tmp_path / "in").mkdir(exist_ok=True)
        p = tmp_path / "in" / f"f{i}.ply"
        p.write_text("x")
        frames.append(p)
    log = logging.getLogger("meshlab_filters.tracking.track_frame")

    def process(frame, stem):
        log.info("frame %s: done its work", stem)
        return {}

    with RunFolder(tmp_path / "out", command="test-stage", parameters={"a": 1}) as output:
        summary = run_frames(frames, output, process, desc="track", progress=None)
    assert len(summary.done) == 3
    text = terminal.getvalue()
    assert "track: 100%|" in text                                   # a bar was drawn
    assert text.count("INFO: frame") == 3
    assert _log_lines_start_clean(text, "INFO: frame") == []
    assert logging.getLogger().handlers == root_handlers            # console logging restored after the bar


def test_log_lines_do_not_break_into_the_bars_of_synth_register_and_batch(terminal, gt_run, tmp_path, monkeypatch):
    from meshlab_filters.registration import register_parts_over_time as rpt
    from meshlab_filters.pipeline import run_batch
    gs = importlib.import_module("meshlab_filters.synthetic.generate_sequence")

    terminal = terminal()
    root_handlers = list(logging.getLogger().handlers)

    def logged(module, name, message):  # the real function, with a log line in each call (inside the bar)
        real = getattr(module, name)

        def call(*a, **k):
            logging.getLogger(module.__name__).info(message)
            return real(*a, **k)
        monkeypatch.setattr(module, name, call)

    logged(gs, "generate_frame", "synth frame")
    logged(rpt, "register_icp", "icp pair")
    gs.generate_sequence(tmp_path / "seq", motion="arm_swing", frames=2, vertices=1500, cameras=6, seed=1, progress=None)
    _, run = gt_run
    assert main(["register", str(_copy_run(run, tmp_path / "run")), "--window", "1"]) == 0

    seqs = tmp_path / "seqs"
    for name in ("a", "b"):
        (seqs / name).mkdir(parents=True)
        (seqs / name / "f1.ply").write_text("x")

    def fake_sequence(name, frames_dir, out_dir, **kw):
        logging.getLogger("meshlab_filters.pipeline.run_batch").info("sequence %s: working", name)
        return {"sequence": name, "status": "done", "seconds": 0.0}

    monkeypatch.setattr(run_batch, "process_sequence", fake_sequence)
    run_batch.run_batch(seqs, tmp_path / "batch_out", workers=1, register=False)
    text = terminal.getvalue()
    for bar in ("synth arm_swing/procedural: 100%|", "register: read: 100%|", "register: features: 100%|",
                "register: 100%|", "batch: 100%|"):
        assert bar in text, bar
    for needle in ("INFO: synth frame", "INFO: icp pair", "INFO: sequence a: working", "INFO: a: done"):
        assert needle in text, needle
        assert _log_lines_start_clean(text, needle) == [], needle
    assert logging.getLogger().handlers == root_handlers


# ---------------------------------------------------------------------------------------------------------
# Also: the demo's folders are ignored; the generator's known defects are said once, at debug level

def test_the_demo_output_folders_are_ignored_by_git():
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    _, commands = _subparsers()
    default = next(a.default for a in commands["demo"]._actions if "--out" in a.option_strings)
    for folder in (default, "demo_out"):
        proc = subprocess.run(["git", "check-ignore", "-q", f"{folder}/run/report/index.html"], cwd=REPO)
        assert proc.returncode == 0, f"{folder}/ is not in .gitignore"


def _sphere_with_doubled_triangle():
    """A closed sphere with the synthetic generator's defect: two faces on the same three vertices, back to back."""
    from tests.conftest import unit_sphere

    v, f = unit_sphere(400)
    a, b, c = f[0]
    p = (v[a] + v[b]) / 2 + 0.01 * (v[a] + v[b])
    v = np.vstack([v, p])
    n = len(v) - 1
    return v, np.vstack([f, [[a, b, n], [b, a, n]]])


def test_demo_says_the_generators_known_defects_once_at_debug_level(caplog):
    from meshlab_filters.preprocessing.check_frame import check_frame
    from meshlab_filters.pipeline.demo import _known_defects_quiet

    v, f = _sphere_with_doubled_triangle()
    caplog.set_level(logging.INFO)
    check_frame(v, f, name="frame_0001.ply")
    loud = [r for r in caplog.records if r.levelno >= logging.INFO and re.search("duplicate faces|non-manifold",
                                                                                 r.getMessage())]
    assert len(loud) == 2  # what any other sequence is told
    caplog.clear()
    with _known_defects_quiet():
        for i in range(3):
            check_frame(v, f, name=f"frame_{i:04d}.ply")
    assert not [r for r in caplog.records if re.search("duplicate faces|non-manifold", r.getMessage())]
    caplog.clear()
    caplog.set_level(logging.DEBUG)
    with _known_defects_quiet():
        for i in range(3):
            check_frame(v, f, name=f"frame_{i:04d}.ply")
    about = [r for r in caplog.records if "known defects" in r.getMessage()]
    assert len(about) == 1 and about[0].levelno == logging.DEBUG and "doubled triangle" in about[0].getMessage()
    demoted = [r for r in caplog.records if r.name == "meshlab_filters.preprocessing.check_frame"
               and re.search("duplicate faces|non-manifold", r.getMessage())]
    assert len(demoted) == 6 and all(r.levelno == logging.DEBUG for r in demoted)
    check_frame(v, f, name="after.ply")   # outside the demo the check speaks as before
    assert [r.levelname for r in caplog.records if r.getMessage().startswith("after.ply")
            and re.search("duplicate faces|non-manifold", r.getMessage())] == ["INFO", "WARNING"]


def test_a_command_module_that_fails_to_import_is_an_error_not_a_missing_subcommand(monkeypatch):
    cli_main = importlib.import_module("meshlab_filters.cli.main")  # the module (the package exports main())
    assert all(module.startswith("meshlab_filters.cli.") for _, module, _ in cli_main.COMMANDS)
    real = importlib.import_module

    def broken(name, *args, **kwargs):
        if name == "meshlab_filters.cli.register":
            raise ImportError("No module named 'a_missing_dependency'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(importlib, "import_module", broken)
    with pytest.raises(ImportError, match="subcommand register: cannot import meshlab_filters.cli.register: "
                                          "No module named 'a_missing_dependency'"):
        cli_main.build_parser()
