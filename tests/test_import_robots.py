"""Real robots' bags in with one command and no hand-written rig: a Pioneer 3-DX driving through
a 6 x 4 m room, its bags written here with ``rosbags`` as RosAria, p2os, AMCL and tf publish
them. Each imports, and its build maps the room's walls with the sonar and with the laser."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dflog.app.cli import main
from dflog.errors import DflogError
from dflog.recording.messages import yaw_to_quaternion
from dflog.recording.reader import open_recording
from dflog.world.rig import load_rig
from recorders.importers.rosbag import import_rosbag

T0 = 1_700_000_000 * 10**9
WALLS = (-1.5, 4.5, -2.0, 2.0)  # x min, x max, y min, y max of the room
STEPS = 40  # 4 s at 10 Hz
LASER_X = 0.1
BEAMS = 181
SONAR_MAX = 5.0
P3DX = load_rig("pioneer-3dx")
ODOM_IN_MAP = (0.4, -0.3, 0.15)  # where the odometry frame lies in the map (x, y, yaw)
P2OS_SONAR = "std_msgs/Header header\nint32 ranges_count\nfloat64[] ranges\n"


def true_pose(k: int) -> tuple[float, float, float]:
    """The robot's pose in the map at step k: along the room, turning a little."""
    return 0.05 * k, 0.2 * math.sin(k / 8), 0.3 * math.sin(k / 10)


def cast(x: float, y: float, angle: float) -> float:
    """Distance from (x, y) along ``angle`` to the room's walls."""
    c, s = math.cos(angle), math.sin(angle)
    x0, x1, y0, y1 = WALLS
    hits = [((x1 if c > 0 else x0) - x) / c] if abs(c) > 1e-12 else []
    hits += [((y1 if s > 0 else y0) - y) / s] if abs(s) > 1e-12 else []
    return min(hits)


def sonar_range(k: int, index: int) -> float:
    """P3-DX sonar ``index``'s reading at step k (the maximum when the wall is beyond it)."""
    x, y, yaw = true_pose(k)
    mount = P3DX.sonars[index].mount
    sx = x + mount.x * math.cos(yaw) - mount.y * math.sin(yaw)
    sy = y + mount.x * math.sin(yaw) + mount.y * math.cos(yaw)
    return min(cast(sx, sy, yaw + mount.yaw), SONAR_MAX)


def to_odom(pose: tuple[float, float, float]) -> tuple[float, float, float]:
    """A map pose in the odometry frame (ODOM_IN_MAP inverted, then composed)."""
    ox, oy, oyaw = ODOM_IN_MAP
    dx, dy = pose[0] - ox, pose[1] - oy
    return (dx * math.cos(oyaw) + dy * math.sin(oyaw), -dx * math.sin(oyaw) + dy * math.cos(oyaw),
            pose[2] - oyaw)


class Robot:
    """Writes the robot's messages into a ROS 1 bag: pick what to publish with ``topics``."""

    def __init__(self, path: Path, topics: set[str], sonar_count: int = 16) -> None:
        self.path, self.topics, self.sonar_count = path, topics, sonar_count
        self.store = get_typestore(Stores.ROS1_NOETIC)
        self.store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                               "tf2_msgs/msg/TFMessage"))
        self.store.register(get_types_from_msg(P2OS_SONAR, "p2os_msgs/msg/SonarArray"))
        self.types = self.store.types

    def header(self, t: int, frame: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        return self.types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)

    def pose(self, x: float, y: float, yaw: float) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        return self.types["geometry_msgs/msg/Pose"](
            position=self.types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))

    def transform(self, t: int, parent: str, child: str, x: float, y: float,
                  yaw: float) -> Any:
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        return self.types["geometry_msgs/msg/TransformStamped"](
            header=self.header(t, parent), child_frame_id=child,
            transform=self.types["geometry_msgs/msg/Transform"](
                translation=self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
                rotation=self.types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)))

    def write(self) -> Path:
        with Writer1(self.path) as writer:
            connections: dict[str, Any] = {}

            def put(topic: str, msgtype: str, t: int, message: Any) -> None:
                if topic not in self.topics:
                    return
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype,
                                                               typestore=self.store)
                writer.write(connections[topic], t,
                             self.store.serialize_ros1(message, msgtype))

            tf = "tf2_msgs/msg/TFMessage"
            put("/tf_static", tf, T0, self.types[tf](transforms=[
                self.transform(T0, "base_link", "laser", LASER_X, 0.0, 0.0)]))
            for k in range(STEPS):
                self.step(put, k, T0 + k * 100_000_000)
        return self.path

    def step(self, put: Callable[[str, str, int, Any], None], k: int, t: int) -> None:
        types, (x, y, yaw) = self.types, true_pose(k)
        covariance = np.zeros(36)
        put("/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", t + 10,
            types["geometry_msgs/msg/PoseWithCovarianceStamped"](
                header=self.header(t, "map"), pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=self.pose(x, y, yaw), covariance=covariance)))
        odom = to_odom((x, y, yaw))
        twist = types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](
                linear=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
            covariance=covariance)
        for topic in ("/RosAria/pose", "/pose"):  # RosAria's odometry, and p2os's
            put(topic, "nav_msgs/msg/Odometry", t + 20, types["nav_msgs/msg/Odometry"](
                header=self.header(t, "odom"), child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(*odom),
                                                                   covariance=covariance),
                twist=twist))
        transforms = [self.transform(t, "odom", "base_link", *odom)]
        if k % 5 == 0:  # AMCL's correction comes seldom
            transforms.append(self.transform(t, "map", "odom", *ODOM_IN_MAP))
        put("/tf", "tf2_msgs/msg/TFMessage", t + 30,
            types["tf2_msgs/msg/TFMessage"](transforms=transforms))
        lx, ly = x + LASER_X * math.cos(yaw), y + LASER_X * math.sin(yaw)
        angles = np.linspace(-math.pi / 2, math.pi / 2, BEAMS)
        put("/scan", "sensor_msgs/msg/LaserScan", t + 40, types["sensor_msgs/msg/LaserScan"](
            header=self.header(t, "laser"), angle_min=-math.pi / 2, angle_max=math.pi / 2,
            angle_increment=math.pi / (BEAMS - 1), time_increment=0.0, scan_time=0.1,
            range_min=0.02, range_max=8.0,
            ranges=np.array([cast(lx, ly, yaw + a) for a in angles], np.float32),
            intensities=np.zeros(0, np.float32)))
        points = []
        for i, sonar in enumerate(P3DX.sonars):
            if i >= 8:  # the rear array is switched off: RosAria's (0, 0, 0)
                points.append(types["geometry_msgs/msg/Point32"](x=0.0, y=0.0, z=0.0))
                continue
            r, m = sonar_range(k, i), sonar.mount
            points.append(types["geometry_msgs/msg/Point32"](
                x=m.x + r * math.cos(m.yaw), y=m.y + r * math.sin(m.yaw), z=0.0))
        put("/RosAria/sonar", "sensor_msgs/msg/PointCloud", t + 50,
            types["sensor_msgs/msg/PointCloud"](header=self.header(t, "base_link"),
                                                points=points, channels=[]))
        ranges = np.array([sonar_range(k, i) for i in range(self.sonar_count)])
        put("/sonar", "p2os_msgs/msg/SonarArray", t + 60, types["p2os_msgs/msg/SonarArray"](
            header=self.header(t, "base_link"), ranges_count=len(ranges), ranges=ranges))


ROSARIA = {"/tf_static", "/tf", "/scan", "/RosAria/sonar", "/amcl_pose"}


def wall_fit(rec: Any, grid_name: str, in_odom: bool) -> tuple[int, float]:
    """(occupied cells, the share of them within 0.3 m of a wall) of a build's grid, whose
    cells are in the odometry frame when ``in_odom``."""
    from analysis import BuildConfig, build_maps

    grid = build_maps(rec, BuildConfig(resolution=0.1, snapshot="end",
                                       extent=(-2.0, -2.5, 5.0, 2.5))).grids[grid_name]
    frame = grid.frame
    rows, cols = np.nonzero((grid.prob > 0.6) & grid.known)
    x = frame.origin_x + (cols + 0.5) * frame.resolution
    y = frame.origin_y + (rows + 0.5) * frame.resolution
    if in_odom:
        ox, oy, oyaw = ODOM_IN_MAP
        x, y = (ox + x * math.cos(oyaw) - y * math.sin(oyaw),
                oy + x * math.sin(oyaw) + y * math.cos(oyaw))
    x0, x1, y0, y1 = WALLS
    to_wall = np.minimum.reduce([np.abs(x - x0), np.abs(x - x1), np.abs(y - y0),
                                 np.abs(y - y1)])
    return rows.size, float(np.mean(to_wall <= 0.3)) if rows.size else 0.0


def assert_maps_the_room(rec: Any, in_odom: bool = False) -> None:
    for grid in ("sonar", "laser"):
        occupied, near_walls = wall_fit(rec, grid, in_odom)
        assert occupied > 100 and near_walls > 0.95, (grid, occupied, near_walls)


def assert_true_poses(rec: Any, topic: str = "/pose") -> None:
    poses = rec.poses(topic)
    want = np.array([true_pose(k) for k in range(STEPS)])
    got = poses.select("x", "y", "theta").to_numpy()
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert set(poses["frame_id"].to_list()) == {"map"}


@pytest.fixture(scope="module")
def rosaria(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any]:
    """The RosAria bag: rear sonars off, AMCL's poses only; imported with no rig at all."""
    folder = tmp_path_factory.mktemp("rosaria")
    bag = Robot(folder / "rosaria.bag", ROSARIA).write()
    summary = import_rosbag(bag, folder / "rosaria.mcap")
    return summary, open_recording(folder / "rosaria.mcap")


def test_a_rosaria_ring_with_its_rear_array_off_takes_the_pioneer_ring(rosaria: tuple) -> None:
    summary, rec = rosaria
    assert summary.skipped == {"/RosAria/sonar points at (0, 0, 0) (disabled sonars)":
                               8 * STEPS}
    assert summary.written["/sonar/s1"] == STEPS and "/sonar/s9" not in summary.written
    disabled = [n for n in summary.notes if "as RosAria publishes a disabled sonar" in n]
    assert disabled == [f"/RosAria/sonar: points at (0, 0, 0), as RosAria publishes a disabled "
                        f"sonar, are no readings and skipped ({8 * STEPS} points, of sonars "
                        f"9, 10, 11, 12, 13, 14, 15, 16)"]
    assert any("fits the built-in rig pioneer-2dx" in n and "also: pioneer-3dx" in n
               for n in summary.notes)
    # the true mounts, not the fitted rays' feet: s1 reads from (0.069, 0.136), not (0.069, 0)
    assert rec.rig.sonars == P3DX.sonars
    s1 = rec.sonar().filter(topic="/sonar/s1")["range_m"].to_numpy()
    want = [sonar_range(k, 0) for k in range(STEPS)]
    np.testing.assert_allclose(s1, [r if r < SONAR_MAX - 0.005 else np.inf for r in want],
                               atol=1e-5)


def test_amcl_poses_alone_are_the_corrected_pose(rosaria: tuple) -> None:
    summary, rec = rosaria
    assert_true_poses(rec)
    assert "/pose: /amcl_pose (geometry_msgs/PoseWithCovarianceStamped in map: corrected)" \
        in summary.notes
    assert rec.session["poses"] == ("/pose = /amcl_pose (geometry_msgs/PoseWithCovarianceStamped "
                                    "in map: corrected)")


def test_the_rosaria_bag_maps_the_room(rosaria: tuple) -> None:
    assert_maps_the_room(rosaria[1])


def test_with_a_built_in_rig_the_laser_comes_from_the_bag(rosaria: tuple,
                                                          tmp_path: Path) -> None:
    bag = Robot(tmp_path / "r.bag", ROSARIA).write()
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "r.mcap"),
                 "--rig", "pioneer-3dx", "--map", "/amcl_pose=/pose"]) == 0
    rec = open_recording(tmp_path / "r.mcap")
    assert rec.rig.sonars == P3DX.sonars and rec.rig.name == "pioneer-3dx"
    assert (rec.rig.laser.frame_id, rec.rig.laser.mount.x) == ("laser", LASER_X)
    assert rec.sonar().equals(rosaria[1].sonar()) and rec.poses().equals(rosaria[1].poses())


def test_several_pose_sources_corrected_over_raw(tmp_path: Path) -> None:
    bag = Robot(tmp_path / "both.bag", ROSARIA | {"/RosAria/pose"}).write()
    summary = import_rosbag(bag, tmp_path / "both.mcap")
    rec = open_recording(tmp_path / "both.mcap")
    assert_true_poses(rec)
    odom = rec.poses("/pose/pose")  # RosAria's odometry kept beside it, for pose_topic
    assert odom["x"][3] == pytest.approx(to_odom(true_pose(3))[0])
    assert "/pose/pose: /RosAria/pose (nav_msgs/Odometry in odom: raw odometry)" in summary.notes
    # --map chooses otherwise: the odometry is /pose, AMCL's kept as /pose/amcl_pose
    import_rosbag(bag, tmp_path / "raw.mcap", {"/RosAria/pose": "/pose"})
    raw = open_recording(tmp_path / "raw.mcap")
    assert raw.poses()["x"][3] == pytest.approx(to_odom(true_pose(3))[0])
    assert raw.poses("/pose/amcl_pose").equals(rec.poses())
    # the build maps with whichever pose_topic names
    from analysis import BuildConfig, build_maps

    extent = (-2.0, -2.5, 5.0, 2.5)
    chosen = build_maps(raw, BuildConfig(resolution=0.1, snapshot="end", extent=extent,
                                         pose_topic="/pose/amcl_pose")).grids["laser"]
    default = build_maps(rec, BuildConfig(resolution=0.1, snapshot="end",
                                          extent=extent)).grids["laser"]
    np.testing.assert_array_equal(chosen.prob, default.prob)


def test_poses_only_on_tf(tmp_path: Path) -> None:
    bag = Robot(tmp_path / "tf.bag", ROSARIA - {"/amcl_pose"}).write()
    summary = import_rosbag(bag, tmp_path / "tf.mcap")
    rec = open_recording(tmp_path / "tf.mcap")
    assert_true_poses(rec)  # map -> odom -> base_link, at each odom -> base_link
    assert "/pose: map -> odom -> base_link (/tf in map: corrected)" in summary.notes
    assert summary.read["map -> odom -> base_link (the /tf chain's poses)"] == STEPS
    assert_maps_the_room(rec)
    # --pose-from-tf odom: the raw chain
    import_rosbag(bag, tmp_path / "odom.mcap", pose_from_tf="odom")
    odom = open_recording(tmp_path / "odom.mcap").poses()
    assert odom["x"][5] == pytest.approx(to_odom(true_pose(5))[0], abs=1e-9)
    assert set(odom["frame_id"].to_list()) == {"odom"}


def test_a_tf_chain_that_never_connects_is_refused(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    bag = Robot(tmp_path / "tf.bag", ROSARIA).write()
    out = tmp_path / "x.mcap"
    assert main(["import", "rosbag", str(bag), "--out", str(out),
                 "--pose-from-tf", "world"]) == 2
    err = capsys.readouterr().err
    assert err == ("dflog import: error: --pose-from-tf world: the bag's /tf never connects "
                   "world to base_link (its transforms: odom -> base_link, base_link -> laser, "
                   "map -> odom)\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tf.bag"]


def test_a_p2os_sonar_array_imports_with_a_built_in_rig(tmp_path: Path) -> None:
    bag = Robot(tmp_path / "p2os.bag", {"/tf_static", "/scan", "/sonar", "/pose"}).write()
    out = tmp_path / "p2os.mcap"
    assert main(["import", "rosbag", str(bag), "--out", str(out), "--rig", "pioneer-3dx"]) == 0
    rec = open_recording(out)
    s12 = rec.sonar().filter(topic="/sonar/s12")["range_m"].to_numpy()  # a rear sonar
    np.testing.assert_allclose(s12, [sonar_range(k, 11) for k in range(STEPS)], atol=1e-12)
    assert set(rec.poses()["frame_id"].to_list()) == {"odom"}  # p2os's /pose: raw odometry
    assert "raw odometry" in rec.session["poses"]
    assert_maps_the_room(rec, in_odom=True)


def test_a_sonar_array_needs_a_rig_of_its_count(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    bag = Robot(tmp_path / "p2os.bag", {"/tf_static", "/scan", "/sonar", "/pose"},
                sonar_count=8).write()
    out = tmp_path / "x.mcap"
    assert main(["import", "rosbag", str(bag), "--out", str(out), "--rig", "pioneer-3at"]) == 2
    assert capsys.readouterr().err == (
        "dflog import: error: /sonar: a p2os_msgs/SonarArray of 8 ranges, but rig "
        "'pioneer-3at' has 16 sonars besides the Range topics' ones: give the rig of the robot "
        "that recorded it\n")
    with pytest.raises(DflogError, match=r"/sonar: a p2os_msgs/SonarArray holds ranges without "
                                          r"the sonars' geometry: give the ring with --rig"):
        import_rosbag(bag, out)
    assert main(["import", "rosbag", str(bag), "--out", str(out), "--rig", "pioneer-9"]) == 3
    assert "known" not in capsys.readouterr().err  # the rig's own line, tested with the rigs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p2os.bag"]


def test_pose2d_is_stamped_at_its_log_time(tmp_path: Path) -> None:
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "pose2d.bag"
    with Writer1(path) as writer:
        pose = writer.add_connection("/pose2d", "geometry_msgs/msg/Pose2D", typestore=store)
        scan = writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store)
        for k in range(3):
            t = T0 + k * 100_000_000
            writer.write(pose, t + 7, store.serialize_ros1(store.types["geometry_msgs/msg/Pose2D"](
                x=0.1 * k, y=0.0, theta=0.2 * k), "geometry_msgs/msg/Pose2D"))
            header = store.types["std_msgs/msg/Header"](
                seq=0, stamp=store.types["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                        nanosec=t % 10**9),
                frame_id="laser")
            writer.write(scan, t + 9, store.serialize_ros1(store.types["sensor_msgs/msg/LaserScan"](
                header=header, angle_min=-0.1, angle_max=0.1, angle_increment=0.1,
                time_increment=0.0, scan_time=0.1, range_min=0.02, range_max=8.0,
                ranges=np.ones(3, np.float32), intensities=np.zeros(0, np.float32)),
                "sensor_msgs/msg/LaserScan"))
    summary = import_rosbag(path, tmp_path / "pose2d.mcap")
    poses = open_recording(tmp_path / "pose2d.mcap").poses()
    assert poses["stamp_ns"].to_list() == [T0 + k * 100_000_000 + 7 for k in range(3)]
    assert poses["theta"].to_list() == pytest.approx([0.0, 0.2, 0.4])
    assert "/pose: /pose2d (geometry_msgs/Pose2D in odom: raw odometry)" in summary.notes


def test_dflog_info_names_each_pose_source(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bag = Robot(tmp_path / "both.bag", ROSARIA | {"/RosAria/pose"}).write()
    import_rosbag(bag, tmp_path / "both.mcap")
    assert main(["info", str(tmp_path / "both.mcap")]) == 0
    out = capsys.readouterr().out
    assert ("             from /pose = /amcl_pose (geometry_msgs/PoseWithCovarianceStamped in\n"
            "             map: corrected)\n"
            "             from /pose/pose = /RosAria/pose (nav_msgs/Odometry in odom: raw\n"
            "             odometry); rig odometry source imported\n") in out
