"""The rig's mounts as ``/tf_static`` (tf2_msgs/TFMessage): base frame -> each sensor frame;
and the robot's pose as ``/tf``: the pose's frame -> the base frame, one message per pose."""

from __future__ import annotations

from dflog.recording.messages import (
    PoseStamped,
    TFMessage,
    TransformStamped,
    yaw_to_quaternion,
)
from dflog.world.rig import Mount, Rig


def static_transforms(rig: Rig, stamp_ns: int,
                      extra: tuple[tuple[str, Mount], ...] = ()) -> TFMessage:
    """The rig's mounts at ``stamp_ns``, plus ``extra`` (frame, mount) pairs of sensors the rig
    cannot describe (a second laser)."""
    mounts = [(s.frame_id, s.mount) for s in rig.sensors]
    transforms = []
    for frame_id, mount in (*mounts, *extra):
        qx, qy, qz, qw = yaw_to_quaternion(mount.yaw)
        transforms.append(TransformStamped(stamp_ns, rig.base_frame, frame_id, mount.x,
                                           mount.y, 0.0, qx, qy, qz, qw))
    return TFMessage(transforms)


def pose_transform(pose: PoseStamped, base_frame: str) -> TFMessage:
    """``pose`` as the ``/tf`` message that places ``base_frame`` in the pose's own frame at
    the pose's stamp: the same numbers, position as translation and orientation as rotation,
    so a player's tf tree holds exactly the pose the analysis maps with."""
    return TFMessage([TransformStamped(pose.stamp_ns, pose.frame_id, base_frame, pose.x, pose.y,
                                       pose.z, pose.qx, pose.qy, pose.qz, pose.qw)])
