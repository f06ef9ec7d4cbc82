"""Benchmark of the notebook's first cell: ``from analysis import build_maps`` as a fresh process.

``python_import_build_maps_seconds`` is the wall time of a new interpreter running that import,
the median of five runs (three with ``--quick``). The name is handed out before its module is
imported (``analysis.lazy.DeferredFunction``), so the import loads neither numba nor polars;
``python_import_build_modules_seconds``, measured the same way, is what the first call of
``build_maps`` pays instead: importing ``analysis.rebuild.result`` with the kernels (compiled
ahead of time; numba's JIT where the install could not compile them). Baseline, in the same
run: the interpreter starting and doing nothing (``python_startup_seconds``). Target (issue
21): ``python_import_build_maps_seconds`` <= 1.0 s.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time


def _median_time(code: str, repeats: int) -> float:
    """Median wall time of ``repeats`` fresh interpreters running ``code``."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def run(quick: bool) -> dict[str, float]:
    """The three fresh-process figures of the module docstring."""
    repeats = 3 if quick else 5
    return {
        "python_startup_seconds": _median_time("pass", repeats),
        "python_import_build_maps_seconds": _median_time("from analysis import build_maps",
                                                         repeats),
        "python_import_build_modules_seconds": _median_time("import analysis.rebuild.result",
                                                            repeats),
    }
