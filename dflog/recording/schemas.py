"""ROS 2 (Humble) message definitions registered in every recording.

``SCHEMAS`` maps a type name (``"sensor_msgs/msg/Range"``) to its full ``ros2msg`` text: the
type's own fields followed by one ``====...====`` / ``MSG: pkg/Type`` section per dependency,
the concatenated form rosbag2 writes and ``mcap_ros2`` parses. Comments are trimmed to units.
"""

from __future__ import annotations

_SEPARATOR = "=" * 80

# short name -> (definition, direct dependencies)
_DEFINITIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "builtin_interfaces/Time": (
        "int32 sec\nuint32 nanosec\n",
        (),
    ),
    "std_msgs/Header": (
        "builtin_interfaces/Time stamp\nstring frame_id\n",
        ("builtin_interfaces/Time",),
    ),
    "geometry_msgs/Point": (
        "float64 x\nfloat64 y\nfloat64 z\n",
        (),
    ),
    "geometry_msgs/Vector3": (
        "float64 x\nfloat64 y\nfloat64 z\n",
        (),
    ),
    "geometry_msgs/Quaternion": (
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
        (),
    ),
    "geometry_msgs/Pose": (
        "Point position\nQuaternion orientation\n",
        ("geometry_msgs/Point", "geometry_msgs/Quaternion"),
    ),
    "geometry_msgs/Transform": (
        "Vector3 translation\nQuaternion rotation\n",
        ("geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    ),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        ("std_msgs/Header", "geometry_msgs/Transform"),
    ),
    "geometry_msgs/PoseStamped": (
        "std_msgs/Header header\nPose pose\n",
        ("std_msgs/Header", "geometry_msgs/Pose"),
    ),
    "sensor_msgs/Range": (
        "std_msgs/Header header\n"
        "uint8 ULTRASOUND=0\n"
        "uint8 INFRARED=1\n"
        "uint8 radiation_type\n"
        "float32 field_of_view  # full cone angle [rad]\n"
        "float32 min_range  # [m]\n"
        "float32 max_range  # [m]\n"
        "float32 range  # [m]\n",
        ("std_msgs/Header",),
    ),
    "sensor_msgs/LaserScan": (
        "std_msgs/Header header\n"
        "float32 angle_min  # [rad]\n"
        "float32 angle_max  # [rad]\n"
        "float32 angle_increment  # [rad]\n"
        "float32 time_increment  # [s]\n"
        "float32 scan_time  # [s]\n"
        "float32 range_min  # [m]\n"
        "float32 range_max  # [m]\n"
        "float32[] ranges  # [m]\n"
        "float32[] intensities\n",
        ("std_msgs/Header",),
    ),
    "tf2_msgs/TFMessage": (
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped",),
    ),
    "nav_msgs/MapMetaData": (
        "builtin_interfaces/Time map_load_time\n"
        "float32 resolution  # [m/cell]\n"
        "uint32 width  # [cells]\n"
        "uint32 height  # [cells]\n"
        "geometry_msgs/Pose origin\n",
        ("builtin_interfaces/Time", "geometry_msgs/Pose"),
    ),
    "nav_msgs/OccupancyGrid": (
        "std_msgs/Header header\n"
        "MapMetaData info\n"
        "int8[] data  # row-major, -1 unknown, 0..100 occupancy percent\n",
        ("std_msgs/Header", "nav_msgs/MapMetaData"),
    ),
    "rcl_interfaces/Log": (
        "byte DEBUG=10\n"
        "byte INFO=20\n"
        "byte WARN=30\n"
        "byte ERROR=40\n"
        "byte FATAL=50\n"
        "builtin_interfaces/Time stamp\n"
        "uint8 level\n"
        "string name\n"
        "string msg\n"
        "string file\n"
        "string function\n"
        "uint32 line\n",
        ("builtin_interfaces/Time",),
    ),
}


def _dependencies(short_name: str) -> list[str]:
    """All dependencies of a type, depth first, each once."""
    ordered: list[str] = []

    def visit(name: str) -> None:
        for dependency in _DEFINITIONS[name][1]:
            if dependency not in ordered:
                ordered.append(dependency)
                visit(dependency)

    visit(short_name)
    return ordered


def _full_text(short_name: str) -> str:
    sections = [_DEFINITIONS[short_name][0]]
    sections += [f"{_SEPARATOR}\nMSG: {name}\n{_DEFINITIONS[name][0]}"
                 for name in _dependencies(short_name)]
    return "".join(sections)


def _long_name(short_name: str) -> str:
    package, name = short_name.split("/")
    return f"{package}/msg/{name}"


_TOP_LEVEL = ("sensor_msgs/Range", "sensor_msgs/LaserScan", "geometry_msgs/PoseStamped",
              "tf2_msgs/TFMessage", "nav_msgs/OccupancyGrid", "rcl_interfaces/Log")

SCHEMAS: dict[str, str] = {_long_name(name): _full_text(name) for name in _TOP_LEVEL}


def short_type(name: str) -> str:
    """A type name without its ``msg`` level: rosbag2 writes ``pkg/msg/Type``, ROS 1-era tools
    and some bridges ``pkg/Type``; both name the same type."""
    return name.replace("/msg/", "/")


def same_type(a: str, b: str) -> bool:
    """Whether two type names (``pkg/msg/Type`` or ``pkg/Type``) name the same type."""
    return short_type(a) == short_type(b)
