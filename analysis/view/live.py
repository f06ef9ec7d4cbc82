"""The live view: a recording followed as it is written (``dflog.recording.follow``), mapped as
it goes (``analysis.live.mapper``) and logged into Rerun with the offline view's entity paths
and layout family (``analysis.view.layout``), so one layout serves both.

Every ``period_s`` of wall time the view logs what arrived: the robot's poses and path, each new
laser scan's points and sonar cone, the sonar ranges, the recording's events, each channel's
message rate (``/health/<channel>``) and a warning when a sensor channel falls silent, and the
six grids as they stand, on the frame the tiles cover so far. When the recording is finished
the last grids are the whole session's; when its writer dies first, the view ends at the last
complete chunk and says so in its notes.

The view only reads the file: the recorder writes it whether or not anybody follows, so a slow,
closed or crashed viewer can only make the view skip frames, never the recording lose messages.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr

from analysis.align import blueprint_on
from analysis.live.mapper import LiveMapper, warm_up
from analysis.rebuild import GRID_NAMES, BuildConfig
from analysis.rebuild.feeds import SonarFeed
from analysis.view import log_grids, log_raw
from analysis.view.layout import (
    EVENTS,
    NOTES,
    ROBOT,
    ROBOT_BODY,
    TRAJECTORY,
    Clock,
    Contents,
    default_layout,
    health_series,
    map_cells,
    sonar_cone,
    sonar_range,
)
from analysis.view.render import APP_ID
from dflog.errors import DflogError
from dflog.recording import cdr
from dflog.recording.contract import EVENTS as EVENTS_CHANNEL
from dflog.recording.contract import SESSION_METADATA
from dflog.recording.follow import (
    FollowedMessage,
    FollowedRecording,
    find_followed,
    writer_holds,
)
from dflog.recording.messages import Log
from dflog.recording.schemas import same_type
from dflog.world.blueprint import GridFrame, parse_blueprint
from dflog.world.rig import Rig, parse_rig

POLL_PERIOD_S = 0.2          # how often the file is read
DEFAULT_UPDATE_PERIOD_S = 0.25  # the maps are derived and logged at most this often (wall s)
SILENT_AFTER_S = 2.0         # a sensor channel without a message this long is reported silent
WAIT_NOTE_PERIOD_S = 10.0
DEFAULT_FRAME_M = 10.0       # the first view bounds without a blueprint: a square this wide
FUSED_3D_PERIOD_S = 5.0      # the fused map's 3D boxes are drawn at most this often (wall s)

Waiting = Callable[[str], None]


@dataclass
class LiveReport:
    """What a live view did: updates logged, messages read, readings mapped, the latency of
    each update (s, wall time from the oldest reading it maps being written to its logging),
    and how it ended."""

    source: str
    updates: int = 0
    messages: int = 0
    mapped: int = 0
    latencies_s: list[float] = field(default_factory=list)
    finished: bool = False
    stopped: str | None = None
    notes: list[str] = field(default_factory=list)
    frame: GridFrame | None = None
    tile_bytes: int = 0


def open_followed(path: Path, waiting: Waiting | None = None, timeout_s: float | None = None,
                  since_ns: int | None = None) -> FollowedRecording:
    """The recording at ``path`` (or its writer's partial file), waiting for a writer that has
    taken the name but not yet made the file; DflogError when there is nothing to follow.

    ``since_ns`` (wall time): follow only a session begun since then (a recorder's own view,
    started beside it): an older file of the same name is not it, so wait for the writer.
    Without it a name that no file has and no writer holds is refused at once (a mistyped
    name must not wait forever).
    """
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    noted = -math.inf
    while True:
        found = find_followed(path)
        if found is None and since_ns is None and not writer_holds(path):
            return FollowedRecording(path)  # refuses: nothing there, nobody writing it
        if found is not None and (since_ns is None or found != path
                                  or found.stat().st_mtime_ns >= since_ns):
            return FollowedRecording(path)
        if deadline is not None and time.monotonic() > deadline:
            raise DflogError(f"{path}: no such recording, and nothing began writing it within "
                             f"{timeout_s:g} s")
        if waiting is not None and time.monotonic() - noted > WAIT_NOTE_PERIOD_S:
            waiting(f"waiting for {path} to be written (Ctrl-C stops)")
            noted = time.monotonic()
        time.sleep(POLL_PERIOD_S)


def read_header(followed: FollowedRecording, timeout_s: float = 5.0) -> list[FollowedMessage]:
    """Read up to the first message (a dflog writer puts the rig, the blueprint and the
    session before it); returns the messages read on the way."""
    deadline = time.monotonic() + timeout_s
    messages: list[FollowedMessage] = []
    while not messages and not (followed.finished or followed.stopped):
        messages += followed.poll()
        if messages or time.monotonic() > deadline:
            break
        time.sleep(POLL_PERIOD_S)
    return messages


def live_recording_id(followed: FollowedRecording) -> str:
    """The offline view's recording id of the same recording (``ViewPlan.recording_id``), so
    a later ``dflog view`` replaces the live one in the viewer; the file's name until the
    session metadata is known."""
    start = followed.metadata.get(SESSION_METADATA, {}).get("start_time_ns")
    key = f"dflog-view:{followed.path.name}:{start}" if start else f"dflog-live:{followed.path}"
    return str(uuid.uuid5(uuid.NAMESPACE_URL, key))


def follow(path: str | os.PathLike[str], connect: Callable[[rr.RecordingStream], None],
           config: BuildConfig | None = None, period_s: float = DEFAULT_UPDATE_PERIOD_S,
           waiting: Waiting | None = None, stop: Callable[[], bool] | None = None,
           since_ns: int | None = None) -> LiveReport:
    """Follow the recording at ``path`` into a stream that ``connect`` points somewhere (an
    .rrd, a viewer), until it is finished, its writer dies, or ``stop()`` (``since_ns``: as
    ``open_followed``)."""
    warm_up(config)  # while the recorder starts, not on its first readings
    followed = open_followed(Path(path), waiting, since_ns=since_ns)
    with followed:
        pending = read_header(followed)
        stream = rr.RecordingStream(APP_ID, recording_id=live_recording_id(followed))
        connect(stream)
        try:
            return LiveView(followed, stream, config, period_s, pending).run(stop)
        finally:
            stream.disconnect()


class LiveView:
    """One followed recording logged into ``stream`` as it grows; ``run`` until it ends."""

    def __init__(self, followed: FollowedRecording, stream: rr.RecordingStream,
                 config: BuildConfig | None = None,
                 period_s: float = DEFAULT_UPDATE_PERIOD_S,
                 pending: list[FollowedMessage] | None = None) -> None:
        """``pending``: messages already read (``read_header``) and not yet taken."""
        self.followed, self.stream, self.period_s = followed, stream, period_s
        self.config = config or BuildConfig()
        self.report = LiveReport(source=followed.path.name)
        self._pending = list(pending or [])
        self.rig: Rig | None = (parse_rig(followed.rig_toml, f"{followed.file_path} (rig)")
                                if followed.rig_toml else None)
        self.blueprint = (parse_blueprint(followed.blueprint_toml,
                                          f"{followed.file_path} (blueprint)")
                          if followed.blueprint_toml else None)
        self.mapper = LiveMapper(self.config, self.rig, self.blueprint, followed.path.name)
        self.names = {s.frame_id: s.name for s in self.rig.sonars} if self.rig else {}
        self._reading_stamps: list[np.ndarray] = []
        self._clock_cache: Clock | None = None
        self._last_heard: dict[str, int] = {}  # channel -> log time of its last message
        self._silent: set[str] = set()
        self._counts: Counter[str] = Counter()
        self._last_update = time.monotonic()
        self._frame: GridFrame | None = None
        self._logged_sonars: set[str] = set()
        self._oldest_written: int | None = None  # log time of the oldest reading not yet shown
        self._last_3d = -math.inf
        self._start_layout()

    # -- the layout and what never changes -------------------------------------------------

    def _view_frame(self) -> GridFrame:
        if self.blueprint is not None:
            return self.blueprint.frame.at_resolution(self.config.resolution)
        res, half = self.config.resolution, DEFAULT_FRAME_M / 2
        cells = round(DEFAULT_FRAME_M / res)
        return GridFrame(-half, -half, res, cells, cells)

    def _start_layout(self) -> None:
        stream, frame = self.stream, self._view_frame()
        stream.set_log_time_enabled(False)
        stream.set_log_tick_enabled(False)
        sonars = tuple(self.names.values())
        grids = tuple(g for g in GRID_NAMES if self._expects(g))
        contents = Contents(grids=grids, frame=frame, sonars=sonars,
                            has_blueprint=self.blueprint is not None, has_table1=False,
                            has_log=True, has_health=True, has_match=False)
        stream.send_blueprint(default_layout(contents))
        log_grids.log_grid_frames(stream, frame, ())
        if self.blueprint is not None:
            truth = blueprint_on(self.blueprint, frame)
            log_grids.log_blueprint(stream, self.blueprint, frame, truth, grids)
        stream.log(ROBOT_BODY, rr.LineStrips2D(log_raw.body_outline(log_raw.body_radius(
            self.rig)), colors=log_raw.ROBOT_COLOUR, radii=log_raw.LINE_RADIUS,
            draw_order=30.0), static=True)
        stream.log(TRAJECTORY, rr.LineStrips2D.from_fields(
            colors=[log_raw.TRAJECTORY_COLOUR], radii=[log_raw.THIN_LINE_RADIUS],
            draw_order=log_raw.READINGS_DRAW_ORDER), static=True)
        stream.log(log_raw.LASER, rr.Points2D.from_fields(
            colors=[log_raw.LASER_COLOUR], radii=[log_raw.POINT_RADIUS],
            draw_order=log_raw.READINGS_DRAW_ORDER), static=True)

    def _expects(self, grid: str) -> bool:
        """Whether the rig promises the input of ``grid`` (without a rig: every grid)."""
        if self.rig is None:
            return True
        if grid in ("sonar", "df_sonar"):
            return bool(self.rig.sonars)
        if grid in ("laser", "df_laser"):
            return self.rig.laser is not None
        return True

    # -- the loop --------------------------------------------------------------------------

    def run(self, stop: Callable[[], bool] | None = None) -> LiveReport:
        """Follow until the recording is finished, its writer dies, or ``stop()`` says so."""
        followed = self.followed
        while True:
            messages, self._pending = self._pending + followed.poll(), []
            self._take(messages)
            ended = followed.finished or followed.stopped is not None
            due = time.monotonic() - self._last_update >= self.period_s
            if ended or due:
                self.update(final=ended)
            if ended or (stop is not None and stop()):
                break
            if not messages:
                time.sleep(POLL_PERIOD_S)
        report = self.report
        report.finished, report.stopped = followed.finished, followed.stopped
        if followed.stopped:
            self._note(followed.stopped, "WARN")
        report.frame, report.tile_bytes = (self.mapper.frame(), self.mapper.sonar_lgm.nbytes
                                           + self.mapper.laser_lgm.nbytes)
        return report

    def _take(self, messages: list[FollowedMessage]) -> None:
        self.mapper.add(messages)
        self.report.messages += len(messages)
        for message in messages:
            self._counts[message.topic] += 1
            self._last_heard[message.topic] = message.log_time_ns
            if message.topic == EVENTS_CHANNEL and same_type(message.schema_name, Log.TYPE):
                self._log_event(cdr.decode(Log.TYPE, message.data))
        written = [m.log_time_ns for m in messages if m.topic != EVENTS_CHANNEL]
        if written and self._oldest_written is None:
            self._oldest_written = min(written)

    def update(self, final: bool = False) -> None:
        """Map what the poses cover and log it: raw readings, health, the grids."""
        mapper = self.mapper
        done = mapper.finish() if final else mapper.advance()
        self.report.mapped += done
        self._log_raw()
        self._log_health()
        if done or final:
            self._log_grids()
            oldest = self._oldest_written
            if done and oldest is not None:
                self.report.latencies_s.append(max(0.0, (time.time_ns() - oldest) / 1e9))
            self._oldest_written = None
        self._last_update = time.monotonic()
        self.report.updates += 1

    def _clock(self) -> Clock:
        """The clock over every reading mapped so far, made again only when readings came."""
        if self._clock_cache is None:
            stamps = (np.concatenate(self._reading_stamps) if self._reading_stamps
                      else np.zeros(0, np.int64))
            self._clock_cache = Clock(stamps)
        return self._clock_cache

    def _log_raw(self) -> None:
        mapper, stream = self.mapper, self.stream
        fed = [feed.stamp_ns for feed in mapper.fed_sonar]
        fed += [scans.stamp_ns for scans, _ in mapper.fed_scans]
        if fed:
            self._reading_stamps += fed
            self._clock_cache = None
        track = mapper.track
        if track is None:
            return
        clock = self._clock()
        for feed in mapper.fed_sonar:
            self._log_cones(clock, feed)
        for scans, sensor in mapper.fed_scans:
            points, lengths = log_raw.scan_points(
                track, scans, (sensor.mount_x, sensor.mount_y, sensor.mount_yaw),
                sensor.min_range, sensor.max_range, self.config.laser_deskew)
            stream.send_columns(log_raw.LASER, indexes=clock.columns(scans.stamp_ns),
                                columns=rr.Points2D.columns(positions=points).partition(lengths))
        half = track.theta / 2
        stream.send_columns(ROBOT, indexes=clock.columns(track.stamp_ns[-1:]),
                            columns=rr.Transform3D.columns(
                                translation=[[track.x[-1], track.y[-1], 0.0]],
                                quaternion=[[0.0, 0.0, np.sin(half[-1]), np.cos(half[-1])]]))
        clock.set(stream, track.end_ns)
        stream.log(TRAJECTORY, rr.LineStrips2D([log_raw.path_so_far(track)]))

    def _log_cones(self, clock: Clock, feed: SonarFeed) -> None:
        stream = self.stream
        for index in np.unique(feed.which):
            rows = feed.which == index
            sensor = feed.sensors[index]
            frame_id = str(feed.frames[index])
            name = self.names.get(frame_id, frame_id)
            stamps = feed.stamp_ns[rows]
            ranges = feed.range_m[rows]
            colour = log_raw.sonar_colour(list(self.names).index(frame_id)
                                          if frame_id in self.names else len(self.names))
            if name not in self._logged_sonars:
                self._logged_sonars.add(name)
                stream.log(sonar_range(name), rr.SeriesLines(names=name, colors=colour),
                           static=True)
                stream.log(sonar_cone(name), rr.LineStrips2D.from_fields(
                    colors=[(*colour, log_raw.CONE_ALPHA)], radii=[log_raw.THIN_LINE_RADIUS],
                    draw_order=log_raw.READINGS_DRAW_ORDER), static=True)
            shown = np.where(np.isinf(ranges), sensor.max_range, ranges)
            stream.send_columns(sonar_range(name), indexes=clock.columns(stamps),
                                columns=rr.Scalars.columns(scalars=shown))
            drawn = feed.mapped[rows]
            if sensor.model is None or not drawn.any():
                continue
            strips = log_raw.cone_strips(feed.x[rows], feed.y[rows], feed.yaw[rows],
                                         np.full(rows.sum(), sensor.model.half_angle), shown)
            stream.send_columns(sonar_cone(name), indexes=clock.columns(stamps),
                                columns=rr.LineStrips2D.columns(strips=list(strips[drawn]))
                                .partition(drawn.astype(np.int64)))

    def _log_health(self) -> None:
        """Messages per second of each channel since the last update, and the sensor channels
        that fell silent: no message for SILENT_AFTER_S of log time while others speak."""
        stream, now = self.stream, time.monotonic()
        elapsed = max(now - self._last_update, 1e-3)
        stamp = self.mapper.last_stamp_ns or (self.followed.last_log_time_ns or 0)
        self._clock().set(stream, stamp)
        for topic in self._last_heard:  # every channel heard of: a silent one plots 0
            stream.log(health_series(topic), rr.Scalars(self._counts[topic] / elapsed))
        self._counts.clear()
        latest = self.followed.last_log_time_ns or 0
        for topic, heard in self._last_heard.items():
            if not topic.startswith(("/sonar", "/scan", "/pose")):
                continue  # events and transforms come when they come
            quiet_s = (latest - heard) / 1e9
            if quiet_s > SILENT_AFTER_S and topic not in self._silent:
                self._silent.add(topic)
                self._note(f"{topic} silent for {quiet_s:.1f} s", "WARN")
            elif quiet_s <= SILENT_AFTER_S and topic in self._silent:
                self._silent.discard(topic)
                self._note(f"{topic} speaks again", "INFO")

    def _log_grids(self) -> None:
        mapper, stream = self.mapper, self.stream
        frame = mapper.frame()
        if frame is None:
            return
        self._clock().set(stream, mapper.last_stamp_ns or 0)
        grids = mapper.grids(frame=frame)
        for name, grid in grids.items():
            image = rr.SegmentationImage(log_grids.grid_classes(grid), opacity=1.0,
                                         draw_order=log_grids.GRID_DRAW_ORDER)
            # the map grows: its placement changes with its frame
            placement = [log_grids.image_placement(frame)] if frame != self._frame else []
            stream.log(map_cells(name), *placement, image)
        # the boxes are the bulkiest thing the view sends: a few a minute keep the viewer light
        now = time.monotonic()
        if "fused" in grids and (self.mapper.finished
                                 or now - self._last_3d >= FUSED_3D_PERIOD_S):
            stream.log(log_grids.FUSED_3D_CELLS, log_grids.fused_boxes(grids["fused"]))
            self._last_3d = now
        self._frame = frame

    def _log_event(self, event: Log) -> None:
        self._clock().set(self.stream, event.stamp_ns)
        self.stream.log(EVENTS, rr.TextLog(f"{event.name}: {event.msg}",
                                           level=log_raw.LOG_LEVELS.get(event.level, "INFO")))

    def _note(self, text: str, level: str) -> None:
        self.report.notes.append(text)
        stamp = self.mapper.last_stamp_ns or (self.followed.last_log_time_ns or 0)
        self._clock().set(self.stream, stamp)
        self.stream.log(NOTES, rr.TextLog(text, level=level))



