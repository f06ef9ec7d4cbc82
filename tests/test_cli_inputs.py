"""Bad input over the command line: a folder, a FIFO, an empty file, random bytes or a missing
file where a command expects a file is one line on stderr and a bad-input exit status, with
nothing written, no traceback and no hang; a full disk under an output is one line too; a closed
stdout ends a command quietly with its own status."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dflog.app.cli import main
from dflog.errors import ConfigError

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
