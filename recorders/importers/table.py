"""Text logs (one reading row a line) become dflog recordings, through a TOML mapping.

The mapping names the files, their delimiter and columns, the units, the time base, the no-echo
value and each sonar's mounting; ``docs/rig.md`` documents every key and
``recorders/importers/examples/`` holds a worked example. A sonar row holds one time and one
reading per sonar (a round); a pose row a time, x, y and heading, from the sonar file or a file
of its own. Each sonar of a row becomes one ``sensor_msgs/Range`` on ``/sonar/<name>``, stamped
at the row's time plus its place in the round times ``[sonar] spacing_s``; each pose row one
``/pose``. The analysis matches poses to readings by time (it interpolates ``/pose``).

Choices, each a key of the mapping:
- A reading equal to ``no_echo`` or at or beyond the sonar's ``max_range`` is a no-echo (+inf,
  REP 117); a reading of zero or below is invalid (NaN: no sonar measures 0).
- Times: ``[time] base = "absolute"`` takes them as seconds (``unit``) since the Unix epoch;
  ``"relative"`` adds them to ``start``. Times before 2000 are noted: they are almost surely a
  relative clock.
- A malformed row (too few columns, a field that is no number, a time going backwards) is listed
  with its file and line and skipped; so is a pose row whose x, y or heading is no finite number
  (nan, inf), and a single sonar reading that is none (the text's no-echo is ``no_echo`` or a
  range at or beyond ``max_range``). A log with no finite sonar reading at all is refused.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np

from dflog.errors import DflogError
from dflog.recording import contract
from dflog.recording.messages import ULTRASOUND, PoseStamped, Range, TFMessage
from dflog.recording.selection import EVERY_TOPIC, WHOLE_LOG, TopicFilter, WindowRequest
from dflog.recording.transforms import pose_transform, static_transforms
from dflog.world.files import check_regular, read_text
from dflog.world.rig import (
    Mount,
    OdometrySpec,
    Rig,
    SonarFiring,
    SonarSpec,
    parse_rig,
)
from dflog.world.toml_checker import TomlChecker, parse_toml
from recorders.importers import ImportSelection, ImportSummary
from recorders.importers.output import imported_recording

LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "tenth_deg": math.pi / 1800.0}
TIME_UNITS = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
TIME_BASES = ("absolute", "relative")
WHITESPACE = "whitespace"
YEAR_2000_NS = 946_684_800 * 1_000_000_000
# the largest range a float32 (Range's range) stores as 0: half its smallest positive value
FLOAT32_ZERO = float(np.finfo(np.float32).smallest_subnormal) / 2
LAST_NS = 2**63 - 1  # the last log time a recording can hold (int64 ns since 1970)
POSE_FIELDS = ("x", "y", "theta")  # the pose columns, in the order timed_rows reads them


@dataclass(frozen=True)
class TextFile:
    """Where rows come from: the file, how its fields are split, which lines are skipped."""

    path: Path
    delimiter: str | None  # None: any run of whitespace
    comment: str
    skip_lines: int
    time_column: int  # counted from 0 here, from 1 in the mapping
    time_scale_ns: int  # ns per unit of the time column


@dataclass(frozen=True)
class SonarColumn:
    """One sonar: its column (from 0) and its place on the robot."""

    spec: SonarSpec
    column: int


@dataclass(frozen=True)
class PoseColumns:
    """Where the poses are: their file, the x, y, heading columns (from 0) and units."""

    source: TextFile
    x: int
    y: int
    theta: int
    length_scale: float  # metres per file unit
    angle_scale: float  # radians per file unit
    frame_id: str


@dataclass(frozen=True)
class TableMapping:
    """A parsed, validated mapping (see the module docstring and docs/rig.md)."""

    source: str
    name: str
    base_frame: str
    start_ns: int | None  # None: absolute times
    sonar_file: TextFile
    range_scale: float
    no_echo: float | None  # in the file's unit
    spacing_s: float
    sonars: tuple[SonarColumn, ...]
    poses: PoseColumns | None

    def rig(self) -> Rig:
        """The rig the mapping describes: its sonars, odometry from the log."""
        specs = tuple(column.spec for column in self.sonars)
        rig = Rig(self.name, self.base_frame, specs, None, OdometrySpec("imported", contract.POSE),
                  SonarFiring(tuple(s.name for s in specs), self.spacing_s))
        return parse_rig(rig.to_toml(), source=f"the rig of {self.source}")


class _MappingReader(TomlChecker):
    """Validates a parsed mapping; errors name the mapping file and the key."""

    def __init__(self, source: str, folder: Path) -> None:
        super().__init__(source)
        self.folder = folder

    def column(self, table: dict[str, Any], key: str, path: str) -> int:
        return self.integer(table, key, path, minimum=1) - 1

    def unit(self, table: dict[str, Any], key: str, path: str, units: dict[str, Any],
             default: str | None = None) -> Any:
        if key not in table:
            if default is None:
                raise self.fail(f"{path}.{key}", "missing key")
            return units[default]
        return units[self.choice(table, key, path, tuple(units))]

    def time_scale(self, table: dict[str, Any], path: str, default: int) -> int:
        if "time_unit" not in table:
            return default
        return TIME_UNITS[self.choice(table, "time_unit", path, tuple(TIME_UNITS))]

    def text_file(self, table: dict[str, Any], path: str, default: Path | None,
                  time_scale_ns: int) -> TextFile:
        if "file" in table:
            file = self.folder / self.string(table, "file", path)
        elif default is not None:
            file = default
        else:
            raise self.fail(f"{path}.file", "missing key")
        delimiter = table.get("delimiter", WHITESPACE)
        if not isinstance(delimiter, str) or (delimiter != WHITESPACE and len(delimiter) != 1):
            raise self.fail(f"{path}.delimiter", f'expected "{WHITESPACE}" or one character '
                                                 f'such as "," or "\\t", got {delimiter!r}')
        comment = table.get("comment", "#")
        if not isinstance(comment, str):
            raise self.fail(f"{path}.comment", f"expected a string, got {comment!r}")
        skip = self.integer(table, "skip_lines", path) if "skip_lines" in table else 0
        return TextFile(file, None if delimiter == WHITESPACE else delimiter, comment, skip,
                        self.column(table, "time_column", path),
                        self.time_scale(table, path, time_scale_ns))

    def start(self, table: dict[str, Any]) -> int | None:
        base = self.choice(table, "base", "time", TIME_BASES) if "base" in table else "absolute"
        if base == "absolute":
            if "start" in table:
                raise self.fail("time.start", 'given with base = "absolute" (times are then '
                                              'since the Unix epoch)')
            return None
        if "start" not in table:
            raise self.fail("time.start", 'missing key (required with base = "relative": the '
                                          'wall time of time 0, e.g. 2024-03-05T14:00:00Z)')
        start = table["start"]
        if isinstance(start, dt.datetime):
            if start.tzinfo is None:
                raise self.fail("time.start", f"{start} has no UTC offset (write e.g. "
                                              f"{start.isoformat()}Z)")
            return round(start.timestamp() * 1e6) * 1000
        return int((Decimal(repr(self.number(table, "start", "time"))) * 10**9)
                   .to_integral_value())

    def sonar(self, table: dict[str, Any], index: int, defaults: dict[str, Any],
              names: set[str], columns: set[int]) -> SonarColumn:
        path = f"sonar.channel[{index}]"
        self.check_keys(table, path, {"column", "bearing_deg"},
                        {"name", "x", "y", "beta_deg", "min_range", "max_range"})
        name = self.string(table, "name", path) if "name" in table else f"s{index + 1}"
        if name in names:
            raise self.fail(f"{path}.name", f"{name!r} is already used by another channel")
        names.add(name)
        column = self.column(table, "column", path)
        if column in columns:
            raise self.fail(f"{path}.column", f"column {column + 1} is already read")
        columns.add(column)
        merged = {**defaults, **table}
        for key in ("beta_deg", "max_range"):
            if key not in merged:
                raise self.fail(f"{path}.{key}", "missing key (give it here or in [sonar])")
        beta_deg = self.positive(merged, "beta_deg", path)
        if beta_deg >= 90:
            raise self.fail(f"{path}.beta_deg", f"{beta_deg} must be below 90 (a half-angle)")
        low = self.number(merged, "min_range", path) if "min_range" in merged else 0.0
        high = self.positive(merged, "max_range", path)
        if not 0 <= low < high:
            raise self.fail(f"{path}.min_range", f"{low} must be >= 0 and below max_range "
                                                 f"{high}")
        mount = Mount(self.number(table, "x", path) if "x" in table else 0.0,
                      self.number(table, "y", path) if "y" in table else 0.0,
                      math.radians(self.number(table, "bearing_deg", path)))
        return SonarColumn(SonarSpec(name, contract.sonar_topic(name), f"sonar_{name}", mount,
                                     low, high, beta=math.radians(beta_deg)), column)

    def poses(self, table: dict[str, Any], sonar_file: TextFile,
              time_scale_ns: int) -> PoseColumns:
        path = "pose"
        self.check_keys(table, path, {"time_column", "x_column", "y_column", "theta_column",
                                      "length_unit", "angle_unit"},
                        {"file", "delimiter", "comment", "skip_lines", "frame", "time_unit"})
        if "file" not in table and any(k in table for k in ("delimiter", "comment",
                                                             "skip_lines")):
            raise self.fail(path, "delimiter, comment and skip_lines belong to a pose file of "
                                  "its own (give pose.file, or set them in [sonar])")
        source = self.text_file(table, path, None, time_scale_ns) if "file" in table \
            else TextFile(sonar_file.path, sonar_file.delimiter, sonar_file.comment,
                          sonar_file.skip_lines, self.column(table, "time_column", path),
                          self.time_scale(table, path, time_scale_ns))
        return PoseColumns(source, self.column(table, "x_column", path),
                           self.column(table, "y_column", path),
                           self.column(table, "theta_column", path),
                           self.unit(table, "length_unit", path, LENGTH_UNITS),
                           self.unit(table, "angle_unit", path, ANGLE_UNITS),
                           self.string(table, "frame", path) if "frame" in table else "odom")

    def mapping(self, document: dict[str, Any], default_name: str) -> TableMapping:
        self.check_keys(document, "", {"time", "sonar"}, {"recording", "pose"})
        head = self.table(document, "recording", "recording") if "recording" in document else {}
        self.check_keys(head, "recording", set(), {"name", "base_frame"})
        time = self.table(document, "time", "time")
        self.check_keys(time, "time", {"unit"}, {"base", "start"})
        sonar = self.table(document, "sonar", "sonar")
        self.check_keys(sonar, "sonar", {"file", "time_column", "range_unit", "channel"},
                        {"delimiter", "comment", "skip_lines", "no_echo", "spacing_s",
                         "beta_deg", "min_range", "max_range", "time_unit"})
        time_scale_ns = TIME_UNITS[self.choice(time, "unit", "time", tuple(TIME_UNITS))]
        sonar_file = self.text_file(sonar, "sonar", None, time_scale_ns)
        tables = self.tables(sonar, "channel")
        if not tables:
            raise self.fail("sonar.channel", "expected at least one [[sonar.channel]]")
        defaults = {k: sonar[k] for k in ("beta_deg", "min_range", "max_range") if k in sonar}
        names: set[str] = set()
        columns = {sonar_file.time_column}
        sonars = tuple(self.sonar(t, i, defaults, names, columns) for i, t in enumerate(tables))
        spacing = self.number(sonar, "spacing_s", "sonar") if "spacing_s" in sonar else 0.0
        if spacing < 0:
            raise self.fail("sonar.spacing_s", f"expected a number >= 0, got {spacing}")
        poses = self.poses(self.table(document, "pose", "pose"), sonar_file, time_scale_ns) \
            if "pose" in document else None
        return TableMapping(
            source=self.source,
            name=self.string(head, "name", "recording") if "name" in head else default_name,
            base_frame=self.string(head, "base_frame", "recording") if "base_frame" in head
            else "base_link",
            start_ns=self.start(time), sonar_file=sonar_file,
            range_scale=self.unit(sonar, "range_unit", "sonar", LENGTH_UNITS),
            no_echo=self.number(sonar, "no_echo", "sonar") if "no_echo" in sonar else None,
            spacing_s=spacing, sonars=sonars, poses=poses)


def parse_table_mapping(text: str, source: str, folder: Path) -> TableMapping:
    """Parse and validate mapping TOML text; files are found relative to ``folder``."""
    document = parse_toml(text, source)
    sonar = document.get("sonar")
    default_name = "table"
    if isinstance(sonar, dict) and isinstance(sonar.get("file"), str):
        default_name = Path(sonar["file"]).stem
    return _MappingReader(source, folder).mapping(document, default_name)


def load_table_mapping(path: str | os.PathLike[str]) -> TableMapping:
    """Read and validate a mapping file."""
    path = Path(path)
    return parse_table_mapping(read_text(path, "table mapping"), str(path), path.parent)


# ---------------------------------------------------------------------------------------------
# Reading rows


def rows(source: TextFile, needed: int, summary: ImportSummary,
         ) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of the data lines that have at least ``needed`` fields."""
    if not source.path.exists():
        raise DflogError(f"{source.path}: no such file (named in the mapping)")
    # a FIFO or a device named by mistake would block the import forever at open()
    check_regular(source.path, "text log (named in the mapping)", DflogError)
    try:
        with open(source.path, encoding="utf-8", errors="replace") as text:
            for number, line in enumerate(text, start=1):
                stripped = line.strip()
                if number <= source.skip_lines or not stripped:
                    continue
                if source.comment and stripped.startswith(source.comment):
                    continue
                fields = [f.strip() for f in stripped.split(source.delimiter)]
                if len(fields) < needed:
                    summary.skip(f"{source.path.name} lines with too few columns",
                                 f"{source.path}:{number}: {len(fields)} columns, expected at "
                                 f"least {needed}")
                    continue
                yield number, fields
    except FileNotFoundError:
        raise DflogError(f"{source.path}: no such file (named in the mapping)") from None
    except OSError as error:
        raise DflogError(f"{source.path}: cannot read it ({error.strerror})") from None


def _numbers(source: TextFile, number: int, fields: list[str], columns: list[int],
             summary: ImportSummary) -> list[float] | None:
    try:
        return [float(fields[c]) for c in columns]
    except ValueError as error:
        summary.skip(f"{source.path.name} lines with a field that is no number",
                     f"{source.path}:{number}: {error}")
        return None


def timed_rows(source: TextFile, columns: list[int], mapping: TableMapping,
               summary: ImportSummary, poses: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Times (ns) and the values of ``columns`` of each good row; times never go back.

    ``poses``: the columns are x, y, heading, and a row where one is no finite number (nan,
    inf) is skipped. Otherwise they are sonar readings, and each one that is no finite number
    is counted as skipped here and kept as it is, for ``import_table`` to leave out."""
    times: list[int] = []
    values: list[list[float]] = []
    needed = max([*columns, source.time_column]) + 1
    for number, fields in rows(source, needed, summary):
        parsed = _numbers(source, number, fields, [source.time_column, *columns], summary)
        if parsed is None:
            continue
        if not math.isfinite(parsed[0]):
            summary.skip(f"{source.path.name} lines with no time",
                         f"{source.path}:{number}: time {fields[source.time_column]!r}")
            continue
        bad = [i for i, value in enumerate(parsed[1:]) if not math.isfinite(value)]
        if bad and poses:
            shown = ", ".join(f"{POSE_FIELDS[i]} {fields[columns[i]]!r}" for i in bad)
            summary.skip(f"{source.path.name} poses that are no finite number",
                         f"{source.path}:{number}: {shown}: expected finite numbers")
            continue
        # Decimal: seconds since 1970 with decimals lose whole microseconds as a float64.
        time = int((Decimal(fields[source.time_column]) * source.time_scale_ns)
                   .to_integral_value()) + (mapping.start_ns or 0)
        if times and time < times[-1]:
            summary.skip(f"{source.path.name} lines whose time goes backwards",
                         f"{source.path}:{number}: time {fields[source.time_column]} is before "
                         f"the previous line's")
            continue
        if time < 0:
            summary.skip(f"{source.path.name} lines before 1970",
                         f"{source.path}:{number}: time {fields[source.time_column]}")
            continue
        if time > LAST_NS:
            summary.skip(f"{source.path.name} lines after 2262",
                         f"{source.path}:{number}: time {fields[source.time_column]} is beyond "
                         "what a recording stamps (int64 ns since 1970)")
            continue
        # counted only for a line that is kept: a dropped line is counted once, as dropped
        for i in bad:
            summary.skip(f"{source.path.name} sonar readings that are no finite number",
                         f"{source.path}:{number}: sonar {mapping.sonars[i].spec.name} reads "
                         f"{fields[columns[i]]!r}: expected a finite range")
        times.append(time)
        values.append(parsed[1:])
    return (np.array(times, dtype=np.int64),
            np.array(values, dtype=np.float64).reshape(len(times), len(columns)))


def readings(raw: np.ndarray, mapping: TableMapping) -> np.ndarray:
    """Raw readings (rows, sonars; the file's unit) as Range ranges in metres."""
    metres = raw * mapping.range_scale
    maxima = np.array([column.spec.max_range for column in mapping.sonars])
    out = metres.copy()
    no_echo = metres >= maxima
    if mapping.no_echo is not None:
        no_echo |= raw == mapping.no_echo
    out[no_echo] = np.inf
    # a range that is 0 once stored (Range holds float32) is as invalid as 0 itself
    out[(metres <= FLOAT32_ZERO) & ~no_echo] = np.nan
    return out


# ---------------------------------------------------------------------------------------------
# The import


def import_table(mapping_path: str | os.PathLike[str], out_path: str | os.PathLike[str],
                 force: bool = False, topics: TopicFilter = EVERY_TOPIC,
                 window: WindowRequest = WHOLE_LOG) -> ImportSummary:
    """Convert the text log a mapping describes into a recording at ``out_path``. ``topics``
    selects among the channels the import makes, ``window`` the log times (from the earliest
    row of the files); the rig is always the mapping's."""
    mapping = load_table_mapping(mapping_path)
    summary = ImportSummary(str(mapping_path))
    sonar_times, raw = timed_rows(mapping.sonar_file, [c.column for c in mapping.sonars],
                                  mapping, summary)
    summary.read[f"{mapping.sonar_file.path.name} rounds"] += sonar_times.size
    if sonar_times.size == 0:
        raise DflogError(f"{mapping.sonar_file.path}: no sonar row could be read "
                         f"({summary.problem_count} malformed; see the mapping {mapping_path})")
    usable = np.isfinite(raw)  # the others are counted as skipped by timed_rows
    if not usable.any():
        raise DflogError(f"{mapping.sonar_file.path}: no sonar reading is a finite number "
                         f"({raw.size} NaN or inf in {sonar_times.size} rows); expected ranges "
                         f"in the mapping's range_unit (see the mapping {mapping_path})")
    pose_times = np.zeros(0, dtype=np.int64)
    poses = np.zeros((0, 3))
    if mapping.poses is not None:
        p = mapping.poses
        pose_times, poses = timed_rows(p.source, [p.x, p.y, p.theta], mapping, summary,
                                       poses=True)
        summary.read[f"{p.source.path.name} poses"] += pose_times.size
        poses = poses * [p.length_scale, p.length_scale, p.angle_scale]
    _note_times(mapping, sonar_times, pose_times, summary)
    rig = mapping.rig()
    ranges = readings(raw, mapping)
    timeline = _timeline(len(rig.sonars), sonar_times, usable, round(mapping.spacing_s * 1e9),
                         pose_times)
    session = {"environment": mapping.name, "source": "table",
               "source_file": mapping.sonar_file.path.name,
               "poses": mapping.poses.source.path.name if mapping.poses else "none"}
    start = int(min(sonar_times[0], pose_times[0] if pose_times.size else sonar_times[0]))
    made = {spec.topic for spec in rig.sonars} | {contract.TF_STATIC, contract.EVENTS}
    if pose_times.size:
        made |= {contract.POSE, contract.TF}
    selection = ImportSelection.resolve(topics, window, made, start, timeline[-1][0],
                                        str(mapping_path), summary)
    start = selection.opening(start)  # --start, when it cuts into the files
    first, rest = selection.kept(_messages(rig, timeline, ranges, poses, mapping),
                                 str(mapping_path))
    with imported_recording(out_path, force, session, rig, static_transforms(rig, start), start,
                            selection, summary) as writer:
        for topic, message, time in itertools.chain([first], rest):
            writer.write(topic, message, time)
    return summary


def _timeline(sonar_count: int, sonar_times: np.ndarray, usable: np.ndarray, spacing_ns: int,
              pose_times: np.ndarray) -> list[tuple[int, int, int]]:
    """(log time, 0 for a pose or 1 for a reading, index) of every message to make, in time
    order (poses first at equal times); a reading's index is row * sonars + its slot in the
    round, and one that is not ``usable`` (no finite number in the file) is left out."""
    events: list[tuple[int, int, int]] = [(int(t), 0, i) for i, t in enumerate(pose_times)]
    events += [(int(t) + slot * spacing_ns, 1, i * sonar_count + slot)
               for i, t in enumerate(sonar_times) for slot in range(sonar_count)
               if usable[i, slot]]
    events.sort()
    return events


def _messages(rig: Rig, timeline: list[tuple[int, int, int]], ranges: np.ndarray,
              poses: np.ndarray, mapping: TableMapping,
              ) -> Iterator[tuple[str, Range | PoseStamped | TFMessage, int]]:
    """The messages of ``timeline`` (``_timeline``): each reading a Range, each pose a
    ``/pose`` followed by its ``/tf`` (pose frame -> the rig's base frame)."""
    frame = mapping.poses.frame_id if mapping.poses else "odom"
    for time, kind, index in timeline:
        if kind == 0:
            x, y, theta = poses[index]
            pose = PoseStamped.planar(time, frame, x, y, theta)
            yield contract.POSE, pose, time
            yield contract.TF, pose_transform(pose, rig.base_frame), time
        else:
            row, slot = divmod(index, len(rig.sonars))
            spec = rig.sonars[slot]
            yield spec.topic, Range(time, spec.frame_id, ULTRASOUND, spec.field_of_view,
                                    spec.min_range, spec.max_range,
                                    float(ranges[row, slot])), time


def _note_times(mapping: TableMapping, sonar_times: np.ndarray, pose_times: np.ndarray,
                summary: ImportSummary) -> None:
    if sonar_times[0] < YEAR_2000_NS:
        first = dt.datetime.fromtimestamp(sonar_times[0] / 1e9, dt.UTC)
        advice = ("set [time] base = \"relative\" and start" if mapping.start_ns is None
                  else "check [time] start")
        summary.notes.append(f"times: the first sonar row is at {first:%Y-%m-%d %H:%M:%S} UTC, "
                             f"before 2000: a relative clock? ({advice} in {mapping.source})")
    if mapping.poses is None:
        summary.notes.append("poses: the mapping has no [pose]: the recording has no /pose, "
                             "so it cannot be mapped")
        return
    if pose_times.size == 0:
        summary.notes.append("poses: no pose row could be read")
        return
    outside = int(np.sum((sonar_times < pose_times[0]) | (sonar_times > pose_times[-1])))
    if outside:
        summary.notes.append(f"poses: {outside} of {sonar_times.size} sonar rounds lie outside "
                             f"the poses' times ({(pose_times[-1] - pose_times[0]) / 1e9:.3f} s "
                             f"from {pose_times[0] / 1e9:.3f})")
