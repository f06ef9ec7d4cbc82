"""Benchmark of ``dflog view``: the .rrd of a 10-minute session, its size and its writing time.

- ``view_10min_seconds``: wall time of ``write_view`` (the build with a snapshot every 2 s, every
  raw reading, every grid) on a simulated continuous session in environment #1: 10 minutes,
  ~21,000 scans, the sonar ring, 50 Hz poses. With ``--quick`` the session lasts 1 minute and the
  figure is scaled to 10 minutes. Budget: 60 s on one core.
- ``view_10min_megabytes``: the .rrd's size (scaled likewise). Budget: 200 MB.
- ``view_build_only_10min_seconds``: its baseline, the same build (same snapshots) without the
  view; ``view_10min_ratio_vs_build`` = view / build: what the logging adds.

Each measurement runs in a fresh process pinned to one CPU, after a short warm-up view that
loads the compiled kernels from numba's cache.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MEGABYTE = 1_000_000
TEN_MINUTES_S = 600.0
WARM_UP_S = 5.0


def _simulated_session(path: Path, duration_s: float) -> Path:
    from recorders.sim.session import simulate

    simulate("env1", path, seed=11, duration=duration_s)
    return path


def _measure(recording: str, warm_up: str, out: str, view: bool) -> dict[str, float]:
    """In the child process: warm up, then time one view (or the build alone)."""
    from analysis.rebuild import BuildConfig, iter_build
    from analysis.view import DEFAULT_PERIOD_S, write_view

    config = BuildConfig(snapshot=DEFAULT_PERIOD_S)
    write_view(warm_up, Path(out).with_name("warm-up.rrd"), config, force=True)
    started = time.perf_counter()
    if view:
        write_view(recording, out, config)
    else:
        for _ in iter_build(recording, config):
            pass
    elapsed = time.perf_counter() - started
    size = Path(out).stat().st_size if view else 0
    return {"seconds": elapsed, "megabytes": size / MEGABYTE}


def _in_child(recording: Path, warm_up: Path, out: Path, view: bool) -> dict[str, float]:
    code = ("import json, sys; from dflog.app.bench.view import _measure; "
            "print(json.dumps(_measure(*json.loads(sys.argv[1]))))")
    args = json.dumps([str(recording), str(warm_up), str(out), view])
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "POLARS_MAX_THREADS": "1", "RAYON_NUM_THREADS": "1"}
    cpu = min(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    command = [sys.executable, "-c", code, args]
    if cpu is not None and Path("/usr/bin/taskset").exists():
        command = ["/usr/bin/taskset", "-c", str(cpu), *command]
    done = subprocess.run(command, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"view benchmark failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run(quick: bool) -> dict[str, float]:
    """Seconds and megabytes of a 10-minute session's view, and the build alone."""
    session_s = 60.0 if quick else TEN_MINUTES_S
    scale = TEN_MINUTES_S / session_s
    with tempfile.TemporaryDirectory(prefix="dflog-view-bench-") as folder:
        folder = Path(folder)
        session = _simulated_session(folder / "session.mcap", session_s)
        warm_up = _simulated_session(folder / "warm-up.mcap", WARM_UP_S)
        view = _in_child(session, warm_up, folder / "session.rrd", view=True)
        build = _in_child(session, warm_up, folder / "build-only.rrd", view=False)
    return {
        "view_10min_seconds": view["seconds"] * scale,
        "view_10min_megabytes": view["megabytes"] * scale,
        "view_build_only_10min_seconds": build["seconds"] * scale,
        "view_10min_ratio_vs_build": view["seconds"] / build["seconds"],
    }
