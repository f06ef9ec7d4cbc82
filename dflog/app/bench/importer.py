"""Import benchmark: ``import_rosbag`` on bags written by ``rosbags`` (683-beam LaserScans and a
pose each), ROS 2 MCAP and ROS 1.

Baseline: decoding the same MCAP bag's scans with ``mcap_ros2`` alone (what the ROS 2 importer
used before ``rosbags``), without writing anything, timed side by side in the same run. Each
figure is the best of a few repetitions.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from dflog.app.bench.format import _best_seconds, _decode_with_mcap_ros2, room_scans
from dflog.recording.messages import LaserScan
from recorders.importers.rosbag import import_rosbag


def _write_bag(scans: list[LaserScan], typestore: Any, ros1: bool, connect: Any,
               write: Any) -> None:
    types = typestore.types
    scan_topic = connect("/scan", "sensor_msgs/msg/LaserScan")
    pose_topic = connect("/pose", "geometry_msgs/msg/PoseStamped")
    for k, scan in enumerate(scans):
        stamp = types["builtin_interfaces/msg/Time"](sec=scan.stamp_ns // 10**9,
                                                     nanosec=scan.stamp_ns % 10**9)

        def header(frame: str, stamp: Any = stamp) -> Any:
            return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame,
                                                **({"seq": 0} if ros1 else {}))

        write(scan_topic, scan.stamp_ns, types["sensor_msgs/msg/LaserScan"](
            header=header(scan.frame_id), angle_min=scan.angle_min, angle_max=scan.angle_max,
            angle_increment=scan.angle_increment, time_increment=scan.time_increment,
            scan_time=scan.scan_time, range_min=scan.range_min, range_max=scan.range_max,
            ranges=scan.ranges, intensities=scan.intensities))
        write(pose_topic, scan.stamp_ns, types["geometry_msgs/msg/PoseStamped"](
            header=header("map"), pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=0.001 * k, y=0.0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                  w=1.0))))


def _bags(folder: Path, scans: list[LaserScan]) -> tuple[Path, Path]:
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(folder / "ros2", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        _write_bag(scans, ros2, False,
                   lambda topic, kind: writer.add_connection(topic, kind, typestore=ros2),
                   lambda c, t, m: writer.write(c, t, ros2.serialize_cdr(m, c.msgtype)))
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(folder / "ros1.bag") as writer:
        _write_bag(scans, ros1, True,
                   lambda topic, kind: writer.add_connection(topic, kind, typestore=ros1),
                   lambda c, t, m: writer.write(c, t, ros1.serialize_ros1(m, c.msgtype)))
    return folder / "ros2", folder / "ros1.bag"


def run(quick: bool) -> dict[str, float]:
    count, repeats = (1_000, 2) if quick else (4_000, 3)
    scans = room_scans(count)
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        ros2, ros1 = _bags(folder, scans)
        mcap_file = next(ros2.glob("*.mcap"))
        if _decode_with_mcap_ros2(mcap_file) != count:
            raise RuntimeError("mcap_ros2 reads another number of scans than were written")

        def imported(bag: Path) -> None:
            summary = import_rosbag(bag, folder / "out.mcap", force=True)
            if summary.written["/scan"] != count:
                raise RuntimeError(f"{bag}: {summary.written['/scan']} scans imported")

        seconds = _best_seconds({"mcap": lambda: imported(ros2), "ros1": lambda: imported(ros1),
                                 "mcap_ros2": lambda: _decode_with_mcap_ros2(mcap_file)},
                                repeats)
    return {
        "import_rosbag_scans_per_s_mcap": count / seconds["mcap"],
        "import_rosbag_scans_per_s_ros1": count / seconds["ros1"],
        "import_decode_scans_per_s_mcap_ros2": count / seconds["mcap_ros2"],
        "import_rosbag_ratio_vs_mcap_ros2_decode": seconds["mcap_ros2"] / seconds["mcap"],
    }
