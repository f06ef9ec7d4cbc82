"""rosbag importer: the same robot written by ``rosbags`` as a ROS 1 bag, a ROS 2 sqlite3 bag and
a ROS 2 MCAP bag imports to the same recording, with the values it was written with: a laser,
three Range sonars, an 8-sonar Pioneer ring as one PointCloud, odometry and static transforms."""

from __future__ import annotations

import math
import sqlite3
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.messages import yaw_to_quaternion
from dflog.recording.reader import Recording, open_recording
from dflog.world.rig import Mount, SonarFiring, SonarSpec
from recorders.importers.rosbag import RING_BETA_DEG, fit_ring, import_rosbag

T0_S = 1_700_000_000
LASER_MOUNT = (0.1, 0.0, 0.0)
RANGE_SONARS = {"left": (0.0, 0.15, math.pi / 2), "front": (0.2, 0.0, 0.0),
                "right": (0.0, -0.15, -math.pi / 2)}
# Pioneer P3-DX front ring (ARIA's p3dx.p: x, y in mm, heading in degrees).
PIONEER = [(69, 136, 90), (114, 119, 50), (148, 78, 30), (166, 27, 10), (166, -27, -10),
           (148, -78, -30), (114, -119, -50), (69, -136, -90)]
CLOUD_FRAME_X = 0.05  # the cloud's frame "sonar" sits 5 cm ahead of base_link
NO_ECHO = 5.0
BEAMS = 5
TICKS = 10  # 1 s of scans, sonar and rings at 10 Hz; odometry at 20 Hz


def ring_reading(i: int, k: int) -> float:
    """Sonar i's range at tick k: some no-echoes, otherwise 0.5 + 0.2 i + 0.02 k metres."""
    return NO_ECHO if (i + k) % 4 == 0 else 0.5 + 0.2 * i + 0.02 * k


def range_reading(i: int, k: int) -> float:
    return 1.0 + 0.1 * i + 0.01 * k


def scan_ranges(k: int) -> np.ndarray:
    ranges = np.full(BEAMS, 2.0 + 0.1 * k, np.float32)
    ranges[1], ranges[3] = np.inf, np.nan
    return ranges


def robot_x(t_s: float) -> float:
    return 1.0 + t_s


def write_robot(typestore: Any, ros1: bool, connect: Callable[[str, str], Any],
                write: Callable[[Any, int, Any], None]) -> None:
    """The robot's messages, through a bag writer's ``connect(topic, type)`` and
    ``write(connection, log_time_ns, message)``."""
    types = typestore.types

    def header(t_ns: int, frame: str) -> Any:
        stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        extra = {"seq": 0} if ros1 else {}
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def vector(x: float, y: float, z: float) -> Any:
        return types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def quaternion(yaw: float) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        return types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def transform(t_ns: int, child: str, x: float, y: float, yaw: float) -> Any:
        return types["geometry_msgs/msg/TransformStamped"](
            header=header(t_ns, "base_link"), child_frame_id=child,
            transform=types["geometry_msgs/msg/Transform"](translation=vector(x, y, 0.2),
                                                            rotation=quaternion(yaw)))

    tf = connect("/tf_static", "tf2_msgs/msg/TFMessage")
    odom = connect("/odom", "nav_msgs/msg/Odometry")
    scan = connect("/base_scan", "sensor_msgs/msg/LaserScan")
    ranges = {name: connect(f"/range/{name}", "sensor_msgs/msg/Range") for name in RANGE_SONARS}
    cloud = connect("/RosAria/sonar", "sensor_msgs/msg/PointCloud")
    t0 = T0_S * 10**9
    write(tf, t0, types["tf2_msgs/msg/TFMessage"](transforms=[
        transform(t0, "laser", *LASER_MOUNT), transform(t0, "sonar", CLOUD_FRAME_X, 0.0, 0.0),
        *(transform(t0, f"us_{name}", *mount) for name, mount in RANGE_SONARS.items())]))
    covariance = np.zeros(36)
    for j in range(2 * TICKS + 1):
        t = t0 + j * 50_000_000
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=robot_x(j * 0.05), y=2.0, z=0.0),
            orientation=quaternion(0.1 * j))
        twist = types["geometry_msgs/msg/Twist"](linear=vector(1.0, 0, 0),
                                                 angular=vector(0, 0, 0))
        write(odom, t, types["nav_msgs/msg/Odometry"](
            header=header(t, "odom"), child_frame_id="base_link",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=covariance),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist,
                                                                 covariance=covariance)))
        if j % 2 == 0 or j // 2 >= TICKS:
            continue
        k = j // 2
        write(scan, t + 1000, types["sensor_msgs/msg/LaserScan"](
            header=header(t, "laser"), angle_min=-math.pi / 2, angle_max=math.pi / 2,
            angle_increment=math.pi / (BEAMS - 1), time_increment=0.0, scan_time=0.1,
            range_min=0.05, range_max=8.0, ranges=scan_ranges(k),
            intensities=np.zeros(0, np.float32)))
        for i, name in enumerate(RANGE_SONARS):
            ts = t + 2000 + i * 10_000_000
            write(ranges[name], ts, types["sensor_msgs/msg/Range"](
                header=header(ts, f"us_{name}"), radiation_type=0, field_of_view=0.5,
                min_range=0.02, max_range=4.0, range=range_reading(i, k)))
        points = []
        for i, (x_mm, y_mm, heading) in enumerate(PIONEER):
            r, yaw = ring_reading(i, k), math.radians(heading)
            points.append(types["geometry_msgs/msg/Point32"](
                x=x_mm / 1000 + r * math.cos(yaw) - CLOUD_FRAME_X,
                y=y_mm / 1000 + r * math.sin(yaw), z=0.0))
        write(cloud, t + 3000, types["sensor_msgs/msg/PointCloud"](
            header=header(t, "sonar"), points=points, channels=[]))


def ros1_bag(folder: Path) -> Path:
    typestore = get_typestore(Stores.ROS1_NOETIC)
    # Noetic's store lacks tf2_msgs; a ROS 1 bag carries the definition of what it holds.
    typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                          "tf2_msgs/msg/TFMessage"))
    path = folder / "room.bag"
    with Writer1(path) as writer:
        write_robot(typestore, True,
                    lambda topic, kind: writer.add_connection(topic, kind, typestore=typestore),
                    lambda c, t, m: writer.write(c, t, typestore.serialize_ros1(m, c.msgtype)))
    return path


def ros2_bag(folder: Path, storage: StoragePlugin) -> Path:
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    path = folder / "room"
    with Writer2(path, version=9, storage_plugin=storage) as writer:
        write_robot(typestore, False,
                    lambda topic, kind: writer.add_connection(topic, kind, typestore=typestore),
                    lambda c, t, m: writer.write(c, t, typestore.serialize_cdr(m, c.msgtype)))
    return path


BAGS = {"ros1": ros1_bag, "db3": lambda f: ros2_bag(f, StoragePlugin.SQLITE3),
        "mcap": lambda f: ros2_bag(f, StoragePlugin.MCAP)}


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Any, Recording]]:
    result = {}
    for kind, make in BAGS.items():
        folder = tmp_path_factory.mktemp(kind)
        bag = make(folder)
        summary = import_rosbag(str(bag), folder / "room.mcap")
        result[kind] = (summary, open_recording(folder / "room.mcap"))
    return result


def test_each_storage_imports_what_was_written(imported: dict) -> None:
    for kind, (summary, rec) in imported.items():
        assert summary.written["/scan"] == TICKS, kind
        assert summary.written["/pose"] == 2 * TICKS + 1, kind
        assert summary.written["/sonar/front"] == TICKS and summary.written["/sonar/s8"] == TICKS
        assert summary.read["/tf_static (transforms)"] == 1
        assert not summary.skipped, kind
        poses = rec.poses()
        assert poses["x"].to_list()[:3] == [1.0, 1.05, 1.1]
        assert poses["theta"].to_list()[2] == pytest.approx(0.2)
        assert poses["stamp_ns"][1] == T0_S * 10**9 + 50_000_000
        scans = rec.scans()
        assert scans.ranges.shape == (TICKS, BEAMS) and scans.frame_id == "laser"
        assert np.array_equal(scans.ranges[4], scan_ranges(4), equal_nan=True)
        assert scans.log_time_ns[0] == T0_S * 10**9 + 50_000_000 + 1000  # tick 0 at j = 1
        sonar = rec.sonar()
        left = sonar.filter(topic="/sonar/left")["range_m"].to_list()
        assert left == pytest.approx([range_reading(0, k) for k in range(TICKS)], abs=1e-6)


def test_the_three_storages_give_the_same_recording(imported: dict) -> None:
    _, ros1 = imported["ros1"]
    for kind in ("db3", "mcap"):
        _, rec = imported[kind]
        assert rec.poses().equals(ros1.poses()), kind
        assert rec.sonar().equals(ros1.sonar()), kind
        assert np.array_equal(rec.scans().ranges, ros1.scans().ranges, equal_nan=True)
        assert np.array_equal(rec.scans().stamp_ns, ros1.scans().stamp_ns)
        assert rec.rig.to_toml() == ros1.rig.to_toml().replace(ros1.rig.name, rec.rig.name)
        assert rec.transforms() == ros1.transforms()


def test_a_bag_without_tf_gets_one_from_its_poses(imported: dict) -> None:
    for kind, (summary, rec) in imported.items():
        poses = rec.poses()
        tfs = [(log_ns, tf.transforms) for _, log_ns, tf in rec.messages(["/tf"])]
        assert summary.written["/tf"] == len(tfs) == 2 * TICKS + 1, kind
        assert [log_ns for log_ns, _ in tfs] == poses["log_time_ns"].to_list()
        # the odometry's own frame (odom) -> base_link, at the odometry's stamps and values
        assert [(t.frame_id, t.child_frame_id, t.stamp_ns, t.x, t.y) for _, (t,) in tfs] == [
            ("odom", "base_link", *row) for row in poses.select("stamp_ns", "x", "y").rows()]


def test_a_bag_with_tf_keeps_its_own(imported: dict, tmp_path: Path) -> None:
    # a ROS 1-era bag: the mounts are published on /tf, as tf (not tf2) did
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    path = tmp_path / "tf"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        write_robot(typestore, False,
                    lambda topic, kind: writer.add_connection(
                        "/tf" if topic == "/tf_static" else topic, kind, typestore=typestore),
                    lambda c, t, m: writer.write(c, t, typestore.serialize_cdr(m, c.msgtype)))
    summary = import_rosbag(path, tmp_path / "tf.mcap")
    rec = open_recording(tmp_path / "tf.mcap")
    ((log_ns, transforms),) = [(t, tf.transforms) for _, t, tf in rec.messages(["/tf"])]
    assert log_ns == T0_S * 10**9 and summary.written["/tf"] == 1
    assert [(t.frame_id, t.child_frame_id, t.z) for t in transforms] == [
        ("base_link", child, 0.2) for child in ("laser", "sonar", "us_left", "us_front",
                                                "us_right")]
    assert any(note.startswith("/tf: the bag's own (/tf), kept as it is; /pose drives no /tf")
               for note in summary.notes)
    # the mounts still come from the bag's transforms, as they did from its /tf_static
    _, plain = imported["mcap"]
    assert rec.transforms() == plain.transforms()
    assert rec.poses().equals(plain.poses())


def test_the_rig_comes_from_the_transforms_and_the_ring(imported: dict) -> None:
    _, rec = imported["mcap"]
    rig = rec.rig
    assert (rig.laser.mount.x, rig.laser.mount.y) == pytest.approx(LASER_MOUNT[:2])
    assert (rig.laser.front_step, rig.laser.beam_count, rig.laser.scan_period) == (2, 5, 0.1)
    front = rig.sonar("front")
    assert (front.mount.x, front.mount.y, front.mount.yaw) == pytest.approx(
        RANGE_SONARS["front"])
    assert (front.beta, front.min_range, front.max_range) == (pytest.approx(0.25), 0.02, 4.0)
    assert rig.firing.order[:3] == ("left", "front", "right")
    assert rig.firing.spacing == pytest.approx(0.01)
    # The ring, fitted: yaw = each sonar's heading; the mount the ray's point nearest base_link.
    for i, (x_mm, y_mm, heading) in enumerate(PIONEER):
        sonar = rig.sonar(f"s{i + 1}")
        yaw = math.radians(heading)
        along = x_mm / 1000 * math.cos(yaw) + y_mm / 1000 * math.sin(yaw)
        assert sonar.mount.yaw == pytest.approx(yaw, abs=1e-6)
        assert (sonar.mount.x, sonar.mount.y) == pytest.approx(
            (x_mm / 1000 - along * math.cos(yaw), y_mm / 1000 - along * math.sin(yaw)),
            abs=1e-6)
        assert sonar.beta == pytest.approx(math.radians(RING_BETA_DEG))
        assert sonar.max_range == pytest.approx(NO_ECHO + along, abs=1e-5)


def test_ring_readings_are_split_per_sonar(imported: dict) -> None:
    _, rec = imported["db3"]
    sonar = rec.sonar()
    # s1 looks along +y from (0.069, 0.136): the fitted mount is (0.069, 0), 0.136 m behind.
    s1 = sonar.filter(topic="/sonar/s1")
    expected = [math.inf if (0 + k) % 4 == 0 else ring_reading(0, k) + 0.136
                for k in range(TICKS)]
    assert s1["range_m"].to_list() == pytest.approx(expected, abs=1e-5)
    assert s1["stamp_ns"][1] == T0_S * 10**9 + 150_000_000  # the cloud's stamp
    assert set(s1["frame_id"].to_list()) == {"sonar_s1"}


def test_with_a_rig_the_readings_are_from_the_true_mounts(imported: dict,
                                                          tmp_path: Path) -> None:
    built = imported["mcap"][1].rig
    ring = tuple(SonarSpec(f"p{i}", f"/sonar/p{i}", f"sonar_p{i}",
                           Mount(x / 1000, y / 1000, math.radians(h)), 0.1, NO_ECHO,
                           beta=math.radians(12.5)) for i, (x, y, h) in enumerate(PIONEER))
    ranges = tuple(s for s in built.sonars if not s.name.startswith("s"))
    rig = replace(built, name="pioneer", sonars=(*ring, *ranges),
                  firing=SonarFiring(tuple(s.name for s in (*ring, *ranges)), 0.04))
    summary = import_rosbag(ros2_bag(tmp_path, StoragePlugin.MCAP), tmp_path / "rig.mcap",
                            rig=rig)
    assert summary.written["/sonar/p7"] == TICKS and summary.written["/sonar/left"] == TICKS
    rec = open_recording(tmp_path / "rig.mcap")
    assert rec.rig == rig
    sonar = rec.sonar()
    for i in range(len(PIONEER)):
        got = sonar.filter(topic=f"/sonar/p{i}")["range_m"].to_list()
        want = [math.inf if (i + k) % 4 == 0 else ring_reading(i, k) for k in range(TICKS)]
        assert got == pytest.approx(want, abs=1e-5)


def test_a_ring_whose_points_are_no_fixed_order_is_refused() -> None:
    rng = np.random.default_rng(1)
    points = rng.uniform(-3, 3, size=(20, 4, 2))
    with pytest.raises(DflogError, match="sonar 1 do not lie on one ray"):
        fit_ring(points, "/cloud")


def test_what_is_no_bag_is_refused(tmp_path: Path) -> None:
    (tmp_path / "folder").mkdir()
    with pytest.raises(DflogError, match=r"without metadata\.yaml"):
        import_rosbag(tmp_path / "folder", tmp_path / "x.mcap")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DflogError, match=r"expected a ROS 1 \.bag file"):
        import_rosbag(tmp_path / "notes.txt", tmp_path / "x.mcap")
    (tmp_path / "bad.bag").write_text("hello")
    with pytest.raises(DflogError, match=r"bad\.bag: cannot read the bag"):
        import_rosbag(tmp_path / "bad.bag", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_the_command_line_imports_bags_and_ros2_is_the_same_command(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    bag = ros1_bag(tmp_path)
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "a.mcap")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"imported {bag}\nread: ") and f"wrote {tmp_path / 'a.mcap'}" in out
    assert main(["import", "ros2", str(bag), "--out", str(tmp_path / "b.mcap"),
                 "--map", "/RosAria/sonar=/sonar"]) == 0
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "a.mcap")]) == 2
    assert "the output exists; pass --force" in capsys.readouterr().err


def test_a_sqlite3_bag_without_definitions_decodes_with_humbles(imported: dict,
                                                               tmp_path: Path) -> None:
    # rosbag2 before Iron kept no message definitions in its sqlite3 files.
    bag = ros2_bag(tmp_path, StoragePlugin.SQLITE3)
    with sqlite3.connect(next(bag.glob("*.db3"))) as db:
        db.execute("DELETE FROM message_definitions")
    import_rosbag(bag, tmp_path / "old.mcap")
    rec, expected = open_recording(tmp_path / "old.mcap"), imported["db3"][1]
    assert rec.sonar().equals(expected.sonar()) and rec.poses().equals(expected.poses())


def test_a_ring_as_pointcloud2_gives_the_same_readings(imported: dict, tmp_path: Path) -> None:
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types = typestore.types
    t0 = T0_S * 10**9
    field = types["sensor_msgs/msg/PointField"]
    with Writer2(tmp_path / "cloud2", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        tf = writer.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=typestore)
        ring = writer.add_connection("/RosAria/sonar_pointcloud2", "sensor_msgs/msg/PointCloud2",
                                     typestore=typestore)

        def header(t: int, frame: str) -> Any:
            return types["std_msgs/msg/Header"](
                stamp=types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                frame_id=frame)

        mount = types["geometry_msgs/msg/TransformStamped"](
            header=header(t0, "base_link"), child_frame_id="sonar",
            transform=types["geometry_msgs/msg/Transform"](
                translation=types["geometry_msgs/msg/Vector3"](x=CLOUD_FRAME_X, y=0.0, z=0.0),
                rotation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        writer.write(tf, t0, typestore.serialize_cdr(
            types["tf2_msgs/msg/TFMessage"](transforms=[mount]), "tf2_msgs/msg/TFMessage"))
        for k in range(TICKS):
            t = t0 + (2 * k + 1) * 50_000_000
            xyz = np.array([(x / 1000 + ring_reading(i, k) * math.cos(math.radians(h))
                             - CLOUD_FRAME_X,
                             y / 1000 + ring_reading(i, k) * math.sin(math.radians(h)), 0.0)
                            for i, (x, y, h) in enumerate(PIONEER)], dtype="<f4")
            message = types["sensor_msgs/msg/PointCloud2"](
                header=header(t, "sonar"), height=1, width=len(PIONEER),
                fields=[field(name=n, offset=4 * j, datatype=7, count=1)
                        for j, n in enumerate("xyz")],
                is_bigendian=False, point_step=12, row_step=12 * len(PIONEER),
                data=np.frombuffer(xyz.tobytes(), dtype=np.uint8), is_dense=True)
            writer.write(ring, t + 3000, typestore.serialize_cdr(
                message, "sensor_msgs/msg/PointCloud2"))
    summary = import_rosbag(tmp_path / "cloud2", tmp_path / "cloud2.mcap")
    assert summary.written["/sonar/s8"] == TICKS
    got = open_recording(tmp_path / "cloud2.mcap").sonar()
    want = imported["mcap"][1].sonar().filter(pl.col("topic").str.starts_with("/sonar/s"))
    assert got.equals(want)


def test_a_fitted_sonar_whose_farthest_reading_comes_once_has_no_no_echo(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    module = sys.modules[__name__]
    plain = module.ring_reading
    # Sonar 1 never reads the no-echo value; its farthest echo (tick 9) comes once.
    monkeypatch.setattr(module, "ring_reading",
                        lambda i, k: 0.5 + 0.02 * k if i == 0 else plain(i, k))
    summary = import_rosbag(ros2_bag(tmp_path, StoragePlugin.MCAP), tmp_path / "once.mcap")
    s1 = open_recording(tmp_path / "once.mcap").sonar().filter(topic="/sonar/s1")
    assert s1["range_m"].to_list() == pytest.approx([0.5 + 0.02 * k + 0.136
                                                     for k in range(TICKS)], abs=1e-5)
    assert s1["max_range"][0] == pytest.approx(0.5 + 0.18 + 0.136 + 0.01, abs=1e-5)
    assert any(note.startswith("sonar s1: its largest reading (0.816 m) comes once")
               for note in summary.notes)
