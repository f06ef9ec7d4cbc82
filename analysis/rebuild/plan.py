"""The build plan: what will be built from what, decided and checked before any reading is
applied. ``plan_build`` refuses a recording or configuration that cannot be built (DflogError
naming the file, frame and stamp); the plan it returns is frozen and is the public face the run,
the view and the benchmarks read.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from analysis.filters import FilterPreset
from analysis.rebuild.config import EXTENT_MARGIN_CELLS, BuildConfig, check_config
from analysis.sensor_model import SensorModel, SensorSetup, model_kind
from analysis.sync import ECHO, NO_ECHO, PLACED, PoseTrack, classify_ranges
from dflog.errors import DflogError, RecordingError
from dflog.recording.contract import (
    EVENTS,
    POSE,
    RANGE_SCHEMA,
    SCAN,
    SCAN_SCHEMA,
    STATION_EVENT,
    TF_STATIC,
    parse_station,
)
from dflog.recording.messages import TransformStamped, quaternion_to_yaw
from dflog.recording.reader import Columns, LaserScans, Recording, open_recording
from dflog.world.blueprint import GridFrame
from dflog.world.rig import Rig
from dflog.world.se2 import compose_arrays

SCAN_BATCH = 2048
# Laser ranges the extent pass keeps for the run, so a recording of up to this size is decoded
# once (the Intel log: 0.7 MB); a longer one is read again rather than held in memory.
KEPT_SCAN_BYTES = 32 << 20

# Peak memory of a build per grid cell: two LGMs (log-odds float64 + update count int32), the
# laser kernel's int64 marks, the six snapshot grids (float64 + bool) and the temporaries of
# filtering and fusion.
BYTES_PER_CELL = 136

Mount = tuple[float, float, float]
Bounds = tuple[float, float, float, float]


@dataclass(frozen=True)
class Sensor:
    """A range sensor as the build uses it: mount in the base frame, valid ranges, model."""

    mount_x: float
    mount_y: float
    mount_yaw: float
    min_range: float
    max_range: float
    model: SensorModel | None


@dataclass(frozen=True)
class BuildPlan:
    """What a build maps, and with what.

    - ``recording``, ``config``, ``preset`` (the dedicated filters of eq. 10, 11);
    - ``track``: the poses the readings are placed by; ``mounts``: sensor frame -> (x, y, yaw);
    - ``sonar_table`` (the reader's sonar frame, None without sonar) and ``sonars``: sonar frame
      -> ``Sensor`` for the frames with a mount;
    - ``laser_topic`` (None without laser) and ``laser``: the laser of the first scan's layout,
      None when its frame has no mount;
    - ``frame``: the grid; ``skipped``: grid -> why it is not built; ``notes``;
    - ``station_ends``: stamps of the stop-and-go stations' ends (snapshot "station");
    - ``laser_scans``: every scan batch of ``laser_topic``, when the extent pass read them and
      they fit ``KEPT_SCAN_BYTES`` (the run then reads them from here), else None;
    - ``pose_frame``: the frame the poses, and so the grids, are in (``map``, ``odom``...).
    """

    recording: Recording
    config: BuildConfig
    preset: FilterPreset
    track: PoseTrack
    mounts: dict[str, Mount]
    sonar_table: Columns | None  # the columns of Recording.sonar()
    sonars: dict[str, Sensor]
    laser_topic: str | None
    laser: Sensor | None
    frame: GridFrame
    skipped: dict[str, str]
    notes: tuple[str, ...]
    station_ends: tuple[int, ...]
    laser_scans: tuple[LaserScans, ...] | None = None
    pose_frame: str = "map"

    @property
    def source(self) -> str:
        """The recording's file name, as errors and reports name it."""
        return self.recording.path.name

    def laser_for(self, scans: LaserScans) -> Sensor | None:
        """The laser of a batch of scans (its layout may differ from the first scan's)."""
        return laser_sensor(self.recording, scans, self.mounts, self.config)


def plan_build(recording: Recording | str | os.PathLike[str],
               config: BuildConfig | None = None) -> BuildPlan:
    """Check ``config`` and the recording and decide the grid; no reading is applied."""
    config = config or BuildConfig()
    preset = check_config(config)
    rec = open_recording(recording) if isinstance(recording, str | os.PathLike) else recording
    source = rec.path.name
    channels = rec.channels
    pose_topic = config.pose_topic or (rec.rig.odometry.topic if rec.rig else POSE)
    if pose_topic not in channels or channels[pose_topic].message_count == 0:
        raise RecordingError(f"{source}: no poses on {pose_topic}: expected the robot pose "
                             "(odometry, stations or a corrected track) to map with")
    has_sonar = any(c.schema_name == RANGE_SCHEMA and c.message_count
                    for c in channels.values())
    laser_topic = _laser_topic(rec)
    if not has_sonar and laser_topic is None:
        raise RecordingError(f"{source}: no range channel: expected sonar readings "
                             f"({RANGE_SCHEMA}) or laser scans ({SCAN_SCHEMA})")
    gap_ns = None if config.max_pose_gap is None else int(config.max_pose_gap * 1e9)
    poses, sonar_table = rec.pose_and_sonar_columns(pose_topic, sonar=has_sonar)
    track = PoseTrack.from_frame(poses, gap_ns)
    mounts = _mounts(rec)
    sonars = sonar_sensors(rec, sonar_table, mounts, config)
    first_scan = (next(iter(rec.iter_scans(batch=1, topic=laser_topic)), None)
                  if laser_topic else None)
    laser = laser_sensor(rec, first_scan, mounts, config)
    kept = _KeptScans()
    frame = _grid_frame(rec, track, config, lambda: _mapped_bounds(
        rec, track, mounts, sonar_table, sonars, laser_topic, config, kept))
    _check_memory(frame, source)
    skipped: dict[str, str] = {}
    if not has_sonar:
        skipped.update(sonar="no sonar channel", df_sonar="no sonar channel")
    if laser_topic is None:
        skipped.update(laser="no laser channel", df_laser="no laser channel")
    notes = []
    if skipped:
        notes.append("conventional and fused use only the "
                     f"{'sonar' if has_sonar else 'laser'} LGM")
    if first_scan is not None and laser is None:
        notes.append(f"laser frame {first_scan.frame_id!r} has no mount in the rig or "
                     f"{TF_STATIC}: its scans are not mapped")
    unmounted = sorted(set(sonar_table["frame_id"].tolist()) - set(sonars)
                       if sonar_table is not None else ())
    if unmounted:
        notes.append(f"sonar frames {', '.join(unmounted)} have no mount in the rig or "
                     f"{TF_STATIC}: their readings are not mapped")
    station_ends = tuple(_station_ends(rec)) if config.snapshot == "station" else ()
    return BuildPlan(rec, config, preset, track, mounts, sonar_table, sonars, laser_topic, laser,
                     frame, skipped, tuple(notes), station_ends,
                     None if kept.batches is None else tuple(kept.batches),
                     _pose_frame(poses))


def _pose_frame(poses: Columns) -> str:
    """The frame the poses are in (their first's; a pose track has one frame): the maps are
    built in it, and ``grids.mcap`` says so, so that the grids chain with the recording's /tf."""
    frame = str(poses["frame_id"][0]) if len(poses["frame_id"]) else ""
    return frame.lstrip("/") or "map"


@dataclass
class _KeptScans:
    """The scan batches the extent pass read: None until it starts, and once they outgrow
    ``KEPT_SCAN_BYTES``."""

    batches: list[LaserScans] | None = None
    size: int = 0

    def add(self, scans: LaserScans) -> None:
        self.size += scans.ranges.nbytes
        if self.size > KEPT_SCAN_BYTES:
            self.batches = None
        elif self.batches is not None:
            self.batches.append(scans)


def _laser_topic(rec: Recording) -> str | None:
    """The laser channel: the rig's, else /scan, else the first LaserScan channel by name."""
    topics = sorted(t for t, c in rec.channels.items()
                    if c.schema_name == SCAN_SCHEMA and c.message_count)
    preferred = rec.rig.laser.topic if rec.rig and rec.rig.laser else SCAN
    if preferred in topics:
        return preferred
    return topics[0] if topics else None


def _mounts(rec: Recording) -> dict[str, tuple[float, float, float]]:
    """Sensor frame -> mount (x, y, yaw) in the base frame: the rig's, else /tf_static's."""
    return sensor_mounts(rec.transforms() if TF_STATIC in rec.channels else [], rec.rig)


def sensor_mounts(static: list[TransformStamped],
                  rig: Rig | None) -> dict[str, tuple[float, float, float]]:
    """Sensor frame -> mount (x, y, yaw) in the base frame: the rig's, else the static
    transforms'."""
    mounts: dict[str, tuple[float, float, float]] = {}
    for t in static:
        mounts[t.child_frame_id] = (t.x, t.y, quaternion_to_yaw(t.qx, t.qy, t.qz, t.qw))
    if rig:
        for spec in rig.sensors:
            mounts[spec.frame_id] = tuple(spec.mount)
    return mounts


def sonar_sensors(rec: Recording, table: Columns | None,
                   mounts: dict[str, tuple[float, float, float]],
                   config: BuildConfig) -> dict[str, Sensor]:
    """Sonar frame -> sensor, for the frames with a mount, with the configured model
    (``sonar_model``). Cone half-angle and ranges come from the rig, else from the frame's
    first reading (field_of_view = 2 beta)."""
    if table is None:
        return {}
    specs = {s.frame_id: s for s in rec.rig.sonars} if rec.rig else {}
    make = model_kind("sonar", config.sonar_model).make
    sensors = {}
    frames, first = np.unique(table["frame_id"].astype(str), return_index=True)
    for frame_id, row in sorted(zip(frames.tolist(), first.tolist(), strict=True),
                                key=lambda found: found[1]):  # in order of first reading
        if frame_id not in mounts:
            continue
        spec = specs.get(frame_id)
        min_range = spec.min_range if spec else table["min_range"][row]
        max_range = spec.max_range if spec else table["max_range"][row]
        setup = SensorSetup(frame_id, float(max_range), half_angle=float(
            spec.beta if spec else table["field_of_view"][row] / 2.0))
        try:
            model = make(config, setup)
        except DflogError as error:
            raise RecordingError(f"{rec.path.name}: sonar frame {frame_id!r}: {error}") from None
        sensors[frame_id] = Sensor(*mounts[frame_id], float(min_range), float(max_range),
                                    model)
    return sensors


def laser_sensor(rec: Recording, first_scan: LaserScans | None,
                  mounts: dict[str, tuple[float, float, float]],
                  config: BuildConfig) -> Sensor | None:
    """The laser, when its frame has a mount, with the configured model (``laser_model``):
    ranges from the rig, else from the scans."""
    if first_scan is None or first_scan.frame_id not in mounts:
        return None
    where = (f"{rec.path.name}: laser scans of frame {first_scan.frame_id!r} from stamp "
             f"{int(first_scan.stamp_ns[0])} ns")
    increment = first_scan.angle_increment
    if not (math.isfinite(first_scan.angle_min) and math.isfinite(increment) and increment):
        raise RecordingError(f"{where}: angle_min {first_scan.angle_min!r}, angle_increment "
                             f"{increment!r} rad: expected finite angles and a non-zero beam "
                             "spacing")
    spec = rec.rig.laser if rec.rig and rec.rig.laser and (
        rec.rig.laser.frame_id == first_scan.frame_id) else None
    min_range = spec.min_range if spec else first_scan.range_min
    max_range = spec.max_range if spec else first_scan.range_max
    setup = SensorSetup(first_scan.frame_id, float(max_range),
                        angle_increment=float(increment))
    try:
        model = model_kind("laser", config.laser_model).make(config, setup)
    except DflogError as error:
        raise type(error)(f"{where}: {error}") from None
    return Sensor(*mounts[first_scan.frame_id], float(min_range), float(max_range), model)


def _grid_frame(rec: Recording, track: PoseTrack, config: BuildConfig,
                mapped_bounds: Callable[[], Bounds]) -> GridFrame:
    """The extent if given, else the blueprint's frame at the build's resolution, else the
    bounding box of the poses and of what the readings map (``mapped_bounds``), with
    ``EXTENT_MARGIN_CELLS`` to spare and the origin on the resolution."""
    res = config.resolution
    if config.extent is not None:
        return _frame_around(*config.extent, res)
    if rec.blueprint is not None:
        return rec.blueprint.frame.at_resolution(res)
    x_min, y_min, x_max, y_max = mapped_bounds()
    margin = EXTENT_MARGIN_CELLS * res
    x_min, x_max = min(x_min, track.x.min()) - margin, max(x_max, track.x.max()) + margin
    y_min, y_max = min(y_min, track.y.min()) - margin, max(y_max, track.y.max()) + margin
    # the origin on the resolution; 1e-9 keeps a bound already on it from rounding down a cell
    return _frame_around(math.floor(x_min / res + 1e-9) * res,
                         math.floor(y_min / res + 1e-9) * res, x_max, y_max, res)


def _reach(ranges: np.ndarray, sensor: Sensor) -> np.ndarray:
    """How far each reading maps (m): as its model says (``SensorModel.reach``) for an echo
    or a no echo, 0 for anything refused (invalid, too close)."""
    codes = classify_ranges(ranges, sensor.min_range, sensor.max_range)
    assert sensor.model is not None  # only mounted sensors are mapped
    # a no echo is sent as +inf, as the feeds send it, so that the model's own test agrees
    sent = np.where(codes == NO_ECHO, np.inf, ranges)
    return np.where((codes == ECHO) | (codes == NO_ECHO), sensor.model.reach(sent), 0.0)


def _mapped_bounds(rec: Recording, track: PoseTrack, mounts: dict[str, Mount],
                   sonar_table: Columns | None, sonars: dict[str, Sensor],
                   laser_topic: str | None, config: BuildConfig, kept: _KeptScans) -> Bounds:
    """(x_min, y_min, x_max, y_max) of the end points of every mapped laser beam and of the
    disc each mapped sonar reading reaches, placed at their stamps (the laser's mid-sweep
    turn moves an end point by well under the margin). The scans read are offered to
    ``kept``."""
    bounds = [math.inf, math.inf, -math.inf, -math.inf]

    def include(xs: np.ndarray, ys: np.ndarray) -> None:  # a running box: memory stays flat
        if xs.size:
            bounds[:] = (min(bounds[0], float(xs.min())), min(bounds[1], float(ys.min())),
                         max(bounds[2], float(xs.max())), max(bounds[3], float(ys.max())))

    if laser_topic is not None:
        kept.batches = []
        for scans in rec.iter_scans(batch=SCAN_BATCH, topic=laser_topic):
            kept.add(scans)
            sensor = laser_sensor(rec, scans, mounts, config)
            placed = track.interpolate(scans.stamp_ns)
            keep = placed.status == PLACED
            if sensor is None or not keep.any():
                continue
            x, y, yaw = compose_arrays(placed.x[keep], placed.y[keep], placed.theta[keep],
                                       sensor.mount_x, sensor.mount_y, sensor.mount_yaw)
            reach = _reach(scans.ranges[keep].astype(np.float64), sensor)
            heading = yaw[:, None] + scans.angles()[None, :]
            include(x, y)
            include(x[:, None] + reach * np.cos(heading), y[:, None] + reach * np.sin(heading))
    if sonar_table is not None and sonars:
        frames = sonar_table["frame_id"].astype(str)
        stamps = sonar_table["stamp_ns"]
        ranges = sonar_table["range_m"].astype(np.float64)
        for frame_id, sensor in sonars.items():
            rows = frames == frame_id
            placed = track.interpolate(stamps[rows])
            keep = placed.status == PLACED
            x, y, _ = compose_arrays(placed.x[keep], placed.y[keep], placed.theta[keep],
                                     sensor.mount_x, sensor.mount_y, sensor.mount_yaw)
            reach = _reach(ranges[rows][keep], sensor)
            include(x - reach, y - reach)
            include(x + reach, y + reach)
    return (bounds[0], bounds[1], bounds[2], bounds[3])


def _frame_around(x_min: float, y_min: float, x_max: float, y_max: float,
                  res: float) -> GridFrame:
    """The frame with its origin at (x_min, y_min) covering up to (x_max, y_max)."""
    return GridFrame(x_min, y_min, res, max(1, math.ceil((x_max - x_min) / res - 1e-9)),
                     max(1, math.ceil((y_max - y_min) / res - 1e-9)))


def _available_memory() -> int:
    """Bytes of memory available to a new allocation (Linux MemAvailable, else physical)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def _check_memory(frame: GridFrame, source: str) -> None:
    """Refuse a grid whose build would not fit in the memory available now."""
    need = frame.width * frame.height * BYTES_PER_CELL
    have = _available_memory()
    if need > have:
        raise DflogError(
            f"{source}: a grid of {frame.width} x {frame.height} cells at {frame.resolution:g} m "
            f"needs about {need / 2**30:.1f} GiB, {have / 2**30:.1f} GiB is available: expected "
            "a coarser resolution or a smaller extent")


def _station_ends(rec: Recording) -> list[int]:
    """Stamps (ns) of the ``end <k>`` station events, in time order."""
    if EVENTS not in rec.channels:
        return []
    return sorted(int(stamp) for stamp, _, _, name, msg in rec.iter_events()
                  if name == STATION_EVENT and (mark := parse_station(name, msg))
                  and not mark.begin)
