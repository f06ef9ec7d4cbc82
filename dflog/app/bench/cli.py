"""Benchmark of the front door: ``dflog COMMAND --help`` and ``dflog info`` as fresh processes.

Each figure is the wall time of a new interpreter running the command (``python -m
dflog.app.cli``, what the ``dflog`` script runs), the best of a few runs, which damps noise from
other processes. Baselines, in the same run: the same interpreter starting and doing nothing
(``cli_python_startup_seconds``), and importing numpy, the one heavy module a ``--help`` may
load (``cli_numpy_import_seconds``): on a loaded machine both grow with every other figure.
Targets (issue 14): the slowest ``--help`` under 0.5 s, ``info`` on a shipped recording under
1 s, on a quiet 2-core machine.
"""

from __future__ import annotations

import subprocess
import sys
import time

from dflog.app.cli import COMMANDS
from dflog.world.environments import RECORDINGS

INFO_RECORDING = RECORDINGS / "env1" / "env1.mcap"


def _best_time(argv: list[str], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - started)
    return best


def run(quick: bool) -> dict[str, float]:
    """The slowest command's --help, info on the shipped env1 recording, and bare start-up."""
    if not INFO_RECORDING.is_file():
        raise RuntimeError(f"no {INFO_RECORDING}: the cli benchmark needs the shipped recording")
    repeats = 1 if quick else 3
    cli = [sys.executable, "-m", "dflog.app.cli"]
    helps = {name: _best_time([*cli, name, "--help"], repeats) for name in COMMANDS}
    return {
        "cli_python_startup_seconds": _best_time([sys.executable, "-c", "pass"], repeats),
        "cli_numpy_import_seconds": _best_time([sys.executable, "-c", "import numpy"], repeats),
        "cli_help_seconds_max": max(helps.values()),
        "cli_info_seconds": _best_time([*cli, "info", str(INFO_RECORDING)], repeats),
    }
