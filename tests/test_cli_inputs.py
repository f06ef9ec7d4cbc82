"""Bad input over the command line: a folder, a FIFO, an empty file, random bytes or a missing
file where a command expects a file is one line on stderr and a bad-input exit status, with
nothing written, no traceback and no hang; a full disk under an output is one line too; a closed
stdout ends a command quietly with its own status.

The table of bad inputs runs over every command of ``dflog.app.cli.COMMANDS`` (each sub-command
of one that has them), so a command is covered the day it is added; each run is a process of
its own, so a hang fails its case instead of stopping the suite."""

from __future__ import annotations

import argparse
import ast
import importlib
import os
import random
import re
import resource
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import pytest

from analysis.metrics import METRIC_NAMES
from dflog.app.cli import COMMANDS, main
from dflog.errors import ConfigError, RecordingError
from dflog.world.blueprint import load_blueprint

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"
MAPPING = REPO / "recorders" / "importers" / "examples" / "pioneer8" / "mapping.toml"
PATIENCE_S = 300  # only how long a hung command may take to be noticed, not a speed bound


def dflog(argv: list[str], folder: Path, **options: object) -> subprocess.CompletedProcess:
    """``dflog argv`` as a process of its own in ``folder``; a hang fails at PATIENCE_S."""
    return subprocess.run([sys.executable, "-m", "dflog.app.cli", *argv], cwd=folder,
                          capture_output=True, text=True, timeout=PATIENCE_S,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, **options)


@pytest.mark.parametrize(("argv", "what"), [
    (["import", "table", "{folder}", "--out", "out.mcap"], "table mapping"),
    (["build", str(SHIPPED), "--config", "{folder}", "--out", "out"], "build configuration"),
    (["record", "--rig", "{folder}", "--out", "out.mcap"], "rig file"),
    (["emulate", "{folder}"], "rig file"),
])
def test_a_folder_given_as_a_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture,
                                              monkeypatch: pytest.MonkeyPatch, argv: list[str],
                                              what: str) -> None:
    folder = tmp_path / "given"
    folder.mkdir()
    monkeypatch.chdir(tmp_path)
    argv = [word.format(folder=folder) for word in argv]
    assert main(argv) == ConfigError.exit_code
    err = capsys.readouterr().err
    assert err == f"dflog {argv[0]}: error: {folder}: a folder, expected a {what} (a regular " \
                  "file)\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["given"]


def closed_stdout(argv: list[str], folder: Path) -> tuple[int, str]:
    """``dflog argv`` whose stdout is a pipe nobody reads (closed before the command prints, as
    ``| head -1`` closes it after one line): its exit status and stderr."""
    process = subprocess.Popen([sys.executable, "-m", "dflog.app.cli", *argv], cwd=folder,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONPATH": str(REPO)})
    process.stdout.close()  # type: ignore[union-attr]
    try:
        _, err = process.communicate(timeout=PATIENCE_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    return process.returncode, err


def test_a_closed_stdout_ends_info_quietly_with_its_status(tmp_path: Path) -> None:
    assert closed_stdout(["info", str(SHIPPED)], tmp_path) == (0, "")
    missing = tmp_path / "missing.mcap"
    assert closed_stdout(["info", str(missing)], tmp_path) == (
        4, f"dflog info: error: {missing}: no such recording\n")


def test_a_closed_stdout_loses_no_result_of_metrics(tmp_path: Path) -> None:
    """dflog metrics prints Table 1 before it writes its files: the files are still written."""
    status, err = closed_stdout(["metrics", str(SHIPPED), "--out", "m.csv", "--no-progress",
                                 "--workers", "1", "--grids", "fused"], tmp_path)
    blocks = len(load_blueprint(SHIPPED.parent / "blueprint.toml").samples)
    assert (status, err) == (0, f"1 recording(s), {len(METRIC_NAMES)} metric rows, {blocks} "
                                "Table 1 rows -> m.csv\n")  # one grid: a row per metric
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv", "m.table1.csv",
                                                          "m.table1.md"]
    assert (tmp_path / "m.table1.md").read_text().startswith("|")


def _small_files() -> None:
    """No file of this process may grow beyond 64 kB (a full disk, for root as for anyone):
    a write beyond fails with EFBIG (Python ignores SIGXFSZ)."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (64_000, 64_000))


def test_a_build_that_cannot_be_written_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "build"
    done = dflog(["build", str(SHIPPED), "--out", str(out)], tmp_path, preexec_fn=_small_files)
    assert (done.returncode, done.stdout) == (2, "")
    assert done.stderr == (f"dflog build: error: {out}: cannot write the build (File too "
                           "large); the output is as it was\n")
    assert list(tmp_path.iterdir()) == []


def assert_refused(argv: list[str], status: int, error: str, capsys: pytest.CaptureFixture,
                   folder: Path, kept: list[str]) -> None:
    """``dflog argv`` ends with ``status``, prints nothing but the one ``error`` line and leaves
    ``folder`` holding only ``kept``."""
    assert main(argv) == status
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == error
    assert sorted(p.name for p in folder.iterdir()) == kept


@pytest.mark.parametrize("command", [["metrics", "--out", "m.csv"],
                                     ["tune", "--sensor", "sonar", "--out", "t.toml"]])
def test_a_fifo_among_the_recordings_is_called_what_it_is(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch,
        command: list[str]) -> None:
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    monkeypatch.chdir(tmp_path)
    assert_refused([command[0], str(fifo), *command[1:]], RecordingError.exit_code,
                   f"dflog {command[0]}: error: {fifo}: a named pipe (FIFO), expected a "
                   "recording (.mcap file) (a regular file)\n", capsys, tmp_path, ["pipe.mcap"])


def test_tune_checks_every_recording_before_it_builds_one(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(SHIPPED.read_bytes()[:-100])
    monkeypatch.chdir(tmp_path)
    assert_refused(["tune", str(SHIPPED), str(cut), "--sensor", "sonar", "--out", "t.toml"],
                   RecordingError.exit_code,
                   f"dflog tune: error: {cut}: truncated recording: no MCAP footer at the end "
                   f"(the writer did not finish, e.g. it crashed); run `dflog recover {cut} "
                   "FIXED.mcap` to rebuild it\n", capsys, tmp_path, ["cut.mcap"])


def test_a_sample_block_outside_the_grid_is_refused_before_a_build(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    samples = tmp_path / "samples.toml"
    samples.write_text('[[sample]]\nname = "P1"\nrow = 10\ncol = 40\nrows = 2\ncols = 68\n'
                       'truth = "occupied"\n\n[[sample]]\nname = "far"\nrow = 135\ncol = 10\n'
                       'rows = 10\ncols = 4\ntruth = "free"\n')
    monkeypatch.chdir(tmp_path)
    assert_refused(["metrics", str(SHIPPED), "--out", "m.csv", "--samples", str(samples),
                    "--workers", "1", "--no-progress"], 2,
                   f"dflog metrics: error: {samples}: sample far (row 135, col 10, 10 x 4 "
                   f"cells) lies outside the blueprint grid of {SHIPPED}: expected rows 0..139 "
                   "and cols 0..159 (x -0.5..7.5 m, y -0.5..6.5 m)\n", capsys, tmp_path,
                   ["samples.toml"])


def test_metrics_refuses_a_bad_recording_alone_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(SHIPPED.read_bytes()[:-100])
    monkeypatch.chdir(tmp_path)
    assert_refused(["metrics", str(cut), "--out", "m.csv", "--workers", "1", "--no-progress"],
                   RecordingError.exit_code,
                   f"dflog metrics: error: {cut}: truncated recording: no MCAP footer at the "
                   f"end (the writer did not finish, e.g. it crashed); run `dflog recover {cut} "
                   "FIXED.mcap` to rebuild it\n", capsys, tmp_path, ["cut.mcap"])


# --- one table of bad inputs over every command the command line registers -----------------

# commands without a file argument, by name, with why
NO_FILE_ARGUMENT = {
    "demo": "runs on the shipped sample data, takes no input file",
    "bench": "times named suites on generated data, takes no input file",
    "rigs": "lists the built-in rigs, takes no input file",
}
# commands whose first file argument is an option (no positional names a file)
FILE_OPTION = {"record": "--rig"}
SUFFIX = re.compile(r"\.(mcap|toml|yaml|parquet|csv|md|png|rrd|log)\b")
GOOD_FILES = {".toml": REPO / "recordings" / "env1" / "blueprint.toml", ".mcap": SHIPPED}
RANDOM_BYTES = random.Random(23).randbytes(4096)  # the same bytes on every run


def _suffix(action: argparse.Action) -> str:
    """The file suffix an argument's metavar or help names first ("" for none)."""
    found = SUFFIX.search(f"{action.metavar or ''} {action.help or ''}")
    return found.group(0) if found else ""


def _invocations() -> list[tuple[list[str], argparse.Action, list[argparse.Action]]]:
    """(the command words, its first file argument, the other arguments it requires) of every
    command in the registry, a command with sub-commands (dflog import FORMAT) once for each."""
    found = []

    def visit(words: list[str], parser: argparse.ArgumentParser) -> None:
        subcommands = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        for action in subcommands:
            for name, sub in action.choices.items():
                visit([*words, name], sub)
        if subcommands:
            return
        needed = [a for a in parser._actions
                  if not a.option_strings or (a.required and a.option_strings)]
        option = FILE_OPTION.get(words[0])
        first = next(a for a in needed if option in a.option_strings) if option else \
            next((a for a in needed if not a.option_strings), None)
        assert first is not None, f"dflog {' '.join(words)}: no file argument; name it in " \
                                  "NO_FILE_ARGUMENT with the reason, or in FILE_OPTION"
        found.append((words, first, [a for a in needed if a is not first]))

    for name, (module_name, _) in COMMANDS.items():
        if name in NO_FILE_ARGUMENT:
            continue
        parser = argparse.ArgumentParser(prog=f"dflog {name}")
        importlib.import_module(module_name).configure(parser)
        visit([name], parser)
    return found


def _argv(words: list[str], first: argparse.Action, others: list[argparse.Action],
          bad: Path, folder: Path) -> list[str]:
    """The command line: the bad input as ``first``, a good value for every other argument it
    requires (outputs inside ``folder``, the first of a choice, a shipped file)."""
    def value(action: argparse.Action) -> str:
        if action is first:
            return str(bad)
        if action.dest.startswith("out"):
            return str(folder / f"out{_suffix(action)}")
        if action.choices:
            return str(next(iter(action.choices)))
        return str(GOOD_FILES.get(_suffix(action), SHIPPED))

    argv = list(words)
    for action in [first, *others]:
        argv += [value(action)] if not action.option_strings else \
            [action.option_strings[0], value(action)]
    return argv


BAD_INPUTS = ("fifo", "folder", "empty", "random", "missing")


def _make_bad(kind: str, path: Path) -> None:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(RANDOM_BYTES)


@pytest.mark.parametrize("kind", BAD_INPUTS)
@pytest.mark.parametrize(("words", "first", "others"),
                         [pytest.param(*case, id=" ".join(case[0])) for case in _invocations()])
def test_every_command_refuses_a_bad_first_file_in_one_line(
        tmp_path: Path, words: list[str], first: argparse.Action,
        others: list[argparse.Action], kind: str) -> None:
    bad = tmp_path / f"input{_suffix(first)}"
    _make_bad(kind, bad)
    before = sorted(p.name for p in tmp_path.iterdir())
    done = dflog(_argv(words, first, others, bad, tmp_path), tmp_path)
    # a bad-input status of the error tree: 2, or 3 to 5 for a rig, a recording, a device
    assert done.returncode in (2, 3, 4, 5), done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1, done.stderr
    assert done.stderr.startswith(f"dflog {words[0]}: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


# --- the rest of the table: a cut file, an unwritable output, a closed stdout, NaN and inf ----

class Run(NamedTuple):
    """The cheapest run of one command that succeeds: its first file (a key of the ``inputs``
    fixture, None for a command without one), its command line (``{input}`` the first file,
    ``{out}`` the output, ``{map}`` the sample map) and its output's name (None: it writes
    nothing), and the status the command ends with when its first file is cut in half: a
    refusal, or 0 where a cut input is still a whole one of its kind (a CARMEN log loses its
    last lines; recover exists to read cut recordings)."""

    input: str | None
    argv: tuple[str, ...]
    out: str | None
    cut_status: int | None = None


BLUEPRINT = REPO / "recordings" / "env1" / "blueprint.toml"
EMULATED_RIG = REPO / "recorders" / "rigs" / "emulated.toml"
# every invocation of the command line (each sub-command of import): a new command fails
# test_every_command_has_a_run until it is given one here
RUNS: dict[str, Run] = {
    "demo": Run(None, ("--out", "{out}"), "demo"),
    "bench": Run(None, ("--quick", "--only", "carmen"), None),
    "rigs": Run(None, (), None),
    "info": Run("recording", ("{input}",), None, 4),
    "recover": Run("recording", ("{input}", "{out}"), "r.mcap", 0),
    "cut": Run("recording", ("{input}", "--end", "5", "--out", "{out}"), "c.mcap", 4),
    "simulate": Run("blueprint", ("{input}", "--duration", "2", "--out", "{out}"), "s.mcap", 3),
    "record": Run("rig", ("--rig", "{input}", "--duration", "1", "--out", "{out}"), "r.mcap", 3),
    "emulate": Run("rig", ("{input}", "--duration", "0.5", "--dir", "{out}"), "devices", 3),
    "import carmen": Run("log", ("{input}", "--out", "{out}"), "c.mcap", 0),
    "import rosbag": Run("recording", ("{input}", "--out", "{out}"), "b.mcap", 2),
    "import ros2": Run("recording", ("{input}", "--out", "{out}"), "b.mcap", 2),
    "import table": Run("mapping", ("{input}", "--out", "{out}"), "t.mcap", 3),
    "build": Run("recording", ("{input}", "--resolution", "0.2", "--out", "{out}"), "b", 4),
    "view": Run("recording", ("{input}", "--resolution", "0.2", "--out", "{out}"), "v.rrd", 4),
    # the blueprint's sample blocks need its own cell size
    "metrics": Run("recording", ("{input}", "--grids", "fused", "--workers", "1",
                                 "--no-progress", "--out", "{out}"), "m.csv", 4),
    "study": Run("spec", ("{input}", "--workers", "1", "--no-figures", "--no-progress",
                          "--out", "{out}"), "study", 2),
    "figure": Run("recording", ("{input}", "--resolution", "0.2", "--out", "{out}"), "f.png",
                  4),
    "score": Run("map", ("{input}", "--blueprint", str(BLUEPRINT), "--out", "{out}"), "s.md",
                 2),
    "compare": Run("map", ("{input}", "{map}", "--figure", "{out}"), "c.png", 2),
    "tune": Run("recording", ("{input}", "--sensor", "sonar", "--resolution", "0.2",
                              "--edge-step", "0.5", "--output-step", "0.5", "--out", "{out}"),
                "t.toml", 4),
}


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A good first file of each kind, each alone in its folder with the files it names (a
    mapping's tables, a map's image): a 20-second part of env1 (with its rig and blueprint), a
    CARMEN log's first 300 lines, the pioneer8 table, a map_server map built from the part, a
    study of the part, the emulated rig and env1's blueprint."""
    import gzip
    import shutil

    from analysis.rebuild.config import BuildConfig
    from analysis.rebuild.result import build_maps
    from dflog.recording.cut import cut_recording
    from dflog.recording.selection import WindowRequest

    root = tmp_path_factory.mktemp("inputs")
    folders = {name: root / name for name in ("recording", "log", "mapping", "map", "spec",
                                              "rig", "blueprint", "build")}
    for folder in folders.values():
        folder.mkdir()
    part = folders["recording"] / "part.mcap"
    cut_recording(SHIPPED, part, window=WindowRequest.parse(None, "20"))
    with gzip.open(REPO / "recordings" / "carmen" / "intel-corrected.log.gz", "rt") as log:
        lines = [line for _, line in zip(range(300), log, strict=False)]
    (folders["log"] / "intel.log").write_text("".join(lines))
    for table in MAPPING.parent.iterdir():
        shutil.copy(table, folders["mapping"])
    build_maps(part, BuildConfig(resolution=0.2), folders["build"] / "maps")
    for suffix in (".yaml", ".pgm"):
        shutil.copy(folders["build"] / "maps" / f"fused{suffix}", folders["map"])
    (folders["spec"] / "study.toml").write_text(
        f'[study]\nname = "part"\nmetrics = ["f1"]\n[[configuration]]\nname = "df"\n'
        f'[recordings]\nfiles = ["{part}"]\n')
    shutil.copy(EMULATED_RIG, folders["rig"])
    shutil.copy(BLUEPRINT, folders["blueprint"])
    return {"recording": part, "log": folders["log"] / "intel.log",
            "mapping": folders["mapping"] / "mapping.toml",
            "map": folders["map"] / "fused.yaml", "spec": folders["spec"] / "study.toml",
            "rig": folders["rig"] / "emulated.toml",
            "blueprint": folders["blueprint"] / "blueprint.toml"}


def _run_argv(name: str, run: Run, first: Path | None, out: Path | None,
              inputs: dict[str, Path]) -> list[str]:
    """``run``'s command line with ``first`` as its first file and ``out`` as its output."""
    words = {"{input}": str(first), "{out}": str(out), "{map}": str(inputs["map"])}
    return [*name.split(), *(words.get(word, word) for word in run.argv)]


def _tree(folder: Path) -> list[str]:
    """Every path under ``folder``, relative, sorted: what a refused run must leave as it was."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _assert_one_line(done: subprocess.CompletedProcess, name: str) -> None:
    assert done.returncode in (2, 3, 4, 5), done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1, done.stderr
    assert done.stderr.startswith(f"dflog {name.split()[0]}: error: "), done.stderr


def test_every_command_has_a_run() -> None:
    """Every command the command line registers (each sub-command of import) has its row in
    RUNS, and RUNS names none that is gone: the rows below then cover a command the day it is
    added."""
    registered = {" ".join(words) for words, _, _ in _invocations()} | set(NO_FILE_ARGUMENT)
    assert set(RUNS) == registered


WITH_INPUT = [name for name, run in RUNS.items() if run.input is not None]
WITH_OUTPUT = [name for name, run in RUNS.items() if run.out is not None]


@pytest.mark.parametrize("name", WITH_INPUT)
def test_every_command_refuses_a_cut_first_file_or_reads_what_is_whole(
        tmp_path: Path, inputs: dict[str, Path], name: str) -> None:
    run = RUNS[name]
    good = inputs[run.input]  # type: ignore[index]
    given = tmp_path / "given"
    given.mkdir()
    for companion in good.parent.iterdir():  # a mapping's tables, a map's image
        if companion != good:
            (given / companion.name).write_bytes(companion.read_bytes())
    data = good.read_bytes()
    (given / good.name).write_bytes(data[:len(data) // 2])
    before = _tree(tmp_path)
    done = dflog(_run_argv(name, run, given / good.name, tmp_path / str(run.out), inputs),
                 tmp_path)
    assert done.returncode == run.cut_status, done.stderr
    if run.cut_status:
        _assert_one_line(done, name)
        assert _tree(tmp_path) == before
    else:
        assert "Traceback" not in done.stderr, done.stderr


@pytest.mark.parametrize("name", WITH_OUTPUT)
def test_every_command_refuses_an_output_it_cannot_write_before_it_starts(
        tmp_path: Path, inputs: dict[str, Path], name: str) -> None:
    """The output's folder is a regular file: nothing can be made in it, by root either (a
    folder without write permission would not stop root, whom CI runs as). The refusal comes
    before the work, in one line, and leaves everything as it was."""
    run = RUNS[name]
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder\n")
    first = None if run.input is None else inputs[run.input]
    done = dflog(_run_argv(name, run, first, blocked / str(run.out), inputs), tmp_path)
    assert done.returncode == 2, done.stderr
    _assert_one_line(done, name)
    assert _tree(tmp_path) == ["a-file"] and blocked.read_text() == "not a folder\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a folder without write "
                    "permission; the regular-file folder above covers root")
@pytest.mark.parametrize("name", WITH_OUTPUT)
def test_every_command_refuses_a_folder_without_write_permission(
        tmp_path: Path, inputs: dict[str, Path], name: str) -> None:
    run = RUNS[name]
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        first = None if run.input is None else inputs[run.input]
        done = dflog(_run_argv(name, run, first, locked / str(run.out), inputs), tmp_path)
        assert done.returncode == 2, done.stderr
        _assert_one_line(done, name)
        assert _tree(tmp_path) == ["locked"]
    finally:
        locked.chmod(0o755)


@pytest.mark.parametrize("name", list(RUNS))
def test_every_command_ends_quietly_with_its_status_on_a_closed_stdout(
        tmp_path: Path, inputs: dict[str, Path], name: str) -> None:
    """``dflog CMD ... | head -0``: the run still succeeds, writes its output and says nothing
    of the closed pipe."""
    run = RUNS[name]
    first = None if run.input is None else inputs[run.input]
    out = tmp_path / str(run.out)
    status, err = closed_stdout(_run_argv(name, run, first, out, inputs), tmp_path)
    assert status == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    if run.out is not None:
        assert out.exists()


# --- one path in and out: command modules leave files to the shared helpers ------------------

COMMANDS_DIR = REPO / "dflog" / "app" / "commands"
# the helpers that hand a command the temporary path it writes into (dflog.world.output_files,
# and the .rrd of a followed view, analysis.view.render.rrd_output, which is output_file's)
OUTPUT_HELPERS = {"output_file", "output_folder", "results_into", "rrd_output"}
# methods and functions that touch a file by its path (Path's, numpy's, polars', matplotlib's,
# Rerun's, shutil's, the os module's)
FILE_CALLS = {"open", "write_text", "write_bytes", "read_text", "read_bytes", "mkdir", "touch",
              "unlink", "rmdir", "savefig", "save", "savez", "write_csv", "write_parquet",
              "read_csv", "read_parquet", "load", "rmtree", "copy", "copyfile", "copytree",
              "move", "replace", "rename"}
MODULE_ONLY = {"load": {"np", "numpy", "tomllib", "json", "yaml"}, "copy": {"shutil"},
               "replace": {"os"}, "rename": {"os"}}  # names that are also str's or dict's


def _helper_call(node: ast.AST) -> bool:
    """Whether ``node`` is ``output_file(...)`` (or another helper), directly or through
    ``stack.enter_context(...)``."""
    if not isinstance(node, ast.Call):
        return False
    name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
    if name == "enter_context":
        return any(_helper_call(a) for a in node.args)
    return name in OUTPUT_HELPERS


def _root(node: ast.AST) -> str | None:
    """The name a path expression starts from: ``partial`` of ``partial / "x"``,
    ``partials[0]`` or ``partial.parent``."""
    while isinstance(node, ast.BinOp | ast.Subscript | ast.Attribute):
        node = node.left if isinstance(node, ast.BinOp) else node.value
    return node.id if isinstance(node, ast.Name) else None


def file_calls(source: str) -> list[str]:
    """Each call in ``source`` that opens, reads or writes a file itself rather than through a
    path handed out by an output helper (``with output_file(...) as partial``, a list of
    ``enter_context(output_file(...))``), as ``line: call``."""
    tree = ast.parse(source)
    handed: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.withitem) and _helper_call(node.context_expr) and isinstance(
                node.optional_vars, ast.Name):
            handed.add(node.optional_vars.id)
        elif isinstance(node, ast.Assign) and any(_helper_call(n) for n in ast.walk(node.value)):
            handed.update(t.id for t in node.targets if isinstance(t, ast.Name))
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
        if name not in FILE_CALLS:
            continue
        receiver = _root(func.value) if isinstance(func, ast.Attribute) else None
        if name in MODULE_ONLY and receiver not in MODULE_ONLY[name]:
            continue
        if isinstance(func, ast.Name) and name != "open":
            continue  # a function of that name imported from the shared helpers
        places = [receiver, *(_root(a) for a in node.args)]
        if not handed.intersection(p for p in places if p):
            found.append(f"{node.lineno}: {ast.unparse(node)[:60]}")
    return found


def test_command_modules_open_and_write_files_only_through_the_shared_helpers() -> None:
    """A command reads its inputs through dflog.world.files (or the readers built on it) and
    writes its outputs through dflog.world.output_files: the checks of the bad-input table then
    hold for a command the day it is added, not only for the commands that had them."""
    found = {path.name: calls for path in sorted(COMMANDS_DIR.glob("*.py"))
             if (calls := file_calls(path.read_text()))}
    assert found == {}


@pytest.mark.parametrize("source", [
    "def run(args):\n    args.out.write_text('x')\n",
    "def run(args):\n    with open(args.out, 'w') as f:\n        f.write('x')\n",
    "def run(args, figure):\n    figure.savefig(args.out)\n",
    "import numpy as np\ndef run(args, a):\n    np.save(args.out, a)\n",
    "def run(args, frame):\n    frame.write_csv(args.out)\n",
    "import os\ndef run(args):\n    os.replace('x', args.out)\n",
    "def run(args):\n    with output_file(args.out, True) as partial:\n        pass\n"
    "    args.out.write_text('x')\n",
    "def run(args):\n    text = args.spec.read_text()\n",
])
def test_the_checker_catches_a_command_writing_or_reading_a_file_itself(source: str) -> None:
    assert len(file_calls(source)) == 1


def test_the_checker_lets_through_what_the_helpers_hand_out() -> None:
    source = ("import numpy as np\n"
              "def run(args, frame, stack, room):\n"
              "    with output_file(args.out, True) as partial:\n"
              "        partial.write_text('x')\n"
              "        frame.write_csv(partial)\n"
              "    parts = [stack.enter_context(output_file(p, True)) for p in args.outs]\n"
              "    parts[0].write_bytes(b'x')\n"
              "    with results_into(args.out) as folder:\n"
              "        (folder / 'study.md').write_text('x')\n"
              "    return room.replace(':', '-'), read_text(args.spec, 'spec')\n")
    assert file_calls(source) == []


# --- NaN and inf in every number option ---------------------------------------------------------

def _number_options() -> list[tuple[str, argparse.Action]]:
    """(the invocation, the option) of every option of every command that takes numbers: a
    float type, or a comma list of numbers (--transform X,Y,YAW_DEG, --extent X0,Y0,X1,Y1)."""
    found = []
    for name in RUNS:
        parser = argparse.ArgumentParser(prog=f"dflog {name}")
        words = name.split()
        importlib.import_module(COMMANDS[words[0]][0]).configure(parser)
        for word in words[1:]:
            parser = next(a for a in parser._actions
                          if isinstance(a, argparse._SubParsersAction)).choices[word]
        for action in parser._actions:
            metavar = str(action.metavar or "")
            if action.option_strings and (action.type is float or (
                    "," in metavar and metavar.isupper())):
                found.append((name, action))
    return found


# an option that only counts with another: the other goes with it
WITH_OPTION = {("view", "--update-period"): ["--follow"]}


def _number_value(action: argparse.Action, bad: str) -> list[str]:
    """The option's words with ``bad`` ("nan", "inf") as its first number, the others sane."""
    metavar = action.metavar
    if isinstance(metavar, tuple):  # --clamp P_MIN P_MAX
        return [bad, *["0.9"] * (len(metavar) - 1)]
    if "," in str(metavar):
        return [",".join([bad, *["1"] * str(metavar).count(",")])]
    return [bad]


@pytest.mark.parametrize("bad", ["nan", "inf"])
@pytest.mark.parametrize(("name", "action"), [
    pytest.param(name, action, id=f"{name} {action.option_strings[0]}")
    for name, action in _number_options()])
def test_every_number_option_refuses_nan_and_inf_by_name(
        tmp_path: Path, inputs: dict[str, Path], capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch, name: str, action: argparse.Action, bad: str) -> None:
    """--resolution nan, --transform inf,1,1, --duration inf ...: no number option has a use
    for a non-finite value, so each is refused, naming the option or its key, before anything
    is written (argparse's own refusals come after its usage line)."""
    run = RUNS[name]
    monkeypatch.chdir(tmp_path)
    first = None if run.input is None else inputs[run.input]
    argv = [*_run_argv(name, run, first, tmp_path / str(run.out), inputs),
            *WITH_OPTION.get((name, action.option_strings[0]), []),
            action.option_strings[0], *_number_value(action, bad)]
    try:
        status = main(argv)
    except SystemExit as stop:  # argparse's refusal
        status = int(stop.code or 0)
    printed = capsys.readouterr()
    assert status in (2, 3, 4, 5), printed
    assert printed.out == "" and "Traceback" not in printed.err
    line = printed.err.splitlines()[-1]
    assert line.startswith(f"dflog {name}: error: ") or line.startswith(
        f"dflog {name.split()[0]}: error: "), printed.err
    key = action.option_strings[0].lstrip("-").replace("-", "_").removesuffix("_deg")
    assert key in line.replace("-", "_") and bad in line, line
    assert _tree(tmp_path) == []


# --- NaN and inf in every text input ------------------------------------------------------------

PAPER_RIG = REPO / "recorders" / "rigs" / "paper-robot.toml"
MAP_YAML = "image: fused.pgm\nresolution: 0.2\norigin: [0, 0, 0]\nnegate: 0\n" \
           "occupied_thresh: 0.65\nfree_thresh: 0.196\n"


def _edited(source: Path, old: str, new: str) -> str:
    text = source.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


# (id, command line ({t}: the test's folder), the files written there from a good one, status,
# what stderr (a refusal) or stdout (an import's summary) must say: the file, line or key)
NON_FINITE = [
    ("record rig", ["record", "--rig", "{t}/rig.toml", "--out", "{t}/r.mcap"],
     {"rig.toml": (EMULATED_RIG, "y = -0.2\n", "y = nan\n")}, 3,
     "rig.toml: sonar[0].y: expected a finite number, got nan"),
    ("emulate rig", ["emulate", "{t}/rig.toml"],
     {"rig.toml": (EMULATED_RIG, "beta_deg = 15.0", "beta_deg = inf")}, 3,
     "rig.toml: sonar[0].beta_deg: expected a finite number, got inf"),
    ("simulate rig", ["simulate", "env1", "--rig", "{t}/rig.toml", "--out", "{t}/s.mcap"],
     {"rig.toml": (PAPER_RIG, "max_range = 6.4516", "max_range = inf")}, 3,
     "rig.toml: sonar[0].max_range: expected a finite number, got inf"),
    ("import carmen rig", ["import", "carmen", "{log}", "--rig", "{t}/rig.toml", "--out",
                           "{t}/c.mcap"],
     {"rig.toml": (PAPER_RIG, "y = -0.2\n", "y = nan\n")}, 3, "rig.toml: sonar[0].y"),
    ("import rosbag rig", ["import", "rosbag", "{recording}", "--rig", "{t}/rig.toml", "--out",
                           "{t}/b.mcap"],
     {"rig.toml": (PAPER_RIG, "y = -0.2\n", "y = nan\n")}, 3, "rig.toml: sonar[0].y"),
    ("simulate blueprint", ["simulate", "{t}/bp.toml", "--out", "{t}/s.mcap"],
     {"bp.toml": (BLUEPRINT, "resolution = 0.05", "resolution = nan")}, 3,
     "bp.toml: frame.resolution: expected a finite number, got nan"),
    ("score blueprint", ["score", "{map}", "--blueprint", "{t}/bp.toml", "--out", "{t}/s.md"],
     {"bp.toml": (BLUEPRINT, "start_theta_deg = 90.0", "start_theta_deg = -inf")}, 3,
     "bp.toml: blueprint.start_theta_deg: expected a finite number, got -inf"),
    ("build config", ["build", "{recording}", "--config", "{t}/build.toml", "--out", "{t}/b"],
     {"build.toml": "resolution = nan\n"}, 3, "build.toml: resolution: expected a finite"),
    ("study spec", ["study", "{t}/spec.toml", "--out", "{t}/st"],
     {"spec.toml": f'[study]\nname = "t"\nmetrics = ["f1"]\n[[configuration]]\nname = "df"\n'
                   f'[recordings]\nfiles = ["{SHIPPED}"]\n[evaluation]\nclamp = [nan, 0.98]\n'},
     2, "spec.toml: [evaluation] clamp: [nan, 0.98]"),
    ("metrics samples", ["metrics", "{recording}", "--samples", "{t}/samples.toml", "--out",
                         "{t}/m.csv"],
     {"samples.toml": '[[sample]]\nname = "P1"\nrow = nan\ncol = 40\nrows = 2\ncols = 68\n'
                      'truth = "occupied"\n'}, 3, "samples.toml: sample[0].row"),
    ("table mapping", ["import", "table", "{t}/mapping.toml", "--out", "{t}/t.mcap"],
     {"mapping.toml": (MAPPING, "max_range = 5.0", "max_range = nan"),
      "sonar.txt": MAPPING.parent / "sonar.txt", "poses.txt": MAPPING.parent / "poses.txt"}, 3,
     "mapping.toml: sonar.channel[0].max_range: expected a finite number, got nan"),
    ("table poses", ["import", "table", "{t}/mapping.toml", "--out", "{t}/t.mcap"],
     {"mapping.toml": MAPPING, "sonar.txt": MAPPING.parent / "sonar.txt",
      "poses.txt": (MAPPING.parent / "poses.txt", "0.05 50 0 0", "0.05 nan inf 0")}, 0,
     "poses.txt:3: x 'nan', y 'inf': expected finite numbers"),
    ("table sonar", ["import", "table", "{t}/mapping.toml", "--out", "{t}/t.mcap"],
     {"mapping.toml": MAPPING, "poses.txt": MAPPING.parent / "poses.txt",
      "sonar.txt": (MAPPING.parent / "sonar.txt", "0.0 864 1150", "0.0 nan inf")}, 0,
     "sonar.txt:2: sonar s2 reads 'inf': expected a finite range"),
    ("carmen log", ["import", "carmen", "{t}/c.log", "--out", "{t}/c.mcap"],
     {"c.log": "ODOM 0.0 0.0 0.0 0.5 0 0 9.0 host 9.0\n"
               "FLASER 4 1.0 2.0 50.0 0.5 0.0 0.0 0.0 0.5 0.0 0.0 10.0 host 10.0\n"
               "ODOM inf 0.0 0.0 0.5 0 0 11.0 host 11.0\n"}, 0,
     "c.log:3: ODOM: pose inf 0.0 0.0: expected finite numbers"),
    ("score map origin", ["score", "{t}/m.yaml", "--blueprint", str(BLUEPRINT), "--out",
                          "{t}/s.md"],
     {"m.yaml": MAP_YAML.replace("[0, 0, 0]", "[.nan, 0, 0]")}, 2,
     "m.yaml: origin: expected [x, y, yaw], finite numbers, got [nan, 0, 0]"),
    ("compare map resolution", ["compare", "{t}/m.yaml", "{map}"],
     {"m.yaml": MAP_YAML.replace("resolution: 0.2", "resolution: .inf")}, 2,
     "m.yaml: resolution: expected a finite number > 0, got inf"),
]


@pytest.mark.parametrize(("argv", "files", "status", "says"),
                         [pytest.param(*case[1:], id=case[0]) for case in NON_FINITE])
def test_nan_and_inf_in_a_text_input_are_refused_by_name_or_skipped_as_the_format_says(
        tmp_path: Path, inputs: dict[str, Path], capsys: pytest.CaptureFixture,
        monkeypatch: pytest.MonkeyPatch, argv: list[str], files: dict, status: int,
        says: str) -> None:
    """A key of a TOML or YAML input is refused in one line naming the file and the key; a
    row of a text table or log is skipped and named in the summary, and the rest imported."""
    for name, given in files.items():
        if isinstance(given, tuple):
            text = _edited(*given)
        else:
            text = given.read_text() if isinstance(given, Path) else given
        (tmp_path / name).write_text(text)
    monkeypatch.chdir(tmp_path)
    words = {"{t}": str(tmp_path), "{log}": str(inputs["log"]),
             "{recording}": str(inputs["recording"]), "{map}": str(inputs["map"])}
    argv = [next((word.replace(k, v) for k, v in words.items() if k in word), word)
            for word in argv]
    before = _tree(tmp_path)
    assert main(argv) == status
    printed = capsys.readouterr()
    if status:
        assert printed.out == "" and len(printed.err.splitlines()) == 1, printed.err
        assert printed.err.startswith(f"dflog {argv[0]}: error: ") and says in printed.err
        assert _tree(tmp_path) == before
    else:
        assert says in printed.out and "Traceback" not in printed.err
