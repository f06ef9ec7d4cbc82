"""Benchmarks of the live view against the emulated rig (``dflog bench --only live``), each a
real session with the view beside it.

- ``live_update_latency_seconds_p95``: wall time from the oldest reading an update maps being
  written (its log time, the recorder's host clock on the wall clock) to that update logged,
  95th percentile over a real-rate session. Target: 1.5 s (chunks close once a second).
- ``live_view_cpu_fraction_real_rate``: CPU time of the live mapping and logging (the follower
  in this process; the recorder is another) over wall time, after its first update (which loads
  the kernels). Target: 0.5 of one core.
- ``live_vs_offline_max_cell_difference``: the largest |P| difference of any grid cell between
  the live view's last maps and ``dflog build`` of the finished recording. Target: 1e-6.
- ``record_10x_dropped_messages_with_view`` and ``record_cpu_fraction_real_rate_with_view``:
  ``analysis``-free recorder measures of ``dflog.app.bench.record``, with a ``dflog view
  --follow`` process following each session. Targets: 0 and 0.15.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr

from analysis.live.mapper import warm_up
from analysis.rebuild import BuildConfig, iter_build
from analysis.view.live import LiveView, live_recording_id, open_followed, read_header
from dflog.app.bench.record import CPU_BUDGET, _rig_at, dropped, session
from dflog.app.relaunch import dflog_command

LATENCY_TARGET_S = 1.5
CPU_TARGET = 0.5
START_TIMEOUT_S = 120.0


def _follower(rec: Path, rrd: Path) -> subprocess.Popen[bytes]:
    """``dflog view REC --follow`` of the session about to start, into ``rrd``."""
    return subprocess.Popen(dflog_command("view", str(rec), "--follow", "--new-session",
                                          "--out", str(rrd)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _live_session(seconds: float, directory: Path) -> dict[str, float]:
    """A real-rate session recorded by another process, followed here."""
    rec = directory / "live.mcap"
    recorder = subprocess.Popen(dflog_command("record", "--rig", str(_rig_at(1.0, directory)),
                                              "--out", str(rec), "--duration", str(seconds)),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        since_ns = time.time_ns()
        warm_up()
        followed = open_followed(rec, timeout_s=START_TIMEOUT_S, since_ns=since_ns)
        pending = read_header(followed, timeout_s=START_TIMEOUT_S)
        stream = rr.RecordingStream("dflog", recording_id=live_recording_id(followed))
        stream.save(directory / "live.rrd")
        view = LiveView(followed, stream, BuildConfig(), pending=pending)
        warm: list[tuple[float, float]] = []

        def after_first_update() -> bool:
            if not warm and view.report.updates >= 1:
                warm.append((time.process_time(), time.monotonic()))
            return False

        report = view.run(after_first_update)
        cpu_s, wall_s = (time.process_time() - warm[0][0], time.monotonic() - warm[0][1])
        stream.disconnect()
        followed.close()
    finally:
        recorder.wait(timeout=START_TIMEOUT_S)
    build = iter_build(rec, BuildConfig(snapshot="end"))
    for _ in build:
        pass
    live = view.mapper.grids(frame=build.frame)
    difference = max(float(np.abs(live[name].prob - grid.prob).max())
                     for name, grid in build.grids().items())
    latencies = np.array(report.latencies_s[1:] or report.latencies_s)
    return {
        "live_update_latency_seconds_p95": float(np.percentile(latencies, 95)),
        "live_update_latency_seconds_median": float(np.median(latencies)),
        "live_update_latency_target_s": LATENCY_TARGET_S,
        "live_view_cpu_fraction_real_rate": cpu_s / wall_s,
        "live_view_cpu_target": CPU_TARGET,
        "live_vs_offline_max_cell_difference": difference,
        "live_updates": float(report.updates),
        "live_session_seconds": seconds,
    }


def _recorded_with_view(rate_scale: float, seconds: float, directory: Path):
    """A session recorded in this process (``bench.record.session``) with a follower beside."""
    rec = directory / f"x{rate_scale:g}.mcap"
    follower = _follower(rec, directory / f"x{rate_scale:g}.rrd")
    try:
        return session(rate_scale, seconds, directory)
    finally:
        try:
            follower.wait(timeout=START_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            follower.kill()
            follower.wait()


def run(quick: bool) -> dict[str, float]:
    live_s, fast_s, real_s = (8.0, 8.0, 8.0) if quick else (20.0, 20.0, 20.0)
    with tempfile.TemporaryDirectory(prefix="dflog-bench-live-") as folder:
        directory = Path(folder)
        results = _live_session(live_s, directory)
        fast = _recorded_with_view(10.0, fast_s, directory)
        _, lacking, overruns = dropped(fast)
        real = _recorded_with_view(1.0, real_s, directory)
    cpu = real.cpu_s / real.duration_s
    return {
        **results,
        "record_10x_dropped_messages_with_view": float(lacking + overruns),
        "record_cpu_fraction_real_rate_with_view": cpu,
        "record_cpu_fraction_with_view_vs_budget": cpu / CPU_BUDGET,
    }
