"""A simulated session: the rig driven through a blueprint's world, written as a recording.

Every time comes from the seed, never from the wall clock, and every random draw from a
generator spawned from the seed, so the same inputs give the same bytes. ``header.stamp`` is the
measurement time; ``log_time`` adds the latency a real host would see (the laser's scan
transfer, the sonar's serial line).
"""

from __future__ import annotations

import heapq
import itertools
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dflog import __version__
from dflog.errors import ConfigError, DflogError
from dflog.recording import contract
from dflog.recording.messages import (
    INFO,
    ULTRASOUND,
    LaserScan,
    Message,
    PoseStamped,
    Range,
    TFMessage,
)
from dflog.recording.transforms import pose_transform, static_transforms
from dflog.recording.writer import RecordingWriter
from dflog.world.blueprint import Blueprint
from dflog.world.environments import environment_blueprint
from dflog.world.files import read_text
from dflog.world.output_files import check_output, output_file
from dflog.world.rig import LaserSpec, Rig, firing_spacing, load_rig
from recorders.rigs import PAPER_ROBOT
from recorders.sim.devices import (
    METRES_PER_INCH,
    Odometry,
    SimulatedLaser,
    SimulatedSonar,
    SonarPhysics,
    to_scan_ranges,
)
from recorders.sim.motion import Motion, follow_path, stop_and_go
from recorders.sim.world import World

DEFAULT_RIG = PAPER_ROBOT
MAP_FRAME = "map"
POSE_RATE_HZ = 50.0
MAX_DURATION_S = 86_400.0
STATION_DWELL_S = 3.0  # standing still at each station
STATION_SETTLE_S = 0.25  # after stopping, before the first reading is taken
# Sessions start on 2024-01-01 09:00 UTC plus one day per seed: plausible, and never the clock.
_EPOCH_NS = 1_704_099_600 * 10**9
_DAY_NS = 86_400 * 10**9
# Host latency: the laser's data arrives after its scan; a sonar's R### line takes ~5 ms at
# 9600 baud; odometry samples are read at once. Plus up to 0.5 ms of scheduling jitter.
_SCAN_TRANSFER_NS = 2_000_000
_SONAR_SERIAL_NS = 5_200_000
_POSE_LATENCY_NS = 1_000_000
_JITTER_NS = 500_000
_PROGRESS_EVERY = 500  # messages between progress callbacks
_ROOM_CHECK_STEP_M = 0.01  # spacing of the points checked along a drive


@dataclass(frozen=True)
class Summary:
    """What a simulated session wrote."""

    path: Path
    environment: str
    mode: str  # "stations" | "continuous"
    seed: int
    start_ns: int
    duration_s: float
    messages: dict[str, int]  # per topic
    stations: int
    size_bytes: int


def start_time_ns(seed: int) -> int:
    """The session's start time (ns since the epoch), derived from the seed alone."""
    return _EPOCH_NS + (seed % 3650) * _DAY_NS


def robot_radius(rig: Rig) -> float:
    """Distance (m) from the base frame's origin to the farthest sensor: the room the robot
    needs around the point it stands on."""
    return max((float(np.hypot(s.mount.x, s.mount.y)) for s in rig.sensors), default=0.0)


def check_room(blueprint: Blueprint, source: str | os.PathLike[str], radius: float,
               stations: bool) -> None:
    """Refuse a start, station or path leg where the robot of ``radius`` would stand in or
    drive through a feature (DflogError naming the blueprint's ``source`` and key)."""
    places = [("blueprint.start_cell", np.array([blueprint.start_pose()[:2]]))]
    if stations:
        places += [(f"station[{i}]", station[None, :2])
                   for i, station in enumerate(blueprint.stations)]
    else:  # the drive goes straight from the start through each waypoint
        name = "path[0].waypoints" if blueprint.paths else "station"
        waypoints = blueprint.paths[0].waypoints if blueprint.paths else blueprint.stations
        legs = np.vstack([places[0][1], waypoints[:, :2]])
        for i, (a, b) in enumerate(itertools.pairwise(legs)):
            samples = max(2, int(np.ceil(np.hypot(*(b - a)) / _ROOM_CHECK_STEP_M)) + 1)
            places.append((f"{name}[{i}]", a + np.linspace(0.0, 1.0, samples)[:, None] * (b - a)))
    for key, points in places:
        clearance = blueprint.clearance(points)
        worst = int(np.argmin(clearance))
        if clearance[worst] < radius:
            x, y = points[worst]
            what = "stands" if len(points) == 1 else "passes"
            raise ConfigError(f"{source}: {key}: the robot {what} at ({x:.2f}, {y:.2f}), "
                              f"{clearance[worst]:.2f} m from the nearest feature; its sensors "
                              f"reach {radius:.2f} m from its centre (expected free floor that "
                              "far round it)")


def simulate(environment: str | os.PathLike[str], out: str | os.PathLike[str], *, seed: int,
             duration: float | None = None, stations: bool = False,
             rig: str | os.PathLike[str] | None = None,
             progress: Callable[[int, int], None] | None = None,
             force: bool = False, sonar_multipath: bool = False) -> Summary:
    """Simulate the rig in ``environment`` (a shipped name, ``random:SEED`` or a blueprint file)
    and write the recording ``out``, which carries the blueprint's TOML text as its attachment.

    ``stations``: stop-and-go through the blueprint's planned stations, readings only while
    stopped, ``/pose`` = the pose the operator enters. Otherwise a continuous drive along the
    blueprint's first path (or through its stations) for ``duration`` seconds (default: once
    along it), ``/pose`` = drifting odometry. ``/pose/truth`` always carries the true pose.
    ``progress(done, total)`` is called now and then with counts of messages. ``out`` appears
    only when the whole session is written; an existing file is replaced only with ``force``.
    ``sonar_multipath``: the sonars also hear echoes folded by one specular bounce
    (``SonarPhysics.multipath``); the session metadata then says ``sonar_multipath = true``.
    """
    _check_request(seed, duration, stations)
    blueprint, source = environment_blueprint(environment)
    if not blueprint.features:
        raise ConfigError(f"blueprint {blueprint.name!r} has no vector features (a raster map): "
                          "the simulator needs walls to cast rays against")
    rig_path = Path(rig) if rig is not None else DEFAULT_RIG
    rig_spec = load_rig(rig_path)
    world = World.from_blueprint(blueprint)
    streams = np.random.SeedSequence(seed).spawn(4 + len(rig_spec.sonars))
    motion_rng, odometry_rng, laser_rng, jitter, *sonar_rngs = (
        np.random.default_rng(stream) for stream in streams)

    start = blueprint.start_pose()
    if not stations and not blueprint.paths and len(blueprint.stations) == 0:
        raise ConfigError(f"blueprint {blueprint.name!r} has neither a [[path]] nor "
                          "[[station]]s to drive through")
    check_room(blueprint, source, robot_radius(rig_spec), stations)
    if stations:
        motion = stop_and_go(start, blueprint.stations, motion_rng, world=world,
                             dwell=STATION_DWELL_S)
    else:
        waypoints = blueprint.paths[0].waypoints if blueprint.paths else blueprint.stations
        motion = follow_path(start, waypoints, duration=duration)

    t0 = start_time_ns(seed)
    timeline = _Timeline(motion, t0, stations)
    sources = [_tf_static(rig_spec, t0), _truth(timeline)]
    sources.append(_with_tf(_entered_poses(timeline, rig_spec) if stations
                            else _odometry(timeline, rig_spec, Odometry(start, odometry_rng),
                                           jitter), rig_spec.base_frame))
    if rig_spec.laser is not None:
        sources.append(_scans(timeline, rig_spec.laser,
                              SimulatedLaser(rig_spec.laser, world, laser_rng), jitter))
    if rig_spec.sonars:
        physics = SonarPhysics(multipath=sonar_multipath)
        devices = {spec.name: SimulatedSonar(spec, world, rng, physics)
                   for spec, rng in zip(rig_spec.sonars, sonar_rngs, strict=True)}
        sources.append(_sonar_ring(timeline, rig_spec, devices, jitter))

    mode = "stations" if stations else "continuous"
    session = _session(blueprint.name, seed, mode, t0, motion.duration, rig_spec.name,
                       sonar_multipath)
    out = Path(out)
    check_output(out, force)  # before the work, not after it
    with output_file(out, force) as partial, RecordingWriter(
            partial, session=session, rig_text=read_text(rig_path, "rig file"),
            blueprint=blueprint, live=False) as writer:
        counts = _write(writer, sources, timeline, 2 * len(motion.stops), progress)
    return Summary(out, blueprint.name, mode, seed, t0, motion.duration, counts,
                   len(motion.stops), out.stat().st_size)


def _check_request(seed: int, duration: float | None, stations: bool) -> None:
    """Refuse a session the simulator cannot run, before any work."""
    if seed < 0:
        raise DflogError(f"seed {seed}: expected an integer >= 0")
    if stations and duration is not None:
        raise DflogError("a stop-and-go run (stations) takes as long as its stations; "
                         "give either stations or a duration, not both")
    if duration is not None and duration > MAX_DURATION_S:
        raise DflogError(f"duration {duration:g} s: expected at most {MAX_DURATION_S:g} s (a "
                         "day); the simulator holds every reading time of the session in memory")


def _session(environment: str, seed: int, mode: str, t0: int, duration_s: float, rig: str,
             sonar_multipath: bool) -> dict[str, str]:
    """The session metadata of a simulated recording."""
    session = {"environment": environment, "seed": str(seed), "mode": mode,
               "software_version": f"dflog {__version__}",
               "start_time_ns": str(t0),
               "start_time": str(np.datetime64(t0, "ns").astype("datetime64[ms]")) + "Z",
               "duration_s": f"{duration_s:.3f}", "source": "simulator", "rig": rig}
    if sonar_multipath:  # only when on, so that a default session's bytes stay as they were
        session["sonar_multipath"] = "true"
    return session


def _write(writer: RecordingWriter, sources: list[Source], timeline: _Timeline, events: int,
           progress: Callable[[int, int], None] | None) -> dict[str, int]:
    """Every source's items and the station events, merged in log-time order, into
    ``writer``; returns the messages written by topic."""
    total = sum(count for count, _ in sources) + events
    counts: dict[str, int] = {}
    written = 0
    merged = heapq.merge(*(items for _, items in sources), _station_events(timeline),
                         key=lambda item: item[0])
    for log_ns, topic, message in merged:
        if topic == contract.EVENTS:
            writer.event(log_ns, INFO, contract.STATION_EVENT, message)
        else:
            writer.write(topic, message, log_ns, publish_time_ns=_stamp(message, log_ns))
        counts[topic] = counts.get(topic, 0) + 1
        written += 1
        if progress is not None and written % _PROGRESS_EVERY == 0:
            progress(written, total)
    if progress is not None:
        progress(written, total)
    return counts


Item = tuple[int, str, Any]  # (log_time_ns, topic, message or event text)
Source = tuple[int, Iterator[Item]]  # (number of items, the items in log-time order)


def _stamp(message: Message, log_ns: int) -> int:
    if isinstance(message, TFMessage) and message.transforms:
        return message.transforms[0].stamp_ns  # /tf is published at its pose's stamp
    return getattr(message, "stamp_ns", log_ns)


class _Timeline:
    """When the rig measures: every slot of a periodic device in the session (continuous), or
    only the slots inside each stop after it settled (stations)."""

    def __init__(self, motion: Motion, t0_ns: int, stations: bool) -> None:
        self.motion = motion
        self.t0_ns = t0_ns
        self.stations = stations
        self.duration_ns = round(motion.duration * 1e9)

    def slots(self, period_s: float, busy_s: float, settle_s: float = 0.0) -> np.ndarray:
        """Offsets (ns from t0) of a device's slots, every ``period_s``, whose ``busy_s``-long
        measurement lies wholly in the session (or in a stop, ``settle_s`` after it began)."""
        period_ns, busy_ns = round(period_s * 1e9), round(busy_s * 1e9)
        every = np.arange(0, self.duration_ns - busy_ns + 1, period_ns, dtype=np.int64)
        if not self.stations:
            return every
        inside = np.zeros(len(every), bool)
        for stop in self.motion.stops:
            begin = round((stop.begin_s + settle_s) * 1e9)
            inside |= (every >= begin) & (every + busy_ns <= round(stop.end_s * 1e9))
        return every[inside]

    def poses(self, offsets_ns: np.ndarray) -> np.ndarray:
        return self.motion.pose_at(offsets_ns / 1e9)


def _tf_static(rig: Rig, t0_ns: int) -> Source:
    return 1, iter([(t0_ns, contract.TF_STATIC, static_transforms(rig, t0_ns))])


def _with_tf(poses: Source, base_frame: str) -> Source:
    """The poses the analysis maps with (``/pose``), each followed by its ``/tf`` (pose frame
    -> ``base_frame``) at the same log time, so a player places every reading with them. The
    true pose drives no ``/tf``: a real session has none to give."""
    count, items = poses

    def with_tf() -> Iterator[Item]:
        for log_ns, topic, pose in items:
            yield log_ns, topic, pose
            yield log_ns, contract.TF, pose_transform(pose, base_frame)

    return 2 * count, with_tf()


def _pose_slots(timeline: _Timeline) -> np.ndarray:
    return timeline.slots(1.0 / POSE_RATE_HZ, 0.0)


def _truth(timeline: _Timeline) -> Source:
    offsets = np.arange(0, timeline.duration_ns + 1, round(1e9 / POSE_RATE_HZ), dtype=np.int64)
    poses = timeline.poses(offsets)

    def items() -> Iterator[Item]:
        for offset, pose in zip(offsets, poses, strict=True):
            stamp = timeline.t0_ns + int(offset)
            yield stamp, contract.TRUE_POSE, PoseStamped.planar(stamp, MAP_FRAME, *pose)

    return len(offsets), items()


def _entered_poses(timeline: _Timeline, rig: Rig) -> Source:
    """Stop-and-go: while the robot stands at a station, the pose the operator entered."""
    offsets = _pose_slots(timeline)
    stops = timeline.motion.stops
    begins = np.array([round(stop.begin_s * 1e9) for stop in stops])
    which = np.searchsorted(begins, offsets, side="right") - 1

    def items() -> Iterator[Item]:
        for offset, stop_index in zip(offsets, which, strict=True):
            stamp = timeline.t0_ns + int(offset)
            pose = PoseStamped.planar(stamp, MAP_FRAME, *stops[stop_index].entered_pose)
            yield stamp + _POSE_LATENCY_NS, rig.odometry.topic, pose

    return len(offsets), items()


def _odometry(timeline: _Timeline, rig: Rig, odometry: Odometry,
              jitter: np.random.Generator) -> Source:
    offsets = _pose_slots(timeline)
    poses = timeline.poses(offsets)
    delays = _POSE_LATENCY_NS + jitter.integers(0, _JITTER_NS, len(offsets))

    def items() -> Iterator[Item]:
        for offset, pose, delay in zip(offsets, poses, delays, strict=True):
            stamp = timeline.t0_ns + int(offset)
            measured = PoseStamped.planar(stamp, MAP_FRAME, *odometry.update(tuple(pose)))
            yield stamp + int(delay), rig.odometry.topic, measured

    return len(offsets), items()


def _scans(timeline: _Timeline, spec: LaserSpec, laser: SimulatedLaser,
           jitter: np.random.Generator) -> Source:
    offsets = timeline.slots(spec.scan_period, spec.scan_period, STATION_SETTLE_S)
    poses = timeline.poses(offsets)
    scan_ns = round(spec.scan_period * 1e9)
    delays = scan_ns + _SCAN_TRANSFER_NS + jitter.integers(0, _JITTER_NS, len(offsets))
    increment = spec.angle_increment

    def items() -> Iterator[Item]:
        for offset, pose, delay in zip(offsets, poses, delays, strict=True):
            stamp = timeline.t0_ns + int(offset)
            ranges = to_scan_ranges(laser.measure(*pose))
            scan = LaserScan(stamp, spec.frame_id, spec.step_angle(spec.first_step),
                             spec.step_angle(spec.last_step), increment,
                             spec.scan_period / spec.steps_per_turn, spec.scan_period,
                             spec.min_range, spec.max_range, ranges)
            yield stamp + int(delay), spec.topic, scan

    return len(offsets), items()


def _sonar_ring(timeline: _Timeline, rig: Rig, devices: dict[str, SimulatedSonar],
                jitter: np.random.Generator) -> Source:
    """The ring fires one sonar per slot, in the rig's firing order, ``spacing`` apart."""
    order = rig.firing.order
    spacing = firing_spacing(rig, "the simulator")
    spacing_ns = round(spacing * 1e9)
    offsets = timeline.slots(spacing, spacing, STATION_SETTLE_S)
    poses = timeline.poses(offsets)
    delays = _SONAR_SERIAL_NS + jitter.integers(0, _JITTER_NS, len(offsets))

    def items() -> Iterator[Item]:
        for offset, pose, delay in zip(offsets, poses, delays, strict=True):
            device = devices[order[int(offset) // spacing_ns % len(order)]]
            stamp = timeline.t0_ns + int(offset)
            spec = device.spec
            inches = device.measure(*pose)
            reading = Range(stamp, spec.frame_id, ULTRASOUND, spec.field_of_view,
                            spec.min_range, spec.max_range, inches * METRES_PER_INCH)
            yield stamp + int(delay), spec.topic, reading

    return len(offsets), items()


def _station_events(timeline: _Timeline) -> Iterator[Item]:
    for stop in timeline.motion.stops:
        yield (timeline.t0_ns + round(stop.begin_s * 1e9), contract.EVENTS,
               contract.station_begin(stop.index))
        yield (timeline.t0_ns + round(stop.end_s * 1e9), contract.EVENTS,
               contract.station_end(stop.index))
