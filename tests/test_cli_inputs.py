"""Bad input over the command line: a folder, a FIFO, an empty file, random bytes or a missing
file where a command expects a file is one line on stderr and a bad-input exit status, with
nothing written, no traceback and no hang; a full disk under an output is one line too; a closed
stdout ends a command quietly with its own status.

The table of bad inputs runs over every command of ``dflog.app.cli.COMMANDS`` (each sub-command
of one that has them), so a command is covered the day it is added; each run is a process of
its own, so a hang fails its case instead of stopping the suite."""

from __future__ import annotations

import argparse
import importlib
import os
import random
import re
import resource
import subprocess
import sys
from pathlib import Path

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
