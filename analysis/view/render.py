"""The Rerun view of a recording, logged: ``write_view`` (an .rrd), ``spawn_view`` (the native
viewer) and ``ViewPlan`` behind both. The maps come from the time-stepped build
(``analysis.rebuild.iter_build``); what goes where is in ``analysis.view.layout``.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import rerun as rr

from analysis.align import blueprint_on
from analysis.rebuild import GRID_NAMES, BuildConfig, MapBuild, iter_build
from analysis.view import DEFAULT_PERIOD_S, log_grids, log_raw
from analysis.view.layout import PANELS, Clock, Contents, default_layout
from analysis.view.serve import listening, no_display, rerun_executable, unreachable
from dflog.errors import DflogError
from dflog.recording.contract import EVENTS, STATION_EVENT, parse_station
from dflog.recording.reader import Recording, open_recording
from dflog.world.blueprint import GridFrame
from dflog.world.output_files import check_output, output_file

APP_ID = "dflog"
SPAWN_PORT = 9876  # the native viewer's (and the SDK's) default

ProgressCallback = Callable[[int, int], None]


@dataclass
class ViewReport:
    """What the view holds: grids drawn, snapshots, readings sent, and the notes it logged."""

    source: str
    frame: GridFrame
    grids: list[str]
    snapshots: int = 0
    scans: int = 0
    sonar_readings: int = 0
    poses: int = 0
    events: int = 0
    notes: list[str] = field(default_factory=list)
    out: Path | None = None


def default_snapshot(rec: Recording) -> str | float:
    """"station" for a stop-and-go recording (station events), else a period in seconds."""
    if EVENTS in rec.channels:
        names = rec.events()["name"]
        if (names == STATION_EVENT).any():
            return "station"
    return DEFAULT_PERIOD_S


def _station_begins(rec: Recording) -> list[tuple[int, int]]:
    """(stamp, k) of every ``begin <k>`` station event."""
    if EVENTS not in rec.channels:
        return []
    begins = []
    for stamp, name, msg in rec.events().select("stamp_ns", "name", "msg").iter_rows():
        mark = parse_station(name, msg)
        if mark is not None and mark.begin:
            begins.append((int(stamp), mark.index))
    return begins


class ViewPlan:
    """A view ready to be logged: the build (checked, nothing applied yet), the clock, what the
    layout shows, and the notes on what it cannot."""

    def __init__(self, recording: Recording | str | os.PathLike[str],
                 config: BuildConfig | None = None,
                 progress: ProgressCallback | None = None) -> None:
        rec = recording if isinstance(recording, Recording) else open_recording(recording)
        config = config or BuildConfig(snapshot=default_snapshot(rec))
        self.build: MapBuild = iter_build(rec, config, progress)
        build, report = self.build, self.build.report
        self.grids = tuple(g for g in GRID_NAMES if g not in report.skipped)
        sonar_stamps = (build.plan.sonar_table["stamp_ns"]
                        if build.plan.sonar_table is not None else np.zeros(0, np.int64))
        begins = _station_begins(rec) if config.snapshot == "station" else []
        self.clock = Clock(np.concatenate([sonar_stamps, log_raw.scan_stamps(build)]), begins)
        self.sonars = log_raw.sonar_names(build)
        self.events = rec.events() if EVENTS in rec.channels else None
        self.truth = self.metrics = None
        if rec.blueprint is not None:
            self.truth = blueprint_on(rec.blueprint, build.frame)
            self.metrics = log_grids.MetricSeries(rec.blueprint, self.truth, build.frame,
                                                  report.source)
        self.notes = self._notes(rec)
        self.report = ViewReport(source=report.source, frame=build.frame,
                                 grids=list(self.grids), notes=self.notes)

    def _notes(self, rec: Recording) -> list[str]:
        report = self.build.report
        notes = []
        for why in sorted(set(report.skipped.values())):
            left_out = [g for g, w in report.skipped.items() if w == why]
            notes.append(f"{why}: the {', '.join(left_out)} views are left out")
        notes += report.notes
        if rec.blueprint is None:
            notes.append("no blueprint in the recording: the maps are shown without the "
                         "blueprint overlay, and MATCH and Table 1 are not drawn")
        elif self.metrics.table1_problem:
            notes.append(self.metrics.table1_problem)
        return notes

    def contents(self) -> Contents:
        rec = self.build.recording
        return Contents(grids=self.grids, frame=self.build.frame,
                        sonars=tuple(self.sonars.values()),
                        has_blueprint=rec.blueprint is not None,
                        has_table1=self.metrics is not None
                        and self.metrics.table1_problem is None,
                        has_log=bool(self.notes) or (self.events is not None
                                                     and self.events.height > 0))

    def layout(self) -> rr.blueprint.Blueprint:
        return default_layout(self.contents())

    def recording_id(self) -> str:
        """Stable per source recording, so reopening a view replaces it in the viewer."""
        rec = self.build.recording
        start = rec.session.get("start_time_ns", str(self.build.plan.track.start_ns))
        return str(uuid.uuid5(uuid.NAMESPACE_URL, f"dflog-view:{self.report.source}:{start}"))

    def log(self, stream: rr.RecordingStream) -> ViewReport:
        """Everything into ``stream``: static placement first, raw channels as columns, then the
        build's snapshots as it runs."""
        build, clock, report = self.build, self.clock, self.report
        rec = build.recording
        stream.set_log_time_enabled(False)
        stream.set_log_tick_enabled(False)
        log_grids.log_grid_frames(stream, build.frame, self.grids)
        if rec.blueprint is not None:
            log_grids.log_blueprint(stream, rec.blueprint, build.frame, self.truth, self.grids)
        log_raw.log_robot(stream, clock, build.plan.track, log_raw.body_radius(rec.rig))
        report.poses = int(build.plan.track.stamp_ns.size)
        report.sonar_readings = log_raw.log_sonar(stream, clock, build)
        if build.plan.laser_topic is not None:
            report.scans = log_raw.log_laser(stream, clock, build)
        if self.events is not None:
            report.events = log_raw.log_events(stream, clock, self.events)
        self._log_snapshots(stream, self.metrics)
        if self.metrics is not None:
            self.metrics.send(stream, clock)
        log_raw.log_notes(stream, clock, build.plan.track.start_ns, report.notes)
        for panel in PANELS:  # the registered views with data of their own
            if panel.log is not None:
                panel.log(stream, self)
        return report

    def _log_snapshots(self, stream: rr.RecordingStream,
                       metrics: log_grids.MetricSeries | None) -> None:
        clock, report = self.clock, self.report
        stride = log_grids.every_nth_for_3d(self._expected_snapshots())
        last = None
        for snapshot in self.build:
            log_grids.log_snapshot_grids(stream, clock, snapshot.stamp_ns, snapshot.grids)
            if metrics is not None:
                metrics.add(snapshot.stamp_ns, snapshot.grids)
            if "fused" in snapshot.grids and snapshot.index % stride == 0:
                log_grids.log_fused_3d(stream, clock, snapshot.stamp_ns, snapshot.grids["fused"])
            last = snapshot
            report.snapshots += 1
        if last is not None and "fused" in last.grids and last.index % stride != 0:
            log_grids.log_fused_3d(stream, clock, last.stamp_ns, last.grids["fused"])

    def _expected_snapshots(self) -> int:
        """About how many snapshots the build will take (it decides the 3D view's stride)."""
        snapshot, clock = self.build.config.snapshot, self.clock
        if snapshot == "station":
            return len(clock.station_stamps_ns) + 1
        if snapshot == "reading":
            return clock.reading_stamps_ns.size + 1
        if isinstance(snapshot, str):
            return 1
        track = self.build.plan.track
        return int((track.end_ns - track.start_ns) / (snapshot * 1e9)) + 1


def _rrd_path(out: str | os.PathLike[str], source: Path | None) -> Path:
    out = Path(out)
    if out.suffix != ".rrd":
        raise DflogError(f"{out}: expected an output file ending in .rrd")
    if source is not None and out.resolve() == source.resolve():
        raise DflogError(f"{out}: is the source recording: expected another file")
    if not out.parent.is_dir():
        raise DflogError(f"{out}: folder {out.parent} does not exist: expected an existing "
                         "folder for the .rrd")
    if out.is_dir():
        raise DflogError(f"{out}: a folder, expected an .rrd file name")
    return out


def write_view(recording: Recording | str | os.PathLike[str], out: str | os.PathLike[str],
               config: BuildConfig | None = None,
               progress: ProgressCallback | None = None, force: bool = False) -> ViewReport:
    """The view of ``recording`` as an .rrd file with its default layout; the file appears
    only when it is complete, and replaces an existing one only with ``force``."""
    plan = ViewPlan(recording, config, progress)
    path = _rrd_path(out, getattr(plan.build.recording, "path", None))
    check_output(path, force)  # before the build, not after it
    with output_file(path, force) as partial:
        stream = rr.RecordingStream(APP_ID, recording_id=plan.recording_id())
        stream.save(partial, default_blueprint=plan.layout())
        try:
            report = plan.log(stream)
        finally:
            stream.disconnect()
    return replace(report, out=path)


def spawn_viewer(stream: rr.RecordingStream, layout: rr.blueprint.Blueprint | None = None,
                 ) -> None:
    """Point ``stream`` at a native viewer on SPAWN_PORT (started if none is running there).

    DflogError when no viewer can run: a native viewer needs a display, and the SDK would
    otherwise wait for one forever.
    """
    if no_display():
        raise DflogError("no display for the native viewer (DISPLAY and WAYLAND_DISPLAY are "
                         "unset): expected a desktop session; write an .rrd (--out) or serve "
                         "the web viewer (--serve) instead")
    rr.spawn(port=SPAWN_PORT, default_blueprint=layout, recording=stream,
             executable_path=rerun_executable())
    if not listening("127.0.0.1", SPAWN_PORT):
        raise DflogError(f"the native Rerun viewer did not start on port {SPAWN_PORT} (see its "
                         "messages above): write an .rrd (--out) or serve the web viewer "
                         "(--serve) instead")


def connect_view(url: str) -> Callable[[rr.RecordingStream], None]:
    """What points a stream at the viewer (or gRPC server) at ``url``, e.g.
    ``rerun+http://127.0.0.1:9876/proxy``; DflogError now if nothing answers there."""
    why = unreachable(url)
    if why is not None:
        raise DflogError(f"--connect {url}: {why}")
    return lambda stream: stream.connect_grpc(url)


@contextmanager
def rrd_output(out: str | os.PathLike[str], source: Path | None,
               force: bool) -> Iterator[Path]:
    """The partial file an .rrd is written to, renamed to ``out`` when the block succeeds."""
    path = _rrd_path(out, source)
    with output_file(path, force) as partial:
        yield partial


def spawn_view(recording: Recording | str | os.PathLike[str], config: BuildConfig | None = None,
               progress: ProgressCallback | None = None) -> ViewReport:
    """Stream the view into a native viewer on SPAWN_PORT (``spawn_viewer``)."""
    plan = ViewPlan(recording, config, progress)
    stream = rr.RecordingStream(APP_ID, recording_id=plan.recording_id())
    spawn_viewer(stream, plan.layout())
    try:
        return plan.log(stream)
    finally:
        stream.disconnect()


__all__ = ["APP_ID", "ViewPlan", "ViewReport", "connect_view", "default_snapshot", "rrd_output",
           "spawn_view", "spawn_viewer", "write_view"]
