"""Recording-format benchmark: writing and reading 683-beam LaserScans.

Baseline: ``mcap_ros2``'s decoder (``mcap_ros2.decoder.DecoderFactory`` with ``mcap``'s reader),
timed side by side with ``open_recording(...).scans()`` on the same file in the same run, the
two taking turns. Both open the file each time, so dflog's figure includes its integrity check
at open (the data section CRC). Each figure is the best of a few repetitions, which damps noise
from other processes.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from dflog.recording.contract import SCAN
from dflog.recording.messages import LaserScan
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter

BEAMS = 683  # the benchmark's scan size; the UBG-04LX-F01's steps 44..725 give 682
SCAN_PERIOD_NS = 28_000_000
_INCREMENT = 2 * np.pi / 1024
_START_NS = 1_700_000_000_000_000_000


def room_scans(count: int, seed: int = 0) -> list[LaserScan]:
    """Scans from a robot driving through a 6 m x 4 m room: millimetre ranges, 5 cm noise,
    about 3% error steps (NaN) and out-of-range steps (+inf) as the driver reports them."""
    rng = np.random.default_rng(seed)
    angles = (np.arange(BEAMS) - (BEAMS - 1) / 2) * _INCREMENT
    scans = []
    for i in range(count):
        x, y = 3.0 + 1.5 * np.sin(i / 400), 2.0 + 0.8 * np.cos(i / 300)
        heading = angles + i / 200
        cos, sin = np.cos(heading), np.sin(heading)
        with np.errstate(divide="ignore"):
            to_x = np.where(cos > 0, (6.0 - x) / cos, -x / cos)
            to_y = np.where(sin > 0, (4.0 - y) / sin, -y / sin)
        ranges = np.minimum(np.abs(to_x), np.abs(to_y)) + rng.normal(0, 0.05, BEAMS)
        ranges = np.round(ranges, 3).astype(np.float32)
        ranges[ranges > 5.6] = np.inf
        ranges[rng.random(BEAMS) < 0.03] = np.nan
        scans.append(LaserScan(_START_NS + i * SCAN_PERIOD_NS, "laser", float(angles[0]),
                               float(angles[-1]), _INCREMENT, 0.028 / 1024, 0.028, 0.02, 5.6,
                               ranges))
    return scans


def _best_seconds(actions: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Fastest of ``repeats`` runs of each action; the actions take turns, so load from other
    processes falls on all of them alike."""
    best = dict.fromkeys(actions, float("inf"))
    for _ in range(repeats):
        for name, action in actions.items():
            started = time.perf_counter()
            action()
            best[name] = min(best[name], time.perf_counter() - started)
    return best


def _decode_with_mcap_ros2(path: Path) -> int:
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        return sum(1 for _ in reader.iter_decoded_messages(topics=[SCAN]))


def _write(path: Path, scans: list[LaserScan]) -> None:
    with RecordingWriter(path, session={"environment": "bench"}) as writer:
        for scan in scans:
            writer.write(SCAN, scan, scan.stamp_ns)


def run(quick: bool) -> dict[str, float]:
    count, repeats = (1_500, 3) if quick else (8_000, 3)
    scans = room_scans(count)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scans.mcap"
        write = _best_seconds({"dflog": lambda: _write(path, scans)}, repeats)
        if not len(open_recording(path).scans()) == count == _decode_with_mcap_ros2(path):
            raise RuntimeError("the readers disagree on the number of scans written")
        read = _best_seconds({"dflog": lambda: open_recording(path).scans(),
                              "mcap_ros2": lambda: _decode_with_mcap_ros2(path)}, repeats)
    return {
        "decode_scans_per_s_dflog": count / read["dflog"],
        "decode_scans_per_s_mcap_ros2": count / read["mcap_ros2"],
        "decode_scans_per_s_ratio_vs_mcap_ros2": read["mcap_ros2"] / read["dflog"],
        "write_scans_per_s_dflog": count / write["dflog"],
    }
