"""ROS bags become dflog recordings: ROS 1 ``.bag`` files and ROS 2 bags in either storage
(a folder with ``metadata.yaml`` and ``.db3`` or ``.mcap`` files, or one ``.mcap`` file).

Bags are read with ``rosbags`` (pure Python, no ROS install); every message is decoded from the
definitions the bag carries, so any ROS 1 or ROS 2 definition of a type works. What is read:

| type | dflog channel |
|---|---|
| ``sensor_msgs/LaserScan`` | ``/scan`` (a second laser: ``/scan/<name>`` through ``--map``) |
| ``sensor_msgs/Range`` | ``/sonar/<name>`` |
| ``sensor_msgs/PointCloud(2)`` (a ring: RosAria's) | ``/sonar/s1`` ... ``/sonar/sN`` |
| ``p2os_msgs/SonarArray`` (ranges, with ``--rig``) | ``/sonar/s1`` ... ``/sonar/sN`` |
| ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped``, ``...WithCovarianceStamped``, ``Pose2D`` |
  ``/pose`` or ``/pose/<name>`` (``bag_poses``) |
| ``tf2_msgs/TFMessage``, ``tf/tfMessage`` (``/tf``, ``/tf_static``) | the rig, ``/tf_static``;
  ``/pose`` from the chain when no pose topic gives it |
| the bag's ``/tf`` (or a topic ``--map``-ped to it) | also ``/tf``, as it is |
| ``rcl_interfaces/Log`` on ``/events`` | ``/events`` |

Topics are matched in this order: ``--map TOPIC=CHANNEL`` first; then a topic already named as
a dflog channel of its type keeps its name (a dflog recording imports as itself); then by type,
in topic order: the first laser takes ``/scan``, each Range topic ``/sonar/<last part of its
name>``, the first point cloud or SonarArray topic the ring ``/sonar``; the pose topics by their
frames, the first corrected one ``/pose`` and each other ``/pose/<name>`` (``bag_poses``).
Every other topic is listed and skipped.

The rig (unless ``--rig`` is given) is built from the bag: a sensor's mount is the chain of
transforms from the base frame to its ``frame_id`` (planar: z, roll and pitch dropped; a frame
with no chain is mounted at the origin and noted); the laser's angles and ranges come from its
first scan, a sonar's beta from ``field_of_view / 2`` and its ranges from ``min_range`` /
``max_range``; the firing order and spacing from the sonars' first readings.

A PointCloud ring holds point i = where sonar i's echo is, in the cloud's frame (RosAria: the
robot's centre, one point per sonar in ARIA's order). Each point becomes one Range reading on
the channel of sonar i, with the cloud's stamp. With ``--rig`` the rig's sonars are the ring, in
the rig's order, and a reading is the distance from the sonar's mount to its point. Without one
the mounts come from the points (``fit_ring``): sonar i's points lie on one ray, whose direction
is sonar i's yaw; the ray's closest point to the base origin stands for its mount (exact for a
sonar whose axis passes through the centre, otherwise the ranges grow by the mount's offset along
the axis: give the true mounts with ``--rig``), unless the points fit a built-in rig's ring,
whose mounts are then used (``bag_rings``: a RosAria Pioneer). Beta is ``RING_BETA_DEG``; each
sonar's largest reading is its maximum range when it comes ``NO_ECHO_MIN_REPEATS`` times (a
no-echo is one fixed value; a farthest echo seldom repeats), else the maximum lies just beyond
it. Either way a reading within ``NO_ECHO_TOLERANCE_M`` of the maximum is a no-echo (+inf, REP
117). A point at the cloud's origin is RosAria's disabled sonar: skipped and counted. A given
rig without a laser (a built-in one) takes the bag's ``/scan`` laser as the bag describes it.

``/tf``: a bag that has one keeps it (every message, every transform, frame ids without a
leading slash), so a player sees the bag's own tree; then the poses drive no ``/tf`` and a note
says so. Otherwise each pose on the rig's pose channel is followed by its ``/tf`` (the pose's
frame -> the base frame), as every dflog recording has.

Times: log times from the bag, stamps from the headers (publish time = stamp).

Selection (``topics``, ``window``): the filter takes or drops the bag's topics, as if the bag
had only those it keeps, except that transform topics are always read (they place the sensors
and give the /tf chain's poses; only copying the bag's /tf depends on the filter). The window
is read through rosbags (messages outside it are not decoded), counted from the bag's first
message; the rig, the ring and the /tf chain come from the whole bag.
"""

from __future__ import annotations

import math
import os
import struct
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dflog.errors import DflogError
from dflog.recording import contract
from dflog.recording.mcap_layout import MAGIC, check_magic
from dflog.recording.messages import (
    ULTRASOUND,
    LaserScan,
    Log,
    Message,
    PoseStamped,
    Range,
    TFMessage,
    TransformStamped,
    quaternion_to_yaw,
)
from dflog.recording.reader import CorruptRecordingError, Recording
from dflog.recording.schemas import short_type
from dflog.recording.selection import (
    EVERY_TOPIC,
    WHOLE_LOG,
    TimeWindow,
    TopicFilter,
    WindowRequest,
)
from dflog.recording.transforms import pose_transform, static_transforms
from dflog.world.files import check_regular
from dflog.world.rig import LaserSpec, Mount, OdometrySpec, Rig, SonarFiring, SonarSpec, parse_rig
from dflog.world.se2 import compose, compose_arrays
from recorders.importers import (
    OUTSIDE_WINDOW,
    ImportSelection,
    ImportSummary,
    dropped_topic,
)
from recorders.importers.bag_poses import (
    POSE_TYPES,
    TfPoses,
    assign_pose_channels,
    describe_sources,
    pose_frame,
    pose_kind,
    pose_message,
)
from recorders.importers.bag_rings import (
    SONAR_ARRAY_TYPE,
    array_ranges,
    array_sonars,
    at_origin,
    fitting_rings,
)
from recorders.importers.output import ImportedRecording, imported_recording

SCAN, SONAR, RING, ARRAY, POSE, TF, EVENTS = (
    "laser scans", "sonar readings", "sonar rings", "sonar arrays", "poses", "transforms",
    "events")
# Normalised type name (no "/msg/") -> kind of reading.
KIND_OF_TYPE = {
    "sensor_msgs/LaserScan": SCAN,
    "sensor_msgs/Range": SONAR,
    "sensor_msgs/PointCloud": RING,
    "sensor_msgs/PointCloud2": RING,
    SONAR_ARRAY_TYPE: ARRAY,
    **dict.fromkeys(POSE_TYPES, POSE),
    "tf2_msgs/TFMessage": TF,
    "tf/tfMessage": TF,
    "rcl_interfaces/Log": EVENTS,
}
RING_CHANNEL = contract.SONAR_PREFIX.rstrip("/")  # "/sonar": one channel per sonar of the ring
DEFAULT_BASE_FRAME = "base_link"
RING_BETA_DEG = 15.0  # Polaroid 6500 (Pioneer ring): a cone of about 30 degrees
NO_ECHO_TOLERANCE_M = 0.005  # a no-echo point sits at the maximum, give or take print rounding
NO_ECHO_MIN_REPEATS = 2  # a real echo at the farthest range seldom comes twice to 5 mm
RING_MIN_SPREAD_M = 0.05  # points closer together than this give no direction of their own
RING_MAX_OFF_RAY_M = 0.05  # rms distance of a sonar's points from its ray
CHAIN_OUTSIDE_WINDOW = "/tf chain poses outside --start/--end"
EVERY_TIME = TimeWindow()  # a window open at both ends


def channel_kind(channel: str) -> str | None:
    """The kind of reading a dflog channel carries, None for a name that is no dflog channel."""
    if channel == contract.SCAN or channel.startswith(contract.SCAN + "/"):
        return SCAN
    if channel == RING_CHANNEL:
        return RING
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
    """One topic of the bag: its type (``pkg/msg/Type``), message count and connections."""

    topic: str
    msgtype: str
    messages: int
    connections: tuple[Any, ...] = ()

    @property
    def kind(self) -> str | None:
        return KIND_OF_TYPE.get(short_type(self.msgtype))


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


def plan_topics(topics: list[BagTopic], mapping: dict[str, str], summary: ImportSummary,
                pose_frames: dict[str, str] | None = None,
                pose_taken: bool = False) -> dict[str, str]:
    """{bag topic: dflog channel} of the readings to import (TF topics map to /tf_static, a
    ring to ``/sonar``). Pose topics left by the first two rules are placed by their frames
    (``pose_frames``, corrected over raw: ``assign_pose_channels``); ``pose_taken``: ``/pose``
    is another source's (the /tf chain's). Skipped topics are counted in ``summary`` and named
    in its notes."""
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
                             f"/scan[/name], /sonar/<name>, /sonar (a PointCloud ring), "
                             f"/pose[/name], /tf_static or /events)")
        if wanted != kind and not (wanted == RING and kind == ARRAY):
            raise DflogError(f"--map {topic}={channel}: {topic} carries "
                             f"{by_name[topic].msgtype}, but {channel} takes {wanted}")
        plan[topic] = channel
    taken: set[str] = {contract.POSE} if pose_taken else set()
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
    poses = [t.topic for t in rest if t.topic not in plan and t.kind == POSE]
    plan |= assign_pose_channels(poses, pose_frames or {}, taken)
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
        listed = ", ".join(f"{t.topic} ({t.msgtype}, {t.messages} messages)" for t in unmapped)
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
    first_choice = {SCAN: contract.SCAN, RING: RING_CHANNEL, ARRAY: RING_CHANNEL}.get(
        kind or "")
    return first_choice if first_choice not in taken else None


# ---------------------------------------------------------------------------------------------
# Decoded messages -> dflog messages


def _f32(value: float) -> float:
    """A float32 field as the shortest decimal that is that float32 (0.02, not 0.0199999995)."""
    return float(str(np.float32(value)))


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def convert(kind: str, ros: Any, log_time_ns: int) -> Message:
    """A decoded ROS message as the dflog message of its kind (not for transforms or rings);
    ``log_time_ns`` stamps what has no header (a Pose2D)."""
    if kind == SCAN:
        return LaserScan(_stamp_ns(ros.header), ros.header.frame_id, ros.angle_min,
                         ros.angle_max, ros.angle_increment, ros.time_increment, ros.scan_time,
                         ros.range_min, ros.range_max, np.asarray(ros.ranges, np.float32),
                         np.asarray(ros.intensities, np.float32))
    if kind == SONAR:
        return Range(_stamp_ns(ros.header), ros.header.frame_id, ros.radiation_type,
                     ros.field_of_view, ros.min_range, ros.max_range, ros.range)
    if kind == POSE:
        return pose_message(ros, log_time_ns)
    if kind == EVENTS:
        return Log(int(ros.stamp.sec) * 1_000_000_000 + int(ros.stamp.nanosec), ros.level,
                   ros.name, ros.msg, ros.file, ros.function, ros.line)
    raise ValueError(f"no conversion for {kind}")


# ---------------------------------------------------------------------------------------------
# Transforms


@dataclass
class TransformTree:
    """Planar transforms parent -> child; the latest one of each child wins."""

    parent_of: dict[str, tuple[str, Mount]] = field(default_factory=dict)

    def add(self, ros_tf_message: Any) -> None:
        for tf in ros_tf_message.transforms:
            t, r = tf.transform.translation, tf.transform.rotation
            self.parent_of[tf.child_frame_id.lstrip("/")] = (
                tf.header.frame_id.lstrip("/"),
                Mount(t.x, t.y, quaternion_to_yaw(r.x, r.y, r.z, r.w)))

    def mount(self, base_frame: str, frame: str) -> Mount | None:
        """Pose of ``frame`` in ``base_frame`` through the chain of parents; None without one."""
        frame = frame.lstrip("/")  # ROS 1 frames may carry a leading slash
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


def _in_base(points: np.ndarray, mount: Mount) -> np.ndarray:
    """(..., 2) points of a frame mounted at ``mount`` in the base frame."""
    x, y, _ = compose_arrays(np.float64(mount.x), np.float64(mount.y), np.float64(mount.yaw),
                             points[..., 0], points[..., 1], 0.0)
    return np.stack([x, y], axis=-1)


# ---------------------------------------------------------------------------------------------
# A sonar ring published as one PointCloud


POINT_FIELD_TYPES = {7: "f4", 8: "f8"}  # sensor_msgs/PointField FLOAT32, FLOAT64


def cloud_size(ros: Any) -> int:
    """The number of points of a ``sensor_msgs/PointCloud`` or ``PointCloud2``."""
    return len(ros.points) if hasattr(ros, "points") else int(ros.width) * int(ros.height)


def cloud_points(ros: Any) -> np.ndarray:
    """The (n, 2) x, y of a ``sensor_msgs/PointCloud``'s or ``PointCloud2``'s points (z
    dropped)."""
    if hasattr(ros, "points"):
        return np.array([(p.x, p.y) for p in ros.points], dtype=np.float64).reshape(-1, 2)
    fields = {f.name: f for f in ros.fields}
    count = cloud_size(ros)
    rows = np.asarray(ros.data, dtype=np.uint8)[:count * ros.point_step].reshape(
        count, ros.point_step)
    columns = []
    for name in ("x", "y"):
        field_ = fields.get(name)
        if field_ is None or field_.datatype not in POINT_FIELD_TYPES:
            raise DflogError(f"a PointCloud2 without a float field {name!r} (fields: "
                             f"{', '.join(fields) or 'none'})")
        kind = np.dtype(POINT_FIELD_TYPES[field_.datatype]).newbyteorder(
            ">" if ros.is_bigendian else "<")
        raw = rows[:, field_.offset:field_.offset + kind.itemsize].copy()
        columns.append(raw.view(kind).ravel().astype(np.float64))
    return np.stack(columns, axis=1)


def fit_ring(points: np.ndarray, topic: str) -> tuple[list[Mount], list[str]]:
    """Each sonar's mount from its points in the base frame, ``points`` (messages, sonars, 2).

    Sonar i's echoes lie on one ray: its direction (the points' principal axis, pointing away
    from the base origin) is the yaw, and the ray's point closest to the base origin stands for
    the mount. Points that do not spread (a sonar that always read the same) give no direction:
    then the mount is the origin and the yaw points at them. Returns the mounts and notes.
    """
    mounts, notes = [], []
    for index in range(points.shape[1]):
        own = points[:, index, :]
        own = own[np.isfinite(own).all(axis=1) & (np.hypot(own[:, 0], own[:, 1]) > 0)]
        if own.shape[0] == 0:
            raise DflogError(f"{topic}: sonar {index + 1} has no point to place it by (none "
                             f"but at the origin: disabled) and the ring fits no built-in rig; "
                             f"give the ring with --rig")
        centre = own.mean(axis=0)
        _, spread, axes = np.linalg.svd(own - centre, full_matrices=False)
        if own.shape[0] < 2 or spread[0] / math.sqrt(own.shape[0]) < RING_MIN_SPREAD_M:
            notes.append(f"{topic}: sonar {index + 1}'s points do not spread (under "
                         f"{RING_MIN_SPREAD_M} m): mounted at the origin, facing them")
            mounts.append(Mount(0.0, 0.0, math.atan2(centre[1], centre[0])))
            continue
        axis = axes[0] if centre @ axes[0] >= 0 else -axes[0]
        off_ray = own - centre - np.outer((own - centre) @ axis, axis)
        rms = float(np.sqrt(np.mean(np.sum(off_ray ** 2, axis=1))))
        if rms > RING_MAX_OFF_RAY_M:
            raise DflogError(f"{topic}: the points of sonar {index + 1} do not lie on one ray "
                             f"(rms {rms:.3f} m off it, expected under {RING_MAX_OFF_RAY_M} m):"
                             f" not one point per sonar in a fixed order; give the ring with "
                             f"--rig")
        foot = centre - (centre @ axis) * axis
        mounts.append(Mount(float(foot[0]), float(foot[1]),
                            math.atan2(float(axis[1]), float(axis[0]))))
    return mounts, notes


def ring_ranges(points: np.ndarray, sonars: tuple[SonarSpec, ...]) -> np.ndarray:
    """Each sonar's reading from its point (n, 2, base frame): the distance from its mount;
    +inf within ``NO_ECHO_TOLERANCE_M`` of its maximum range."""
    mounts = np.array([(s.mount.x, s.mount.y) for s in sonars])
    ranges = np.hypot(points[:, 0] - mounts[:, 0], points[:, 1] - mounts[:, 1])
    maxima = np.array([s.max_range for s in sonars])
    ranges[ranges >= maxima - NO_ECHO_TOLERANCE_M] = np.inf
    return ranges


@dataclass
class Ring:
    """The ring being imported: its topic, its frame's mount, its sonars; ``array``: a
    SonarArray of ranges, not a PointCloud of echoes."""

    topic: str
    frame_mount: Mount
    sonars: tuple[SonarSpec, ...] = ()
    array: bool = False


# ---------------------------------------------------------------------------------------------
# The rig from the bag


def build_rig(name: str, base_frame: str, tree: TransformTree, first: dict[str, list[Any]],
              plan: dict[str, str], ring: Ring | None, summary: ImportSummary) -> Rig:
    """The rig of the mapped sensors; ``first`` holds each sensor topic's first messages
    (decoded, up to two), ``plan`` maps bag topics to dflog channels, ``ring`` the ring's
    sonars (fitted)."""
    laser = None
    sonars = []
    for topic, channel in plan.items():
        messages = first.get(topic)
        if not messages:
            continue
        ros = messages[0]
        frame = ros.header.frame_id
        if channel == contract.SCAN:
            laser = _laser_spec(ros, messages, frame, mount_of(tree, base_frame, frame, topic,
                                                               summary))
        elif channel_kind(channel) == SONAR:
            sonars.append((_stamp_ns(ros.header), SonarSpec(
                channel.removeprefix(contract.SONAR_PREFIX), channel, frame,
                mount_of(tree, base_frame, frame, topic, summary),
                max(_f32(ros.min_range), 0.0), _f32(ros.max_range),
                beta=_f32(ros.field_of_view) / 2.0)))
    sonars.sort(key=lambda item: item[0])  # firing order: by first reading
    specs = [s for _, s in sonars] + list(ring.sonars if ring else ())
    firing = SonarFiring((), 0.0)
    if specs:
        starts = np.array([start for start, _ in sonars], dtype=np.int64)
        spacing = float(np.median(np.diff(starts))) / 1e9 if len(sonars) > 1 else 0.0
        firing = SonarFiring(tuple(s.name for s in specs), max(spacing, 0.0))
    rig = Rig(name, base_frame, tuple(specs), laser, OdometrySpec("imported", contract.POSE),
              firing)
    return parse_rig(rig.to_toml(), source="the rig built from the bag")


def mount_of(tree: TransformTree, base_frame: str, frame: str, topic: str,
             summary: ImportSummary) -> Mount:
    """The frame's mount in the base frame; the origin (noted) without a chain of transforms."""
    mount = tree.mount(base_frame, frame)
    if mount is None:
        summary.notes.append(f"no transform chain {base_frame} -> {frame} ({topic}): "
                             f"mounted at the origin")
        return Mount(0.0, 0.0, 0.0)
    return mount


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


class Bag:
    """An open bag: its topics and its messages, decoded (``rosbags.highlevel.AnyReader``)."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        _check_bag_path(path)
        # Bags without their message definitions (rosbag2's sqlite3 storage before Iron) are
        # decoded with the standard definitions of the last ROS 2 LTS of that age.
        default = get_typestore(Stores.ROS1_NOETIC if path.suffix == ".bag"
                                else Stores.ROS2_HUMBLE)
        try:
            self._reader = AnyReader([path], default_typestore=default)
            self._reader.open()
        except (AnyReaderError, FileNotFoundError, OSError, ValueError, KeyError) as error:
            raise DflogError(f"{path}: cannot read the bag ({error})") from None
        self._error = AnyReaderError
        self.ros1 = not self._reader.is2

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def topics(self) -> list[BagTopic]:
        """The bag's topics (only CDR ones for ROS 2: a JSON channel is not decodable here)."""
        topics = []
        for name, info in self._reader.topics.items():
            formats = {getattr(c.ext, "serialization_format", "cdr") for c in info.connections}
            msgtype = info.msgtype or ""
            if formats != {"cdr"}:
                msgtype = f"{msgtype or 'schemaless'} ({', '.join(sorted(formats))})"
            topics.append(BagTopic(name, msgtype, info.msgcount, tuple(info.connections)))
        return topics

    @property
    def first_ns(self) -> int:
        """The log time of the bag's first message (ns)."""
        return int(self._reader.start_time)

    @property
    def last_ns(self) -> int:
        """The log time of the bag's last message (ns; rosbags' end time is just after it)."""
        return int(self._reader.end_time) - 1

    def decoded(self, topics: list[BagTopic], limit: int | None = None,
                window: TimeWindow = EVERY_TIME) -> Iterator[tuple[str, Any, int]]:
        """(topic, decoded message, log time) of ``topics`` logged inside ``window``, in
        log-time order; ``limit`` messages in all at most."""
        connections = [c for t in topics for c in t.connections]
        if not connections:
            return
        try:
            for count, (connection, log_time, raw) in enumerate(self._reader.messages(
                    connections=connections, start=window.start_ns, stop=window.end_ns)):
                if limit is not None and count >= limit:
                    return
                yield connection.topic, self._reader.deserialize(raw, connection.msgtype), \
                    log_time
        # a corrupt size in a bag dflog's reader could not check can ask for too much memory
        except (self._error, ValueError, EOFError, IndexError, KeyError, OverflowError,
                MemoryError, struct.error) as error:
            raise DflogError(f"{self.path}: cannot decode the bag's messages ({error})") from None


def _check_bag_path(path: Path) -> None:
    """Refuse what is no bag before rosbags sees it, saying what was expected."""
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise DflogError(f"{path}: a folder without metadata.yaml: expected a ROS 2 bag "
                             f"folder, a .bag (ROS 1) or a .mcap file")
        return
    if not path.exists():
        raise DflogError(f"{path}: cannot open the bag (no such file or folder)")
    if path.suffix not in (".bag", ".mcap", ".db3"):
        raise DflogError(f"{path}: expected a ROS 1 .bag file, a ROS 2 bag folder, or a "
                         f".mcap or .db3 file")
    check_regular(path, "bag", DflogError)  # a FIFO would block the reader
    if path.suffix == ".mcap":
        try:
            with open(path, "rb") as stream:
                check_magic(path, stream.read(len(MAGIC)))
                stream.seek(-len(MAGIC), os.SEEK_END)
                ends_well = stream.read() == MAGIC
        except OSError as error:
            raise DflogError(f"{path}: cannot open the bag ({error.strerror})") from None
        if not ends_well:
            raise DflogError(f"{path}: the bag ends without an MCAP footer (cut or still being "
                             f"written); run `dflog recover {path} FIXED.mcap` first")
        _refuse_corrupt(path)


def _refuse_corrupt(path: Path) -> None:
    """Refuse an MCAP bag that fails dflog's integrity checks (CRCs, chunk records and message
    indexes against the summary) before rosbags trusts its sizes and copies its values; a bag
    dflog's reader cannot index (no summary, no chunks) is left to rosbags."""
    try:
        Recording(path)
    except CorruptRecordingError:
        raise
    except DflogError:
        pass


def import_rosbag(bag_path: str | os.PathLike[str], out_path: str | os.PathLike[str],
                  mapping: dict[str, str] | None = None, rig: Rig | None = None,
                  base_frame: str = DEFAULT_BASE_FRAME, force: bool = False,
                  pose_from_tf: str | None = None, topics: TopicFilter = EVERY_TOPIC,
                  window: WindowRequest = WHOLE_LOG) -> ImportSummary:
    """Convert a ROS 1 or ROS 2 bag into a recording at ``out_path``; returns what was done.
    ``pose_from_tf``: ``/pose`` is the base frame's pose in that frame through the bag's
    ``/tf`` (as it is, without the flag, when the bag has no pose topic). ``topics`` selects
    among the bag's topics (a transform topic it drops still places the sensors and gives the
    /tf chain's poses: only copying it depends on it), ``window`` the log times (from the bag's
    first message); the rig is always the whole bag's."""
    bag_path, out_path = Path(bag_path), Path(out_path)
    summary = ImportSummary(str(bag_path))
    mapping = mapping or {}
    with Bag(bag_path) as bag:
        every = bag.topics()
        selection = ImportSelection.resolve(topics, window, [t.topic for t in every],
                                            bag.first_ns, bag.last_ns, str(bag_path), summary)
        routes = _route_topics(bag, _selected_topics(every, mapping, topics, summary),
                               mapping, topics, pose_from_tf, summary)
        tree, tf_poses = _read_transforms(bag, routes, base_frame, pose_from_tf, summary)
        rig, ring, extra = _rig_and_ring(bag, routes, tree, base_frame, rig, summary)
        session = {"environment": bag_path.stem, "source": "ros1" if bag.ros1 else "ros2",
                   "source_file": bag_path.name,
                   "poses": describe_sources(_note_sources(routes, tf_poses, rig, summary))}
        source = _Source(bag, routes, rig, ring, extra,
                         _chain_in_window(tf_poses, selection.window, summary))
        _write_recording(out_path, force, session, source, selection, summary)
    return summary


@dataclass(frozen=True)
class _Routes:
    """Where the bag's read topics go: ``plan`` {bag topic: dflog channel} with each topic's
    ``kinds``, the pose topics' ``frames``, and ``kept_tf``, the bag's /tf topics the filter
    keeps (copied as they are)."""

    by_name: dict[str, BagTopic]
    kinds: dict[str, str | None]
    plan: dict[str, str]
    frames: dict[str, str]
    kept_tf: list[str]

    @property
    def sensor_topics(self) -> list[BagTopic]:
        """The mapped topics of readings (all but the transforms)."""
        return [self.by_name[topic] for topic in self.plan if self.kinds[topic] != TF]

    @property
    def transform_topics(self) -> list[BagTopic]:
        """The mapped transform topics (read for the tree whatever the filter says)."""
        return [self.by_name[topic] for topic in self.plan if self.kinds[topic] == TF]

    @property
    def read_topics(self) -> list[BagTopic]:
        """The topics whose messages are written: the readings, then the kept /tf."""
        return self.sensor_topics + [self.by_name[topic] for topic in self.kept_tf]


@dataclass(frozen=True)
class _Source:
    """What the recording is written from: the open bag, its routes, the rig (with the ring
    and the lasers it does not describe, for /tf_static) and the /tf chain's poses inside the
    window."""

    bag: Bag
    routes: _Routes
    rig: Rig
    ring: Ring | None
    extra_lasers: tuple[tuple[str, Mount], ...]
    chain_poses: list[tuple[int, PoseStamped]]


def _selected_topics(every: list[BagTopic], mapping: dict[str, str], topics: TopicFilter,
                     summary: ImportSummary) -> list[BagTopic]:
    """The bag's topics the filter keeps, and every transform topic (they place the sensors);
    the messages of the others are counted as skipped. ``--map`` of a dropped topic is
    refused."""
    names = {t.topic for t in every}
    for topic, channel in mapping.items():
        if topic in names and not topics.keeps(topic) and channel_kind(channel) != TF:
            raise DflogError(f"--map {topic}={channel}: {topic} is dropped by --topics/"
                             f"--exclude")
    for dropped in every:
        if dropped.kind != TF and not topics.keeps(dropped.topic):
            summary.skipped[dropped_topic(dropped.topic)] += dropped.messages
    return [t for t in every if t.kind == TF or topics.keeps(t.topic)]


def _route_topics(bag: Bag, bag_topics: list[BagTopic], mapping: dict[str, str],
                  topics: TopicFilter, pose_from_tf: str | None,
                  summary: ImportSummary) -> _Routes:
    """The channel of each topic (``plan_topics``, pose topics placed by their first
    message's frame) and the bag's /tf topics to copy; a bag with no topic of readings is
    refused."""
    by_name = {t.topic: t for t in bag_topics}
    kinds = {t.topic: t.kind for t in bag_topics}
    frames = {t.topic: pose_frame(ros) for t in bag_topics if t.kind == POSE
              for _, ros, _ in bag.decoded([t], limit=1)}
    if pose_from_tf and contract.POSE in mapping.values():
        raise DflogError(f"--pose-from-tf {pose_from_tf}: /pose would be the /tf chain's, "
                         f"but --map sends a topic to /pose")
    plan = plan_topics(bag_topics, mapping, summary, frames, bool(pose_from_tf))
    kept_tf = []
    for topic in _bag_tf(plan, kinds, mapping):
        if topics.keeps(topic):
            kept_tf.append(topic)
        else:
            summary.skipped[dropped_topic(topic)] += by_name[topic].messages
    routes = _Routes(by_name, kinds, plan, frames, kept_tf)
    if not routes.sensor_topics:
        listed = ", ".join(f"{t.topic} ({t.msgtype})" for t in bag_topics) or "none"
        kept = " kept by --topics/--exclude" if topics.given else ""
        raise DflogError(f"{bag.path}: no topic to import (its topics{kept}: {listed}); "
                         f"expected LaserScan, Range, PointCloud, Odometry or PoseStamped "
                         f"topics")
    return routes


def _read_transforms(bag: Bag, routes: _Routes, base_frame: str, pose_from_tf: str | None,
                     summary: ImportSummary) -> tuple[
                         TransformTree, tuple[str, list[tuple[int, PoseStamped]], str] | None]:
    """The tree of the bag's transforms (the whole bag's) and, when ``/pose`` is theirs, the
    /tf chain's poses (``_tf_poses``)."""
    tree = TransformTree()
    # the /tf chain gives /pose when asked, or when no pose topic does
    chain = TfPoses(base_frame) if pose_from_tf or contract.POSE not in routes.plan.values() \
        else None
    for topic, ros, log_time in bag.decoded(routes.transform_topics):
        tree.add(ros)
        summary.read[f"{topic} ({TF})"] += 1
        if chain is not None:
            chain.add(topic, ros, log_time, tree)
    return tree, _tf_poses(chain, tree, pose_from_tf, summary)


def _rig_and_ring(bag: Bag, routes: _Routes, tree: TransformTree, base_frame: str,
                  rig: Rig | None, summary: ImportSummary) -> tuple[
                      Rig, Ring | None, tuple[tuple[str, Mount], ...]]:
    """The rig (built from the bag, or the given one checked against it), the ring, and the
    mounts of the mapped lasers the rig does not describe."""
    plan, by_name = routes.plan, routes.by_name
    first: dict[str, list[Any]] = {}  # each sensor topic's first messages, up to two
    for topic, channel in plan.items():
        if channel_kind(channel) in (SCAN, SONAR):
            first[topic] = [ros for _, ros, _ in bag.decoded([by_name[topic]], limit=2)]
    ring = _ring(bag, by_name, plan, tree, base_frame, rig, summary)
    if rig is None:
        rig = build_rig(bag.path.stem, base_frame, tree, first, plan, ring, summary)
        if ring is not None:  # the parsed rig's own specs (the ring's are its last sonars)
            ring.sonars = rig.sonars[len(rig.sonars) - len(ring.sonars):]
    else:
        rig = _with_bag_laser(rig, tree, first, plan, summary)
        _check_frames(rig, first, plan)
    return rig, ring, _extra_lasers(rig, tree, first, plan)


def _note_sources(routes: _Routes, tf_poses: tuple[str, list[tuple[int, PoseStamped]], str]
                  | None, rig: Rig, summary: ImportSummary) -> list[tuple[str, str, str, str]]:
    """The pose sources (channel, source, type, frame), each noted with its kind, the /tf
    chain's first; a note when the bag's own /tf is kept."""
    sources = [(channel, topic, short_type(routes.by_name[topic].msgtype),
                routes.frames.get(topic, "no frame (no message)"))
               for topic, channel in routes.plan.items() if routes.kinds[topic] == POSE]
    if tf_poses is not None:
        sources.insert(0, (contract.POSE, tf_poses[2], "/tf", tf_poses[0]))
    for channel, source, msgtype, frame in sources:
        summary.notes.append(f"{channel}: {source} ({msgtype} in {frame}: "
                             f"{pose_kind(frame)})")
    if routes.kept_tf:
        summary.notes.append(f"/tf: the bag's own ({', '.join(routes.kept_tf)}), kept as it "
                             f"is; {rig.odometry.topic} drives no /tf")
    return sources


def _chain_in_window(tf_poses: tuple[str, list[tuple[int, PoseStamped]], str] | None,
                     window: TimeWindow, summary: ImportSummary) -> list[tuple[int, PoseStamped]]:
    """The /tf chain's poses logged inside ``window``; those outside are counted as skipped."""
    if tf_poses is None:
        return []
    inside = [(t, pose) for t, pose in tf_poses[1] if window.contains(t)]
    if len(inside) < len(tf_poses[1]):
        summary.skipped[CHAIN_OUTSIDE_WINDOW] += len(tf_poses[1]) - len(inside)
    return inside


def _opening(source: _Source, selection: ImportSelection) -> int:
    """The log time of the recording's start: its first message (a read one or a /tf chain
    pose), or --start when it cuts into the bag; a window that keeps nothing is refused."""
    first_read = next(source.bag.decoded(source.routes.read_topics, 1, selection.window), None)
    starts = [first_read[2]] if first_read else []
    if source.chain_poses:
        starts.append(source.chain_poses[0][0])
    if not starts:
        raise selection.nothing_kept(str(source.bag.path))
    return selection.opening(min(starts))


def _write_recording(out_path: Path, force: bool, session: dict[str, str], source: _Source,
                     selection: ImportSelection, summary: ImportSummary) -> None:
    """The recording: /tf_static and the notes at its start, the readings, then the import's
    counts as its metadata."""
    start = _opening(source, selection)
    with imported_recording(out_path, force, session, source.rig,
                            static_transforms(source.rig, start, source.extra_lasers), start,
                            selection, summary) as writer:
        _write_readings(writer, source, selection.window, summary)


def _write_readings(writer: ImportedRecording, source: _Source, window: TimeWindow,
                    summary: ImportSummary) -> None:
    """The read topics' messages inside ``window`` in log-time order, the /tf chain's poses
    merged in; the messages outside it are counted as skipped."""
    kept_tf = bool(source.routes.kept_tf)
    read_topics = source.routes.read_topics
    inside: Counter[str] = Counter()  # messages read inside the window, by topic
    pending = iter(source.chain_poses)
    chain_pose = next(pending, None)
    for topic, ros, log_time in source.bag.decoded(read_topics, window=window):
        inside[topic] += 1
        while chain_pose is not None and chain_pose[0] <= log_time:  # in log-time order
            _write_pose(writer, source.rig, chain_pose[1], chain_pose[0], kept_tf)
            chain_pose = next(pending, None)
        _write_reading(writer, source, topic, ros, log_time, summary)
    for log_time, pose in ([chain_pose] if chain_pose else []) + list(pending):
        _write_pose(writer, source.rig, pose, log_time, kept_tf)
    outside = sum(t.messages - inside[t.topic] for t in read_topics)
    if outside:
        summary.skipped[OUTSIDE_WINDOW] += outside


def _write_reading(writer: ImportedRecording, source: _Source, topic: str, ros: Any,
                   log_time: int, summary: ImportSummary) -> None:
    """One decoded message of a read topic, written as its kind asks."""
    kind, channel = source.routes.kinds[topic], source.routes.plan[topic]
    if kind == TF:  # the bag's /tf: read into the rig's tree already
        writer.write(contract.TF, bag_transforms(ros), log_time)
        return
    summary.read[f"{topic} ({kind})"] += 1
    if kind in (RING, ARRAY):
        assert source.ring is not None
        _write_ring(writer, source.ring, ros, log_time, summary)
        return
    assert kind is not None  # a mapped topic has a kind
    message = convert(kind, ros, log_time)
    if isinstance(message, PoseStamped):
        _write_pose(writer, source.rig, message, log_time, bool(source.routes.kept_tf), channel)
        return
    writer.write(channel, message, log_time)


def _tf_poses(chain: TfPoses | None, tree: TransformTree, asked: str | None,
              summary: ImportSummary) -> tuple[str, list[tuple[int, PoseStamped]], str] | None:
    """The /tf chain's poses for ``/pose`` (its frame, the poses, the chain as text), None when
    they are not wanted or, unasked, no chain connects (noted)."""
    if chain is None:
        return None
    found = chain.poses(tree, asked)
    if found is None:
        summary.notes.append(f"no pose topic, and the bag's /tf connects none of "
                             f"{', '.join(chain.fixed_frames)} to {chain.base_frame}: no /pose")
        return None
    summary.read[f"{found[2]} (the /tf chain's poses)"] += len(found[1])
    return found


def _write_pose(writer: ImportedRecording, rig: Rig, pose: PoseStamped, log_time: int,
                kept_tf: bool, channel: str = contract.POSE) -> None:
    """One pose on ``channel``; on the rig's pose channel followed by its /tf (pose frame ->
    base frame) unless the bag's own /tf is kept."""
    writer.write(channel, pose, log_time)
    if channel == rig.odometry.topic and not kept_tf:
        writer.write(contract.TF, pose_transform(pose, rig.base_frame), log_time,
                     publish_time_ns=pose.stamp_ns)


def _bag_tf(plan: dict[str, str], kinds: dict[str, str | None],
            mapping: dict[str, str]) -> list[str]:
    """The bag's transform topics that are its ``/tf``: a topic named ``/tf`` that ``--map``
    sends nowhere else, and any topic ``--map``-ped to ``/tf``."""
    return [topic for topic, channel in plan.items() if kinds[topic] == TF
            and (channel == contract.TF or (topic == contract.TF and topic not in mapping))]


def bag_transforms(ros: Any) -> TFMessage:
    """A decoded ROS ``TFMessage`` (ROS 1 or 2) as dflog's: every transform, in 3D as it is,
    frame ids without the leading slash ROS 1 allowed (tf2 refuses it)."""
    return TFMessage([
        TransformStamped(_stamp_ns(tf.header), tf.header.frame_id.lstrip("/"),
                         tf.child_frame_id.lstrip("/"), tf.transform.translation.x,
                         tf.transform.translation.y, tf.transform.translation.z,
                         tf.transform.rotation.x, tf.transform.rotation.y,
                         tf.transform.rotation.z, tf.transform.rotation.w)
        for tf in ros.transforms])


def _ring(bag: Bag, by_name: dict[str, BagTopic], plan: dict[str, str], tree: TransformTree,
          base_frame: str, rig: Rig | None, summary: ImportSummary) -> Ring | None:
    """The ring of the PointCloud topic mapped to ``/sonar``: from the rig, or fitted."""
    topic = next((t for t, channel in plan.items() if channel == RING_CHANNEL), None)
    if topic is None:
        return None
    first = next(bag.decoded([by_name[topic]], limit=1), None)
    if first is None:
        return None
    if not hasattr(first[1], "points") and not hasattr(first[1], "data"):  # a SonarArray
        ring = Ring(topic, Mount(0.0, 0.0, 0.0), array=True)
        ring.sonars = array_sonars(topic, len(first[1].ranges), _rig_ring(
            rig, bag, by_name, plan) if rig else (), rig.name if rig else None)
        summary.notes.append(f"{topic}: range i of each {SONAR_ARRAY_TYPE} is the rig's sonar "
                             f"i ({', '.join(s.name for s in ring.sonars)})")
        return ring
    cloud_frame = first[1].header.frame_id
    ring = Ring(topic, mount_of(tree, base_frame, cloud_frame, topic, summary))
    size = cloud_size(first[1])
    raws = [cloud_points(ros) for _, ros, _ in bag.decoded([by_name[topic]])
            if cloud_size(ros) == size]
    _note_disabled(topic, np.stack(raws), summary)
    if rig is not None:
        ring.sonars = _rig_ring(rig, bag, by_name, plan)
        if len(ring.sonars) != size:
            raise DflogError(f"--rig: {topic} holds {size} points a message, rig {rig.name!r} "
                             f"has {len(ring.sonars)} sonars besides the Range topics' ones")
        summary.notes.append(f"{topic}: a ring of {size} sonars, point i is the rig's sonar i "
                             f"({', '.join(s.name for s in ring.sonars)}); a reading is the "
                             f"distance from its mount")
        return ring
    points = np.stack([_in_base(raw, ring.frame_mount) for raw in raws])
    points[at_origin(np.stack(raws))] = np.nan  # a disabled sonar's point is no echo
    fitting = fitting_rings(points)
    if fitting:
        name, ring.sonars = fitting[0]
        summary.notes.append(
            f"{topic}: a ring of {size} sonars that fits the built-in rig {name} (ARIA's "
            f"geometry; also: {', '.join(n for n, _ in fitting[1:]) or 'none'}): every point "
            f"lies on its sonar's ray; its mounts, beta and ranges are used")
        return ring
    mounts, notes = fit_ring(points, topic)
    summary.notes += notes
    sonars = []
    taken = set(plan.values())
    for index, mount in enumerate(mounts, start=1):
        name = f"s{index}"
        if contract.sonar_topic(name) in taken:
            raise DflogError(f"{topic}: the ring's sonar {name} would take "
                             f"{contract.sonar_topic(name)}, which another topic has; map that "
                             f"topic elsewhere with --map")
        reach = np.hypot(points[:, index - 1, 0] - mount.x, points[:, index - 1, 1] - mount.y)
        sonars.append(SonarSpec(name, contract.sonar_topic(name), f"sonar_{name}", mount, 0.0,
                                _ring_maximum(reach[np.isfinite(reach)], name, summary),
                                beta=math.radians(RING_BETA_DEG)))
    ring.sonars = tuple(sonars)
    summary.notes.append(
        f"{topic}: a ring of {size} sonars s1..s{size} placed by their points (yaw along each "
        f"sonar's ray, mount at the ray's point nearest {base_frame}; give true mounts with "
        f"--rig); beta {RING_BETA_DEG:g} deg; a sonar's largest reading, when it repeats, is "
        f"its maximum range and a no-echo")
    return ring


def _note_disabled(topic: str, raws: np.ndarray, summary: ImportSummary) -> None:
    """Note once which sonars of the ring (``raws``: messages, sonars, 2) report the origin."""
    off = at_origin(raws).sum(axis=0)
    if off.any():
        named = ", ".join(f"{i + 1}" for i in np.flatnonzero(off))
        summary.notes.append(f"{topic}: points at (0, 0, 0), as RosAria publishes a disabled "
                             f"sonar, are no readings and skipped ({int(off.sum())} points, "
                             f"of sonars {named})")


def _with_bag_laser(rig: Rig, tree: TransformTree, first: dict[str, list[Any]],
                    plan: dict[str, str], summary: ImportSummary) -> Rig:
    """A given rig without a laser (a built-in one) takes the bag's ``/scan`` laser as the bag
    describes it: its mount from the transforms, its steps from its first scan."""
    topic = next((t for t, c in plan.items() if c == contract.SCAN and first.get(t)), None)
    if rig.laser is not None or topic is None:
        return rig
    ros = first[topic][0]
    laser = _laser_spec(ros, first[topic], ros.header.frame_id,
                        mount_of(tree, rig.base_frame, ros.header.frame_id, topic, summary))
    summary.notes.append(f"rig {rig.name!r} has no laser: {topic}'s (frame "
                         f"{ros.header.frame_id}) is taken from the bag, mounted by its /tf")
    return parse_rig(replace(rig, laser=laser).to_toml(), source=f"rig {rig.name!r} with the "
                                                                 f"bag's laser")


def _rig_ring(rig: Rig, bag: Bag, by_name: dict[str, BagTopic],
              plan: dict[str, str]) -> tuple[SonarSpec, ...]:
    """The rig's sonars that no Range topic reads (by frame), in the rig's order."""
    frames = set()
    for topic, channel in plan.items():
        if channel_kind(channel) == SONAR:
            frames |= {ros.header.frame_id for _, ros, _ in bag.decoded([by_name[topic]], 1)}
    return tuple(s for s in rig.sonars if s.frame_id not in frames)


def _ring_maximum(reach: np.ndarray, name: str, summary: ImportSummary) -> float:
    """A fitted sonar's maximum range: its largest reading when that repeats (a no-echo is one
    fixed value); otherwise the largest reading is an echo and the maximum lies just beyond."""
    top = float(reach.max())
    if int(np.sum(reach >= top - NO_ECHO_TOLERANCE_M)) >= NO_ECHO_MIN_REPEATS:
        return top
    summary.notes.append(f"sonar {name}: its largest reading ({top:.3f} m) comes once: no "
                         f"no-echo; maximum range {top + 2 * NO_ECHO_TOLERANCE_M:.3f} m")
    return top + 2 * NO_ECHO_TOLERANCE_M


def _write_ring(writer: ImportedRecording, ring: Ring, ros: Any, log_time: int,
                summary: ImportSummary) -> None:
    """One Range reading per sonar from one PointCloud (or SonarArray) of the ring; a disabled
    sonar's point (at the origin) is skipped, counted."""
    size = len(ros.ranges) if ring.array else cloud_size(ros)
    if size != len(ring.sonars):
        summary.skip(f"{ring.topic} messages with other than {len(ring.sonars)} "
                     f"{'ranges' if ring.array else 'points'}",
                     f"{ring.topic} at log time {log_time}: {size}")
        return
    stamp = _stamp_ns(ros.header)
    if ring.array:
        ranges, disabled = array_ranges(ros.ranges), np.zeros(size, bool)
    else:
        raw = cloud_points(ros)
        ranges, disabled = ring_ranges(_in_base(raw, ring.frame_mount), ring.sonars), \
            at_origin(raw)
    for spec, reading, off in zip(ring.sonars, ranges.tolist(), disabled, strict=True):
        if off:
            summary.skipped[f"{ring.topic} points at (0, 0, 0) (disabled sonars)"] += 1
            continue
        writer.write(spec.topic, Range(stamp, spec.frame_id, ULTRASOUND, spec.field_of_view,
                                       spec.min_range, spec.max_range, reading), log_time)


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
    described = {s.frame_id for s in rig.sensors}
    extra = []
    for topic, channel in plan.items():
        if channel_kind(channel) == SCAN and first.get(topic):
            frame = first[topic][0].header.frame_id
            mount = tree.mount(rig.base_frame, frame)
            if frame not in described and mount is not None:
                extra.append((frame, mount))
                described.add(frame)
    return tuple(extra)
