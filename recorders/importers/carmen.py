"""CARMEN text logs (``.log`` or ``.log.gz``) become dflog recordings.

Lines read: ``FLASER``/``RLASER`` (front/rear laser, old format), ``ROBOTLASER1``/``ROBOTLASER2``
(the same with the laser's geometry and pose on the line), ``ODOM``, ``TRUEPOS``, ``SONAR`` and
``PARAM``; ``NEFF`` (gmapping's particle count) and ``#`` comments are ignored. A malformed line
is reported with its line number and skipped; other line types are counted as unsupported.

Choices, each reported in the import's notes:
- Poses. A "corrected" log (gmapping's output) carries the SLAM-corrected pose on its laser lines
  and echoes it on an ``ODOM ... 0 <host> 0`` line after each; the other ODOM lines are raw
  odometry, re-anchored at each correction. The log counts as corrected when it has echo lines or
  when its laser poses stray from the raw odometry interpolated at their times (median over
  ``CORRECTED_DEVIATION_M``). Then ``/pose`` holds the robot pose at each laser line's time, in
  the ``map`` frame; otherwise ``/pose`` is the raw odometry (``odom`` frame).
- Laser geometry. A FLASER line carries ranges only: the beams cover ``laser_front_laser_fov``
  (default 180 deg) from -fov/2, ``laser_front_laser_resolution`` apart, or fov/n apart for an
  even beam count n (180 beams over -90..+89 deg) and fov/(n-1) for an odd one (181 or 361 beams
  over -90..+90 deg). ROBOTLASER lines give start angle, resolution and maximum range. A field
  of view of at most ``RADIAN_FOV_LIMIT`` (``3.14159``) only makes sense in radians and is read
  so; a resolution then takes the unit that fits the beam count.
- Mounts. The pose on an old-format laser line is the laser's; the robot's is that pose with the
  mount removed. The mount is ``robot_frontlaser_offset``, ``_side_offset``,
  ``_angular_offset`` (metres, metres, radians; the rear laser's yaw defaults to pi), or the
  median laser-in-robot pose of the ROBOTLASER lines.
- Ranges at or beyond the maximum (``robot_front_laser_max``, the ROBOTLASER field, or
  ``DEFAULT_MAX_RANGE_M``) are no-returns (+inf, REP 117); zero or negative ranges are invalid
  (NaN). Without a logged maximum, a laser whose largest reading recurs (``SCALE_TOP_REPEATS``
  times or more) reports its no-returns as the top of its scale (a SICK's codes sit within
  ``SCALE_TOP_SHARE`` of it: 81.83-81.91 m, 32.759-32.767 m): readings that high are
  no-returns too, whatever the default says.
- Times. Timestamps (the ipc timestamp, seconds) are kept when they never go backwards and are
  never missing. Otherwise the line order rules: a missing (zero) or backward timestamp is placed
  ``SYNTHETIC_STEP_NS`` after the previous line, and after a jump back of more than
  ``CLOCK_RESTART_NS`` (a wrapped or restarted clock) times continue from the previous line.
  Stamps too coarse to order the lines (fewer distinct ones than ``COARSE_DISTINCT_FRACTION``
  of the lines, as ``1.13486e+09`` written with six digits gives) are dropped: the lines follow
  the first stamp ``SYNTHETIC_STEP_NS`` apart. Every line moved is counted as repaired.
- Sonar. ``SONAR cone n r1..rn (x y theta) x n`` lines give the ring: sonar i is ``s<i>`` with the
  mount of its offset, beta = cone / 2 (a cone over pi is taken as degrees); readings at or beyond
  the largest reading of the log are no-returns. The readings carry no pose: the analysis
  interpolates ``/pose`` to their times.
"""

from __future__ import annotations

import gzip
import itertools
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from dflog.errors import DflogError
from dflog.recording import contract
from dflog.recording.messages import ULTRASOUND, LaserScan, Message, PoseStamped, Range
from dflog.recording.selection import EVERY_TOPIC, WHOLE_LOG, TopicFilter, WindowRequest
from dflog.recording.transforms import pose_transform, static_transforms
from dflog.world.files import check_regular
from dflog.world.rig import LaserSpec, Mount, OdometrySpec, Rig, SonarFiring, SonarSpec, parse_rig
from dflog.world.se2 import between, compose, inverse
from recorders.importers import ImportSelection, ImportSummary
from recorders.importers.output import imported_recording

DEFAULT_MAX_RANGE_M = 50.0  # SICK logs: 50 m or more (81.83 in Intel's) means no return
DEFAULT_FOV_DEG = 180.0
SYNTHETIC_STEP_NS = 1_000_000
SCALE_TOP_SHARE = 1e-3
SCALE_TOP_REPEATS = 10
CLOCK_RESTART_NS = 60_000_000_000
# Fewer distinct stamps than this share of the lines (406 scans, 2 stamps in a log written with
# "%g"): the stamps cannot order the lines, which then set the times alone.
COARSE_DISTINCT_FRACTION = 0.2
COARSE_MIN_LINES = 10
RADIAN_FOV_LIMIT = 2.0 * math.pi  # a "degrees" field of view up to this is radians
POSES_CORRECTED = "laser lines (corrected)"
POSES_LASER = "laser lines"
POSES_ODOMETRY = "ODOM lines (raw odometry)"
# Interpolated raw odometry matches an uncorrected log's laser poses to print precision.
CORRECTED_DEVIATION_M = 0.01

REAR_SCAN_TOPIC = "/scan/rear"
FRONT_FRAME, REAR_FRAME, BASE_FRAME = "laser", "rear_laser", "base_link"

Pose2D = tuple[float, float, float]


class _Malformed(ValueError):
    """A line that does not have the fields its type needs."""


@dataclass(frozen=True)
class BeamLayout:
    """Beam angles of a scan (radians, in the laser frame) and its maximum range (metres)."""

    angle_min: float
    angle_increment: float
    max_range: float


@dataclass
class LaserLine:
    """One FLASER/RLASER/ROBOTLASER line. ``robot_pose`` and ``geometry`` only come with
    ROBOTLASER lines; old-format lines get them from the mount and the PARAM lines."""

    line: int
    stamp_s: float
    laser: str  # "front" or "rear"
    ranges: np.ndarray
    laser_pose: Pose2D
    robot_pose: Pose2D | None = None
    geometry: BeamLayout | None = None
    stamp_ns: int = 0


@dataclass
class PoseLine:
    """One ODOM or TRUEPOS line: a robot pose (m, m, rad)."""

    line: int
    stamp_s: float
    pose: Pose2D
    stamp_ns: int = 0


@dataclass
class SonarLine:
    """One SONAR line: the ring's readings and each sonar's mount."""

    line: int
    stamp_s: float
    cone: float  # full cone angle, radians
    ranges: np.ndarray
    offsets: np.ndarray  # (n, 3): x, y, theta in the robot frame
    stamp_ns: int = 0


@dataclass
class CarmenLog:
    """A parsed log, lines in file order."""

    source: str
    summary: ImportSummary
    params: dict[str, str] = field(default_factory=dict)
    lasers: dict[str, list[LaserLine]] = field(default_factory=dict)  # type -> lines
    odometry: list[PoseLine] = field(default_factory=list)  # raw, echo lines removed
    truth: list[PoseLine] = field(default_factory=list)
    sonars: list[SonarLine] = field(default_factory=list)
    echo_lines: int = 0


# ---------------------------------------------------------------------------------------------
# Parsing


def _floats(tokens: list[str], start: int, count: int, what: str) -> list[float]:
    if len(tokens) < start + count:
        raise _Malformed(f"{what}: expected {count} values from field {start}, "
                         f"the line has {len(tokens) - 1} fields")
    try:
        return [float(token) for token in tokens[start:start + count]]
    except ValueError as error:
        raise _Malformed(f"{what}: {error}") from None


def _finite(values: list[float], what: str) -> list[float]:
    """``values`` when all are finite: a NaN or infinite pose, time or mount is a malformed
    line (counted and listed, never written)."""
    if not all(map(math.isfinite, values)):
        raise _Malformed(f"{what} {' '.join(map(str, values))}: expected finite numbers")
    return values


def _count(tokens: list[str], index: int, what: str) -> int:
    if len(tokens) <= index:
        raise _Malformed(f"{what}: the line ends before field {index}")
    try:
        count = int(tokens[index])
    except ValueError:
        raise _Malformed(f"{what}: field {index} is {tokens[index]!r}, expected a count") from None
    if count < 0:
        raise _Malformed(f"{what}: field {index} is a negative count {count}")
    return count


def _stamp(tokens: list[str], index: int) -> float:
    """The ipc timestamp at ``index``, followed by the host name (the logger time is optional)."""
    if len(tokens) < index + 2:
        raise _Malformed(f"expected a timestamp and a host name from field {index}, "
                         f"the line has {len(tokens) - 1} fields")
    if len(tokens) > index + 3:
        raise _Malformed(f"{len(tokens) - 1} fields, expected at most {index + 2}")
    return _finite(_floats(tokens, index, 1, "timestamp"), "timestamp")[0]


def _parse_old_laser(tokens: list[str], laser: str) -> LaserLine:
    # FLASER n r1..rn x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    n = _count(tokens, 1, "beam count")
    ranges = np.array(_floats(tokens, 2, n, "ranges"))
    x, y, theta = _finite(_floats(tokens, 2 + n, 3, "laser pose"), "laser pose")
    _floats(tokens, 5 + n, 3, "odometry pose")
    return LaserLine(0, _stamp(tokens, 8 + n), laser, ranges, (x, y, theta))


def _parse_robot_laser(tokens: list[str], laser: str) -> LaserLine:
    # ROBOTLASER1 type start_angle fov resolution max_range accuracy remission_mode
    #   n r1..rn n_rem rem1..  laser_x laser_y laser_theta robot_x robot_y robot_theta
    #   tv rv forward_safety side_safety turn_axis ipc_timestamp host logger_timestamp
    start, _fov, resolution, max_range = _floats(tokens, 2, 4, "laser geometry")
    n = _count(tokens, 8, "beam count")
    ranges = np.array(_floats(tokens, 9, n, "ranges"))
    n_remissions = _count(tokens, 9 + n, "remission count")
    poses_at = 10 + n + n_remissions
    lx, ly, ltheta, rx, ry, rtheta = _finite(_floats(tokens, poses_at, 6, "laser and robot poses"),
                                             "laser and robot poses")
    _floats(tokens, poses_at + 6, 5, "velocities and safety distances")
    if resolution <= 0 or max_range <= 0:
        raise _Malformed(f"resolution {resolution} and max range {max_range}: expected both > 0")
    return LaserLine(0, _stamp(tokens, poses_at + 11), laser, ranges, (lx, ly, ltheta),
                     (rx, ry, rtheta), BeamLayout(start, resolution, max_range))


def _parse_pose(tokens: list[str]) -> PoseLine:
    # ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp
    # TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta ipc_timestamp host logger_ts
    x, y, theta = _finite(_floats(tokens, 1, 3, "pose"), "pose")
    _floats(tokens, 4, 3, "velocities" if tokens[0] == "ODOM" else "odometry pose")
    return PoseLine(0, _stamp(tokens, 7), (x, y, theta))


def _parse_sonar(tokens: list[str]) -> SonarLine:
    # SONAR cone n r1..rn (x y theta) x n ipc_timestamp host logger_timestamp
    cone = _floats(tokens, 1, 1, "cone angle")[0]
    n = _count(tokens, 2, "sonar count")
    ranges = np.array(_floats(tokens, 3, n, "ranges"))
    offsets = np.array(_finite(_floats(tokens, 3 + n, 3 * n, "sonar offsets"),
                               "sonar offsets")).reshape(n, 3)
    if not 0 < cone < 360:
        raise _Malformed(f"cone angle {cone}: expected one between 0 and 360 degrees")
    cone = math.radians(cone) if cone > math.pi else cone
    return SonarLine(0, _stamp(tokens, 3 + 4 * n), cone, ranges, offsets)


LASER_TYPES = {"FLASER": ("front", _parse_old_laser), "RLASER": ("rear", _parse_old_laser),
               "ROBOTLASER1": ("front", _parse_robot_laser),
               "ROBOTLASER2": ("rear", _parse_robot_laser)}
IGNORED_TYPES = {"NEFF": "gmapping particle counts (NEFF)", "#": "comments"}
# The PARAM values the importer reads (laser geometry and mounts); each must be a number.
NUMERIC_PARAMS = frozenset(
    name for laser in ("front", "rear") for name in (
        f"laser_{laser}_laser_fov", f"laser_{laser}_laser_resolution", f"robot_{laser}_laser_max",
        f"robot_{laser}laser_offset", f"robot_{laser}laser_side_offset",
        f"robot_{laser}laser_angular_offset"))


def parse_carmen(lines: Iterable[str], source: str) -> CarmenLog:
    """Parse a log's lines; malformed lines are counted and listed in ``log.summary``."""
    log = CarmenLog(source, ImportSummary(source))
    summary = log.summary
    # The laser line just read, until the next line: an ODOM line repeating its pose with an
    # earlier stamp (zero, or garbage in Intel's log) is gmapping's echo, not odometry.
    echo_of: LaserLine | None = None
    for number, text in enumerate(lines, start=1):
        tokens = text.split()
        if not tokens:
            continue
        kind = "#" if tokens[0].startswith("#") else tokens[0]
        previous_laser, echo_of = echo_of, None
        try:
            if kind in LASER_TYPES:
                laser, parse = LASER_TYPES[kind]
                record = parse(tokens, laser)
                record.line = number
                log.lasers.setdefault(kind, []).append(record)
                echo_of = record
            elif kind == "ODOM":
                pose_line = _parse_pose(tokens)
                pose_line.line = number
                if previous_laser is not None and _is_echo(pose_line, previous_laser):
                    log.echo_lines += 1
                    summary.skip("ODOM echo lines (repeat the laser line's pose)")
                else:
                    log.odometry.append(pose_line)
            elif kind == "TRUEPOS":
                pose_line = _parse_pose(tokens)
                pose_line.line = number
                log.truth.append(pose_line)
            elif kind == "SONAR":
                sonar = _parse_sonar(tokens)
                sonar.line = number
                log.sonars.append(sonar)
            elif kind == "PARAM":
                if len(tokens) < 3:
                    raise _Malformed("expected PARAM name value")
                if tokens[1] in NUMERIC_PARAMS:
                    _finite(_floats(tokens, 2, 1, tokens[1]), tokens[1])
                log.params[tokens[1]] = tokens[2]
            elif kind in IGNORED_TYPES:
                summary.skip(IGNORED_TYPES[kind])
                continue
            else:
                summary.skip(f"unsupported {kind} lines")
                continue
        except _Malformed as error:
            summary.skip(f"malformed {kind} lines", f"{source}:{number}: {kind}: {error}")
            continue
        summary.read[kind] += 1
    return log


def _is_echo(odometry: PoseLine, laser: LaserLine) -> bool:
    return odometry.pose == laser.laser_pose and (
        odometry.stamp_s < laser.stamp_s or round(odometry.stamp_s * 1e9) <= 0)


def read_carmen(path: str | os.PathLike[str]) -> CarmenLog:
    """Parse a log file, plain or gzip-compressed (recognised by its content, not its name)."""
    check_regular(path, "CARMEN log", DflogError)
    try:
        with open(path, "rb") as raw:
            compressed = raw.read(2) == b"\x1f\x8b"
        opener = gzip.open if compressed else open
        with opener(path, "rt", encoding="utf-8", errors="replace") as text:
            return parse_carmen(text, str(path))
    except FileNotFoundError:
        raise DflogError(f"{path}: no such CARMEN log") from None
    except (OSError, EOFError) as error:
        raise DflogError(f"{path}: cannot read the log ({error})") from None


# ---------------------------------------------------------------------------------------------
# Interpretation


def laser_geometry(params: dict[str, str], laser: str, beams: int,
                   summary: ImportSummary | None = None) -> BeamLayout:
    """Geometry of an old-format laser line of ``beams`` ranges, from the PARAM values.

    The PARAMs are degrees; a field of view of at most ``RADIAN_FOV_LIMIT`` only makes sense
    in radians (a laser under 7 degrees wide) and is read so, and a resolution is then read in
    the unit that fits the beam count; each such reading is noted and counted in ``summary``.
    """
    fov_name, resolution_name = f"laser_{laser}_laser_fov", f"laser_{laser}_laser_resolution"
    fov = _param(params, fov_name, DEFAULT_FOV_DEG)
    if 0 < fov <= RADIAN_FOV_LIMIT:
        _repair(summary, f"PARAM {fov_name} read as radians",
                f"PARAM {fov_name} {params[fov_name]}: no laser is {fov:g} degrees wide; "
                f"read as radians ({math.degrees(fov):.1f} degrees)")
    else:
        fov = math.radians(fov)
    spacing = fov / beams if beams % 2 == 0 else fov / max(beams - 1, 1)
    if resolution_name in params:
        value = _param(params, resolution_name, 0.0)
        # The unit whose increment is nearer (by ratio) to the spacing the beam count implies.
        increment = min((math.radians(value), value),
                        key=lambda v: abs(math.log(v / spacing)) if v > 0 else math.inf)
        if increment == value and value != math.radians(value):
            _repair(summary, f"PARAM {resolution_name} read as radians",
                    f"PARAM {resolution_name} {params[resolution_name]}: read as radians, "
                    f"which fits {beams} beams over {math.degrees(fov):.1f} degrees")
    else:
        increment = spacing
    max_range = _param(params, f"robot_{laser}_laser_max", DEFAULT_MAX_RANGE_M)
    return BeamLayout(-fov / 2.0, increment, max_range)


def _repair(summary: ImportSummary | None, what: str, note: str, count: int = 1) -> None:
    if summary is not None:
        summary.repaired[what] += count
        summary.notes.append(note)


def _param(params: dict[str, str], name: str, default: float) -> float:
    if name not in params:
        return default
    try:
        return float(params[name])
    except ValueError:
        raise DflogError(f"PARAM {name} is {params[name]!r}: expected a number") from None


def param_mount(params: dict[str, str], laser: str) -> Pose2D:
    """The laser's mount (x, y, yaw) in the robot frame from the robot_<laser>laser_* PARAMs."""
    default_yaw = math.pi if laser == "rear" else 0.0
    return (_param(params, f"robot_{laser}laser_offset", 0.0),
            _param(params, f"robot_{laser}laser_side_offset", 0.0),
            _param(params, f"robot_{laser}laser_angular_offset", default_yaw))


def relative_pose(robot: Pose2D, sensor: Pose2D) -> Pose2D:
    """The sensor's pose in the robot's frame (robot^-1 * sensor in SE(2))."""
    return between(robot, sensor)


def remove_mount(sensor: Pose2D, mount: Pose2D) -> Pose2D:
    """The robot pose whose sensor at ``mount`` is at ``sensor`` (sensor * mount^-1)."""
    return compose(sensor, inverse(mount))


def line_mount(lines: list[LaserLine]) -> Pose2D:
    """The median laser-in-robot pose of ROBOTLASER lines."""
    relative = np.array([relative_pose(line.robot_pose, line.laser_pose) for line in lines
                         if line.robot_pose is not None])
    x, y = np.median(relative[:, :2], axis=0)
    yaw = math.atan2(np.median(np.sin(relative[:, 2])), np.median(np.cos(relative[:, 2])))
    return float(x), float(y), yaw


def monotonic_times(stamps_s: np.ndarray) -> tuple[np.ndarray, str | None]:
    """Integer-ns times of the log's lines in file order, and a note when they were repaired.

    Kept as logged when none is missing (<= 0) and none goes backwards; otherwise ordered by line
    as the module docstring says.
    """
    stamps_ns = np.round(np.asarray(stamps_s, dtype=np.float64) * 1e9).astype(np.int64)
    distinct = np.unique(stamps_ns[stamps_ns > 0]).size
    if stamps_ns.size >= COARSE_MIN_LINES and distinct < COARSE_DISTINCT_FRACTION * stamps_ns.size:
        first = int(stamps_ns[stamps_ns > 0][0]) if distinct else 0
        example = next((float(s) for s in np.asarray(stamps_s) if s > 0), 0.0)
        return (first + np.arange(stamps_ns.size, dtype=np.int64) * SYNTHETIC_STEP_NS,
                f"timestamps too coarse to order the lines ({distinct} distinct among "
                f"{stamps_ns.size} lines, e.g. {example:g}): times synthesised in line order, "
                f"{SYNTHETIC_STEP_NS / 1e6:g} ms apart from the first (durations are not real)")
    if stamps_ns.size == 0 or ((stamps_ns > 0).all() and (np.diff(stamps_ns) >= 0).all()):
        return stamps_ns, None
    times = np.empty_like(stamps_ns)
    previous_time: int | None = None
    previous_stamp: int | None = None
    offset = missing = backwards = restarts = 0
    largest_step_back = 0
    for index, stamp in enumerate(stamps_ns.tolist()):
        if stamp <= 0:
            missing += 1
            time = 0 if previous_time is None else previous_time + SYNTHETIC_STEP_NS
        else:
            if previous_time is not None and previous_stamp is not None \
                    and stamp < previous_stamp - CLOCK_RESTART_NS:
                restarts += 1
                offset = previous_time + SYNTHETIC_STEP_NS - stamp
            time = stamp + offset
            previous_stamp = stamp
            if previous_time is not None and time < previous_time:
                backwards += 1
                largest_step_back = max(largest_step_back, previous_time - time)
                time = previous_time + SYNTHETIC_STEP_NS
        times[index] = time
        previous_time = time
    facts = []
    if missing:
        facts.append(f"{missing} missing (zero)")
    if backwards:
        facts.append(f"{backwards} going backwards (by up to {largest_step_back / 1e9:.3f} s)")
    if restarts:
        facts.append(f"{restarts} clock restarts")
    note = (f"timestamps: {', '.join(facts)}; times synthesised in line order "
            f"(such a line is {SYNTHETIC_STEP_NS / 1e6:g} ms after the previous one)")
    return times, note


def odometry_deviation(laser_times: np.ndarray, laser_poses: np.ndarray,
                       odometry: list[PoseLine]) -> float:
    """Median distance (m) between laser-line robot poses and the raw odometry interpolated at
    their times; NaN without odometry."""
    if not odometry or laser_times.size == 0:
        return math.nan
    times = np.array([line.stamp_ns for line in odometry], dtype=np.float64)
    poses = np.array([line.pose for line in odometry])
    x = np.interp(laser_times.astype(np.float64), times, poses[:, 0])
    y = np.interp(laser_times.astype(np.float64), times, poses[:, 1])
    return float(np.median(np.hypot(laser_poses[:, 0] - x, laser_poses[:, 1] - y)))


def scan_ranges(ranges: np.ndarray, max_range: float) -> np.ndarray:
    """Logged ranges as LaserScan ranges: +inf at or beyond the maximum, NaN at or below zero."""
    out = ranges.astype(np.float32)
    out[ranges >= max_range] = np.inf
    out[ranges <= 0] = np.nan
    return out


# ---------------------------------------------------------------------------------------------
# Writing


@dataclass
class _Laser:
    """One laser of the log, resolved: its lines, geometry, mount, topic and frame."""

    kind: str
    lines: list[LaserLine]
    geometry: BeamLayout
    mount: Pose2D
    topic: str
    frame_id: str


def _resolve_lasers(log: CarmenLog) -> list[_Laser]:
    lasers = []
    for laser, topic, frame in (("front", contract.SCAN, FRONT_FRAME),
                                ("rear", REAR_SCAN_TOPIC, REAR_FRAME)):
        new_kind, old_kind = ("ROBOTLASER1", "FLASER") if laser == "front" else (
            "ROBOTLASER2", "RLASER")
        if log.lasers.get(new_kind):
            lines = log.lasers[new_kind]
            for _ in log.lasers.get(old_kind, []):
                log.summary.skip(f"{old_kind} lines (the log's {new_kind} lines hold the scans)")
            mount = line_mount(lines)
            geometry = lines[0].geometry
            kind = new_kind
        elif log.lasers.get(old_kind):
            lines = log.lasers[old_kind]
            kind = old_kind
            mount = param_mount(log.params, laser)
            geometry = laser_geometry(log.params, laser, lines[0].ranges.size, log.summary)
            if f"robot_{laser}_laser_max" not in log.params:
                geometry = _scale_top(geometry, lines, log)
            for line in lines:
                line.robot_pose = remove_mount(line.laser_pose, mount)
        else:
            continue
        beams = lines[0].ranges.size
        kept = [line for line in lines if line.ranges.size == beams]
        for line in lines:
            if line.ranges.size != beams:
                log.summary.skip(f"{kind} lines with a beam count other than {beams}",
                                 f"{log.source}:{line.line}: {kind}: {line.ranges.size} beams, "
                                 f"the first line has {beams}")
        lasers.append(_Laser(kind, kept, geometry, mount, topic, frame))
    return lasers


def _scale_top(geometry: BeamLayout, lines: list[LaserLine], log: CarmenLog) -> BeamLayout:
    """The geometry with its no-return limit lowered to the top of the laser's scale, when the
    log's largest reading recurs (see the module docstring)."""
    top = max(float(line.ranges.max()) for line in lines if line.ranges.size)
    repeats = sum(int(np.sum(line.ranges == top)) for line in lines)
    limit = top * (1.0 - SCALE_TOP_SHARE)
    if repeats < SCALE_TOP_REPEATS or limit >= geometry.max_range:
        return geometry
    log.summary.notes.append(
        f"laser: the largest reading, {top:g} m, recurs {repeats} times: the top of the "
        f"laser's scale, so readings from {limit:g} m are no-returns")
    return replace(geometry, max_range=limit)


def _drop_odd_sonar_lines(log: CarmenLog) -> None:
    """Keep the SONAR lines with the first line's sonar count: the ring does not change."""
    if not log.sonars:
        return
    count = log.sonars[0].ranges.size
    for line in log.sonars:
        if line.ranges.size != count:
            log.summary.skip(f"SONAR lines with a sonar count other than {count}",
                             f"{log.source}:{line.line}: SONAR: {line.ranges.size} sonars, "
                             f"the first line has {count}")
    log.sonars = [line for line in log.sonars if line.ranges.size == count]


def import_carmen(log_path: str | os.PathLike[str], out_path: str | os.PathLike[str],
                  rig: Rig | None = None, force: bool = False,
                  topics: TopicFilter = EVERY_TOPIC,
                  window: WindowRequest = WHOLE_LOG) -> ImportSummary:
    """Convert a CARMEN log into a recording at ``out_path``; returns what was done.

    ``rig`` replaces the rig built from the log; its laser and sonars give the front laser's and
    the ring's topics, frames and sonar ranges. ``topics`` selects among the channels the import
    makes, ``window`` the log times (from the log's first line, after its times are repaired);
    the rig is always the whole log's.
    """
    log_path, out_path = Path(log_path), Path(out_path)
    log = read_carmen(log_path)
    summary = log.summary
    lasers = _resolve_lasers(log)
    if not lasers and not log.odometry:
        raise DflogError(f"{log_path}: no laser and no ODOM line could be read "
                         f"(expected a CARMEN log with FLASER or ROBOTLASER1 lines)")
    _drop_odd_sonar_lines(log)
    rig = rig if rig is not None else built_rig(log, lasers, log_path)
    if log.sonars and len(rig.sonars) != log.sonars[0].ranges.size:
        raise DflogError(f"rig {rig.name!r} has {len(rig.sonars)} sonars, the SONAR lines of "
                         f"{log_path} {log.sonars[0].ranges.size}")
    front = next((laser for laser in lasers if laser.topic == contract.SCAN), None)
    if front is not None and rig.laser is not None:
        front.topic, front.frame_id = rig.laser.topic, rig.laser.frame_id

    records = _timed_records(log, lasers)
    corrected = _poses_corrected(log, [r for r in records if isinstance(r, LaserLine)])
    poses = (POSES_CORRECTED if corrected else POSES_ODOMETRY if log.odometry
             else POSES_LASER)
    selection = ImportSelection.resolve(topics, window, _made_topics(log, lasers, rig),
                                        records[0].stamp_ns, records[-1].stamp_ns,
                                        str(log_path), summary)
    # the log's first line is the recording's start, or --start when it cuts into the log
    start_ns = selection.opening(records[0].stamp_ns)
    first, rest = selection.kept(carmen_messages(log, records, lasers, rig, corrected),
                                 str(log_path))
    session = {"environment": _log_name(log_path), "source": "carmen",
               "source_file": log_path.name, "poses": poses}
    rear = tuple((laser.frame_id, Mount(*laser.mount)) for laser in lasers
                 if laser.topic == REAR_SCAN_TOPIC)
    with imported_recording(out_path, force, session, rig,
                            static_transforms(rig, start_ns, rear), start_ns, selection,
                            summary) as writer:
        for topic, message, time_ns in itertools.chain([first], rest):
            writer.write(topic, message, time_ns)
    return summary


def _made_topics(log: CarmenLog, lasers: list[_Laser], rig: Rig) -> set[str]:
    """The channels an import of ``log`` writes, for ``--topics`` and ``--exclude`` to match:
    the lasers', ``/pose`` and its ``/tf``, ``/tf_static``, ``/events`` (the notes), the ring's
    when the log has SONAR lines and ``/pose/truth`` when it has TRUEPOS lines."""
    made = {laser.topic for laser in lasers} | {contract.POSE, contract.TF, contract.TF_STATIC,
                                                contract.EVENTS}
    if log.sonars:
        made |= {spec.topic for spec in rig.sonars}
    if log.truth:
        made.add(contract.TRUE_POSE)
    return made


def _timed_records(log: CarmenLog, lasers: list[_Laser]) -> list[LaserLine | PoseLine | SonarLine]:
    """The lines to convert, in file order, with their (repaired) times set."""
    laser_lines = [line for laser in lasers for line in laser.lines]
    records = sorted([*laser_lines, *log.odometry, *log.truth, *log.sonars],
                     key=lambda record: record.line)
    stamps = np.array([record.stamp_s for record in records])
    times, note = monotonic_times(stamps)
    for record, time in zip(records, times.tolist(), strict=True):
        record.stamp_ns = time
    if note:
        moved = int(np.sum(times != np.round(stamps * 1e9).astype(np.int64)))
        _repair(log.summary, "line times synthesised in line order", note, moved)
    return records


def carmen_messages(log: CarmenLog, records: list[LaserLine | PoseLine | SonarLine],
                    lasers: list[_Laser], rig: Rig, corrected: bool,
                    ) -> Iterator[tuple[str, Message, int]]:
    """(topic, message, log time) of each output message, in file order."""
    laser_of = {id(line): laser for laser in lasers for line in laser.lines}
    truth = {id(line) for line in log.truth}
    odometry_poses = not corrected and bool(log.odometry)
    pose_frame = "map" if corrected else "odom"
    for record in records:
        t = record.stamp_ns
        if isinstance(record, LaserLine):
            laser = laser_of[id(record)]
            yield laser.topic, _scan(record, laser), t
            if not odometry_poses:
                yield from _pose_and_tf(PoseStamped.planar(t, pose_frame, *record.robot_pose),
                                        rig.base_frame)
        elif isinstance(record, SonarLine):
            for spec, reading in zip(rig.sonars, record.ranges.tolist(), strict=True):
                echo = reading if reading < spec.max_range else math.inf
                yield spec.topic, Range(t, spec.frame_id, ULTRASOUND, spec.field_of_view,
                                        spec.min_range, spec.max_range, echo), t
        elif id(record) in truth:
            yield contract.TRUE_POSE, PoseStamped.planar(t, "map", *record.pose), t
        elif odometry_poses:
            yield from _pose_and_tf(PoseStamped.planar(t, pose_frame, *record.pose),
                                    rig.base_frame)


def _pose_and_tf(pose: PoseStamped, base_frame: str) -> Iterator[tuple[str, Message, int]]:
    """``/pose`` and its ``/tf`` (the pose's frame, ``map`` or ``odom``, -> ``base_frame``),
    both at the pose's time: whichever poses drive ``/pose`` drive ``/tf``; TRUEPOS lines
    drive neither."""
    yield contract.POSE, pose, pose.stamp_ns
    yield contract.TF, pose_transform(pose, base_frame), pose.stamp_ns


def built_rig(log: CarmenLog, lasers: list[_Laser], log_path: Path) -> Rig:
    """The rig the log implies: its front laser and its SONAR ring."""
    front = next((laser for laser in lasers if laser.topic == contract.SCAN), None)
    laser_spec = None if front is None else _laser_spec(front)
    sonars: tuple[SonarSpec, ...] = ()
    firing = SonarFiring((), 0.0)
    if log.sonars:
        first = log.sonars[0]
        max_range = _sonar_max_range(log)
        sonars = tuple(
            SonarSpec(f"s{i}", contract.sonar_topic(f"s{i}"), f"sonar_s{i}",
                      Mount(float(x), float(y), float(yaw)), 0.0, max_range,
                      beta=first.cone / 2.0)
            for i, (x, y, yaw) in enumerate(first.offsets.tolist(), start=1))
        # A SONAR line holds the whole ring at one time: no firing spacing is known.
        firing = SonarFiring(tuple(s.name for s in sonars), 0.0)
    rig = Rig(f"carmen-{_log_name(log_path)}", BASE_FRAME, sonars, laser_spec,
              OdometrySpec("imported", contract.POSE), firing)
    # Parsing the text back validates what the log implied (a cone over 180 deg, ...).
    return parse_rig(rig.to_toml(), source=f"the rig built from {log_path}")


def _laser_spec(laser: _Laser) -> LaserSpec:
    geometry = laser.geometry
    steps_per_turn = round(2.0 * math.pi / geometry.angle_increment)
    front_step = round(-geometry.angle_min / geometry.angle_increment)
    return LaserSpec(laser.kind.lower(), laser.topic, laser.frame_id, Mount(*laser.mount),
                     0.0, geometry.max_range, 0, laser.lines[0].ranges.size - 1, front_step,
                     steps_per_turn, _median_interval([line.stamp_s for line in laser.lines]))


def _median_interval(stamps_s: list[float]) -> float:
    """Median positive interval between successive timestamps (s); 0.1 s when there is none."""
    steps = np.diff(np.asarray(stamps_s, dtype=np.float64))
    steps = steps[steps > 0]
    return float(np.median(steps)) if steps.size else 0.1


def _poses_corrected(log: CarmenLog, laser_lines: list[LaserLine]) -> bool:
    times = np.array([line.stamp_ns for line in laser_lines], dtype=np.int64)
    poses = np.array([line.robot_pose for line in laser_lines]).reshape(-1, 3)
    deviation = odometry_deviation(times, poses, log.odometry)
    corrected = log.echo_lines > 0 or deviation > CORRECTED_DEVIATION_M
    facts = [f"{log.echo_lines} ODOM lines echo the laser poses"]
    if not math.isnan(deviation):
        facts.append(f"the laser poses are {deviation * 100:.1f} cm from the raw odometry "
                     f"(median)")
    if corrected:
        log.summary.notes.append(f"poses: a corrected log ({'; '.join(facts)}): /pose is the "
                                 f"laser lines' poses")
        for _ in log.odometry:
            log.summary.skip("raw ODOM lines (the laser lines hold the corrected poses)")
    elif log.odometry:
        log.summary.notes.append(f"poses: raw odometry ({'; '.join(facts)}): /pose is the "
                                 f"ODOM lines")
    else:
        log.summary.notes.append("poses: the log has no ODOM lines; /pose is the laser lines' "
                                 "poses")
    return corrected


def _scan(line: LaserLine, laser: _Laser) -> LaserScan:
    geometry = line.geometry or laser.geometry
    beams = line.ranges.size
    return LaserScan(line.stamp_ns, laser.frame_id, geometry.angle_min,
                     geometry.angle_min + (beams - 1) * geometry.angle_increment,
                     geometry.angle_increment, 0.0, 0.0, 0.0, geometry.max_range,
                     scan_ranges(line.ranges, geometry.max_range))


def _sonar_max_range(log: CarmenLog) -> float:
    readings = np.concatenate([line.ranges for line in log.sonars]) if log.sonars else np.zeros(1)
    finite = readings[np.isfinite(readings)]
    return float(finite.max()) if finite.size else math.inf


def _log_name(path: Path) -> str:
    name = path.name
    for suffix in (".gz", ".log"):
        name = name.removesuffix(suffix)
    return name
