"""The front door: ``dflog COMMAND --help`` parses without loading the heavy modules.

Each command runs in a fresh interpreter, which then reports which heavy top-level modules it
holds (``sys.modules``, not a clock: timing belongs to ``dflog bench``).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dflog.app.cli import COMMANDS, main
from dflog.errors import ConfigError, DeviceError, DflogError, RecordingError

HEAVY = ("numpy", "numba", "rerun", "polars", "scipy", "matplotlib", "PIL", "dask", "mcap_ros2")
# what a command may parse with but must not run with: the build's plan, feeds and run
BUILD_MACHINERY = ("analysis.rebuild.plan", "analysis.rebuild.feeds", "analysis.rebuild.run",
                   "analysis.rebuild.result", "analysis.view.render")

_PROBE = """
import contextlib, io, json, sys
from dflog.app.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        code = main([sys.argv[1], "--help"])
    except SystemExit as exit:
        code = exit.code
print(json.dumps({"code": code, "help": out.getvalue(), "modules": sorted(sys.modules)}))
"""


def help_of(command: str) -> dict:
    done = subprocess.run([sys.executable, "-c", _PROBE, command], capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_loads_no_heavy_module(command: str) -> None:
    probe = help_of(command)
    assert probe["code"] == 0
    assert probe["help"].startswith(f"usage: dflog {command} ")
    loaded = {name.split(".")[0] for name in probe["modules"]}
    assert sorted(loaded.intersection(HEAVY)) == []
    assert sorted(set(probe["modules"]).intersection(BUILD_MACHINERY)) == []



def test_the_top_level_help_lists_every_exit_status(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    errors = (DflogError, ConfigError, RecordingError, DeviceError)
    assert [error.exit_code for error in errors] == [2, 3, 4, 5]
    for error in errors:
        assert f"\n  {error.exit_code:<4} " in out and f"({error.__name__})" in out


def test_the_cli_benchmark_times_every_help_and_info_as_fresh_processes(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from dflog.app.bench import cli as bench

    timed: list[list[str]] = []

    def fake_time(argv: list[str], repeats: int) -> float:
        timed.append(argv)
        return float(len(timed))  # the n-th process measured takes n seconds

    monkeypatch.setattr(bench, "_best_time", fake_time)
    figures = bench.run(quick=True)
    helps = [argv[3] for argv in timed if argv[-1] == "--help"]
    assert helps == list(COMMANDS)
    assert all(argv[:3] == [sys.executable, "-m", "dflog.app.cli"] for argv in timed
               if argv[-1] == "--help")
    assert timed[-1][3:] == ["info", str(bench.INFO_RECORDING)]
    # the helps are the first processes timed, so the slowest is the last of them
    assert figures == {"cli_python_startup_seconds": len(COMMANDS) + 1.0,
                       "cli_numpy_import_seconds": len(COMMANDS) + 2.0,
                       "cli_help_seconds_max": float(len(COMMANDS)),
                       "cli_info_seconds": len(COMMANDS) + 3.0}
