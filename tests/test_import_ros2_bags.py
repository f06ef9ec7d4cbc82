"""rosbag importer on single ROS 2 MCAP files (written by mcap_ros2): a dflog recording imports
as itself; a foreign bag imports by type or --map, its rig comes from the transforms, and it
builds a map of the room it was recorded in."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from dflog.errors import DflogError
from dflog.recording.messages import (
    INFO,
    ULTRASOUND,
    LaserScan,
    PoseStamped,
    Range,
    yaw_to_quaternion,
)
from dflog.recording.reader import open_recording
from dflog.recording.schemas import SCHEMAS
from dflog.recording.transforms import static_transforms
from dflog.recording.writer import RecordingWriter
from dflog.world.rig import load_rig
from recorders.importers.rosbag import import_rosbag, parse_mapping

REPO = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000
SEPARATOR = "=" * 80 + "\n"
ODOMETRY_SCHEMA = SEPARATOR.join([
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n",
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n",
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
    "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance\n",
    "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n",
    "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n",
    "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "MSG: geometry_msgs/TwistWithCovariance\nTwist twist\nfloat64[36] covariance\n",
    "MSG: geometry_msgs/Twist\nVector3 linear\nVector3 angular\n",
    "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
])


# ---------------------------------------------------------------------------------------------
# A dflog recording fed back


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Half a second of the paper robot: poses and truth at 10 Hz, the ring, one scan each."""
    rig = load_rig(REPO / "recorders" / "rigs" / "paper-robot.toml")
    laser = rig.laser
    path = tmp_path_factory.mktemp("dflog") / "session.mcap"
    with RecordingWriter(path, session={"environment": "env1"}, rig_text=rig.to_toml()) as w:
        w.write("/tf_static", static_transforms(rig, T0), T0)
        w.event(T0, INFO, "dflog.recorder", "start")
        for k in range(5):
            t = T0 + k * 100_000_000
            quaternion = yaw_to_quaternion(0.1 * k)
            w.write("/pose", PoseStamped(t, "map", 0.1 * k, 0.0, 0.0, *quaternion), t)
            w.write("/pose/truth", PoseStamped(t, "map", 0.1 * k, 0.01, 0.0, *quaternion), t)
            for i, sonar in enumerate(rig.sonars):
                ts = t + i * 7_000_000
                w.write(sonar.topic, Range(ts, sonar.frame_id, ULTRASOUND, sonar.field_of_view,
                                           sonar.min_range, sonar.max_range, 1.0 + 0.1 * i), ts)
            ranges = np.full(laser.beam_count, 2.0 + 0.1 * k, np.float32)
            ranges[3], ranges[5] = np.inf, np.nan
            w.write("/scan", LaserScan(
                t + 5, laser.frame_id, laser.step_angle(laser.first_step),
                laser.step_angle(laser.last_step), laser.angle_increment, 0.028 / 1024,
                laser.scan_period, laser.min_range, laser.max_range, ranges), t + 5)
    return path


def test_a_recording_imports_as_itself(recording: Path, tmp_path: Path) -> None:
    summary = import_rosbag(recording, tmp_path / "back.mcap")
    original, back = open_recording(recording), open_recording(tmp_path / "back.mcap")
    assert original.poses().equals(back.poses())
    assert original.poses("/pose/truth").equals(back.poses("/pose/truth"))
    assert original.sonar().equals(back.sonar())
    before, after = original.scans(), back.scans()
    assert np.array_equal(before.ranges, after.ranges, equal_nan=True)
    assert np.array_equal(before.stamp_ns, after.stamp_ns)
    assert np.array_equal(before.log_time_ns, after.log_time_ns)
    assert (before.angle_min, before.angle_increment, before.frame_id) == (
        after.angle_min, after.angle_increment, after.frame_id)
    assert back.events().filter(name="dflog.recorder")["msg"].to_list() == ["start"]
    assert summary.written["/scan"] == 5 and summary.written["/sonar/s7"] == 5
    assert not summary.skipped


def test_the_shipped_sample_imports_as_itself(tmp_path: Path) -> None:
    sample = REPO / "recordings" / "env1" / "env1.mcap"
    if not sample.is_file():
        pytest.skip(f"no sample recording at {sample}")
    summary = import_rosbag(sample, tmp_path / "back.mcap")
    original, back = open_recording(sample), open_recording(tmp_path / "back.mcap")
    for topic in ("/pose", "/pose/truth"):
        assert original.poses(topic).equals(back.poses(topic))
    assert original.sonar().equals(back.sonar())
    assert np.array_equal(original.scans().ranges, back.scans().ranges, equal_nan=True)
    # stations and all; the notes name the pose sources and say the recording's own /tf was
    # kept, as it was
    events = back.events()
    noted = events["name"] == "dflog.import"
    assert events.filter(noted)["msg"].to_list() == [
        "/pose: /pose (geometry_msgs/PoseStamped in map: corrected)",
        "/pose/truth: /pose/truth (geometry_msgs/PoseStamped in map: corrected)",
        "/tf: the bag's own (/tf), kept as it is; /pose drives no /tf"]
    assert original.events().equals(events.filter(~noted))
    assert list(original.messages(["/tf"])) == list(back.messages(["/tf"]))
    assert back.rig.firing == original.rig.firing
    assert not summary.skipped


def test_the_rig_built_from_a_recording_has_its_geometry(recording: Path,
                                                         tmp_path: Path) -> None:
    import_rosbag(recording, tmp_path / "back.mcap")
    rig, built = open_recording(recording).rig, open_recording(tmp_path / "back.mcap").rig
    for sonar, again in zip(rig.sonars, built.sonars, strict=True):
        assert (again.name, again.frame_id, again.topic) == (sonar.name, sonar.frame_id,
                                                               sonar.topic)
        assert (again.mount.x, again.mount.y, again.mount.yaw) == pytest.approx(
            (sonar.mount.x, sonar.mount.y, sonar.mount.yaw), abs=1e-9)
        assert again.beta == pytest.approx(sonar.beta, abs=1e-7)  # float32 on the wire
        assert (again.min_range, again.max_range) == pytest.approx(
            (sonar.min_range, sonar.max_range), abs=1e-6)
    assert built.firing.order == rig.firing.order
    assert built.firing.spacing == pytest.approx(0.007)  # the test's sonars fire 7 ms apart
    laser, again = rig.laser, built.laser
    assert again.frame_id == laser.frame_id and again.mount == laser.mount
    assert again.steps_per_turn == laser.steps_per_turn and again.beam_count == laser.beam_count
    assert again.step_angle(again.first_step) == pytest.approx(
        laser.step_angle(laser.first_step))
    assert (again.min_range, again.max_range) == (0.02, 5.6)


# ---------------------------------------------------------------------------------------------
# A foreign bag: a robot driving through a 6 x 4 m room


ROOM_X, ROOM_Y = 6.0, 4.0
LASER_MOUNT = (0.1, 0.05, 0.0)  # base_link -> laser_mount -> base_laser, composed by hand
SONAR_MOUNT = (0.2, 0.0, 0.0)
BEAMS = 181
LASER_MAX = 8.0


def room_range(x: float, y: float, angle: np.ndarray) -> np.ndarray:
    """Distance from (x, y) along each angle to the walls of the room [0, 6] x [0, 4]."""
    cos, sin = np.cos(angle), np.sin(angle)
    with np.errstate(divide="ignore"):
        tx = np.where(cos > 0, (ROOM_X - x) / cos, np.where(cos < 0, -x / cos, np.inf))
        ty = np.where(sin > 0, (ROOM_Y - y) / sin, np.where(sin < 0, -y / sin, np.inf))
    return np.minimum(tx, ty)


def header(t_ns: int, frame: str) -> dict:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000},
            "frame_id": frame}


def transform(t_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> dict:
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return {"header": header(t_ns, parent), "child_frame_id": child,
            "transform": {"translation": {"x": x, "y": y, "z": 0.3},
                          "rotation": {"x": qx, "y": qy, "z": qz, "w": qw}}}


def robot_x(t_s: float) -> float:
    return 1.0 + t_s  # 1 m/s along y = 2 from x = 1 to x = 5


@pytest.fixture(scope="module")
def foreign_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("ros2") / "room.mcap"
    angles = -math.pi / 2 + np.arange(BEAMS) * math.pi / 180
    with open(path, "wb") as stream:
        writer = Ros2Writer(stream)
        scan = writer.register_msgdef("sensor_msgs/msg/LaserScan",
                                      SCHEMAS["sensor_msgs/msg/LaserScan"])
        sonar = writer.register_msgdef("sensor_msgs/msg/Range", SCHEMAS["sensor_msgs/msg/Range"])
        tf = writer.register_msgdef("tf2_msgs/msg/TFMessage", SCHEMAS["tf2_msgs/msg/TFMessage"])
        odometry = writer.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY_SCHEMA)
        chatter = writer.register_msgdef("std_msgs/msg/String", "string data\n")
        writer.write_message("/tf", tf, {"transforms": [
            transform(T0, "base_link", "laser_mount", 0.1, 0.0, math.pi / 2),
            transform(T0, "laser_mount", "base_laser", 0.05, 0.0, -math.pi / 2),
            transform(T0, "base_link", "us_front", *SONAR_MOUNT)]}, T0)
        writer.write_message("/chatter", chatter, {"data": "hello"}, T0)
        for k in range(81):  # odometry at 20 Hz, 4 s
            t = T0 + k * 50_000_000
            x = robot_x(k * 0.05)
            qx, qy, qz, qw = yaw_to_quaternion(0.0)
            pose = {"pose": {"position": {"x": x, "y": 2.0, "z": 0.0},
                             "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}},
                    "covariance": [0.0] * 36}
            twist = {"twist": {"linear": {"x": 1.0, "y": 0.0, "z": 0.0},
                               "angular": {"x": 0.0, "y": 0.0, "z": 0.0}},
                     "covariance": [0.0] * 36}
            writer.write_message("/odom", odometry, {
                "header": header(t, "odom"), "child_frame_id": "base_link", "pose": pose,
                "twist": twist}, t)
            writer.write_message("/tf", tf, {"transforms": [
                transform(t, "odom", "base_link", x, 2.0, 0.0)]}, t)
            if k % 2 == 1 and k < 80:  # scans and sonar at 10 Hz, inside the odometry
                lx = x + LASER_MOUNT[0]
                ranges = room_range(lx, 2.0 + LASER_MOUNT[1], angles)
                ranges[ranges > LASER_MAX] = np.inf
                writer.write_message("/base_scan", scan, {
                    "header": header(t, "base_laser"), "angle_min": -math.pi / 2,
                    "angle_max": math.pi / 2, "angle_increment": math.pi / 180,
                    "time_increment": 0.0, "scan_time": 0.1, "range_min": 0.05,
                    "range_max": LASER_MAX, "ranges": ranges.astype(np.float32).tolist(),
                    "intensities": []}, t)
                writer.write_message("/ultrasound/front", sonar, {
                    "header": header(t, "us_front"), "radiation_type": ULTRASOUND,
                    "field_of_view": 0.5, "min_range": 0.02, "max_range": 4.0,
                    "range": ROOM_X - (x + SONAR_MOUNT[0])}, t)
        writer.finish()
    return path


@pytest.fixture(scope="module")
def imported_room(foreign_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple:
    out = tmp_path_factory.mktemp("room") / "room-rec.mcap"
    summary = import_rosbag(foreign_bag, out)
    return summary, open_recording(out)


def test_a_foreign_bag_imports_by_type(imported_room: tuple) -> None:
    summary, rec = imported_room
    assert summary.written["/scan"] == 40 and summary.written["/pose"] == 81
    assert summary.written["/sonar/front"] == 40
    assert summary.skipped["messages on unmapped /chatter"] == 1
    assert summary.read["/tf (transforms)"] == 82
    assert any("/chatter (std_msgs/msg/String, 1 messages)" in n for n in summary.notes)
    poses = rec.poses()
    assert poses["x"].to_list()[:3] == [1.0, 1.05, 1.1]
    assert set(poses["frame_id"].to_list()) == {"odom"}
    scans = rec.scans()
    assert scans.frame_id == "base_laser" and scans.ranges.shape == (40, 181)
    # Beam 90 looks along +x from the laser at x = 1.05 + 0.1 (the first scan): 4.85 m.
    assert scans.ranges[0, 90] == pytest.approx(ROOM_X - 1.15, abs=1e-5)
    assert rec.sonar()["range_m"][0] == pytest.approx(ROOM_X - 1.25, abs=1e-6)


def test_the_rig_comes_from_the_transforms(imported_room: tuple) -> None:
    _, rec = imported_room
    laser, (sonar,) = rec.rig.laser, rec.rig.sonars
    assert (laser.mount.x, laser.mount.y, laser.mount.yaw) == pytest.approx(LASER_MOUNT,
                                                                             abs=1e-12)
    assert (laser.min_range, laser.max_range, laser.scan_period) == (0.05, 8.0, 0.1)
    assert (laser.front_step, laser.steps_per_turn, laser.beam_count) == (90, 360, 181)
    assert (sonar.name, sonar.frame_id) == ("front", "us_front")
    assert (sonar.mount.x, sonar.mount.y, sonar.mount.yaw) == pytest.approx(SONAR_MOUNT)
    assert sonar.beta == pytest.approx(0.25)
    assert (sonar.min_range, sonar.max_range) == (0.02, 4.0)
    frames = {(t.frame_id, t.child_frame_id): (t.x, t.y) for t in rec.transforms()}
    assert sorted(frames) == [("base_link", "base_laser"), ("base_link", "us_front")]
    assert frames[("base_link", "base_laser")] == pytest.approx((0.1, 0.05))


def test_map_arguments_give_the_same_recording(foreign_bag: Path, imported_room: tuple,
                                               tmp_path: Path) -> None:
    mapping = parse_mapping(["/base_scan=/scan", "/odom=/pose", "/ultrasound/front=/sonar/front"])
    import_rosbag(foreign_bag, tmp_path / "mapped.mcap", mapping)
    _, automatic = imported_room
    mapped = open_recording(tmp_path / "mapped.mcap")
    assert mapped.poses().equals(automatic.poses())
    assert mapped.sonar().equals(automatic.sonar())
    assert np.array_equal(mapped.scans().ranges, automatic.scans().ranges)
    renamed = tmp_path / "renamed.mcap"
    import_rosbag(foreign_bag, renamed, parse_mapping(["/ultrasound/front=/sonar/s4"]))
    assert open_recording(renamed).rig.sonars[0].name == "s4"


def test_the_foreign_bag_builds_a_map_of_the_room(imported_room: tuple) -> None:
    from analysis import BuildConfig, build_maps

    _, rec = imported_room
    config = BuildConfig(resolution=0.05, snapshot="end", extent=(-0.5, -0.5, 6.5, 4.5))
    grid = build_maps(rec, config).grids["laser"]
    frame = grid.frame
    rows, cols = np.nonzero((grid.prob > 0.9) & grid.known)
    x = frame.origin_x + (cols + 0.5) * frame.resolution
    y = frame.origin_y + (rows + 0.5) * frame.resolution
    to_wall = np.minimum.reduce([np.abs(x), np.abs(x - ROOM_X), np.abs(y), np.abs(y - ROOM_Y)])
    assert rows.size > 200
    assert np.mean(to_wall <= 0.1) > 0.95
    # The band the robot drove along is free.
    row = int((2.0 - frame.origin_y) / frame.resolution)
    start, stop = (int((v - frame.origin_x) / frame.resolution) for v in (2.0, 4.5))
    assert np.all(grid.prob[row, start:stop] < 0.1)


# ---------------------------------------------------------------------------------------------
# Bad input


def test_bad_mappings_are_refused(foreign_bag: Path, recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    with pytest.raises(DflogError, match="expected TOPIC=CHANNEL"):
        parse_mapping(["base_scan=/scan"])
    with pytest.raises(DflogError, match="the bag has no topic /nope"):
        import_rosbag(foreign_bag, out, {"/nope": "/scan"})
    with pytest.raises(DflogError, match="/odom carries nav_msgs/msg/Odometry, but /scan takes"):
        import_rosbag(foreign_bag, out, {"/odom": "/scan"})
    with pytest.raises(DflogError, match="/chatter is no dflog channel"):
        import_rosbag(foreign_bag, out, {"/odom": "/chatter"})
    with pytest.raises(DflogError, match="two topics map to /pose"):
        import_rosbag(recording, out, {"/pose": "/pose", "/pose/truth": "/pose"})
    paper_robot = load_rig(REPO / "recorders" / "rigs" / "paper-robot.toml")
    with pytest.raises(DflogError, match=r"--rig: /base_scan -> /scan: .* 'base_laser'"):
        import_rosbag(foreign_bag, out, rig=paper_robot)
    assert not out.exists()


def test_unreadable_bags_are_refused(foreign_bag: Path, tmp_path: Path) -> None:
    text = tmp_path / "text.mcap"
    text.write_text("not a bag\n")
    with pytest.raises(DflogError, match=r"text\.mcap: not an MCAP file"):
        import_rosbag(text, tmp_path / "x.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(foreign_bag.read_bytes()[:5000])
    with pytest.raises(DflogError, match=r"ends without an MCAP footer .* run `dflog recover"):
        import_rosbag(cut, tmp_path / "x.mcap")
    with pytest.raises(DflogError, match="cannot open the bag"):
        import_rosbag(tmp_path / "missing.mcap", tmp_path / "x.mcap")
