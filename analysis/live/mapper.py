"""The maps of a session while it is recorded: messages in as they are written, the sonar and
laser LGMs on growing tiles (``analysis.live.tiles``), and the six grids of a snapshot derived
from them on demand, as the offline build derives them (``analysis.rebuild.run.derive_layers``).

A reading is mapped as soon as the pose track covers it (a laser scan: its whole sweep), by the
offline build's own feeds (``analysis.rebuild.feeds``): the same placement, classification and
model, so at the end of a session the live LGMs equal ``dflog build`` of the finished recording
with the same configuration, cell by cell to float rounding. Readings the track cannot place
yet wait; when the session ends (``finish``) the ones after the last pose are counted as the
offline build counts them (after the pose track) and left out.

Two things the offline build knows in advance are learnt here as the session goes: the nominal
pose period that sets the longest pose gap a reading is placed across (the median interval of
the poses so far; give ``max_pose_gap`` to fix it), and which channel is the laser (the rig's,
else the first LaserScan channel that speaks, where the offline build prefers ``/scan``).
``readings_per_pose`` is an offline-only option: a live map refuses it rather than map
differently.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.live.tiles import TiledLogOddsGrid
from analysis.outputs import ProbabilityGrid
from analysis.rebuild.config import GRID_NAMES, BuildConfig, check_config
from analysis.rebuild.feeds import LaserFeed, SonarFeed
from analysis.rebuild.plan import Sensor, laser_sensor, sensor_mounts, sonar_sensors
from analysis.rebuild.run import SCAN_COUNT_KEYS, derive_layers
from analysis.sensor_model import ConeModel, LaserModel, Scan
from analysis.sync import REASONS, PoseTrack
from dflog.errors import DflogError
from dflog.recording import cdr
from dflog.recording.contract import POSE, TF_STATIC
from dflog.recording.follow import FollowedMessage
from dflog.recording.messages import (
    LaserScan,
    PoseStamped,
    Range,
    TFMessage,
    TransformStamped,
    quaternion_to_yaw,
)
from dflog.recording.reader import Columns, LaserScans
from dflog.recording.schemas import same_type
from dflog.world.blueprint import Blueprint, GridFrame
from dflog.world.rig import Rig

SONAR_COLUMNS = {"stamp_ns": pl.Int64, "frame_id": pl.String, "range_m": pl.Float32,
                 "min_range": pl.Float32, "max_range": pl.Float32, "field_of_view": pl.Float32}


def _columns(frame: pl.DataFrame) -> Columns:
    """A frame's columns as numpy arrays, as the build's feeds read a recording's tables."""
    return {name: frame[name].to_numpy() for name in frame.columns}


@dataclass
class _Source:
    """What the build's sensor set-up asks of a recording: its name and rig."""

    path: Path
    rig: Rig | None


@dataclass
class _Step:
    """The inputs of one feed pass, shaped as the feeds read a ``BuildPlan``."""

    config: BuildConfig
    track: PoseTrack
    sonar_table: Columns | None
    sonars: dict[str, Sensor]
    laser_sensor: Any

    def laser_for(self, scans: LaserScans) -> Sensor | None:
        return self.laser_sensor(scans)


@dataclass
class LiveCounts:
    """What the live map did with every reading so far (``BuildReport.counts``' keys)."""

    sonar: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    laser_scans: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SCAN_COUNT_KEYS,
                                                                              0))
    laser_beams: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REASONS, 0))


class LiveMapper:
    """The LGMs of a recording that is still being written; ``add`` messages, ``advance`` to
    map what the poses cover, ``grids`` for a snapshot, ``finish`` when the session ends."""

    def __init__(self, config: BuildConfig | None = None, rig: Rig | None = None,
                 blueprint: Blueprint | None = None, source: str = "live session") -> None:
        self.config = config = config or BuildConfig()
        self.preset = check_config(config)
        if config.readings_per_pose is not None:
            raise DflogError(f"readings_per_pose {config.readings_per_pose}: a live map cannot "
                             "cap readings per pose (an offline build option); leave it unset")
        self.rig, self.blueprint = rig, blueprint
        self._source = _Source(Path(source), rig)
        self.pose_topic = config.pose_topic or (rig.odometry.topic if rig else POSE)
        self.laser_topic: str | None = rig.laser.topic if rig and rig.laser else None
        anchor = _anchor(config, blueprint)
        self.sonar_lgm = TiledLogOddsGrid(*anchor, config.resolution, config.clamp)
        self.laser_lgm = TiledLogOddsGrid(*anchor, config.resolution, config.clamp)
        self.has_sonar = self.has_laser = False
        self.counts = LiveCounts()
        self._gap_ns = None if config.max_pose_gap is None else int(config.max_pose_gap * 1e9)
        # the poses so far, one array per ``add`` (joined by numpy, not Python, at each advance)
        self._pose_stamps: list[np.ndarray] = []
        self._pose_values: list[np.ndarray] = []  # x, y, theta
        self._static: list[TransformStamped] = []
        self._mounts = sensor_mounts([], rig)
        self._sonars: dict[str, Sensor] = {}
        self._sonar_rows: list[tuple[int, str, float, float, float, float]] = []
        self._scans: list[tuple[int, LaserScan]] = []
        self.track: PoseTrack | None = None
        self.mapped = 0  # readings (sonar readings and laser scans) through the feeds
        # what the last advance fed, for a view to draw: sonar feeds, and (scans, laser) pairs
        self.fed_sonar: list[SonarFeed] = []
        self.fed_scans: list[tuple[LaserScans, Sensor]] = []
        self.last_stamp_ns: int | None = None
        self.finished = False

    # -- in --------------------------------------------------------------------------------

    def add(self, messages: Iterable[FollowedMessage]) -> None:
        """Take messages as they were written (any channel; the ones the maps need are kept)."""
        poses: list[tuple[int, float, float, float]] = []
        for message in messages:
            schema = message.schema_name
            if message.topic == self.pose_topic and same_type(schema, PoseStamped.TYPE):
                pose = cdr.decode(PoseStamped.TYPE, message.data)
                poses.append((pose.stamp_ns, pose.x, pose.y,
                              quaternion_to_yaw(pose.qx, pose.qy, pose.qz, pose.qw)))
            elif same_type(schema, Range.TYPE):
                reading = cdr.decode(Range.TYPE, message.data)
                self._sonar_rows.append((reading.stamp_ns, reading.frame_id, reading.range,
                                         reading.min_range, reading.max_range,
                                         reading.field_of_view))
                self.has_sonar = True
            elif same_type(schema, LaserScan.TYPE) and self._is_laser(message.topic):
                self._scans.append((message.log_time_ns, cdr.decode(LaserScan.TYPE,
                                                                    message.data)))
                self.has_laser = True
            elif message.topic == TF_STATIC and same_type(schema, TFMessage.TYPE):
                self._static += cdr.decode(TFMessage.TYPE, message.data).transforms
                self._mounts = sensor_mounts(self._static, self.rig)
        if poses:
            self._pose_stamps.append(np.array([p[0] for p in poses], np.int64))
            self._pose_values.append(np.array([p[1:] for p in poses], np.float64))

    def _is_laser(self, topic: str) -> bool:
        if self.laser_topic is None:
            self.laser_topic = topic  # no rig laser: the first laser channel that speaks
        return topic == self.laser_topic

    # -- mapping ---------------------------------------------------------------------------

    def advance(self) -> int:
        """Map every waiting reading the pose track now covers; returns how many were mapped."""
        return self._map(final=False)

    def finish(self) -> int:
        """The session has ended: map what the track covers, count the rest as the offline
        build would (after the pose track) and map nothing more."""
        done = self._map(final=True)
        self.finished = True
        return done

    def _map(self, final: bool) -> int:
        if self.finished or not self._pose_stamps:
            return 0
        self.fed_sonar, self.fed_scans = [], []
        values = np.concatenate(self._pose_values)
        self.track = track = PoseTrack(np.concatenate(self._pose_stamps), values[:, 0],
                                       values[:, 1], values[:, 2], self._gap_ns)
        updates: list[tuple[int, int, Any]] = []
        updates += self._sonar_updates(track, final)
        updates += self._laser_updates(track, final)
        updates.sort(key=lambda update: (update[0], update[1]))  # the build's order
        for stamp, _, apply in updates:
            apply()
            self.last_stamp_ns = max(stamp, self.last_stamp_ns or stamp)
        self.mapped += len(updates)
        return len(updates)

    def _step(self, track: PoseTrack, table: Columns | None) -> _Step:
        return _Step(self.config, track, table, self._sonars,
                     lambda scans: laser_sensor(self._source, scans, self._mounts, self.config))

    def _sonar_updates(self, track: PoseTrack, final: bool) -> list[tuple[int, int, Any]]:
        ready = [row for row in self._sonar_rows if final or row[0] <= track.end_ns]
        if not ready:
            return []
        self._sonar_rows = [row for row in self._sonar_rows if not final and row[0] >
                            track.end_ns]
        table = pl.DataFrame(ready, schema=SONAR_COLUMNS, orient="row").sort(
            "stamp_ns", maintain_order=True)
        new = table.filter(~pl.col("frame_id").is_in(list(self._sonars)))
        if new.height:
            self._sonars.update(sonar_sensors(self._source, _columns(new), self._mounts,
                                              self.config))
        counts: dict[str, int] = {}
        feed = SonarFeed(self._step(track, _columns(table)), self.sonar_lgm, counts)
        for reason, count in counts.items():
            self.counts.sonar[reason] += count
        self.fed_sonar.append(feed)
        return [(stamp, 0, apply) for stamp, apply in feed.until(table.height)]

    def _laser_updates(self, track: PoseTrack, final: bool) -> list[tuple[int, int, Any]]:
        ready, waiting = [], []
        for log_time, scan in self._scans:
            sweep_ns = round((scan.ranges.size - 1) * max(_finite(scan.time_increment), 0.0)
                             * 1e9)
            (ready if final or scan.stamp_ns + sweep_ns <= track.end_ns else waiting).append(
                (log_time, scan))
        self._scans = waiting
        if not ready:
            return []
        feed = LaserFeed(self._step(track, None), self.laser_lgm, self.counts.laser_scans,
                         self.counts.laser_beams)
        updates = []
        for scans in _batches(ready):
            for j in feed.load(scans):
                if feed.placed[j]:
                    updates.append((int(scans.stamp_ns[j]), 1, feed.updater(j)))
            if feed.sensor is not None:
                self.fed_scans.append((scans, feed.sensor))
        return updates

    # -- out -------------------------------------------------------------------------------

    @property
    def waiting(self) -> int:
        """Readings received that the pose track does not cover yet."""
        return len(self._sonar_rows) + len(self._scans)

    @property
    def mounts(self) -> dict[str, tuple[float, float, float]]:
        """Sensor frame -> mount in the base frame, as known so far (rig, /tf_static)."""
        return self._mounts

    def frame(self) -> GridFrame | None:
        """The frame holding every tile of both LGMs, None before the first mapped reading."""
        frames = [f for f in (self.sonar_lgm.bounds(), self.laser_lgm.bounds()) if f]
        if not frames:
            return None
        res = self.config.resolution
        left = min(f.origin_x for f in frames)
        bottom = min(f.origin_y for f in frames)
        right = max(f.origin_x + f.width * res for f in frames)
        top = max(f.origin_y + f.height * res for f in frames)
        return GridFrame(left, bottom, res, round((right - left) / res),
                         round((top - bottom) / res))

    def grids(self, names: tuple[str, ...] = GRID_NAMES,
              frame: GridFrame | None = None) -> dict[str, ProbabilityGrid]:
        """The grids of ``names`` the session can give so far, on ``frame`` (default: the
        tiles' bounding frame), derived from the LGMs as the offline build derives them."""
        frame = frame or self.frame()
        if frame is None:
            return {}
        shape = (frame.height, frame.width)
        nothing = (np.full(shape, 0.5), np.zeros(shape, bool))
        sonar = self.sonar_lgm.layer(frame) if self.has_sonar else nothing
        laser = self.laser_lgm.layer(frame) if self.has_laser else nothing
        layers = derive_layers(sonar, laser, self.config, self.preset, names)
        skipped = set()
        if not self.has_sonar:
            skipped |= {"sonar", "df_sonar"}
        if not self.has_laser:
            skipped |= {"laser", "df_laser"}
        return {name: ProbabilityGrid(*layers[name], frame) for name in names
                if name not in skipped}


def warm_up(config: BuildConfig | None = None) -> None:
    """Load every kernel a live map uses (numba's cache; compiled once per machine), on a
    scratch grid, so that a view started before its session maps the first readings at once."""
    config = config or BuildConfig()
    res = config.resolution
    grid = TiledLogOddsGrid(0.0, 0.0, res)
    grid.add_reading(ConeModel(math.radians(15.0), 2.0, 2 * res), 0.0, 0.0, 0.0, 1.0)
    beams = np.linspace(-1.0, 1.0, 64)
    for halfwidth in (res / 2.0, math.inf):  # the beam-axis kernel and the window kernel
        grid.add_reading(LaserModel(0.02, 2.0, 2 * res, axis_halfwidth=halfwidth), 0.0, 0.0,
                         0.0, Scan(beams, np.full(beams.size, 1.0)))
    frame = grid.bounds()
    layer = grid.layer(frame)
    derive_layers(layer, layer, config, check_config(config), GRID_NAMES)


def _anchor(config: BuildConfig, blueprint: Blueprint | None) -> tuple[float, float]:
    """The lattice corner the offline build's frame would lie on (``plan._grid_frame``)."""
    if config.extent is not None:
        return float(config.extent[0]), float(config.extent[1])
    if blueprint is not None:
        frame = blueprint.frame.at_resolution(config.resolution)
        return frame.origin_x, frame.origin_y
    return 0.0, 0.0


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 0.0


def _batches(scans: list[tuple[int, LaserScan]]) -> list[LaserScans]:
    """Consecutive scans of one layout (frame, angles, timing, limits, beam count) as one
    ``LaserScans`` batch each, as the reader hands them to the build."""
    batches: list[LaserScans] = []
    start = 0
    for end in range(1, len(scans) + 1):
        if end < len(scans) and _layout(scans[end][1]) == _layout(scans[start][1]):
            continue
        group = scans[start:end]
        first = group[0][1]
        batches.append(LaserScans(
            stamp_ns=np.array([s.stamp_ns for _, s in group], np.int64),
            log_time_ns=np.array([t for t, _ in group], np.int64),
            ranges=np.vstack([s.ranges for _, s in group]).astype(np.float32),
            frame_id=first.frame_id, angle_min=first.angle_min,
            angle_increment=first.angle_increment, time_increment=first.time_increment,
            scan_time=first.scan_time, range_min=first.range_min, range_max=first.range_max))
        start = end
    return batches


def _layout(scan: LaserScan) -> tuple:
    return (scan.frame_id, scan.angle_min, scan.angle_increment, scan.time_increment,
            scan.scan_time, scan.range_min, scan.range_max, scan.ranges.size)
