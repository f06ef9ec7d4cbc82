"""Raw readings in the world frame, sent as columns: the robot pose and its path, each laser
scan's points, each sonar's cone, sonar ranges as time series, and the recording's events.

Readings are placed as the build places them (``analysis.sync``): the robot pose interpolated at
the reading's stamp, composed with the sensor's mount; a laser scan from its mid-sweep pose with
each beam turned by its share of the sweep's turn. A reading the pose track cannot place, or
whose range the model refuses, still gets its row, empty, so that the view never keeps showing an
older reading in its place.
"""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import rerun as rr

from analysis.rebuild import MapBuild
from analysis.sync import (
    ECHO,
    NO_ECHO,
    PLACED,
    PoseTrack,
    classify_ranges,
    scan_yaw_ramp,
)
from analysis.view.layout import (
    EVENTS,
    LASER,
    NOTES,
    ROBOT,
    ROBOT_BODY,
    TRAJECTORY,
    Clock,
    sonar_cone,
    sonar_range,
)
from dflog.recording.reader import LaserScans
from dflog.world.rig import Rig
from dflog.world.se2 import compose_arrays

LASER_COLOUR = (255, 60, 60)
ROBOT_COLOUR = (80, 255, 120)
TRAJECTORY_COLOUR = (80, 255, 120, 110)
SONAR_PALETTE = ((66, 165, 245), (255, 202, 40), (171, 71, 188), (38, 198, 218),
                 (255, 112, 67), (156, 204, 101), (236, 64, 122), (141, 110, 99),
                 (120, 144, 156), (255, 238, 88), (92, 107, 192), (0, 150, 136))
POINT_RADIUS = rr.components.Radius.ui_points(1.5)
LINE_RADIUS = rr.components.Radius.ui_points(1.0)
THIN_LINE_RADIUS = rr.components.Radius.ui_points(0.75)
CONE_ALPHA = 140  # the cones cross every map: see-through, so the cells under them stay legible
ARC_POINTS = 9            # points on a cone's range arc
TRAJECTORY_SPACING_M = 0.05
MAX_TRAJECTORY_UPDATES = 600
DEFAULT_BODY_RADIUS_M = 0.2
LOG_LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "CRITICAL"}
READINGS_DRAW_ORDER = 20.0


def sonar_colour(index: int) -> tuple[int, int, int]:
    return SONAR_PALETTE[index % len(SONAR_PALETTE)]


# -- robot --------------------------------------------------------------------------------------


def body_outline(radius: float, points: int = 32) -> list[np.ndarray]:
    """The robot as a circle with a radius towards its heading (+x), in the base frame."""
    angle = np.linspace(0.0, 2 * np.pi, points + 1)
    circle = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    return [circle.astype(np.float32), np.array([[0.0, 0.0], [radius, 0.0]], np.float32)]


def body_radius(rig: Rig | None) -> float:
    """How far the rig's sensors sit from the base frame: the sonars ring the body."""
    mounts = [math.hypot(s.mount.x, s.mount.y) for s in rig.sonars] if rig else []
    return max(mounts, default=0.0) or DEFAULT_BODY_RADIUS_M


def log_robot(stream: rr.RecordingStream, clock: Clock, track: PoseTrack,
              radius: float) -> None:
    """The pose at every stamp of the track, the body outline, and the path so far."""
    stream.log(ROBOT_BODY, rr.LineStrips2D(body_outline(radius), colors=ROBOT_COLOUR,
                                           radii=LINE_RADIUS, draw_order=30.0), static=True)
    half = track.theta / 2
    quaternions = np.column_stack([np.zeros_like(half), np.zeros_like(half), np.sin(half),
                                   np.cos(half)])
    translations = np.column_stack([track.x, track.y, np.zeros_like(track.x)])
    stream.send_columns(ROBOT, indexes=clock.columns(track.stamp_ns),
                        columns=rr.Transform3D.columns(translation=translations,
                                                       quaternion=quaternions))
    update_stamps, strips = trajectory_updates(track)
    stream.log(TRAJECTORY, rr.LineStrips2D.from_fields(colors=[TRAJECTORY_COLOUR],
                                                       radii=[THIN_LINE_RADIUS],
                                                       draw_order=READINGS_DRAW_ORDER),
               static=True)
    stream.send_columns(TRAJECTORY, indexes=clock.columns(update_stamps),
                        columns=rr.LineStrips2D.columns(strips=strips).partition(
                            np.ones(len(strips), np.int64)))


def trajectory_updates(track: PoseTrack) -> tuple[np.ndarray, list[np.ndarray]]:
    """Stamps and polylines of the path driven so far: the poses thinned to one per
    TRAJECTORY_SPACING_M of path, up to each update (at most MAX_TRAJECTORY_UPDATES, at least a
    second apart, the last at the track's end), ending at the latest pose."""
    xy = np.column_stack([track.x, track.y]).astype(np.float32)
    kept = _thinned(track)
    period = max(10**9, (track.end_ns - track.start_ns) // MAX_TRAJECTORY_UPDATES)
    stamps = np.append(np.arange(track.start_ns, track.end_ns, period, dtype=np.int64),
                       track.end_ns)
    latest = np.searchsorted(track.stamp_ns, stamps, side="right") - 1
    strips = []
    for last in latest:
        shown = kept[:np.searchsorted(kept, last, side="left")]
        strips.append(np.vstack([xy[shown], xy[last:last + 1]]))
    return stamps, strips


def _thinned(track: PoseTrack) -> np.ndarray:
    """Indices of the poses kept to draw the path: one per TRAJECTORY_SPACING_M travelled."""
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(track.x),
                                                          np.diff(track.y)))])
    # (the tolerance keeps float sums of equal steps from falling just short of a bucket edge)
    bucket = np.floor(travelled / TRAJECTORY_SPACING_M + 1e-9)
    return np.flatnonzero(np.concatenate([[True], bucket[1:] != bucket[:-1]]))


def path_so_far(track: PoseTrack) -> np.ndarray:
    """float32 [P, 2]: the path driven up to the track's last pose, as ``trajectory_updates``
    draws its last update."""
    xy = np.column_stack([track.x, track.y]).astype(np.float32)
    kept = _thinned(track)
    return np.vstack([xy[kept[kept < len(xy) - 1]], xy[-1:]])


# -- laser --------------------------------------------------------------------------------------


def scan_points(track: PoseTrack, scans: LaserScans, mount: tuple[float, float, float],
                min_range: float, max_range: float, deskew: bool,
                ) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) float32 [P, 2] of every echo of a batch and the number per scan."""
    count, beams = scans.ranges.shape
    increment = scans.time_increment if math.isfinite(scans.time_increment) else 0.0
    sweep_ns = np.full(count, round((beams - 1) * max(increment, 0.0) * 1e9), np.int64)
    placed, turn = scan_yaw_ramp(track, scans.stamp_ns, sweep_ns)
    x, y, yaw = compose_arrays(placed.x, placed.y, placed.theta, *mount)
    ramp = np.linspace(-0.5, 0.5, beams) if deskew else np.zeros(beams)
    angles = yaw[:, None] + scans.angles()[None, :] + turn[:, None] * ramp[None, :]
    ranges = scans.ranges.astype(np.float64)
    echo = (classify_ranges(ranges, min_range, max_range) == ECHO) & (
        placed.status == PLACED)[:, None]
    points = np.column_stack([(x[:, None] + ranges * np.cos(angles))[echo],
                              (y[:, None] + ranges * np.sin(angles))[echo]])
    return points.astype(np.float32), echo.sum(axis=1)


def log_laser(stream: rr.RecordingStream, clock: Clock, build: MapBuild) -> int:
    """Each scan's echoes at the scan's stamp, batch by batch; returns the scans sent."""
    rec, topic = build.recording, build.plan.laser_topic
    spec = rec.rig.laser if rec.rig else None
    stream.log(LASER, rr.Points2D.from_fields(colors=[LASER_COLOUR], radii=[POINT_RADIUS],
                                              draw_order=READINGS_DRAW_ORDER), static=True)
    sent = 0
    for scans in rec.iter_scans(topic=topic):
        mount = build.plan.mounts.get(scans.frame_id)
        if mount is None:
            continue  # the build's report notes the unmounted frame
        same = spec is not None and spec.frame_id == scans.frame_id
        min_range = spec.min_range if same else scans.range_min
        max_range = spec.max_range if same else scans.range_max
        points, lengths = scan_points(build.plan.track, scans, mount, min_range, max_range,
                                      build.config.laser_deskew)
        stream.send_columns(LASER, indexes=clock.columns(scans.stamp_ns),
                            columns=rr.Points2D.columns(positions=points).partition(lengths))
        sent += len(lengths)
    return sent


def scan_stamps(build: MapBuild) -> np.ndarray:
    """Stamps of every scan of the build's laser channel (none without one)."""
    if build.plan.laser_topic is None:
        return np.zeros(0, np.int64)
    parts = [s.stamp_ns for s in build.recording.iter_scans(topic=build.plan.laser_topic)]
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


# -- sonar --------------------------------------------------------------------------------------


def cone_strips(apex_x: np.ndarray, apex_y: np.ndarray, yaw: np.ndarray, half_angle: np.ndarray,
                radius: np.ndarray) -> np.ndarray:
    """float32 [N, ARC_POINTS + 2, 2]: apex, the arc at ``radius`` from -beta to +beta, apex."""
    spread = np.linspace(-1.0, 1.0, ARC_POINTS)
    angles = yaw[:, None] + half_angle[:, None] * spread[None, :]
    arc = np.stack([apex_x[:, None] + radius[:, None] * np.cos(angles),
                    apex_y[:, None] + radius[:, None] * np.sin(angles)], axis=-1)
    apex = np.stack([apex_x, apex_y], axis=-1)[:, None, :]
    return np.concatenate([apex, arc, apex], axis=1).astype(np.float32)


def sonar_names(build: MapBuild) -> dict[str, str]:
    """Sonar frame -> display name (the rig's sonar name, else the topic's last part), in the
    rig's order, then the others by frame."""
    if build.plan.sonar_table is None:
        return {}
    table = pl.DataFrame(build.plan.sonar_table)
    rig = build.recording.rig
    names = {s.frame_id: s.name for s in rig.sonars} if rig else {}
    seen = table.select("frame_id", "topic").unique(maintain_order=True)
    found = {frame: names.get(frame, topic.rsplit("/", 1)[-1])
             for frame, topic in seen.iter_rows()}
    order = [f for f in names if f in found] + sorted(set(found) - set(names))
    return {frame: found[frame] for frame in order}


def log_sonar(stream: rr.RecordingStream, clock: Clock, build: MapBuild) -> int:
    """Each sonar's cone at every reading (its range arc, or the maximum range for a no-echo)
    and its ranges as a time series; returns the readings sent."""
    if build.plan.sonar_table is None:
        return 0
    table = pl.DataFrame(build.plan.sonar_table)
    sent = 0
    for index, (frame, name) in enumerate(sonar_names(build).items()):
        rows = table.filter(pl.col("frame_id") == frame)
        stamps = rows["stamp_ns"].to_numpy()
        ranges = rows["range_m"].to_numpy().astype(np.float64)
        colour = sonar_colour(index)
        indexes = clock.columns(stamps)
        stream.log(sonar_range(name), rr.SeriesLines(names=name, colors=colour), static=True)
        stream.send_columns(sonar_range(name), indexes=indexes,
                            columns=rr.Scalars.columns(scalars=ranges))
        mount = build.plan.mounts.get(frame)
        if mount is None:
            continue  # the build's report notes the unmounted frame
        placed = build.plan.track.interpolate(stamps)
        x, y, yaw = compose_arrays(placed.x, placed.y, placed.theta, *mount)
        max_range = rows["max_range"].to_numpy().astype(np.float64)
        codes = classify_ranges(ranges, rows["min_range"].to_numpy(), max_range)
        drawn = (placed.status == PLACED) & np.isin(codes, (ECHO, NO_ECHO))
        radius = np.where(codes == NO_ECHO, max_range, ranges)
        strips = cone_strips(x, y, yaw, rows["field_of_view"].to_numpy() / 2.0, radius)
        path = sonar_cone(name)
        stream.log(path, rr.LineStrips2D.from_fields(colors=[(*colour, CONE_ALPHA)],
                                                     radii=[THIN_LINE_RADIUS],
                                                     draw_order=READINGS_DRAW_ORDER),
                   static=True)
        stream.send_columns(path, indexes=indexes,
                            columns=rr.LineStrips2D.columns(strips=list(strips[drawn])).partition(
                                drawn.astype(np.int64)))
        sent += len(stamps)
    return sent


# -- events and notes ---------------------------------------------------------------------------


def log_events(stream: rr.RecordingStream, clock: Clock, events: pl.DataFrame) -> int:
    """The recording's events as a text log at their stamps; returns how many."""
    if events.height == 0:
        return 0
    text = [f"{name}: {msg}" for name, msg in zip(events["name"], events["msg"], strict=True)]
    levels = [LOG_LEVELS.get(int(level), "INFO") for level in events["level"]]
    stream.send_columns(EVENTS, indexes=clock.columns(events["stamp_ns"].to_numpy()),
                        columns=rr.TextLog.columns(text=text, level=levels))
    return events.height


def log_notes(stream: rr.RecordingStream, clock: Clock, stamp_ns: int, notes: list[str]) -> None:
    """What the view could not show and why, at the start of the recording."""
    if notes:
        stamps = np.full(len(notes), stamp_ns, np.int64)
        stream.send_columns(NOTES, indexes=clock.columns(stamps),
                            columns=rr.TextLog.columns(text=notes, level=["WARN"] * len(notes)))
