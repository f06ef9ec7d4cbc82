"""Benchmarks of the session recorder against the emulated rig (``dflog bench --only record``).

- ``record_10x_dropped_messages``: the emulators run ten times faster than the real devices
  (357 scans/s, 204 sonar readings/s, 500 poses/s) for 30 s (8 s with ``quick``); what the
  emulators sent intact minus what the recording holds, plus the frames an emulator could not
  send because the recorder let its 64 KB output buffer (the host's USB serial buffers: 23
  scans, 65 ms at 10x) fill up. Baseline: 0.
- ``record_cpu_fraction_real_rate``: process CPU time of the recorder (``time.process_time``,
  every thread of the recording process; the emulators run in a process of their own) over wall
  time, at the real rates, for 20 s (8 s with ``quick``). Baseline: 0.15, the budget.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from recorders.session import EMULATED_RIG, SessionSummary, record

CPU_BUDGET = 0.15


def _rig_at(rate_scale: float, directory: Path) -> Path:
    path = directory / f"emulated-x{rate_scale:g}.toml"
    text = EMULATED_RIG.read_text(encoding="utf-8")
    path.write_text(text.replace("rate_scale = 1.0", f"rate_scale = {rate_scale:g}"),
                    encoding="utf-8")
    return path


def dropped(summary: SessionSummary) -> tuple[int, int, int]:
    """(frames the emulators sent, of which the recording lacks, frames the emulators could not
    send because the recorder left its input buffer full). Dropped = lacking + overruns."""
    stats = summary.emulator_stats
    emitted = {"/scan": stats.get("laser", {}).get("scan", 0),
               "/pose": stats.get("odometry", {}).get("pose", 0),
               "/sonar": stats.get("sonar-mux", {}).get("reading", 0)}
    recorded = {"/scan": summary.messages.get("/scan", 0),
                "/pose": summary.messages.get("/pose", 0),
                "/sonar": sum(count for topic, count in summary.messages.items()
                              if topic.startswith("/sonar/"))}
    overruns = sum(device.get("overrun", 0) for device in stats.values())
    return sum(emitted.values()), sum(emitted[k] - recorded[k] for k in emitted), overruns


def session(rate_scale: float, seconds: float, directory: Path) -> SessionSummary:
    return record(_rig_at(rate_scale, directory), directory / f"x{rate_scale:g}.mcap",
                  duration=seconds, show_status=False)


def run(quick: bool) -> dict[str, float]:
    fast_s, real_s = (8.0, 8.0) if quick else (30.0, 20.0)
    with tempfile.TemporaryDirectory(prefix="dflog-bench-record-") as folder:
        directory = Path(folder)
        fast = session(10.0, fast_s, directory)
        emitted, lacking, overruns = dropped(fast)
        real = session(1.0, real_s, directory)
    return {
        "record_10x_dropped_messages": float(lacking + overruns),
        "record_10x_emitted_messages": float(emitted),
        "record_10x_overruns": float(overruns),
        "record_10x_seconds": fast.duration_s,
        "record_10x_scans_per_s": fast.messages.get("/scan", 0) / fast.duration_s,
        "record_cpu_fraction_real_rate": real.cpu_s / real.duration_s,
        "record_cpu_fraction_budget": CPU_BUDGET,
        "record_cpu_fraction_vs_budget": real.cpu_s / real.duration_s / CPU_BUDGET,
        "record_real_rate_seconds": real.duration_s,
    }
