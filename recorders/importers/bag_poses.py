"""Where a bag's robot poses come from: a pose topic of any common type, or the ``/tf`` chain.

Pose topics: ``nav_msgs/Odometry``, ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``
(AMCL's, nav2's) and ``Pose2D``. A ``Pose2D`` has no header: its stamp is the message's log time
in the bag (when the recorder received it, the best time the bag holds) and its frame ``odom``
(what publishes one is, as a rule, a base driver's odometry).

**Raw or corrected**, by the frame the poses are given in (REP 105): ``map``, ``world`` and
``earth`` are world-fixed frames, where a localiser or SLAM puts its corrected poses (AMCL's
``/amcl_pose``, a map-frame ``/tf``); any other frame (``odom``) holds raw odometry, which drifts.

**Which one is** ``/pose`` (``assign_pose_channels``): of the pose topics ``--map`` and the
dflog channel names leave, the first corrected one in topic order, else the first raw one; each
other one is kept as ``/pose/<last part of its name>`` (``/odom`` -> ``/pose/odom``), so the
build's ``pose_topic`` can choose it.

**The /tf chain** (``TfPoses``): when the bag has no pose topic, or ``--pose-from-tf FRAME``
asks for it, ``/pose`` is the base frame's pose in FRAME through the bag's transforms (``map ->
odom -> base_link`` or ``odom -> base_link``; without ``--pose-from-tf``, ``map`` when its chain
connects, else ``odom``). A pose is made at each transform of the chain's moving link nearest
the base (``odom -> base_link``), stamped with that transform's stamp, from the latest transform
of every other link (AMCL's ``map -> odom`` comes seldom and is not interpolated); a stamp that
does not advance gives no pose.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from dflog.errors import DflogError
from dflog.recording import contract
from dflog.recording.messages import PoseStamped
from dflog.world.rig import Mount

POSE_TYPES = ("nav_msgs/Odometry", "geometry_msgs/PoseStamped",
              "geometry_msgs/PoseWithCovarianceStamped", "geometry_msgs/Pose2D")
CORRECTED_FRAMES = ("map", "world", "earth")  # REP 105's world-fixed frames
POSE2D_FRAME = "odom"
TF_FIXED_FRAMES = ("map", "odom")  # tried in this order when --pose-from-tf names none
STATIC_TF_TOPIC = "/tf_static"


def is_corrected(frame: str) -> bool:
    """Poses in ``frame`` are corrected (a world-fixed frame), not raw odometry."""
    return frame.lstrip("/") in CORRECTED_FRAMES


def pose_kind(frame: str) -> str:
    """``corrected`` or ``raw odometry``, as the import summary and ``dflog info`` say it."""
    return "corrected" if is_corrected(frame) else "raw odometry"


def pose_frame(ros: Any) -> str:
    """The frame of a decoded pose message (a Pose2D, having no header, is in ``odom``)."""
    return ros.header.frame_id.lstrip("/") if hasattr(ros, "header") else POSE2D_FRAME


def pose_message(ros: Any, log_time_ns: int) -> PoseStamped:
    """A decoded Odometry, PoseStamped, PoseWithCovarianceStamped or Pose2D as dflog's pose;
    a Pose2D is stamped with its log time."""
    if not hasattr(ros, "header"):  # geometry_msgs/Pose2D: x, y, theta
        return PoseStamped.planar(log_time_ns, POSE2D_FRAME, ros.x, ros.y, ros.theta)
    pose = ros.pose.pose if hasattr(ros.pose, "pose") else ros.pose  # the covariance nests it
    p, q = pose.position, pose.orientation
    stamp = int(ros.header.stamp.sec) * 1_000_000_000 + int(ros.header.stamp.nanosec)
    return PoseStamped(stamp, ros.header.frame_id.lstrip("/"), p.x, p.y, p.z, q.x, q.y, q.z,
                       q.w)


def assign_pose_channels(pending: list[str], frames: dict[str, str],
                         taken: set[str]) -> dict[str, str]:
    """{topic: channel} for the pose topics ``pending`` (in topic order): the first corrected
    one takes ``/pose`` (the first raw one when none is corrected), each other
    ``/pose/<name>``; channels in ``taken`` are left alone, and ``taken`` grows."""
    order = sorted(pending, key=lambda topic: not is_corrected(frames.get(topic, "")))
    plan = {}
    for topic in order:
        parts = topic.strip("/").split("/")
        for channel in (contract.POSE, f"{contract.POSE}/{parts[-1]}",
                        f"{contract.POSE}/{'_'.join(parts)}"):
            if channel not in taken:
                plan[topic] = channel
                taken.add(channel)
                break
    return plan


def describe_sources(sources: Iterable[tuple[str, str, str, str]]) -> str:
    """The session's ``poses``: ``channel = source (type in frame: kind)`` for each pose
    channel, ``; ``-separated (``source`` a bag topic or a /tf chain)."""
    return "; ".join(f"{channel} = {source} ({msgtype} in {frame}: {pose_kind(frame)})"
                     for channel, source, msgtype, frame in sources) or "none"


@dataclass
class _Candidate:
    child: str  # the frame whose transform made it
    log_time_ns: int
    pose: PoseStamped


@dataclass
class TfPoses:
    """The base frame's poses in each fixed frame of ``TF_FIXED_FRAMES`` (or the one asked
    for), gathered while the bag's transforms are read in log-time order (``add``)."""

    base_frame: str
    fixed_frames: tuple[str, ...] = TF_FIXED_FRAMES
    candidates: dict[str, list[_Candidate]] = field(default_factory=dict)

    def add(self, topic: str, ros: Any, log_time_ns: int, tree: Any) -> None:
        """Note the poses the transforms of one message give; ``tree`` (a ``TransformTree``)
        already holds them."""
        if topic == STATIC_TF_TOPIC:
            return  # a static transform moves nothing
        chain = set(_chain(tree, self.base_frame))
        for tf in ros.transforms:
            child = tf.child_frame_id.lstrip("/")
            if child not in chain:
                continue
            stamp = int(tf.header.stamp.sec) * 1_000_000_000 + int(tf.header.stamp.nanosec)
            for fixed in self.fixed_frames:
                mount = tree.mount(fixed, self.base_frame)
                if mount is not None and child != fixed:
                    self.candidates.setdefault(fixed, []).append(
                        _Candidate(child, log_time_ns, _pose(stamp, fixed, mount)))

    def poses(self, tree: Any, asked: str | None) -> tuple[str, list[tuple[int, PoseStamped]],
                                                          str] | None:
        """(fixed frame, [(log time, pose)], the chain as text) for the frame ``asked`` (or the
        first of ``TF_FIXED_FRAMES`` whose chain connects); None when none connects and none was
        asked; DflogError naming the frames when the asked one never connects."""
        for fixed in (asked,) if asked else self.fixed_frames:
            found = self.candidates.get(fixed)
            if not found:
                continue
            links = _chain(tree, self.base_frame, fixed)
            moving = {c.child for c in found}
            trigger = next((frame for frame in links if frame in moving), None)
            if trigger is None:
                continue
            kept: list[tuple[int, PoseStamped]] = []
            for candidate in found:
                if candidate.child == trigger and (
                        not kept or candidate.pose.stamp_ns > kept[-1][1].stamp_ns):
                    kept.append((candidate.log_time_ns, candidate.pose))
            return fixed, kept, " -> ".join([fixed, *reversed(links)])
        if asked:
            known = ", ".join(f"{parent} -> {child}" for child, (parent, _)
                              in sorted(tree.parent_of.items())) or "none"
            raise DflogError(f"--pose-from-tf {asked}: the bag's /tf never connects {asked} to "
                             f"{self.base_frame} (its transforms: {known})")
        return None


def _chain(tree: Any, base_frame: str, top: str | None = None) -> list[str]:
    """The frames from ``base_frame`` up its parents (base first), to ``top`` (left out)."""
    frames, frame = [base_frame], base_frame
    while frame in tree.parent_of and frame != top:
        frame = tree.parent_of[frame][0]
        if frame in frames:
            break  # a loop
        frames.append(frame)
    return [f for f in frames if f != top]


def _pose(stamp_ns: int, frame: str, mount: Mount) -> PoseStamped:
    return PoseStamped.planar(stamp_ns, frame, mount.x, mount.y, mount.yaw)
