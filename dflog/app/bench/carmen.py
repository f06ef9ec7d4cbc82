"""Real-log benchmark: a full ``dflog build`` of the shipped Intel Research Lab log
(recordings/carmen, 910 scans of 180 beams) at 0.05 m against OctoMap inserting the same scans.

- ``carmen_build_seconds``: ``build_maps`` with the default options, every output written, the
  recording imported beforehand (not timed).
- ``carmen_octomap_seconds``: ``OcTree(0.05).insertPointCloud`` of each scan's returned beams
  (``analysis.octomap_reference``, maximum range 30 m), the point clouds made beforehand.
- ``carmen_build_ratio_vs_octomap``: OctoMap's time over dflog's (the bar: >= 5).

Both run side by side in one fresh process pinned to one CPU, one thread each (OctoMap's OpenMP
too), the fastest of five turns each, taken in alternation, in CPU time (which other processes
on a shared machine do not inflate); OctoMap's is its insertions alone, dflog's the whole build
(reading, grids and files included). numba's kernels are compiled beforehand. ``--quick`` takes one
turn each.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dflog.world.environments import RECORDINGS

INTEL = RECORDINGS / "carmen" / "intel-corrected.log.gz"  # in a checkout: wheels leave it out


def _measure(log: str, folder: str, turns: int) -> dict[str, float]:
    """In the child process: the fastest of ``turns`` builds and OctoMap insertions."""
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    from analysis.octomap_reference import octomap_occupied, point_clouds, read_flaser
    from analysis.rebuild import BuildConfig, build_maps
    from recorders.importers.carmen import import_carmen

    recording = Path(folder) / "intel.mcap"
    import_carmen(Path(log), recording)
    clouds = point_clouds(read_flaser(log))
    build_maps(recording, BuildConfig(snapshot="end"))  # kernels compiled or loaded from cache
    best = {"build": float("inf"), "octomap": float("inf")}
    for turn in range(turns):
        started = time.process_time()
        build_maps(recording, BuildConfig(), Path(folder) / f"out{turn}")
        best["build"] = min(best["build"], time.process_time() - started)
        best["octomap"] = min(best["octomap"], octomap_occupied(clouds, 0.05)[1])
    return best


def run(quick: bool) -> dict[str, float]:
    """dflog's build of the Intel log and OctoMap's insertion of its scans, and their ratio."""
    with tempfile.TemporaryDirectory(prefix="dflog-carmen-bench-") as folder:
        code = ("import json, sys; from dflog.app.bench.carmen import _measure; "
                "print(json.dumps(_measure(*json.loads(sys.argv[1]))))")
        args = json.dumps([str(INTEL), folder, 1 if quick else 5])
        env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "POLARS_MAX_THREADS": "1"}
        done = subprocess.run([sys.executable, "-c", code, args], capture_output=True,
                              text=True, env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"carmen benchmark failed: {done.stderr.strip()[-2000:]}")
    best = json.loads(done.stdout.strip().splitlines()[-1])
    return {
        "carmen_build_seconds": best["build"],
        "carmen_octomap_seconds": best["octomap"],
        "carmen_build_ratio_vs_octomap": best["octomap"] / best["build"],
    }
