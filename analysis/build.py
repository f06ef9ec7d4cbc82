"""The time-stepped build: every reading of a recording into the sonar and laser LGMs, in time
order, with snapshots of every derived grid along the way (the paper's Figure 3).

Readings are placed by ``analysis.sync`` (SE(2) pose at the header stamp, composed with the
sensor mount) and applied with the recursive Bayes update (eq. 8) of Murphy's model (eq. 2-5).
A snapshot turns the two LGMs into six grids: ``sonar`` and ``laser`` (the LGMs), ``conventional``
(the thresholding baseline), ``df_sonar`` and ``df_laser`` (the dedicated filters, eq. 10, 11)
and ``fused`` (the fusion of the two filtered LGMs). Laser scans stream in batches, so memory
stays bounded by the grids whatever the recording's length.

Everything that can be refused is refused before any reading is applied: a bad configuration,
an unknown preset or fusion rule, a grid too large for memory, a recording without poses or
without any range channel.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from functools import partial
from itertools import count
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from analysis.align import check_compatible
from analysis.conventional import ConventionalParams, conventional_map
from analysis.filters import DEFAULT_PRESET, FilterPreset, apply_filter, load_preset
from analysis.fusion import DEFAULT_FUSION, FUSION_RULES, fuse
from analysis.lgm import LogOddsGrid
from analysis.match import match_grids
from analysis.outputs import (
    GRIDS_MCAP,
    SUMMARY_JSON,
    ProbabilityGrid,
    grid_files,
    write_grid_files,
    write_snapshot,
    write_summary,
)
from analysis.sensor_model import ConeModel, LaserModel
from analysis.sync import (
    AFTER_TRACK,
    BEFORE_TRACK,
    IN_GAP,
    INVALID,
    MAPPED_CODES,
    NO_ECHO,
    PLACED,
    REASONS,
    TOO_CLOSE,
    UNKNOWN_FRAME,
    PoseTrack,
    classify_ranges,
    scan_yaw_ramp,
)
from dflog.errors import DflogError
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
from dflog.recording.messages import quaternion_to_yaw
from dflog.recording.reader import LaserScans, Recording, open_recording
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import GridFrame
from dflog.world.se2 import compose_arrays, wrap_angles

GRID_NAMES = ("sonar", "laser", "conventional", "df_sonar", "df_laser", "fused")
SNAPSHOT_MODES = ("station", "end", "reading")
SCAN_BATCH = 2048
# Peak memory of a build per grid cell: two LGMs (log-odds float64 + update count int32), the six
# snapshot grids (float64 + bool) and the temporaries of filtering and fusion.
BYTES_PER_CELL = 128
SCAN_COUNT_KEYS = ("mapped", *(REASONS[code] for code in (BEFORE_TRACK, AFTER_TRACK, IN_GAP,
                                                          UNKNOWN_FRAME)))

ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class BuildConfig:
    """How to rebuild the maps.

    - ``resolution``: cell size (m). The grid frame is the blueprint's (resampled to this cell
      size) when the recording has one, else the pose track's bounding box grown by the longest
      sensor range; ``extent`` = (x_min, y_min, x_max, y_max) in metres overrides both.
    - ``filter_preset``: dedicated filter preset name or .toml path (eq. 10, 11).
    - ``fusion``: how the filtered LGMs are fused, one of ``analysis.fusion.FUSION_RULES``.
    - ``conventional``: parameters of the reconstructed thresholding baseline (eq. 1).
    - ``sonar_tolerance``, ``laser_tolerance``: Region I half-width (m) of eq. 2-5.
    - ``laser_group``: beam decimation of the paper's footnote 1; ``laser_beam_half_angle``
      (rad): the beam cone, None = half the spacing of the kept beams; ``laser_on_axis``:
      score the laser's cells as elements of the optic axis (True, see analysis.sensor_model)
      or with their own angle from the beam (False, the literal cone).
    - ``max_occupied``: eq. 2's ceiling (0.98, the paper).
    - ``clamp``: (p_min, p_max) log-odds clamp of the LGMs, None = unclamped (the paper).
    - ``snapshot``: "station" (at the end of each stop-and-go station, and at the end), "end",
      a period in seconds of recording time, or "reading" (after every mapped reading).
    - ``max_pose_gap``: longest pose interval (s) a reading may be interpolated across, None =
      twice the nominal pose period.
    - ``laser_deskew``: correct each beam for the robot's turn during the sweep.
    - ``pose_topic``: the poses to map with, None = the rig's odometry topic, else /pose (the
      simulator's ground truth /pose/truth separates sensor-model error from odometry error).
    """

    resolution: float = 0.05
    filter_preset: str = DEFAULT_PRESET
    fusion: str = DEFAULT_FUSION
    conventional: ConventionalParams = field(default_factory=ConventionalParams)
    sonar_tolerance: float = 0.1
    laser_tolerance: float = 0.05
    laser_group: int = 1
    laser_beam_half_angle: float | None = None
    laser_on_axis: bool = True
    max_occupied: float = 0.98
    clamp: tuple[float, float] | None = None
    snapshot: str | float = "station"
    extent: tuple[float, float, float, float] | None = None
    max_pose_gap: float | None = None
    laser_deskew: bool = True
    pose_topic: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The configuration as plain JSON-able values."""
        return asdict(self)


@dataclass
class BuildReport:
    """What the build did with every reading, and what it could not build.

    ``counts`` maps "sonar" and "laser_beams" to a count per reason of ``analysis.sync.REASONS``
    (echo and no_echo are mapped, the others are not) and "laser_scans" to "mapped" and the
    track reasons. ``skipped`` maps a grid (or input) that was not built to why.
    """

    source: str
    frame: GridFrame
    counts: dict[str, dict[str, int]]
    skipped: dict[str, str]
    notes: list[str]
    poses: int
    invalid_poses: int
    pose_gaps: int
    nominal_pose_period_s: float
    max_pose_gap_s: float
    steps: int = 0
    snapshots: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON-able values."""
        return asdict(self)


@dataclass(frozen=True)
class Snapshot:
    """The grids after ``step`` mapped readings (sonar readings and laser scans), at recording
    time ``stamp_ns``; ``index`` counts snapshots from 0."""

    index: int
    step: int
    stamp_ns: int
    grids: dict[str, ProbabilityGrid]


@dataclass(frozen=True)
class _Sensor:
    """A range sensor as the build uses it: mount in the base frame, valid ranges, model."""

    mount_x: float
    mount_y: float
    mount_yaw: float
    min_range: float
    max_range: float
    model: ConeModel | LaserModel | None


def check_config(config: BuildConfig) -> FilterPreset:
    """Refuse an impossible configuration (DflogError naming the key); returns the preset."""
    def fail(key: str, value: object, expected: str) -> DflogError:
        return DflogError(f"build config: {key} {value!r}, expected {expected}")

    if not (math.isfinite(config.resolution) and config.resolution > 0):
        raise fail("resolution", config.resolution, "a positive cell size in metres")
    if config.fusion not in FUSION_RULES:
        raise fail("fusion", config.fusion, f"one of {', '.join(FUSION_RULES)}")
    snapshot = config.snapshot
    if isinstance(snapshot, str):
        if snapshot not in SNAPSHOT_MODES:
            raise fail("snapshot", snapshot, f"one of {', '.join(SNAPSHOT_MODES)} or seconds")
    elif isinstance(snapshot, bool) or not (math.isfinite(snapshot) and snapshot > 0):
        raise fail("snapshot period", snapshot, "a positive number of seconds")
    if config.extent is not None:
        x_min, y_min, x_max, y_max = config.extent
        if not (all(math.isfinite(v) for v in config.extent) and x_min < x_max
                and y_min < y_max):
            raise fail("extent", config.extent,
                       "finite (x_min, y_min, x_max, y_max) with x_min < x_max, y_min < y_max")
    if config.max_pose_gap is not None and not config.max_pose_gap > 0:
        raise fail("max_pose_gap", config.max_pose_gap, "a positive number of seconds")
    if config.clamp is not None and not 0.0 < config.clamp[0] < 0.5 < config.clamp[1] < 1.0:
        raise fail("clamp", config.clamp, "(p_min, p_max) with 0 < p_min < 0.5 < p_max < 1")
    for key in ("sonar_tolerance", "laser_tolerance"):
        value = getattr(config, key)
        if not (math.isfinite(value) and value >= 0):
            raise fail(key, value, "a tolerance >= 0 in metres")
    if not 0.0 < config.max_occupied <= 1.0:
        raise fail("max_occupied", config.max_occupied, "a probability in (0, 1]")
    if isinstance(config.laser_group, bool) or not (isinstance(config.laser_group, int)
                                                    and config.laser_group >= 1):
        raise fail("laser_group", config.laser_group, "an integer >= 1")
    half_angle = config.laser_beam_half_angle
    if half_angle is not None and not 0.0 < half_angle < math.pi / 2:
        raise fail("laser_beam_half_angle", half_angle, "radians in (0, pi/2)")
    if not isinstance(config.conventional, ConventionalParams):
        raise fail("conventional", config.conventional, "a ConventionalParams")
    return load_preset(config.filter_preset)


class MapBuild:
    """A build in progress: iterate it for its snapshots; ``report`` fills as it runs.

    Construction does every check and reads the poses; no reading is applied until the first
    snapshot is asked for.
    """

    def __init__(self, recording: Recording | str | os.PathLike[str],
                 config: BuildConfig | None = None,
                 progress: ProgressCallback | None = None) -> None:
        self.config = config = config or BuildConfig()
        self.preset = check_config(config)
        if isinstance(recording, str | os.PathLike):
            recording = open_recording(recording)
        self.recording = rec = recording
        self.progress = progress
        source = rec.path.name
        channels = rec.channels
        pose_topic = config.pose_topic or (rec.rig.odometry.topic if rec.rig else POSE)
        if pose_topic not in channels or channels[pose_topic].message_count == 0:
            raise DflogError(f"{source}: no poses on {pose_topic}: expected the robot pose "
                             "(odometry, stations or a corrected track) to map with")
        has_sonar = any(c.schema_name == RANGE_SCHEMA and c.message_count
                        for c in channels.values())
        self.laser_topic = _laser_topic(rec)
        if not has_sonar and self.laser_topic is None:
            raise DflogError(f"{source}: no range channel: expected sonar readings "
                             f"({RANGE_SCHEMA}) or laser scans ({SCAN_SCHEMA})")
        gap_ns = None if config.max_pose_gap is None else int(config.max_pose_gap * 1e9)
        self.track = track = PoseTrack.from_frame(rec.poses(pose_topic), gap_ns)
        self.mounts = _mounts(rec)
        self.sonar_table = rec.sonar() if has_sonar else None
        self.sonars = _sonar_sensors(rec, self.sonar_table, self.mounts, config)
        first_scan = (next(iter(rec.iter_scans(batch=1, topic=self.laser_topic)), None)
                      if self.laser_topic else None)
        laser = _laser_sensor(rec, first_scan, self.mounts, config)
        self.frame = _grid_frame(rec, track, [*self.sonars.values(), laser], config)
        _check_memory(self.frame, source)
        skipped: dict[str, str] = {}
        if not has_sonar:
            skipped.update(sonar="no sonar channel", df_sonar="no sonar channel")
        if self.laser_topic is None:
            skipped.update(laser="no laser channel", df_laser="no laser channel")
        notes = []
        if skipped:
            notes.append("conventional and fused use only the "
                         f"{'sonar' if has_sonar else 'laser'} LGM")
        if first_scan is not None and laser is None:
            notes.append(f"laser frame {first_scan.frame_id!r} has no mount in the rig or "
                         f"{TF_STATIC}: its scans are not mapped")
        unmounted = sorted(set(self.sonar_table["frame_id"].unique()) - set(self.sonars)
                           if self.sonar_table is not None else ())
        if unmounted:
            notes.append(f"sonar frames {', '.join(unmounted)} have no mount in the rig or "
                         f"{TF_STATIC}: their readings are not mapped")
        self.report = BuildReport(
            source=source, frame=self.frame,
            counts={"sonar": dict.fromkeys(REASONS, 0),
                    "laser_scans": dict.fromkeys(SCAN_COUNT_KEYS, 0),
                    "laser_beams": dict.fromkeys(REASONS, 0)},
            skipped=skipped, notes=notes, poses=int(track.stamp_ns.size),
            invalid_poses=track.invalid_poses, pose_gaps=track.gaps,
            nominal_pose_period_s=track.nominal_period_ns / 1e9,
            max_pose_gap_s=track.max_gap_ns / 1e9)
        self._station_ends = _station_ends(rec) if config.snapshot == "station" else []
        self.sonar_lgm = LogOddsGrid(self.frame, config.clamp) if has_sonar else None
        self.laser_lgm = LogOddsGrid(self.frame, config.clamp) if self.laser_topic else None
        self._snapshots = self._run()

    def __iter__(self) -> MapBuild:
        return self

    def __next__(self) -> Snapshot:
        return next(self._snapshots)

    def grids(self) -> dict[str, ProbabilityGrid]:
        """The grids the recording can give, from the LGMs as they stand now."""
        frame, config = self.frame, self.config
        shape = (frame.height, frame.width)
        nothing = (np.full(shape, 0.5), np.zeros(shape, bool))
        sonar = (self.sonar_lgm.probability(), self.sonar_lgm.known()) if self.sonar_lgm \
            else nothing
        laser = (self.laser_lgm.probability(), self.laser_lgm.known()) if self.laser_lgm \
            else nothing
        df_sonar = apply_filter(sonar[0], self.preset.sonar, sonar[1])
        df_laser = apply_filter(laser[0], self.preset.laser, laser[1])
        layers = {
            "sonar": sonar,
            "laser": laser,
            "conventional": conventional_map(*sonar, *laser, config.conventional),
            "df_sonar": (df_sonar, sonar[1]),
            "df_laser": (df_laser, laser[1]),
            "fused": fuse(df_sonar, sonar[1], df_laser, laser[1], config.fusion),
        }
        return {name: ProbabilityGrid(*layers[name], frame)
                for name in GRID_NAMES if name not in self.report.skipped}

    # -- the run -------------------------------------------------------------------------------

    def _run(self) -> Iterator[Snapshot]:
        """Apply the readings in time order, yielding the scheduled snapshots and a final one."""
        snapshot = self.config.snapshot
        schedule = self._schedule()
        due = next(schedule, None)
        index, step, stamp, taken_at = 0, 0, self.track.start_ns, -1
        for reading_stamp, apply in self._readings():
            while due is not None and due < reading_stamp:
                stamp = max(stamp, due)
                yield self._snapshot(index, step, stamp)
                index, taken_at, due = index + 1, step, next(schedule, None)
            apply()
            step += 1
            stamp = max(stamp, reading_stamp)
            if snapshot == "reading":
                yield self._snapshot(index, step, stamp)
                index, taken_at = index + 1, step
        if snapshot == "station":  # stations that end after the last reading
            for due_stamp in ([] if due is None else [due, *schedule]):
                stamp = max(stamp, due_stamp)
                yield self._snapshot(index, step, stamp)
                index, taken_at = index + 1, step
        if taken_at != step:
            yield self._snapshot(index, step, stamp)

    def _schedule(self) -> Iterator[int]:
        """Recording times (ns) of the snapshots taken between readings."""
        snapshot = self.config.snapshot
        if snapshot == "station":
            return iter(self._station_ends)
        if isinstance(snapshot, str):
            return iter(())
        period_ns = round(snapshot * 1e9)
        return (self.track.start_ns + k * period_ns for k in count(1))

    def _snapshot(self, index: int, step: int, stamp_ns: int) -> Snapshot:
        self.report.steps, self.report.snapshots = step, index + 1
        return Snapshot(index, step, int(stamp_ns), self.grids())

    def _readings(self) -> Iterator[tuple[int, Callable[[], None]]]:
        """(stamp, update) of every mapped reading, sonar and laser merged in stamp order (each
        laser batch in stamp order); refused readings are counted, never yielded."""
        sonar = _SonarFeed(self) if self.sonar_table is not None else None
        sonar_total = 0 if sonar is None else sonar.stamp_ns.size
        scan_total = (self.recording.channels[self.laser_topic].message_count
                      if self.laser_topic else 0)
        scans_done = 0
        if self.laser_topic:
            laser = _LaserFeed(self)
            for scans in self.recording.iter_scans(batch=SCAN_BATCH, topic=self.laser_topic):
                order = laser.load(scans)
                # the sonar readings due before each scan, found for the whole batch at once
                sonar_stops = (np.searchsorted(sonar.stamp_ns, scans.stamp_ns[order], "right")
                               if sonar is not None else ())
                for position, j in enumerate(order):
                    if sonar is not None:
                        yield from sonar.until(sonar_stops[position])
                    if laser.placed[j]:
                        yield int(scans.stamp_ns[j]), laser.updater(j)
                scans_done += scans.stamp_ns.size
                self._progress(scans_done + (sonar.next_row if sonar else 0),
                               scan_total + sonar_total)
        if sonar is not None:
            yield from sonar.until(sonar.stamp_ns.size)
        self._progress(scan_total + sonar_total, scan_total + sonar_total)

    def _progress(self, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress(done, total)


class _SonarFeed:
    """The sonar readings, placed all at once (the table is small), handed out in stamp order."""

    def __init__(self, build: MapBuild) -> None:
        table, sonars = build.sonar_table, build.sonars
        self.lgm, self.next_row = build.sonar_lgm, 0
        self.stamp_ns = table["stamp_ns"].to_numpy()
        self.range_m = table["range_m"].to_numpy().astype(np.float64)
        frames, self.which = np.unique(table["frame_id"].to_numpy().astype(str),
                                       return_inverse=True)
        unmounted = _Sensor(0.0, 0.0, 0.0, math.nan, math.nan, None)
        self.sensors = [sonars.get(f, unmounted) for f in frames]
        per_row = {key: np.array([getattr(s, key) for s in self.sensors])[self.which]
                   for key in ("mount_x", "mount_y", "mount_yaw", "min_range", "max_range")}
        placed = build.track.interpolate(self.stamp_ns)
        self.x, self.y, self.yaw = compose_arrays(placed.x, placed.y, placed.theta,
                                                 per_row["mount_x"], per_row["mount_y"],
                                                 per_row["mount_yaw"])
        codes = placed.status.copy()
        mounted = np.array([f in sonars for f in frames])[self.which]
        codes[(codes == PLACED) & ~mounted] = UNKNOWN_FRAME
        by_range = classify_ranges(self.range_m, per_row["min_range"], per_row["max_range"])
        # The model decides no-echo on the float64 limit; send +inf so that it agrees.
        self.range_m[by_range == NO_ECHO] = np.inf
        codes = np.where(codes == PLACED, by_range, codes)
        tally = np.bincount(codes, minlength=len(REASONS))
        build.report.counts["sonar"] = dict(zip(REASONS, map(int, tally), strict=True))
        self.mapped = np.isin(codes, MAPPED_CODES)

    def until(self, stop: int) -> Iterator[tuple[int, Callable[[], None]]]:
        """The mapped readings of the rows before ``stop`` not handed out yet."""
        while self.next_row < stop:
            row = self.next_row
            self.next_row += 1
            if self.mapped[row]:
                yield int(self.stamp_ns[row]), partial(
                    self.lgm.update_cone, self.x[row], self.y[row], self.yaw[row],
                    self.range_m[row], self.sensors[self.which[row]].model)


class _LaserFeed:
    """One batch of laser scans at a time: placed, deskewed and classified beam by beam."""

    def __init__(self, build: MapBuild) -> None:
        self.build, self.track, self.lgm = build, build.track, build.laser_lgm
        self.deskew = build.config.laser_deskew
        self.scan_counts = build.report.counts["laser_scans"]
        self.beam_counts = build.report.counts["laser_beams"]
        self._sensors: dict[tuple[str, float, float, float], _Sensor | None] = {}

    def _sensor(self, scans: LaserScans) -> _Sensor | None:
        """The laser of this batch's layout (the reader starts a new batch when it changes)."""
        layout = (scans.frame_id, scans.angle_increment, scans.range_min, scans.range_max)
        if layout not in self._sensors:
            build = self.build
            self._sensors[layout] = _laser_sensor(build.recording, scans, build.mounts,
                                                  build.config)
        return self._sensors[layout]

    def load(self, scans: LaserScans) -> np.ndarray:
        """Place and classify a batch; returns its scan indices in stamp order."""
        n, beams = scans.ranges.shape
        self.sensor = s = self._sensor(scans)
        increment = scans.time_increment if math.isfinite(scans.time_increment) else 0.0
        sweep_ns = np.full(n, round((beams - 1) * max(increment, 0.0) * 1e9), np.int64)
        placed, turn = scan_yaw_ramp(self.track, scans.stamp_ns, sweep_ns)
        status = placed.status if s is not None else np.full(n, UNKNOWN_FRAME)
        self.placed = status == PLACED
        refused = np.bincount(status[~self.placed], minlength=len(REASONS))
        for code in np.flatnonzero(refused):
            self.scan_counts[REASONS[code]] += int(refused[code])
            self.beam_counts[REASONS[code]] += int(refused[code]) * beams
        self.scan_counts["mapped"] += int(self.placed.sum())
        order = np.argsort(scans.stamp_ns, kind="stable")
        if not self.placed.any():
            return order
        self.rows = np.cumsum(self.placed) - 1  # scan index -> row among the placed scans
        self.ranges = scans.ranges[self.placed].astype(np.float64)
        codes = classify_ranges(self.ranges, s.min_range, s.max_range)
        for code, total in enumerate(np.bincount(codes.ravel(), minlength=len(REASONS))):
            self.beam_counts[REASONS[code]] += int(total)
        # The model maps every non-negative range: refused beams must touch nothing, and
        # no-echo beams are sent as +inf so that the model's own float64 test agrees.
        self.ranges[(codes == INVALID) | (codes == TOO_CLOSE)] = np.nan
        self.ranges[codes == NO_ECHO] = np.inf
        self.x, self.y, self.yaw = compose_arrays(placed.x, placed.y, placed.theta, s.mount_x,
                                                 s.mount_y, s.mount_yaw)
        # Deskew: beam i of B is measured (i / (B - 1) - 1/2) of a sweep after mid-sweep, when
        # the robot has turned that share of the sweep's turn.
        ramp = np.linspace(-0.5, 0.5, beams) if self.deskew else np.zeros(beams)
        angles = scans.angles()[None, :] + turn[self.placed][:, None] * ramp[None, :]
        self.angles = wrap_angles(angles) if np.abs(angles).max() > np.pi else angles
        return order

    def updater(self, j: int) -> Callable[[], None]:
        """The update of placed scan ``j``, from the mid-sweep sensor pose."""
        row = self.rows[j]
        return partial(self.lgm.update_scan, self.x[j], self.y[j], self.yaw[j], self.angles[row],
                       self.ranges[row], self.sensor.model)


# -- planning helpers ---------------------------------------------------------------------------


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
    mounts: dict[str, tuple[float, float, float]] = {}
    if TF_STATIC in rec.channels:
        for t in rec.transforms():
            mounts[t.child_frame_id] = (t.x, t.y, quaternion_to_yaw(t.qx, t.qy, t.qz, t.qw))
    if rec.rig:
        for spec in (*rec.rig.sonars, *([rec.rig.laser] if rec.rig.laser else [])):
            mounts[spec.frame_id] = (spec.mount.x, spec.mount.y, spec.mount.yaw)
    return mounts


def _sonar_sensors(rec: Recording, table: pl.DataFrame | None,
                   mounts: dict[str, tuple[float, float, float]],
                   config: BuildConfig) -> dict[str, _Sensor]:
    """Sonar frame -> sensor, for the frames with a mount. Cone half-angle and ranges come from
    the rig, else from the frame's first reading (field_of_view = 2 beta)."""
    if table is None:
        return {}
    specs = {s.frame_id: s for s in rec.rig.sonars} if rec.rig else {}
    sensors = {}
    for row in table.group_by("frame_id", maintain_order=True).first().iter_rows(named=True):
        frame_id = row["frame_id"]
        if frame_id not in mounts:
            continue
        spec = specs.get(frame_id)
        beta = spec.beta if spec else row["field_of_view"] / 2.0
        min_range = spec.min_range if spec else row["min_range"]
        max_range = spec.max_range if spec else row["max_range"]
        try:
            model = ConeModel(float(beta), float(max_range), config.sonar_tolerance,
                              config.max_occupied)
        except DflogError as error:
            raise DflogError(f"{rec.path.name}: sonar frame {frame_id!r}: {error}") from None
        sensors[frame_id] = _Sensor(*mounts[frame_id], float(min_range), float(max_range),
                                    model)
    return sensors


def _laser_sensor(rec: Recording, first_scan: LaserScans | None,
                  mounts: dict[str, tuple[float, float, float]],
                  config: BuildConfig) -> _Sensor | None:
    """The laser, when its frame has a mount: ranges from the rig, else from the scans."""
    if first_scan is None or first_scan.frame_id not in mounts:
        return None
    where = (f"{rec.path.name}: laser scans of frame {first_scan.frame_id!r} from stamp "
             f"{int(first_scan.stamp_ns[0])} ns")
    increment = first_scan.angle_increment
    if not (math.isfinite(first_scan.angle_min) and math.isfinite(increment) and increment):
        raise DflogError(f"{where}: angle_min {first_scan.angle_min!r}, angle_increment "
                         f"{increment!r} rad: expected finite angles and a non-zero beam spacing")
    spec = rec.rig.laser if rec.rig and rec.rig.laser and (
        rec.rig.laser.frame_id == first_scan.frame_id) else None
    min_range = spec.min_range if spec else first_scan.range_min
    max_range = spec.max_range if spec else first_scan.range_max
    try:
        if config.laser_beam_half_angle is None:
            model = LaserModel.for_scan(increment, float(max_range), config.laser_tolerance,
                                        config.laser_group, config.max_occupied,
                                        on_axis=config.laser_on_axis)
        else:
            model = LaserModel(config.laser_beam_half_angle, float(max_range),
                               config.laser_tolerance, config.max_occupied, config.laser_group,
                               on_axis=config.laser_on_axis)
    except DflogError as error:
        raise DflogError(f"{where}: {error}") from None
    return _Sensor(*mounts[first_scan.frame_id], float(min_range), float(max_range), model)


def _grid_frame(rec: Recording, track: PoseTrack, sensors: list[_Sensor | None],
                config: BuildConfig) -> GridFrame:
    """The extent if given, else the blueprint's frame at the build's resolution, else the pose
    track's bounding box grown by the farthest a sensor reaches (origin on the resolution)."""
    res = config.resolution
    if config.extent is not None:
        return _frame_around(*config.extent, res)
    if rec.blueprint is not None:
        return rec.blueprint.frame.at_resolution(res)
    reach = max((math.hypot(s.mount_x, s.mount_y) + s.max_range for s in sensors if s),
                default=0.0)
    x_min, x_max = track.x.min() - reach, track.x.max() + reach
    y_min, y_max = track.y.min() - reach, track.y.max() + reach
    return _frame_around(math.floor(x_min / res) * res, math.floor(y_min / res) * res,
                         x_max, y_max, res)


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
    events = rec.events().filter(pl.col("name") == STATION_EVENT)
    return sorted(int(stamp) for stamp, name, msg in events.select("stamp_ns", "name", "msg")
                  .iter_rows() if (mark := parse_station(name, msg)) and not mark.begin)


def iter_build(recording: Recording | str | os.PathLike[str], config: BuildConfig | None = None,
               progress: ProgressCallback | None = None) -> MapBuild:
    """The build as an iterator of ``Snapshot`` s (see ``BuildConfig.snapshot``); the returned
    ``MapBuild`` also carries ``report`` and ``frame``. Raises DflogError before any reading is
    applied when the recording or the configuration cannot be built. ``progress(done, total)``
    is called as readings are consumed."""
    return MapBuild(recording, config, progress)


@dataclass
class BuildResult:
    """The final grids, the report, and what was written (``out_dir`` builds only): the number of
    snapshots in ``grids.mcap``, the files, and the MATCH score of each grid when the recording
    has a blueprint."""

    grids: dict[str, ProbabilityGrid]
    report: BuildReport
    snapshots_written: int = 0
    files: list[Path] = field(default_factory=list)
    match: dict[str, float] = field(default_factory=dict)


def build_maps(recording: Recording | str | os.PathLike[str], config: BuildConfig | None = None,
               out_dir: str | os.PathLike[str] | None = None,
               progress: ProgressCallback | None = None) -> BuildResult:
    """Build every grid of a recording to its end (see ``iter_build``).

    With ``out_dir``, also write each final grid as map_server YAML + PGM and as .npy
    (probabilities and known mask), every snapshot to ``out_dir/grids.mcap`` and a summary JSON;
    the same input gives the same bytes. A build that fails or is interrupted part-way removes
    what it had written.
    """
    build = iter_build(recording, config, progress)
    rec, blueprint = build.recording, build.recording.blueprint
    if blueprint is not None:  # MATCH needs the blueprint on the grid: refuse now, not at the end
        reference = blueprint.frame
        check_compatible(reference, (reference.height, reference.width), build.frame)
    if out_dir is None:
        *_, final = build  # the build always ends with a snapshot of its final state
        return BuildResult(final.grids, build.report,
                           match=match_grids(final.grids, blueprint) if blueprint else {})
    created = not Path(out_dir).exists()
    out = _output_dir(out_dir, rec)
    files = [out / GRIDS_MCAP]
    try:
        return _build_into(build, out, files)
    except BaseException:  # a refused reading, a full disk, Ctrl-C: leave no half-written output
        for path in files:
            path.unlink(missing_ok=True)
        if created and not any(out.iterdir()):
            out.rmdir()
        raise


def _build_into(build: MapBuild, out: Path, files: list[Path]) -> BuildResult:
    """Run ``build`` writing every snapshot to ``files[0]`` (grids.mcap), then the final grids
    and the summary; every file is listed in ``files`` before it is written."""
    rec, blueprint = build.recording, build.recording.blueprint
    written = 0
    with RecordingWriter(files[0], session={"source": build.report.source,
                                            "derived_by": "dflog build",
                                            "config": json.dumps(build.config.to_dict(),
                                                                 sort_keys=True)},
                         rig_text=rec.rig.to_toml() if rec.rig else None,
                         blueprint=blueprint) as writer:
        for snapshot in build:  # the build always ends with a snapshot of its final state
            write_snapshot(writer, snapshot.stamp_ns, snapshot.grids)
            written += 1
    grids = snapshot.grids
    match = match_grids(grids, blueprint) if blueprint is not None else {}
    result = BuildResult(grids, build.report, written, files, match)
    for name, grid in grids.items():
        files += grid_files(out, name)
        write_grid_files(out, name, grid)
    files.append(out / SUMMARY_JSON)
    write_summary(files[-1], summary(result, build.config))
    return result


def summary(result: BuildResult, config: BuildConfig) -> dict[str, Any]:
    """What ``summary.json`` holds: configuration, report, and per grid its evidence and MATCH."""
    grids = {name: {"known_cells": int(grid.known.sum()),
                    "mean_known_probability": float(grid.prob[grid.known].mean())
                    if grid.known.any() else float("nan"),
                    "match": result.match.get(name)}
             for name, grid in result.grids.items()}
    return {"config": config.to_dict(), "report": result.report.to_dict(), "grids": grids,
            "snapshots_written": result.snapshots_written}


def _output_dir(out_dir: str | os.PathLike[str], rec: Recording) -> Path:
    out = Path(out_dir)
    if rec.path.resolve() == (out / GRIDS_MCAP).resolve():
        raise DflogError(f"{out}: the output directory holds the source recording as "
                         f"{GRIDS_MCAP}: expected another directory (the source is never "
                         "overwritten)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DflogError(f"{out}: cannot create the output directory ({error.strerror})") \
            from error
    return out
