"""Summarise a recording: channels, rates, gaps, rig, session, attachments and problems.

A gap is a pause between two messages of a channel longer than twice its nominal period (the
median time between its messages). Ranges are named as the build names them
(``analysis.sync.classify_ranges``): an echo, a no-echo (at or beyond the maximum range, or
+inf: a no-return the build maps as free space), too close (below the minimum) or invalid (NaN).
Poses: each pose channel with its frames, and where the poses come from (the session's
``poses``: for a bag, each pose channel's source and whether it is raw odometry or corrected;
the rig's odometry source). An importer's counts (metadata ``dflog.import``): what
it read, repaired and skipped.

Problems are what would spoil an analysis: channels without messages, log times going
backwards, laser steps mostly unmappable (invalid or too close), header stamps far from log
times, times before 2000 (a relative clock read as absolute), a channel that ends long before
the recording does (a sensor that stopped), a rig or blueprint that does not parse, no range
reading at all (no sonar, no laser: the rig's sensors without readings are named).
"""

from __future__ import annotations

import argparse
import json
import textwrap
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dflog.errors import DflogError
from dflog.recording.contract import (
    EVENTS,
    IMPORT_METADATA,
    POSE_SCHEMA,
    RANGE_SCHEMA,
    SCAN_SCHEMA,
)
from dflog.recording.schemas import same_type

if TYPE_CHECKING:
    import numpy as np

    from dflog.recording.reader import Recording

GAP_FACTOR = 2.0  # a gap is longer than this many nominal periods
UNMAPPABLE_SCAN_FRACTION = 0.5  # more invalid or too-close laser steps than this is a problem
STAMP_SKEW_S = 1.0  # median |log time - header stamp| above this is a problem
YEAR_2000_NS = 946_684_800 * 1_000_000_000  # an earlier start is a relative clock
# A channel whose last message is this share of the recording (and at least STOPPED_MIN_S)
# before the recording's end has stopped.
STOPPED_FRACTION = 0.1
STOPPED_MIN_S = 1.0
_NS = 1e9
_WIDTH = 80


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the .mcap recording")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from dflog.recording.reader import open_recording

    summary = summarise(open_recording(args.recording, strict=False))
    print(json.dumps(summary, indent=2) if args.json else render(summary))
    return 0


def summarise(rec: Recording) -> dict[str, Any]:
    """Everything ``dflog info`` reports, as plain JSON-ready values (times in ns and s)."""
    problems = list(rec.problems)  # corrupt chunks; the rest reads only the intact ones
    starts = [c.start_ns for c in rec.channels.values() if c.start_ns is not None]
    ends = [c.end_ns for c in rec.channels.values() if c.end_ns is not None]
    start_ns = min(starts) if starts else None
    end_ns = max(ends) if ends else None
    if start_ns is not None and start_ns < YEAR_2000_NS:
        problems.append(f"times before 2000 (the first is {_utc(start_ns)}): a relative clock "
                        f"read as absolute?")
    channels = [_channel_summary(rec, topic, problems) for topic in rec.channels]
    if start_ns is not None and end_ns is not None:
        _stopped_channels(channels, start_ns, end_ns, problems)
    sonar = _sonar_summary(rec)
    rig = _rig_summary(rec, problems)
    blueprint = _blueprint_name(rec, problems)
    _missing_sensors(rec, problems)
    return {
        "path": str(rec.path),
        "bytes": rec.path.stat().st_size,
        "start_ns": start_ns,
        "end_ns": end_ns,
        "duration_s": (end_ns - start_ns) / _NS if start_ns is not None else 0.0,
        "channels": channels,
        "sonar": sonar,
        "poses": _poses_summary(rec, channels),
        "rig": rig,
        "blueprint": blueprint,
        "session": rec.session,
        "attachments": {name: len(data) for name, data in rec.attachments.items()},
        "events": dict(Counter(log.name for _, _, log in rec.messages([EVENTS])).most_common()
                       if EVENTS in rec.channels else {}),
        "import": rec.metadata.get(IMPORT_METADATA),
        "problems": problems,
    }


def _utc(stamp_ns: int) -> str:
    return datetime.fromtimestamp(stamp_ns / _NS, UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def _stopped_channels(channels: list[dict[str, Any]], start_ns: int, end_ns: int,
                      problems: list[str]) -> None:
    duration = end_ns - start_ns
    for channel in channels:
        if channel["messages"] < 2 or channel["topic"] == EVENTS:
            continue
        tail = end_ns - channel["last_ns"]
        if tail > STOPPED_FRACTION * duration and tail > STOPPED_MIN_S * _NS:
            problems.append(f"{channel['topic']}: ends {tail / _NS:.1f} s before the recording "
                            f"does ({tail / duration:.0%} of it): a sensor that stopped?")


def _missing_sensors(rec: Recording, problems: list[str]) -> None:
    """A recording without any range reading (no sonar, no laser: nothing a build could map),
    with the rig's sensors that have no channel."""
    if any(info.message_count and (same_type(info.schema_name, RANGE_SCHEMA)
                                   or same_type(info.schema_name, SCAN_SCHEMA))
           for info in rec.channels.values()):
        return
    try:
        rig = rec.rig
    except DflogError:
        rig = None  # _rig_summary reports it
    missing = [f"{'laser' if sensor is rig.laser else 'sonar'} {sensor.name} ({sensor.topic})"
               for sensor in (rig.sensors if rig is not None else ())
               if not (sensor.topic in rec.channels and rec.channels[sensor.topic].message_count)]
    problems.append("no range channel: no sonar (sensor_msgs/Range) or laser "
                    "(sensor_msgs/LaserScan) reading, nothing a build can map"
                    + (f"; the rig's sensors without readings: {', '.join(missing)}"
                       if missing else ""))


def _range_fractions(codes: np.ndarray) -> dict[str, float]:
    """Share of each range class (the build's names) among ``codes``."""
    import numpy as np

    from analysis.sync import ECHO, INVALID, NO_ECHO, TOO_CLOSE

    total = max(codes.size, 1)
    return {name: float(np.sum(codes == code)) / total
            for code, name in ((ECHO, "echo"), (NO_ECHO, "no_echo"), (TOO_CLOSE, "too_close"),
                               (INVALID, "invalid"))}


def _sonar_summary(rec: Recording) -> dict[str, Any] | None:
    import numpy as np

    from analysis.sync import classify_ranges

    # messages() rather than the polars frame of rec.sonar(): info stays free of polars
    topics = [topic for topic, info in rec.channels.items()
              if same_type(info.schema_name, RANGE_SCHEMA) and info.message_count]
    if not topics:
        return None
    ranges = np.array([(r.range, r.min_range, r.max_range)
                       for _, _, r in rec.messages(topics)], np.float32).reshape(-1, 3)
    codes = classify_ranges(ranges[:, 0], ranges[:, 1], ranges[:, 2])
    return {"readings": len(ranges), "channels": len(topics), **_range_fractions(codes)}


def _poses_summary(rec: Recording, channels: list[dict[str, Any]]) -> dict[str, Any]:
    """Each pose channel with its frames, and where the poses come from."""
    topics = {}
    for channel in channels:
        if same_type(channel["type"], POSE_SCHEMA) and channel["messages"]:
            frames = sorted(rec.frame_ids(channel["topic"]))
            topics[channel["topic"]] = {"messages": channel["messages"], "frames": frames}
    try:
        source = rec.rig.odometry.source if rec.rig is not None else None
    except DflogError:
        source = None
    return {"topics": topics, "from": rec.session.get("poses"), "rig_odometry": source}


def _channel_summary(rec: Recording, topic: str, problems: list[str]) -> dict[str, Any]:
    import numpy as np

    info = rec.channels[topic]
    summary: dict[str, Any] = {
        "topic": topic, "type": info.schema_name, "messages": info.message_count,
        "first_ns": info.start_ns, "last_ns": info.end_ns, "rate_hz": 0.0,
        "nominal_period_s": None, "gaps": 0, "longest_gaps": []}
    if not info.message_count:
        problems.append(f"{topic}: no messages")
        return summary
    times = rec.log_times(topic)
    if len(times) > 1 and info.end_ns > info.start_ns:
        summary["rate_hz"] = (len(times) - 1) / ((info.end_ns - info.start_ns) / _NS)
    periods = np.diff(times)
    backwards = int((periods < 0).sum())
    if backwards:
        problems.append(f"{topic}: log time goes backwards {backwards} times")
    if len(periods) >= 2:
        nominal = float(np.median(periods))
        summary["nominal_period_s"] = nominal / _NS
        gaps = np.flatnonzero(periods > GAP_FACTOR * nominal) if nominal > 0 else []
        summary["gaps"] = len(gaps)
        longest = sorted(gaps, key=lambda i: -periods[i])[:5]
        summary["longest_gaps"] = [{"after_ns": int(times[i]), "length_s": periods[i] / _NS}
                                   for i in longest]
    if same_type(info.schema_name, SCAN_SCHEMA):
        _scan_checks(rec, topic, summary, problems)
    return summary


def _scan_checks(rec: Recording, topic: str, summary: dict[str, Any],
                 problems: list[str]) -> None:
    import numpy as np

    from analysis.sync import INVALID, NO_ECHO, REASONS, TOO_CLOSE, classify_ranges

    counts = np.zeros(len(REASONS), dtype=np.int64)
    skews = []
    beams: set[int] = set()
    for scans in rec.iter_scans(topic=topic):
        codes = classify_ranges(scans.ranges, scans.range_min, scans.range_max)
        counts += np.bincount(codes.ravel(), minlength=len(REASONS))[:len(REASONS)]
        beams.add(scans.ranges.shape[1])
        skews.append(np.abs(scans.log_time_ns - scans.stamp_ns))
    summary["beams"] = sorted(beams)
    total = max(int(counts.sum()), 1)
    for code, name in ((NO_ECHO, "no_echo"), (TOO_CLOSE, "too_close"), (INVALID, "invalid")):
        summary[f"{name}_fraction"] = int(counts[code]) / total
    unmappable = summary["invalid_fraction"] + summary["too_close_fraction"]
    if unmappable > UNMAPPABLE_SCAN_FRACTION:
        problems.append(f"{topic}: {unmappable:.0%} of laser steps cannot be mapped (invalid: "
                        f"NaN, or too close: below the scan's minimum)")
    skew = float(np.median(np.concatenate(skews))) / _NS
    if skew > STAMP_SKEW_S:
        problems.append(f"{topic}: header stamps are a median {skew:.1f} s away from log times "
                        "(device clock not mapped onto the host clock?)")


def _rig_summary(rec: Recording, problems: list[str]) -> dict[str, Any] | None:
    try:
        rig = rec.rig
    except DflogError as error:
        problems.append(f"the rig does not parse: {error}")
        return None
    if rig is None:
        return None
    return {"name": rig.name, "base_frame": rig.base_frame,
            "sonars": [sonar.name for sonar in rig.sonars],
            "laser": rig.laser.name if rig.laser else None,
            "odometry": rig.odometry.source}


def _blueprint_name(rec: Recording, problems: list[str]) -> str | None:
    try:
        blueprint = rec.blueprint
    except DflogError as error:
        problems.append(f"the blueprint does not parse: {error}")
        return None
    return None if blueprint is None else blueprint.name


def _bare_type_name(schema_name: str) -> str:
    return schema_name.rsplit("/", 1)[-1] or "(no schema)"


def _seconds_after(start_ns: int | None, stamp_ns: int | None) -> str:
    return "-" if stamp_ns is None or start_ns is None else f"{(stamp_ns - start_ns) / _NS:.2f}"


def _size(count: int) -> str:
    for unit in ("B", "kB", "MB"):
        if count < 1000:
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1000
    return f"{count:.1f} GB"


def _field(label: str, lines: list[str], whole: int | None = None) -> list[str]:
    """``label`` then ``lines`` wrapped to 80 columns, continuation lines indented; line
    ``whole`` (one naming a file) is never wrapped, so a path is printed in one piece beside its
    words, however long it is."""
    indent = " " * 13
    out = []
    for i, line in enumerate(lines or ["none"]):
        first = f"{label:<12} " if i == 0 else indent
        if i == whole:
            out.append(first + line)
            continue
        out += textwrap.wrap(line, _WIDTH, initial_indent=first, subsequent_indent=indent,
                             break_on_hyphens=False) or [first.rstrip()]
    return out


def _poses_lines(poses: dict[str, Any]) -> list[str]:
    lines = [f"{topic}: {info['messages']} in frame {', '.join(info['frames'])}"
             for topic, info in poses["topics"].items()]
    # a bag's import names each pose channel's source, raw or corrected, "; " between them
    sources = poses["from"].split("; ") if poses["from"] else []
    lines += [f"from {source}" for source in sources[:-1]]
    origin = [f"from {sources[-1]}"] if sources else []
    if poses["rig_odometry"]:
        origin.append(f"rig odometry source {poses['rig_odometry']}")
    return [*lines, "; ".join(origin)] if origin else lines


def _import_lines(counts: dict[str, str]) -> list[str]:
    """The ``dflog.import`` counts: read, repaired, skipped (one line each) and problems."""
    lines = [f"from {counts.get('source', '?')}"]
    for prefix in ("read", "repaired", "skipped"):
        items = [f"{value} {key.removeprefix(prefix + '.')}" for key, value in counts.items()
                 if key.startswith(prefix + ".")]
        lines.append(f"{prefix}: {', '.join(items) or 'nothing'}")
    lines.append(f"{counts.get('problems', '0')} malformed inputs, {counts.get('notes', '0')} "
                 f"notes (on /events)")
    return lines


def _rig_line(rig: dict[str, Any]) -> str:
    sonars = (f"{len(rig['sonars'])} sonars ({', '.join(rig['sonars'])})" if rig["sonars"]
              else "no sonars")
    return f"{rig['name']}: {sonars}, laser {rig['laser'] or 'none'}, odometry {rig['odometry']}"


def render(summary: dict[str, Any]) -> str:
    """The summary as text that fits an 80-column terminal, but for the lines that name a file
    (the recording, an import's source), which hold its path whole."""
    start = summary["start_ns"]
    lines = _field("recording", [f"{summary['path']} ({_size(summary['bytes'])})"], whole=0)
    if start is not None:
        when = datetime.fromtimestamp(start / _NS, UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
        lines += _field("start", [f"{when} UTC"])
    lines += _field("duration", [f"{summary['duration_s']:.2f} s"])
    topic_width = min(max([len(c["topic"]) for c in summary["channels"]] + [7]), 26)
    lines += ["", f"{'channel':<{topic_width}} {'type':<13} {'messages':>8} {'rate Hz':>8} "
                  f"{'first s':>8} {'last s':>8}"]
    for c in summary["channels"]:
        lines.append(f"{c['topic']:<{topic_width}} {_bare_type_name(c['type'])[:13]:<13} "
                     f"{c['messages']:>8} {c['rate_hz']:>8.2f} "
                     f"{_seconds_after(start, c['first_ns']):>8} "
                     f"{_seconds_after(start, c['last_ns']):>8}")
    lines.append("")
    gaps = [f"{c['topic']}: {c['gaps']} over {GAP_FACTOR:g} x {c['nominal_period_s']:.3f} s, "
            f"longest {c['longest_gaps'][0]['length_s']:.2f} s after "
            f"{_seconds_after(start, c['longest_gaps'][0]['after_ns'])} s"
            for c in summary["channels"] if c["gaps"]]
    lines += _field("gaps", gaps)
    lasers = [f"{c['topic']}: {'/'.join(map(str, c['beams']))} beams; steps "
              f"{c['no_echo_fraction']:.1%} no-echo, {c['too_close_fraction']:.1%} too close, "
              f"{c['invalid_fraction']:.1%} invalid"
              for c in summary["channels"] if "beams" in c]
    if lasers:
        lines += _field("laser", lasers)
    sonar = summary["sonar"]
    if sonar is not None:
        lines += _field("sonar", [
            f"{sonar['readings']} readings on {sonar['channels']} channels: "
            f"{sonar['echo']:.1%} echo, {sonar['no_echo']:.1%} no-echo, "
            f"{sonar['too_close']:.1%} too close, {sonar['invalid']:.1%} invalid"])
    lines += _field("poses", _poses_lines(summary["poses"]))
    rig = summary["rig"]
    lines += _field("rig", [] if rig is None else [_rig_line(rig)])
    lines += _field("blueprint", [summary["blueprint"]] if summary["blueprint"] else [])
    lines += _field("session", [f"{key} = {value}" for key, value in summary["session"].items()])
    lines += _field("attachments", [f"{name} ({_size(size)})"
                                    for name, size in summary["attachments"].items()])
    lines += _field("events", [f"{count} x {name}" for name, count in summary["events"].items()])
    if summary["import"] is not None:
        lines += _field("import", _import_lines(summary["import"]), whole=0)
    lines += _field("problems", summary["problems"])
    return "\n".join(lines)
