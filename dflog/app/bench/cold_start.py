"""Benchmark of the most common command from a cold start: ``dflog build`` of a shipped room.

- ``build_small_room_wall_seconds``: the wall time of a fresh ``python -m dflog.app.cli build
  recordings/env1/env1.mcap --out DIR`` (what the ``dflog`` script runs; a new DIR each time),
  the median of five runs (three with ``--quick``).
- ``build_small_room_numpy_import_seconds``: the baseline, a fresh ``python -c "import numpy"``,
  timed in turn with each build, so that load from other processes falls on both alike.
- ``build_small_room_ratio_vs_python_startup``: the first over the second, which makes the
  figure comparable across machines.
- ``build_small_room_wall_seconds_jit``: the same build with numba's JIT kernels
  (``DFLOG_KERNELS=jit``), timed in turn with the others: what the kernels compiled ahead of
  time spare. ``kernels_ahead_of_time`` is 1 when the builds above ran those (the install
  compiled them), 0 when they ran the JIT too.

Both are timed as a user who has run dflog before sees them: one untimed build first loads (or
compiles) the kernels into numba's cache, and every child reads and writes Python's bytecode in
a temporary cache folder (``PYTHONPYCACHEPREFIX``) even when the benchmark's own environment
sets ``PYTHONDONTWRITEBYTECODE``, which would otherwise compile every module from source in
every process (twice the wall time measured). Target (issue 24): ``build_small_room_wall_seconds``
<= 1.5 s on a quiet 2-core machine.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dflog.world.environments import RECORDINGS

SMALL_ROOM = RECORDINGS / "env1" / "env1.mcap"


def _seconds(argv: list[str], env: dict[str, str]) -> float:
    """Wall time of one fresh process running ``argv``."""
    started = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env=env)
    return time.perf_counter() - started


def run(quick: bool) -> dict[str, float]:
    """The cold build's median wall time, its baseline's, and their ratio."""
    if not SMALL_ROOM.is_file():
        raise RuntimeError(f"no {SMALL_ROOM}: the cold-start benchmark needs the shipped "
                           "recording")
    repeats = 3 if quick else 5
    with tempfile.TemporaryDirectory(prefix="dflog-cold-start-") as scratch:
        folder = Path(scratch)
        env = {key: value for key, value in os.environ.items()
               if key != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = str(folder / "bytecode")
        numpy = [sys.executable, "-c", "import numpy"]

        jit_env = {**env, "DFLOG_KERNELS": "jit"}

        def build(out: str) -> list[str]:
            return [sys.executable, "-m", "dflog.app.cli", "build", str(SMALL_ROOM), "--out",
                    str(folder / out)]

        _seconds(build("warm-up"), env)
        _seconds(build("warm-up-jit"), jit_env)
        _seconds(numpy, env)
        builds, jit_builds, baselines = [], [], []
        for k in range(repeats):
            baselines.append(_seconds(numpy, env))
            builds.append(_seconds(build(f"out-{k}"), env))
            jit_builds.append(_seconds(build(f"jit-{k}"), jit_env))
    wall, baseline = statistics.median(builds), statistics.median(baselines)
    from analysis.kernel_loader import KIND

    return {
        "build_small_room_wall_seconds": wall,
        "build_small_room_numpy_import_seconds": baseline,
        "build_small_room_ratio_vs_python_startup": wall / baseline,
        "build_small_room_wall_seconds_jit": statistics.median(jit_builds),
        "kernels_ahead_of_time": float(KIND == "aot"),
    }
