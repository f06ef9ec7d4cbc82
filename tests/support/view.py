"""Small recordings with hand-computable readings for the view tests, and reading an .rrd back
through rerun's own chunk reader (``rerun.chunk``, the 0.41 query API)."""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from dflog.recording.messages import INFO, WARN, LaserScan, PoseStamped, Range
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import parse_blueprint

S = 10**9
T0 = 1_700_000_000 * S
SONAR_MIN, SONAR_MAX = 0.1524, 6.4516
BETA = math.radians(15.0)
LASER_INCREMENT = 2 * math.pi / 1024
LASER_MOUNT = (0.1, 0.0, 0.0)
S1_MOUNT = (0.1, 0.0, 0.0)
S2_MOUNT = (0.0, 0.1, math.pi / 2)
SPEED = 0.5  # m/s along +x, facing +y (theta = pi/2)
START = (1.0, 1.0, math.pi / 2)
DURATION_S = 2.0
POSE_PERIOD_NS = 10_000_000
SCAN_PERIOD_NS = 100_000_000
SCAN_OFFSET_NS = 50_000_000
SONAR_PERIOD_NS = 100_000_000
SONAR_OFFSET_NS = 20_000_000
SCAN_RANGES = (1.0, 1.5, 2.0)  # beams -1, 0, +1 (front), then NaN for the 4th scan's front
S1_RANGE, S2_RANGE = 1.2, 0.8

RIG = f"""
[rig]
name = "view-test-rig"
base_frame = "base_link"

[[sonar]]
name = "s1"
frame = "sonar_s1"
x = {S1_MOUNT[0]}
y = {S1_MOUNT[1]}
yaw_deg = 0.0
beta_deg = 15.0
min_range = {SONAR_MIN}
max_range = {SONAR_MAX}

[[sonar]]
name = "s2"
frame = "sonar_s2"
x = {S2_MOUNT[0]}
y = {S2_MOUNT[1]}
yaw_deg = 90.0
beta_deg = 15.0
min_range = {SONAR_MIN}
max_range = {SONAR_MAX}

[sonar_firing]
order = ["s1", "s2"]
spacing_s = 0.05

[laser]
name = "hokuyo"
frame = "laser"
x = {LASER_MOUNT[0]}
y = 0.0
yaw_deg = 0.0
min_range = 0.02
max_range = 5.6
first_step = 383
last_step = 385
front_step = 384
steps_per_turn = 1024
scan_period_s = 0.028

[odometry]
source = "simulated"
"""

BLUEPRINT = """
[blueprint]
name = "box-room"
start_cell = [40, 40]
start_theta_deg = 90.0
segment_thickness = 0.1

[frame]
origin_x = -1.0
origin_y = -1.0
resolution = 0.05
width = 100
height = 100

[[feature]]
name = "walls"
kind = "segment"
material = "wall"
points = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.5], [0.0, 3.5], [0.0, 0.0]]

[[feature]]
name = "crate"
kind = "polygon"
material = "obstacle"
points = [[2.2, 2.2], [2.6, 2.2], [2.6, 2.6], [2.2, 2.6]]

[[sample]]
name = "N"
row = 89
col = 30
rows = 2
cols = 30
truth = "occupied"

[[sample]]
name = "F"
row = 50
col = 30
rows = 6
cols = 20
truth = "free"
"""
# The north wall at y = 3.5 (0.1 m thick) covers rows 89..90 of the frame (row r spans y from
# -1.0 + 0.05 r): sample N; F is free floor in front of the robot.


def robot_pose(t_ns: int) -> tuple[float, float, float]:
    """The robot's true (and recorded) pose at recording time ``t_ns``."""
    t = (t_ns - T0) / S
    return START[0] + SPEED * t, START[1], START[2]


def pose_message(t_ns: int) -> PoseStamped:
    x, y, theta = robot_pose(t_ns)
    return PoseStamped.planar(t_ns, "map", x, y, theta)


def scan_message(t_ns: int, index: int) -> LaserScan:
    ranges = np.array(SCAN_RANGES, np.float32)
    if index == 3:
        ranges[1] = np.nan  # an invalid step: no point
    return LaserScan(t_ns, "laser", -LASER_INCREMENT, LASER_INCREMENT, LASER_INCREMENT, 0.0,
                     0.028, 0.02, 5.6, ranges)


def sonar_message(t_ns: int, frame: str, range_m: float) -> Range:
    return Range(t_ns, frame, 0, 2 * BETA, SONAR_MIN, SONAR_MAX, range_m)


def scan_stamps() -> np.ndarray:
    return T0 + SCAN_OFFSET_NS + SCAN_PERIOD_NS * np.arange(int(DURATION_S * S) // SCAN_PERIOD_NS)


def sonar_stamps(frame: str) -> np.ndarray:
    offset = SONAR_OFFSET_NS + (0 if frame == "sonar_s1" else SONAR_PERIOD_NS // 2)
    return T0 + offset + SONAR_PERIOD_NS * np.arange(int(DURATION_S * S) // SONAR_PERIOD_NS - 1)


def sonar_range(frame: str, index: int) -> float:
    """s1 reads S1_RANGE, its 5th reading NaN (invalid), its 6th no echo; s2 reads S2_RANGE."""
    if frame == "sonar_s2":
        return S2_RANGE
    return {4: math.nan, 5: SONAR_MAX}.get(index, S1_RANGE)


DRIVER_EVENT, DRIVER_TEXT = "dflog.driver.laser", "checksum error, resync"
STATIONS = ((T0, "begin 0"), (T0 + S - 1, "end 0"), (T0 + S, "begin 1"),
            (T0 + 2 * S - 1, "end 1"))


@dataclass(frozen=True)
class Variant:
    """Which parts a fixture recording has."""

    laser: bool = True
    sonar: bool = True
    blueprint: bool = True
    stations: bool = True
    events: bool = True


def write_fixture(path: Path, variant: Variant = Variant()) -> Path:
    """A 2 s recording: the robot drives +x at SPEED facing +y, poses every 10 ms, a 3-beam scan
    every 100 ms (at a pose stamp, no sweep), two sonars every 100 ms, station events."""
    items: list[tuple[int, str, Any]] = []
    pose_count = int(DURATION_S * S) // POSE_PERIOD_NS + 1
    items += [(T0 + k * POSE_PERIOD_NS, "/pose", pose_message(T0 + k * POSE_PERIOD_NS))
              for k in range(pose_count)]
    if variant.laser:
        items += [(int(t), "/scan", scan_message(int(t), k)) for k, t in enumerate(scan_stamps())]
    if variant.sonar:
        for frame, topic in (("sonar_s1", "/sonar/s1"), ("sonar_s2", "/sonar/s2")):
            items += [(int(t), topic, sonar_message(int(t), frame, sonar_range(frame, k)))
                      for k, t in enumerate(sonar_stamps(frame))]
    blueprint = parse_blueprint(BLUEPRINT, "box-room") if variant.blueprint else None
    with RecordingWriter(path, session={"environment": "box-room"}, rig_text=RIG,
                         blueprint=blueprint) as writer:
        if variant.events:
            events = [*((stamp, INFO, "dflog.station", text) for stamp, text in STATIONS
                        if variant.stations), (T0 + S // 2, WARN, DRIVER_EVENT, DRIVER_TEXT)]
            for stamp, level, name, text in sorted(events):
                writer.event(stamp, level, name, text)
        for stamp, topic, message in sorted(items, key=lambda item: (item[0], item[1])):
            writer.write(topic, message, stamp)
    return path


# -- reading an .rrd back -----------------------------------------------------------------------


@dataclass
class EntityData:
    """Every chunk of one entity: temporal rows (with their timelines) and static values."""

    temporal: list[pa.RecordBatch]
    static: list[pa.RecordBatch]
    timelines: set[str]

    def column(self, name: str) -> list[Any]:
        """A component column over every temporal row, ordered by ``time``."""
        rows = []
        for batch in self.temporal:
            times = batch.column("time").cast(pa.int64()).to_pylist()
            rows += zip(times, batch.column(name).to_pylist(), strict=True)
        return [value for _, value in sorted(rows, key=lambda row: row[0])]

    def times_ns(self) -> list[int]:
        return sorted(t for b in self.temporal for t in b.column("time").cast(pa.int64())
                      .to_pylist())

    def steps(self) -> list[int]:
        rows = []
        for batch in self.temporal:
            rows += zip(batch.column("time").cast(pa.int64()).to_pylist(),
                        batch.column("step").to_pylist(), strict=True)
        return [step for _, step in sorted(rows)]

    def at(self, name: str, time_ns: int) -> Any:
        """The value of a component in the row at ``time_ns`` (the last such row)."""
        found = None
        for batch in self.temporal:
            times = batch.column("time").cast(pa.int64()).to_pylist()
            values = batch.column(name).to_pylist()
            for t, value in zip(times, values, strict=True):
                if t == time_ns:
                    found = value
        return found

    def static_value(self, name: str) -> Any:
        for batch in self.static:
            if name in batch.schema.names:
                return batch.column(name).to_pylist()[-1]
        return None


def read_rrd(path: Path) -> dict[str, EntityData]:
    """Entity path -> its chunks, from the file's recording store."""
    entities: dict[str, EntityData] = defaultdict(lambda: EntityData([], [], set()))
    for chunk in RrdReader(path).stream():
        entry = entities[chunk.entity_path]
        batch = chunk.to_record_batch()
        if chunk.is_static:
            entry.static.append(batch)
        else:
            entry.temporal.append(batch)
            entry.timelines.update(chunk.timeline_names)
    return dict(entities)
