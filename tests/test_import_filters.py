"""--topics / --exclude and --start / --end on every importer: a CARMEN log, a text table and a
ROS 2 bag written here keep exactly the messages of the window and the channels asked for, the
part still carries its rig and builds, and each bad selection is one line, with nothing written.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.messages import yaw_to_quaternion
from dflog.recording.reader import Recording, open_recording

S = 10**9


def channels(rec: Recording) -> Counter[str]:
    """Messages per channel."""
    return Counter(topic for topic, _, _ in rec.messages(sorted(rec.channels)))


def log_times(rec: Recording, topic: str) -> list[int]:
    return [log_ns for _, log_ns, _ in rec.messages([topic])]


def imported(argv: list[str], capsys: pytest.CaptureFixture) -> tuple[str, Recording]:
    """``dflog import argv``: what it printed and the recording it wrote (``--out``)."""
    assert main(["import", *argv]) == 0
    out = Path(argv[argv.index("--out") + 1])
    return capsys.readouterr().out, open_recording(out)


def builds(rec: Recording, grid: str) -> int:
    """Known cells of ``grid`` in a build of ``rec`` over its poses plus 3 m."""
    from analysis import BuildConfig, build_maps

    poses = rec.poses()
    x, y = poses["x"].to_numpy(), poses["y"].to_numpy()
    config = BuildConfig(resolution=0.1, snapshot="end",
                         extent=(x.min() - 3, y.min() - 3, x.max() + 3, y.max() + 3))
    return int(build_maps(rec, config).grids[grid].known.sum())


def assert_refused(argv: list[str], error: str, capsys: pytest.CaptureFixture,
                   folder: Path) -> None:
    """``dflog import argv`` fails with DflogError's status and the one ``error`` line, and
    leaves nothing beside the input in ``folder``."""
    before = sorted(p.name for p in folder.iterdir())
    assert main(["import", *argv]) == DflogError.exit_code
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == f"dflog import: error: {error}\n"
    assert sorted(p.name for p in folder.iterdir()) == before


# ---------------------------------------------------------------------------------------------
# CARMEN: a raw log, one second a step from 10 s: ODOM at 10 + i, SONAR at + 0.25, FLASER at
# + 0.5 (its pose the odometry's there), TRUEPOS at + 0.75.


def carmen_log(folder: Path) -> Path:
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    for i in range(10):
        t, x = 10 + i, 0.1 * i
        lines += [f"ODOM {x:.2f} 0.0 0.0 0.1 0 0 {t}.0 host {t}.0",
                  f"SONAR 0.5 2 {1.0 + 0.1 * i:.2f} 3.0 0.1 0.05 0.3 0.1 -0.05 -0.3 "
                  f"{t}.25 host {t}.25",
                  f"FLASER 4 1.0 2.0 1.5 2.5 {x + 0.05:.3f} 0.0 0.0 {x + 0.05:.3f} 0.0 0.0 "
                  f"{t}.5 host {t}.5",
                  f"TRUEPOS {x:.2f} 0.0 0.0 {x:.2f} 0.0 0.0 {t}.75 host {t}.75"]
    path = folder / "walk.log"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_carmen_window_keeps_the_lines_inside_it(tmp_path: Path,
                                                capsys: pytest.CaptureFixture) -> None:
    log, out = carmen_log(tmp_path), tmp_path / "part.mcap"
    printed, rec = imported(["carmen", str(log), "--out", str(out), "--start", "2",
                             "--end", "5"], capsys)
    # [12 s, 15 s): ODOM 12, 13, 14; SONAR 12.25 ... 14.25; FLASER 12.5 ... 14.5
    assert log_times(rec, "/pose") == log_times(rec, "/tf") == [12 * S, 13 * S, 14 * S]
    assert log_times(rec, "/scan") == [int(12.5 * S), int(13.5 * S), int(14.5 * S)]
    assert log_times(rec, "/sonar/s1") == [int(12.25 * S), int(13.25 * S), int(14.25 * S)]
    assert rec.poses()["x"].to_list() == pytest.approx([0.2, 0.3, 0.4])
    assert [r for r in rec.sonar().filter(topic="/sonar/s1")["range_m"]] == pytest.approx(
        [1.2, 1.3, 1.4])
    assert log_times(rec, "/pose/truth") == [int(12.75 * S), int(13.75 * S), int(14.75 * S)]
    # the rig's mounts at the window's start, the rig the whole log's
    assert log_times(rec, "/tf_static") == [12 * S]
    assert {t.child_frame_id for t in rec.transforms()} == {"laser", "sonar_s1", "sonar_s2"}
    assert [s.name for s in rec.rig.sonars] == ["s1", "s2"]
    # 7 of the 10 steps (ODOM and /tf, 2 ranges, a scan, a truth pose: 6 messages) are out
    assert rec.metadata["dflog.import"]["skipped.messages outside --start/--end"] == str(7 * 6)
    assert "skipped: 42 messages outside --start/--end" in printed
    assert ("note: selection: /events, /pose, /pose/truth, /scan, /sonar/s1, /sonar/s2, /tf, "
            "/tf_static; log times 2.000..5.000 s from the input's start") in printed
    assert builds(rec, "laser") > 0 and builds(rec, "sonar") > 0


def test_carmen_absolute_times_and_topic_globs(tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    log, out = carmen_log(tmp_path), tmp_path / "sonar.mcap"
    _, rec = imported(["carmen", str(log), "--out", str(out), "--start", "@13.25",
                       "--topics", "/sonar/*", "/pose", "/tf*", "--exclude", "/sonar/s2"],
                      capsys)
    assert channels(rec) == {"/sonar/s1": 7, "/pose": 6, "/tf": 6, "/tf_static": 1}
    assert log_times(rec, "/sonar/s1")[0] == int(13.25 * S)  # start included
    assert log_times(rec, "/pose")[0] == 14 * S
    summary = rec.metadata["dflog.import"]
    for topic, count in (("/scan", 10), ("/pose/truth", 10), ("/sonar/s2", 10)):
        assert summary[f"skipped.messages on {topic} (dropped by --topics/--exclude)"] == \
            str(count)
    assert builds(rec, "sonar") > 0  # no laser kept, and the ring still maps


@pytest.mark.parametrize(("options", "error"), [
    (["--topics", "/scan", "/laser*"], "--topics '/laser*' matches no topic; it has /events, "
     "/pose, /pose/truth, /scan, /sonar/s1, /sonar/s2, /tf, /tf_static"),
    (["--start", "10"], "--start 10 (10.000 s) is after the last message; it spans 0..9.750 s "
     "(@10..@19.75, 1970-01-01T00:00:10.000Z..1970-01-01T00:00:19.750Z)"),
    (["--start", "3", "--end", "3"], "--start 3 is not before --end 3 (3.000 s >= 3.000 s); "
     "it spans 0..9.750 s (@10..@19.75, 1970-01-01T00:00:10.000Z..1970-01-01T00:00:19.750Z)"),
    (["--topics", "/scan", "--start", "2.6", "--end", "3.4"], "the import keeps no message: "
     "no message of /scan is logged in 2.600..3.400 s from the input's start (start included, "
     "end excluded)"),
])
def test_carmen_bad_selections_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture,
                                           options: list[str], error: str) -> None:
    log = carmen_log(tmp_path)
    assert_refused(["carmen", str(log), "--out", str(tmp_path / "out.mcap"), *options],
                   f"{log}: {error}", capsys, tmp_path)


# ---------------------------------------------------------------------------------------------
# A table: a row a second from 2024-03-05T14:00:00Z, two sonars 50 ms apart, poses in the row.

START = 1_709_647_200 * S
MAPPING = """
[time]
unit = "s"
base = "relative"
start = 2024-03-05T14:00:00Z

[sonar]
file = "log.txt"
time_column = 1
range_unit = "m"
max_range = 5.0
beta_deg = 15.0
spacing_s = 0.05

[[sonar.channel]]
name = "left"
column = 2
bearing_deg = 90

[[sonar.channel]]
name = "front"
column = 3
bearing_deg = 0

[pose]
time_column = 1
x_column = 4
y_column = 5
theta_column = 6
length_unit = "m"
angle_unit = "rad"
"""


def table(folder: Path) -> Path:
    (folder / "log.txt").write_text("".join(
        f"{k} {1 + 0.1 * k:.1f} {2 + 0.1 * k:.1f} {0.1 * k:.1f} 0 0\n" for k in range(10)))
    path = folder / "mapping.toml"
    path.write_text(MAPPING)
    return path


def test_table_window_keeps_each_reading_by_its_own_time(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    mapping, out = table(tmp_path), tmp_path / "part.mcap"
    _, rec = imported(["table", str(mapping), "--out", str(out), "--start", "2",
                       "--end", "4.05"], capsys)
    # the front sonar fires 50 ms after the left one: 4.05 s is the end, excluded
    assert log_times(rec, "/sonar/left") == [START + k * S for k in (2, 3, 4)]
    assert log_times(rec, "/sonar/front") == [START + k * S + S // 20 for k in (2, 3)]
    assert log_times(rec, "/pose") == log_times(rec, "/tf") == [START + k * S
                                                                  for k in (2, 3, 4)]
    assert rec.sonar().filter(topic="/sonar/front")["range_m"].to_list() == pytest.approx(
        [2.2, 2.3])
    assert log_times(rec, "/tf_static") == log_times(rec, "/events") == [START + 2 * S]
    # out: 7 + 8 readings, 7 poses and their 7 /tf
    assert rec.metadata["dflog.import"]["skipped.messages outside --start/--end"] == "29"
    assert builds(rec, "sonar") > 0


def test_table_exclude_drops_a_sonar_and_the_rig_stays_whole(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    mapping, out = table(tmp_path), tmp_path / "left.mcap"
    printed, rec = imported(["table", str(mapping), "--out", str(out), "--exclude",
                             "/sonar/front", "/tf_static", "/events"], capsys)
    assert channels(rec) == {"/sonar/left": 10, "/pose": 10, "/tf": 10}
    assert [s.name for s in rec.rig.sonars] == ["left", "front"]  # the rig holds the mounts
    assert "10 messages on /sonar/front (dropped by --topics/--exclude)" in printed
    assert builds(rec, "sonar") > 0  # mounted from the rig, without /tf_static


@pytest.mark.parametrize(("options", "error"), [
    (["--topics", "/scan"], "--topics '/scan' matches no topic; it has /events, /pose, "
     "/sonar/front, /sonar/left, /tf, /tf_static"),
    (["--exclude", "/sonar/*", "/pose", "/tf*", "/events"], "--topics (all) with --exclude "
     "/sonar/* /pose /tf* /events keeps no topic; it has /events, /pose, /sonar/front, "
     "/sonar/left, /tf, /tf_static"),
    (["--end", "2024-03-05T13:59:59Z"], "--end 2024-03-05T13:59:59Z (-1.000 s) is not after "
     "the first message; it spans 0..9.050 s (@1709647200..@1709647209.05, "
     "2024-03-05T14:00:00.000Z..2024-03-05T14:00:09.050Z)"),
])
def test_table_bad_selections_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture,
                                          options: list[str], error: str) -> None:
    mapping = table(tmp_path)
    assert_refused(["table", str(mapping), "--out", str(tmp_path / "out.mcap"), *options],
                   f"{mapping}: {error}", capsys, tmp_path)


# ---------------------------------------------------------------------------------------------
# A ROS 2 bag: 20 ticks of 100 ms from T0: /odom and the bag's own /tf (odom -> base_link) at
# the tick, /base_scan 1 ms after it, /range/front 2 ms after; the mounts on /tf_static at T0.

T0 = 1_700_000_000 * S
TICKS = 20
BEAMS = 31
WALL_X = 4.0  # a wall ahead of the robot


def ros2_bag(folder: Path) -> Path:
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = store.types

    def header(t: int, frame: str) -> Any:
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=t // S, nanosec=t % S),
            frame_id=frame)

    def quaternion(yaw: float) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        return types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def transform(t: int, parent: str, child: str, x: float, y: float) -> Any:
        return types["geometry_msgs/msg/TransformStamped"](
            header=header(t, parent), child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                rotation=quaternion(0.0)))

    tf_type = "tf2_msgs/msg/TFMessage"
    path = folder / "walk"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        def connect(topic: str, msgtype: str) -> Any:
            return writer.add_connection(topic, msgtype, typestore=store)

        def put(connection: Any, t: int, message: Any) -> None:
            writer.write(connection, t, store.serialize_cdr(message, connection.msgtype))

        static, tf = connect("/tf_static", tf_type), connect("/tf", tf_type)
        odom = connect("/odom", "nav_msgs/msg/Odometry")
        scan = connect("/base_scan", "sensor_msgs/msg/LaserScan")
        sonar = connect("/range/front", "sensor_msgs/msg/Range")
        put(static, T0, types[tf_type](transforms=[
            transform(T0, "base_link", "laser", 0.1, 0.0),
            transform(T0, "base_link", "us_front", 0.2, 0.0)]))
        covariance = np.zeros(36)
        angles = np.linspace(-math.pi / 4, math.pi / 4, BEAMS)
        for k in range(TICKS):
            t, x = T0 + k * S // 10, 0.05 * k
            pose = types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
                orientation=quaternion(0.0))
            twist = types["geometry_msgs/msg/Twist"](
                linear=types["geometry_msgs/msg/Vector3"](x=0.5, y=0.0, z=0.0),
                angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0))
            put(odom, t, types["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                                   covariance=covariance),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                                     covariance=covariance)))
            put(tf, t, types[tf_type](transforms=[transform(t, "odom", "base_link", x, 0.0)]))
            put(scan, t + S // 1000, types["sensor_msgs/msg/LaserScan"](
                header=header(t, "laser"), angle_min=-math.pi / 4, angle_max=math.pi / 4,
                angle_increment=math.pi / 2 / (BEAMS - 1), time_increment=0.0, scan_time=0.1,
                range_min=0.05, range_max=8.0,
                ranges=((WALL_X - x - 0.1) / np.cos(angles)).astype(np.float32),
                intensities=np.zeros(0, np.float32)))
            put(sonar, t + 2 * S // 1000, types["sensor_msgs/msg/Range"](
                header=header(t, "us_front"), radiation_type=0, field_of_view=0.5,
                min_range=0.02, max_range=5.0, range=WALL_X - x - 0.2))
    return path


BAG_TOPICS = "/base_scan, /odom, /range/front, /tf, /tf_static"
BAG_SPAN = ("it spans 0..1.902 s (@1700000000..@1700000001.902, "
            "2023-11-14T22:13:20.000Z..2023-11-14T22:13:21.902Z)")


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ros2_bag(tmp_path_factory.mktemp("bag"))


def test_bag_window_keeps_the_messages_logged_inside_it(
        bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "part.mcap"
    printed, rec = imported(["rosbag", str(bag), "--out", str(out), "--start", "0.5",
                             "--end", "1.5"], capsys)
    ticks = [T0 + k * S // 10 for k in range(5, 15)]
    assert log_times(rec, "/pose") == log_times(rec, "/tf") == ticks  # the bag's own /tf
    assert log_times(rec, "/scan") == [t + S // 1000 for t in ticks]
    assert log_times(rec, "/sonar/front") == [t + 2 * S // 1000 for t in ticks]
    assert rec.poses()["x"].to_list() == pytest.approx([0.05 * k for k in range(5, 15)])
    # the mounts, read from the bag's /tf_static at T0, at the window's start
    assert log_times(rec, "/tf_static") == [T0 + S // 2]
    assert {t.child_frame_id: t.x for t in rec.transforms()} == pytest.approx(
        {"laser": 0.1, "us_front": 0.2})
    # 10 of 20 on each of /odom, /tf, /base_scan and /range/front
    assert "skipped: 40 messages outside --start/--end" in printed
    assert builds(rec, "laser") > 0 and builds(rec, "sonar") > 0


def test_bag_topics_select_the_bag_topics_and_its_tf_still_places_the_sensors(
        bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "sonar.mcap"
    printed, rec = imported(["rosbag", str(bag), "--out", str(out), "--topics", "/range/*",
                             "/odom", "/tf_static", "--end", "@1700000001"], capsys)
    # the bag's /tf is dropped: the poses drive /tf, as in a bag without one
    assert channels(rec) == {"/sonar/front": 10, "/pose": 10, "/tf": 10, "/tf_static": 1}
    assert log_times(rec, "/sonar/front")[-1] == T0 + 9 * S // 10 + 2 * S // 1000
    assert rec.rig.laser is None and rec.rig.sonar("front").mount.x == pytest.approx(0.2)
    assert "20 messages on /base_scan (dropped by --topics/--exclude)" in printed
    assert "20 messages on /tf (dropped by --topics/--exclude)" in printed
    assert builds(rec, "sonar") > 0


def test_bag_exclude_a_glob(bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "laser.mcap"
    _, rec = imported(["rosbag", str(bag), "--out", str(out), "--exclude", "/range/*"], capsys)
    assert "/sonar/front" not in rec.channels and not rec.rig.sonars
    assert channels(rec)["/scan"] == TICKS and channels(rec)["/tf"] == TICKS


@pytest.mark.parametrize(("options", "error"), [
    (["--topics", "/sonar/*"], f"--topics '/sonar/*' matches no topic; it has {BAG_TOPICS}"),
    (["--exclude", "/odom", "/scan"], f"--exclude '/scan' matches no topic; it has "
     f"{BAG_TOPICS}"),
    (["--start", "2"], f"--start 2 (2.000 s) is after the last message; {BAG_SPAN}"),
    (["--start", "1.2", "--end", "0.8"], "--start 1.2 is not before --end 0.8 (1.200 s >= "
     f"0.800 s); {BAG_SPAN}"),
    (["--topics", "/base_scan", "--start", "0.002", "--end", "0.1"], "the import keeps no "
     "message: no message of /base_scan is logged in 0.002..0.100 s from the input's start "
     "(start included, end excluded)"),
])
def test_bag_bad_selections_are_refused(bag: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture, options: list[str],
                                        error: str) -> None:
    assert_refused(["rosbag", str(bag), "--out", str(tmp_path / "out.mcap"), *options],
                   f"{bag}: {error}", capsys, tmp_path)


def test_a_map_of_a_dropped_topic_is_refused(bag: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    assert_refused(["rosbag", str(bag), "--out", str(tmp_path / "out.mcap"), "--map",
                    "/base_scan=/scan", "--exclude", "/base_scan"],
                   "--map /base_scan=/scan: /base_scan is dropped by --topics/--exclude",
                   capsys, tmp_path)


def test_a_malformed_time_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    log = carmen_log(tmp_path)
    assert_refused(["carmen", str(log), "--out", str(tmp_path / "out.mcap"), "--start",
                    "soon"], "--start 'soon': expected SECONDS from the start of the input "
                   "(12.5), @UNIX_SECONDS (@1704186012.5) or an ISO-8601 time with its zone "
                   "(2024-01-02T09:00:12.5Z)", capsys, tmp_path)
