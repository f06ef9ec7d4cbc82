"""Benchmark of the map build: recording time over wall time, and peak memory, one core.

- ``build_realtime_factor``: a full ``build_maps`` (every grid, outputs written) of a simulated
  continuous session in environment #1 (10 minutes: ~21,000 scans, the sonar ring, 50 Hz poses;
  1 minute with ``--quick``), recording seconds per wall second. Its baseline,
  ``build_kernel_realtime_factor``, is the LGM updates alone on the same scans and readings
  (poses precomputed, no reading, no snapshot): what the sensor model's speed allows at best.
- ``build_peak_rss_megabytes``: peak resident memory of that build's process.
- ``build_long_peak_rss_megabytes``: peak resident memory of a build of a synthetic one-hour
  recording (10 minutes with ``--quick``) over a 40 m x 40 m grid at 5 cm, with a snapshot every
  minute written to grids.mcap: laser scans stream in batches, so this must stay far below 1 GB.
- ``build_cpu_realtime_factor``, ``build_kernel_cpu_realtime_factor``: the same two factors
  over the process's CPU time, which other processes on a shared machine do not inflate.
- ``build_small_room_wall_seconds`` and its ratio to a bare ``import numpy``: a fresh
  ``dflog build`` of a shipped room, measured first (``dflog.app.bench.cold_start``).

Each build runs in a fresh process pinned to one CPU, which reports its own wall time and
``ru_maxrss``; the compiled kernels are loaded from numba's cache before the timing starts.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.rebuild import BuildConfig, MapBuild, build_maps, iter_build
from dflog.app.bench import cold_start

MEGABYTE = 1024 * 1024
LONG_EXTENT = (0.0, 0.0, 40.0, 40.0)


def _simulated_session(folder: Path, duration_s: float) -> Path:
    from recorders.sim.session import simulate

    path = folder / "env1-continuous.mcap"
    simulate("env1", path, seed=11, duration=duration_s)
    return path


def _synthetic_long_recording(folder: Path, duration_s: float) -> Path:
    """Scans at 35.7 Hz, seven sonars at 20 Hz in all and poses at 50 Hz along a lawnmower path
    over the 40 m square; short ranges, so that the build's time goes to streaming, not to the
    sensor model."""
    from dflog.recording.messages import LaserScan, PoseStamped, Range
    from dflog.recording.writer import RecordingWriter
    from dflog.world.rig import load_rig
    from recorders.sim.session import DEFAULT_RIG

    rig = load_rig(DEFAULT_RIG)
    laser, sonars = rig.laser, rig.sonars
    t0 = 1_704_099_600 * 10**9
    beams = laser.beam_count
    ranges = np.full(beams, 0.6, np.float32)
    path = folder / "long.mcap"

    def pose_at(t: float) -> tuple[float, float, float]:
        lane, along = divmod(t * 0.3, 38.0)
        row = lane % 36.0
        x = 1.0 + (along if row % 2 == 0 else 38.0 - along)
        return x, 1.0 + row, 0.0 if row % 2 == 0 else math.pi

    items: list[tuple[int, int, str]] = []
    for kind, rate in (("pose", 50.0), ("scan", 1.0 / laser.scan_period), ("sonar", 20.0)):
        items += [(round(k * 1e9 / rate), i, kind)
                  for i, k in enumerate(range(int(duration_s * rate)))]
    items.sort()
    with RecordingWriter(path, session={"environment": "synthetic"},
                         rig_text=rig.to_toml()) as writer:
        for offset, index, kind in items:
            stamp = t0 + offset
            if kind == "pose":
                x, y, theta = pose_at(offset / 1e9)
                writer.write("/pose", PoseStamped.planar(stamp, "map", x, y, theta), stamp)
            elif kind == "scan":
                writer.write(laser.topic, LaserScan(
                    stamp, laser.frame_id, laser.step_angle(laser.first_step),
                    laser.step_angle(laser.last_step), laser.angle_increment,
                    laser.scan_period / laser.steps_per_turn, laser.scan_period,
                    laser.min_range, laser.max_range, ranges), stamp)
            else:
                sonar = sonars[index % len(sonars)]
                writer.write(sonar.topic, Range(stamp, sonar.frame_id, 0, sonar.field_of_view,
                                                sonar.min_range, sonar.max_range, 0.6), stamp)
    return path


def _measure(path: str, config: dict, out_dir: str, kernels_only: bool) -> dict[str, float]:
    """In the child process: time one build (or its kernel calls alone) and report memory."""
    if hasattr(os, "sched_setaffinity"):  # one core
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    config_object = BuildConfig(**config)
    _warm_up_kernels()
    if kernels_only:
        elapsed, cpu = _kernel_seconds(iter_build(path, config_object))
    else:
        started, cpu_started = time.perf_counter(), time.process_time()
        build_maps(path, config_object, out_dir)
        elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"seconds": elapsed, "cpu_seconds": cpu,
            "peak_rss_megabytes": peak_kb * 1024 / MEGABYTE}


def _warm_up_kernels() -> None:
    from analysis.lgm import LogOddsGrid
    from analysis.sensor_model import ConeModel, LaserModel
    from dflog.world.blueprint import GridFrame

    grid = LogOddsGrid(GridFrame(0.0, 0.0, 0.05, 20, 20))
    grid.update_cone(0.5, 0.5, 0.0, 0.3, ConeModel(0.2, 1.0, 0.05))
    for axis in (math.inf, 0.025):  # the wedge and the optic-axis kernels
        grid.update_scan(0.5, 0.5, 0.0, np.array([-0.1, 0.0, 0.1]), np.array([0.3, 0.3, 0.3]),
                         LaserModel(0.05, 1.0, 0.05, axis_halfwidth=axis))


def _kernel_seconds(build: MapBuild) -> tuple[float, float]:
    """Wall and CPU time of the build's LGM updates alone: every mapped reading's update
    prepared (placed, classified) first, then only the updates timed."""
    updates = [update for _, update in build.readings()]
    started, cpu_started = time.perf_counter(), time.process_time()
    for update in updates:
        update()
    return time.perf_counter() - started, time.process_time() - cpu_started


def _in_child(path: Path, config: dict, out_dir: Path, kernels_only: bool = False,
              ) -> dict[str, float]:
    code = ("import json, sys; from dflog.app.bench.build import _measure; "
            "print(json.dumps(_measure(*json.loads(sys.argv[1]))))")
    args = json.dumps([str(path), config, str(out_dir), kernels_only])
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "POLARS_MAX_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code, args], capture_output=True, text=True,
                          env=env, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark build failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run(quick: bool) -> dict[str, float]:
    """The cold start of a small build; real-time factors of the build and of its kernels
    alone, and peak memory."""
    small_room = cold_start.run(quick)
    session_s, long_s = (60.0, 600.0) if quick else (600.0, 3600.0)
    with tempfile.TemporaryDirectory(prefix="dflog-build-bench-") as folder:
        folder = Path(folder)
        session = _simulated_session(folder, session_s)
        full = _in_child(session, {"snapshot": "station"}, folder / "out")
        kernels = _in_child(session, {"snapshot": "station"}, folder / "unused", True)
        long = _synthetic_long_recording(folder, long_s)
        session.unlink()
        long_build = _in_child(long, {"extent": LONG_EXTENT, "snapshot": 60.0},
                               folder / "long-out")
    realtime = session_s / full["seconds"]
    kernel_realtime = session_s / kernels["seconds"]
    return {
        **small_room,
        "build_realtime_factor": realtime,
        "build_kernel_realtime_factor": kernel_realtime,
        "build_realtime_factor_ratio_vs_kernels": realtime / kernel_realtime,
        # on a shared machine wall time includes other processes' turns; CPU time does not
        "build_cpu_realtime_factor": session_s / full["cpu_seconds"],
        "build_kernel_cpu_realtime_factor": session_s / kernels["cpu_seconds"],
        "build_peak_rss_megabytes": full["peak_rss_megabytes"],
        "build_long_recording_hours": long_s / 3600.0,
        "build_long_peak_rss_megabytes": long_build["peak_rss_megabytes"],
    }
