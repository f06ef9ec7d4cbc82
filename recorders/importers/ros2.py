"""ROS 2 bags (MCAP, CDR) become dflog recordings.

Every message is decoded with ``mcap_ros2`` from the bag's own schema text, so any ROS 2
definition of a type works. What is read, and where it goes:

| ROS 2 type | dflog channel |
|---|---|
| ``sensor_msgs/LaserScan`` | ``/scan`` (a second laser: ``/scan/<name>`` through ``--map``) |
| ``sensor_msgs/Range`` | ``/sonar/<name>`` |
| ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped`` | ``/pose`` (or ``/pose/<name>``) |
| ``tf2_msgs/TFMessage`` (``/tf``, ``/tf_static``) | the rig, and ``/tf_static`` from it |
| ``rcl_interfaces/Log`` on ``/events`` | ``/events`` |

Topics are matched in this order: ``--map TOPIC=CHANNEL`` first; then a topic already named as
a dflog channel of its type keeps its name (a dflog recording imports as itself); then by type,
in topic order: the first laser takes ``/scan``, the first odometry or pose topic ``/pose``, each
Range topic ``/sonar/<last part of its name>``. Every other topic is listed and skipped.

The rig (unless ``--rig`` is given) is built from the bag: the mount of each sensor is the chain
of transforms from the base frame (``base_link``) to the sensor's ``frame_id`` (planar: z, roll
and pitch are dropped; a frame with no chain is mounted at the origin and noted); the laser's
angles and ranges come from its first scan, a sonar's beta from ``field_of_view / 2`` and its
ranges from ``min_range`` / ``max_range``; the firing order and spacing from the sonars' first
readings. Times are kept: log and publish time from the bag, stamps from the headers.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import McapReader, make_reader
from mcap_ros2.decoder import DecoderFactory

from dflog.errors import DflogError
from dflog.recording import contract
from dflog.recording.mcap_layout import MAGIC, check_magic
from dflog.recording.messages import (
    INFO,
    LaserScan,
    Log,
    Message,
    PoseStamped,
    Range,
    quaternion_to_yaw,
)
from dflog.recording.schemas import short_type
from dflog.recording.transforms import static_transforms
from dflog.recording.writer import RecordingWriter, output_file
from dflog.world.rig import LaserSpec, Mount, OdometrySpec, Rig, SonarFiring, SonarSpec, parse_rig
from dflog.world.se2 import compose
from recorders.importers import ImportSummary

SCAN, SONAR, POSE, TF, EVENTS = "laser scans", "sonar readings", "poses", "transforms", "events"
# Normalised type name (no "/msg/") -> kind of reading.
KIND_OF_TYPE = {
    "sensor_msgs/LaserScan": SCAN,
    "sensor_msgs/Range": SONAR,
    "nav_msgs/Odometry": POSE,
    "geometry_msgs/PoseStamped": POSE,
    "tf2_msgs/TFMessage": TF,
    "rcl_interfaces/Log": EVENTS,
}
DEFAULT_BASE_FRAME = "base_link"
MIN_FIRING_SPACING_S = 0.001  # sonars read at the same instant still need a positive spacing


def channel_kind(channel: str) -> str | None:
    """The kind of reading a dflog channel carries, None for a name that is no dflog channel."""
    if channel == contract.SCAN or channel.startswith(contract.SCAN + "/"):
        return SCAN
    if channel.startswith(contract.SONAR_PREFIX) and len(channel) > len(contract.SONAR_PREFIX) \
            and "/" not in channel[len(contract.SONAR_PREFIX):]:
        return SONAR
    if channel == contract.POSE or channel.startswith(contract.POSE + "/"):
        return POSE
    if channel in (contract.TF_STATIC, "/tf"):
        return TF
    if channel == contract.EVENTS:
        return EVENTS
    return None


@dataclass(frozen=True)
class BagTopic:
    """One topic of the bag as its summary lists it."""

    topic: str
    schema_name: str
    encoding: str
    messages: int

    @property
    def kind(self) -> str | None:
        if self.encoding != "cdr":
            return None
        return KIND_OF_TYPE.get(short_type(self.schema_name))


def parse_mapping(items: Iterable[str]) -> dict[str, str]:
    """``--map TOPIC=CHANNEL`` arguments as {topic: channel}."""
    mapping: dict[str, str] = {}
    for item in items:
        topic, sep, channel = item.partition("=")
        if not sep or not topic.startswith("/") or not channel.startswith("/"):
            raise DflogError(f"--map {item!r}: expected TOPIC=CHANNEL, both starting with '/' "
                             f"(e.g. /base_scan=/scan)")
        if topic in mapping:
            raise DflogError(f"--map {item!r}: {topic} is mapped twice")
        mapping[topic] = channel
    return mapping


def plan_topics(topics: list[BagTopic], mapping: dict[str, str],
                summary: ImportSummary) -> dict[str, str]:
    """{bag topic: dflog channel} of the readings to import (TF topics map to /tf_static).

    Skipped topics are counted in ``summary`` and named in its notes.
    """
    by_name = {t.topic: t for t in topics}
    plan: dict[str, str] = {}
    for topic, channel in mapping.items():
        if topic not in by_name:
            known = ", ".join(sorted(by_name)) or "none"
            raise DflogError(f"--map {topic}={channel}: the bag has no topic {topic} "
                             f"(its topics: {known})")
        wanted, kind = channel_kind(channel), by_name[topic].kind
        if wanted is None:
            raise DflogError(f"--map {topic}={channel}: {channel} is no dflog channel (expected "
                             f"/scan[/name], /sonar/<name>, /pose[/name], /tf_static or /events)")
        if wanted != kind:
            raise DflogError(f"--map {topic}={channel}: {topic} carries "
                             f"{by_name[topic].schema_name}, but {channel} takes {wanted}")
        plan[topic] = channel
    taken: set[str] = set()
    for channel in plan.values():
        if channel in taken and channel != contract.TF_STATIC:
            raise DflogError(f"--map: two topics map to {channel}")
        taken.add(channel)

    rest = sorted((t for t in topics if t.topic not in plan), key=lambda t: t.topic)
    for bag_topic in rest:  # dflog channel names first, so that a recording maps onto itself
        if bag_topic.kind is not None and channel_kind(bag_topic.topic) == bag_topic.kind \
                and bag_topic.topic not in taken:
            plan[bag_topic.topic] = (contract.TF_STATIC if bag_topic.kind == TF
                                     else bag_topic.topic)
            taken.add(bag_topic.topic)
    unmapped = []
    for bag_topic in rest:
        if bag_topic.topic in plan:
            continue
        channel = _default_channel(bag_topic, taken)
        if channel is None:
            unmapped.append(bag_topic)
            continue
        plan[bag_topic.topic] = channel
        taken.add(channel)
    for bag_topic in unmapped:
        summary.skipped[f"messages on unmapped {bag_topic.topic}"] += bag_topic.messages
    if unmapped:
        listed = ", ".join(f"{t.topic} ({t.schema_name or t.encoding}, {t.messages} messages)"
                           for t in unmapped)
        summary.notes.append(f"unmapped topics, skipped (map one with --map TOPIC=CHANNEL): "
                             f"{listed}")
    return plan


def _default_channel(bag_topic: BagTopic, taken: set[str]) -> str | None:
    kind = bag_topic.kind
    if kind == TF:
        return contract.TF_STATIC
    if kind == SONAR:
        parts = bag_topic.topic.strip("/").split("/")
        for name in (parts[-1], "_".join(parts)):
            if contract.sonar_topic(name) not in taken:
                return contract.sonar_topic(name)
        return None
    first_choice = {SCAN: contract.SCAN, POSE: contract.POSE}.get(kind or "")
    return first_choice if first_choice not in taken else None


# ---------------------------------------------------------------------------------------------
# Decoded ROS 2 messages -> dflog messages


def _f32(value: float) -> float:
    """A float32 field as the shortest decimal that is that float32 (0.02, not 0.0199999995)."""
    return float(str(np.float32(value)))


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def convert(kind: str, ros: Any) -> Message:
    """A decoded ROS 2 message as the dflog message of its kind (not for transforms)."""
    if kind == SCAN:
        return LaserScan(_stamp_ns(ros.header), ros.header.frame_id, ros.angle_min,
                         ros.angle_max, ros.angle_increment, ros.time_increment, ros.scan_time,
                         ros.range_min, ros.range_max, np.asarray(ros.ranges, np.float32),
                         np.asarray(ros.intensities, np.float32))
    if kind == SONAR:
        return Range(_stamp_ns(ros.header), ros.header.frame_id, ros.radiation_type,
                     ros.field_of_view, ros.min_range, ros.max_range, ros.range)
    if kind == POSE:
        pose = ros.pose.pose if hasattr(ros.pose, "pose") else ros.pose  # Odometry nests it
        p, q = pose.position, pose.orientation
        return PoseStamped(_stamp_ns(ros.header), ros.header.frame_id, p.x, p.y, p.z,
                           q.x, q.y, q.z, q.w)
    if kind == EVENTS:
        return Log(int(ros.stamp.sec) * 1_000_000_000 + int(ros.stamp.nanosec), ros.level,
                   ros.name, ros.msg, ros.file, ros.function, ros.line)
    raise ValueError(f"no conversion for {kind}")


# ---------------------------------------------------------------------------------------------
# The rig from the bag


@dataclass
class TransformTree:
    """Planar transforms parent -> child; the latest one of each child wins."""

    parent_of: dict[str, tuple[str, Mount]] = field(default_factory=dict)

    def add(self, ros_tf_message: Any) -> None:
        for tf in ros_tf_message.transforms:
            t, r = tf.transform.translation, tf.transform.rotation
            self.parent_of[tf.child_frame_id] = (
                tf.header.frame_id, Mount(t.x, t.y, quaternion_to_yaw(r.x, r.y, r.z, r.w)))

    def mount(self, base_frame: str, frame: str) -> Mount | None:
        """Pose of ``frame`` in ``base_frame`` through the chain of parents; None without one."""
        x, y, yaw = 0.0, 0.0, 0.0
        seen = {frame}
        while frame != base_frame:
            if frame not in self.parent_of:
                return None
            frame, step = self.parent_of[frame]
            if frame in seen:
                return None  # a loop: no chain to the base
            seen.add(frame)
            # (parent <- frame) composed with what we have so far (frame <- sensor).
            x, y, yaw = compose((step.x, step.y, step.yaw), (x, y, yaw))
        return Mount(x, y, yaw)


def build_rig(name: str, base_frame: str, tree: TransformTree, first: dict[str, list[Any]],
              plan: dict[str, str], summary: ImportSummary) -> Rig:
    """The rig of the mapped sensors; ``first`` holds each sensor topic's first messages
    (decoded, up to two) and ``plan`` maps bag topics to dflog channels."""

    def mount_of(frame: str, topic: str) -> Mount:
        mount = tree.mount(base_frame, frame)
        if mount is None:
            summary.notes.append(f"no transform chain {base_frame} -> {frame} ({topic}): "
                                 f"mounted at the origin")
            return Mount(0.0, 0.0, 0.0)
        return mount

    laser = None
    sonars = []
    for topic, channel in plan.items():
        messages = first.get(topic)
        if not messages:
            continue
        ros = messages[0]
        frame = ros.header.frame_id
        if channel == contract.SCAN:
            laser = _laser_spec(ros, messages, frame, mount_of(frame, topic))
        elif channel_kind(channel) == SONAR:
            sonars.append((_stamp_ns(ros.header), SonarSpec(
                channel.removeprefix(contract.SONAR_PREFIX), channel, frame,
                mount_of(frame, topic), _f32(ros.field_of_view) / 2.0,
                max(_f32(ros.min_range), 0.0), _f32(ros.max_range))))
    sonars.sort(key=lambda item: item[0])  # firing order: by first reading
    firing = SonarFiring((), 0.0)
    if sonars:
        starts = np.array([start for start, _ in sonars], dtype=np.int64)
        spacing = float(np.median(np.diff(starts))) / 1e9 if len(sonars) > 1 else 0.0
        firing = SonarFiring(tuple(s.name for _, s in sonars),
                             max(spacing, MIN_FIRING_SPACING_S))
    rig = Rig(name, base_frame, tuple(s for _, s in sonars), laser,
              OdometrySpec("imported", contract.POSE), firing)
    return parse_rig(rig.to_toml(), source="the rig built from the bag")


def _laser_spec(ros: Any, messages: list[Any], frame: str, mount: Mount) -> LaserSpec:
    increment = abs(_f32(ros.angle_increment))
    beams = len(ros.ranges)
    steps_per_turn = max(round(2.0 * math.pi / increment), beams)
    period = _f32(ros.scan_time)
    if period <= 0 and len(messages) > 1:
        period = (_stamp_ns(messages[1].header) - _stamp_ns(ros.header)) / 1e9
    return LaserSpec("laser", contract.SCAN, frame, mount, max(_f32(ros.range_min), 0.0),
                     _f32(ros.range_max), 0, beams - 1, round(-ros.angle_min / increment),
                     steps_per_turn, period if period > 0 else 0.1)


# ---------------------------------------------------------------------------------------------
# The import


def _open_bag(path: Path) -> tuple[BinaryIO, McapReader]:
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed by the caller
    except OSError as error:
        raise DflogError(f"{path}: cannot open the bag ({error.strerror})") from None
    try:
        check_magic(path, stream.read(len(MAGIC)))
        stream.seek(-len(MAGIC), os.SEEK_END)
        if stream.read() != MAGIC:
            raise DflogError(f"{path}: the bag ends without an MCAP footer (cut or still being "
                             f"written); run `dflog recover {path} FIXED.mcap` first")
        stream.seek(0)
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        if reader.get_summary() is None:
            raise DflogError(f"{path}: the bag has no summary section (no index); run "
                             f"`dflog recover {path} FIXED.mcap` first")
        return stream, reader
    except (McapError, ValueError, EOFError, OSError) as error:
        stream.close()
        raise DflogError(f"{path}: not a readable MCAP file ({error})") from None
    except DflogError:
        stream.close()
        raise


def bag_topics(reader: McapReader) -> list[BagTopic]:
    """The bag's topics with type, encoding and message count."""
    summary = reader.get_summary()
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    topics = []
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        topics.append(BagTopic(channel.topic, schema.name if schema else "",
                               channel.message_encoding, counts.get(channel.id, 0)))
    return topics


def import_ros2(bag_path: Path, out_path: Path, mapping: dict[str, str] | None = None,
                rig: Rig | None = None, base_frame: str = DEFAULT_BASE_FRAME,
                force: bool = False) -> ImportSummary:
    """Convert a ROS 2 MCAP bag into a recording at ``out_path``; returns what was done."""
    summary = ImportSummary(str(bag_path))
    stream, reader = _open_bag(bag_path)
    with stream:
        topics = bag_topics(reader)
        kinds = {t.topic: t.kind for t in topics}
        plan = plan_topics(topics, mapping or {}, summary)
        tree = TransformTree()
        first: dict[str, list[Any]] = {}
        sensor_topics = [topic for topic in plan if kinds[topic] != TF]
        if not sensor_topics:
            listed = ", ".join(f"{t.topic} ({t.schema_name})" for t in topics) or "none"
            raise DflogError(f"{bag_path}: no topic to import (its topics: {listed}); expected "
                             f"LaserScan, Range, Odometry or PoseStamped topics")
        for topic, ros in _decoded(reader, [t for t in plan if kinds[t] == TF], bag_path):
            tree.add(ros)
            summary.read[f"{topic} ({TF})"] += 1
        for topic, channel in plan.items():
            if channel_kind(channel) in (SCAN, SONAR):
                first[topic] = [ros for _, ros in _decoded(reader, [topic], bag_path, limit=2)]
        if rig is None:
            rig = build_rig(bag_path.stem, base_frame, tree, first, plan, summary)
        else:
            _check_frames(rig, first, plan)
        extra = _extra_lasers(rig, tree, first, plan)
        session = {"environment": bag_path.stem, "source": "ros2", "source_file": bag_path.name}
        with output_file(out_path, force) as partial, \
                RecordingWriter(partial, session=session, rig_text=rig.to_toml()) as writer:
            started = False
            for topic, ros, log_time, publish_time in _decoded_with_times(
                    reader, sensor_topics, bag_path):
                if not started:
                    writer.write(contract.TF_STATIC, static_transforms(rig, log_time, extra),
                                 log_time)
                    summary.written[contract.TF_STATIC] += 1
                    for note in summary.notes:
                        writer.event(log_time, INFO, contract.IMPORT_EVENT, note)
                        summary.written[contract.EVENTS] += 1
                    started = True
                summary.read[f"{topic} ({kinds[topic]})"] += 1
                writer.write(plan[topic], convert(kinds[topic], ros), log_time, publish_time)
                summary.written[plan[topic]] += 1
    return summary


def _check_frames(rig: Rig, first: dict[str, list[Any]], plan: dict[str, str]) -> None:
    """A given rig must describe the sensor of each /scan and /sonar/<name> topic."""
    for topic, messages in first.items():
        if messages and (plan[topic] == contract.SCAN or channel_kind(plan[topic]) == SONAR):
            try:
                rig.sensor_by_frame(messages[0].header.frame_id)
            except DflogError as error:
                raise DflogError(f"--rig: {topic} -> {plan[topic]}: {error}") from None


def _extra_lasers(rig: Rig, tree: TransformTree, first: dict[str, list[Any]],
                  plan: dict[str, str]) -> tuple[tuple[str, Mount], ...]:
    """Mounts of mapped lasers the rig does not describe (/scan/<name>), for /tf_static."""
    described = {s.frame_id for s in (*rig.sonars, *([rig.laser] if rig.laser else []))}
    extra = []
    for topic, channel in plan.items():
        if channel_kind(channel) == SCAN and first.get(topic):
            frame = first[topic][0].header.frame_id
            mount = tree.mount(rig.base_frame, frame)
            if frame not in described and mount is not None:
                extra.append((frame, mount))
                described.add(frame)
    return tuple(extra)


def _decoded(reader: McapReader, topics: list[str], path: Path,
             limit: int | None = None) -> Iterator[tuple[str, Any]]:
    for count, (topic, ros, _, _) in enumerate(_decoded_with_times(reader, topics, path)):
        if limit is not None and count >= limit:
            return
        yield topic, ros


def _decoded_with_times(reader: McapReader, topics: list[str], path: Path,
                        ) -> Iterator[tuple[str, Any, int, int]]:
    if not topics:
        return
    try:
        for _, channel, message, ros in reader.iter_decoded_messages(topics=topics,
                                                                      log_time_order=True):
            yield channel.topic, ros, message.log_time, message.publish_time
    except (McapError, ValueError, EOFError, IndexError) as error:
        raise DflogError(f"{path}: cannot decode the bag's messages ({error})") from None
