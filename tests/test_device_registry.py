"""A new device for the session recorder is one driver and one registration
(recorders/drivers/registry.py): a toy laser, registered here, is recorded by `record` from a
rig file that names its kind, beside a registered pose source."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from dflog.errors import ConfigError
from dflog.recording.messages import LaserScan
from dflog.recording.reader import open_recording
from dflog.world.rig import LaserSpec
from recorders.drivers.clock import host_time_ns
from recorders.drivers.registry import LASER_DRIVERS, POSE_SOURCES, DeviceContext, register_laser
from recorders.session import record

TOY_RIG = """
[rig]
name = "toy-rig"
base_frame = "base_link"

[laser]
name = "toy"
frame = "laser"
x = 0.1
y = 0.0
yaw_deg = 0.0
min_range = 0.02
max_range = 5.6
first_step = 0
last_step = 8
front_step = 4
steps_per_turn = 16
scan_period_s = 0.05
[laser.transport]
kind = "toy"

[odometry]
source = "fixed"
topic = "/pose"
[odometry.transport]
pose = [1.0, 2.0, 0.0]
rate_hz = 20
"""
RANGES = np.linspace(1.0, 1.8, 9, dtype=np.float32)


class ToyLaser:
    """The toy device: a scan of the same nine ranges every scan period, no port."""

    def __init__(self, spec: LaserSpec, context: DeviceContext) -> None:
        self.spec, self.sink = spec, context.sink

    def connect(self) -> dict[str, str]:
        return {"laser.model": "toy"}

    def run(self, stop: threading.Event) -> None:
        step = 2 * math.pi / 16
        while not stop.is_set():
            now = host_time_ns()
            self.sink.publish("/scan", LaserScan(now, self.spec.frame_id, -4 * step, 4 * step,
                                                 step, 0.0, 0.05, 0.02, 5.6, RANGES), now)
            stop.wait(0.05)

    def close(self) -> None:
        """Nothing to release."""


def test_a_registered_laser_is_recorded_from_the_rig_that_names_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(LASER_DRIVERS, "toy", ToyLaser)
    rig = tmp_path / "toy.toml"
    rig.write_text(TOY_RIG, encoding="utf-8")
    summary = record(rig, tmp_path / "toy.mcap", duration=1.0, show_status=False)
    assert summary.messages["/scan"] >= 5 and summary.messages["/pose"] >= 5
    rec = open_recording(tmp_path / "toy.mcap")
    assert rec.session["laser.model"] == "toy"
    scans = rec.scans()
    assert np.array_equal(scans.ranges[0], RANGES)
    assert rec.poses()["x"].unique().to_list() == [1.0]


def test_an_unknown_kind_is_refused_with_the_known_ones(tmp_path: Path) -> None:
    rig = tmp_path / "toy.toml"
    rig.write_text(TOY_RIG, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"laser\.transport\.kind 'toy': expected one of scip2"):
        record(rig, tmp_path / "toy.mcap", duration=1.0, show_status=False)
    assert not (tmp_path / "toy.mcap").exists()
    assert sorted(POSE_SOURCES) == ["fixed", "odometry", "stations"]
    with pytest.raises(ValueError, match="'scip2' is registered already"):
        register_laser("scip2", ToyLaser)
