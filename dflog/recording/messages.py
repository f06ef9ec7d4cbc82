"""The messages a recording holds, as plain Python/numpy values.

Each class mirrors one ROS 2 message type (the ``TYPE`` attribute) field for field, flattened
where ROS nests small structs (a header becomes ``stamp_ns`` + ``frame_id``; a pose becomes
position and quaternion fields). Times are integer nanoseconds since the Unix epoch; the codec
splits them into ROS ``builtin_interfaces/Time`` (sec, nanosec).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ULTRASOUND = 0  # sensor_msgs/Range radiation_type
INFRARED = 1

# rcl_interfaces/msg/Log levels
DEBUG, INFO, WARN, ERROR, FATAL = 10, 20, 30, 40, 50


@dataclass
class _Header:
    """std_msgs/Header, flattened: the measurement time and the frame it is expressed in."""

    stamp_ns: int
    frame_id: str


@dataclass
class Range(_Header):
    """sensor_msgs/msg/Range: one sonar reading (metres; field_of_view is the full cone, 2 beta)."""

    TYPE = "sensor_msgs/msg/Range"
    radiation_type: int
    field_of_view: float
    min_range: float
    max_range: float
    range: float


@dataclass
class LaserScan(_Header):
    """sensor_msgs/msg/LaserScan: one scan; invalid steps are NaN or +inf (REP 117)."""

    TYPE = "sensor_msgs/msg/LaserScan"
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float
    ranges: np.ndarray  # float32, one per step
    intensities: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))


@dataclass
class _Pose:
    """geometry_msgs/Pose (position, orientation) or geometry_msgs/Transform (translation,
    rotation), flattened; every field defaults as in ROS, to the identity."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    qx: float = 0.0
    qy: float = 0.0
    qz: float = 0.0
    qw: float = 1.0


# A dataclass takes its bases' fields last base first: the header, then the pose.
@dataclass
class PoseStamped(_Pose, _Header):
    """geometry_msgs/msg/PoseStamped: the robot pose in the map frame."""

    TYPE = "geometry_msgs/msg/PoseStamped"

    @classmethod
    def planar(cls, stamp_ns: int, frame_id: str, x: float, y: float,
               yaw: float) -> PoseStamped:
        """A pose in the plane: (``x``, ``y``) metres, heading ``yaw`` radians about z."""
        return cls(stamp_ns, frame_id, float(x), float(y), 0.0, *yaw_to_quaternion(float(yaw)))


@dataclass
class _TransformHeader(_Header):
    """The header of a transform, and the frame it carries into."""

    child_frame_id: str


@dataclass
class TransformStamped(_Pose, _TransformHeader):
    """geometry_msgs/msg/TransformStamped: parent ``frame_id`` -> ``child_frame_id``."""

    TYPE = "geometry_msgs/msg/TransformStamped"


@dataclass
class TFMessage:
    """tf2_msgs/msg/TFMessage: the rig's static transforms (``/tf_static``) or the robot's pose
    (``/tf``)."""

    TYPE = "tf2_msgs/msg/TFMessage"
    transforms: list[TransformStamped]


@dataclass
class OccupancyGrid(_Header):
    """nav_msgs/msg/OccupancyGrid: row-major, row 0 at the origin; -1 unknown, 0..100 percent."""

    TYPE = "nav_msgs/msg/OccupancyGrid"
    map_load_time_ns: int
    resolution: float
    width: int
    height: int
    origin_x: float
    origin_y: float
    origin_z: float
    origin_qx: float
    origin_qy: float
    origin_qz: float
    origin_qw: float
    data: np.ndarray  # int8, height * width


@dataclass
class Log:
    """rcl_interfaces/msg/Log: an event the recorder saw (checksum error, resync, station...)."""

    TYPE = "rcl_interfaces/msg/Log"
    stamp_ns: int
    level: int
    name: str
    msg: str
    file: str = ""
    function: str = ""
    line: int = 0


Message = Range | LaserScan | PoseStamped | TFMessage | OccupancyGrid | Log


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a rotation by ``yaw`` radians about z."""
    return 0.0, 0.0, float(np.sin(yaw / 2.0)), float(np.cos(yaw / 2.0))


def quaternion_to_yaw(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (radians, about z) of a quaternion; exact for planar rotations."""
    return float(quaternions_to_yaws(qx, qy, qz, qw))


def quaternions_to_yaws(qx: np.ndarray, qy: np.ndarray, qz: np.ndarray,
                        qw: np.ndarray) -> np.ndarray:
    """``quaternion_to_yaw`` of arrays of quaternions, element by element."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
