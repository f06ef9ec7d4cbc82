"""The robot's motion, and simulated sessions end to end: channels, rates, times, determinism."""

from __future__ import annotations

import itertools
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from dflog.app import cli
from dflog.errors import ConfigError
from dflog.recording.messages import quaternion_to_yaw
from dflog.recording.reader import open_recording
from dflog.world.environments import resolve_environment
from recorders.sim.motion import RoutePlanner, follow_path, stop_and_go
from recorders.sim.session import simulate, start_time_ns
from recorders.sim.world import World

# A 4 x 3 m room with a 1.5 m window in its north wall and a box; the robot starts at
# (2.025, 1.025) facing north, 1.975 m short of the window.
ROOM = """
[blueprint]
name = "test-room"
start_cell = [50, 30]
start_theta_deg = 90.0

[frame]
origin_x = -0.5
origin_y = -0.5
resolution = 0.05
width = 100
height = 80

[[feature]]
name = "walls"
kind = "segment"
material = "wall"
points = [[1.0, 3.0], [0.0, 3.0], [0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [2.5, 3.0]]

[[feature]]
name = "window"
kind = "segment"
material = "glass"
points = [[1.0, 3.0], [2.5, 3.0]]

[[feature]]
name = "box"
kind = "polygon"
material = "obstacle"
points = [[3.2, 0.4], [3.6, 0.4], [3.6, 0.8], [3.2, 0.8]]

[[station]]
x = 2.025
y = 1.025
theta_deg = 90.0

[[station]]
x = 1.0
y = 1.5
theta_deg = 180.0

[[path]]
name = "across"
waypoints = [[1.0, 1.0], [3.0, 1.0]]
"""


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("env") / "room.toml"
    path.write_text(ROOM, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def continuous(room: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "continuous.mcap"
    simulate(room, out, seed=3, duration=10.0)
    return out


@pytest.fixture(scope="module")
def stations(room: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "stations.mcap"
    simulate(room, out, seed=3, stations=True)
    return out


# --- motion -------------------------------------------------------------------------------------

def test_follow_path_turns_then_drives_at_constant_speed() -> None:
    motion = follow_path((0.0, 0.0, 0.0), np.array([[1.0, 0.0], [1.0, 1.0]]), speed=0.5,
                         turn_rate=1.0)
    # 2 s to (1, 0), pi/2 s turning left, 2 s to (1, 1).
    np.testing.assert_allclose(motion.times, [0.0, 2.0, 2.0 + math.pi / 2, 4.0 + math.pi / 2])
    np.testing.assert_allclose(motion.pose_at(1.0), [0.5, 0.0, 0.0])
    np.testing.assert_allclose(motion.pose_at(2.0 + math.pi / 4), [1.0, 0.0, math.pi / 4])
    np.testing.assert_allclose(motion.pose_at(3.0 + math.pi / 2), [1.0, 0.5, math.pi / 2])
    assert motion.stops == ()


def test_follow_path_for_a_duration_goes_back_and_forth() -> None:
    motion = follow_path((0.0, 0.0, 0.0), np.array([[1.0, 0.0], [2.0, 0.0]]), speed=1.0,
                         turn_rate=math.pi, duration=5.5)
    assert motion.duration == pytest.approx(5.5)
    # Out to x = 2 at t = 2, a half turn (1 s), back to x = 1 at t = 4, a half turn, out again.
    np.testing.assert_allclose(motion.pose_at(3.5)[:2], [1.5, 0.0])
    assert abs(motion.pose_at(3.5)[2]) == pytest.approx(math.pi)
    np.testing.assert_allclose(motion.pose_at(5.5), [1.5, 0.0, 0.0], atol=1e-12)


def test_stop_and_go_places_the_robot_near_each_station() -> None:
    planned = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, math.pi / 2]])
    motion = stop_and_go((0.0, 0.0, 0.0), planned, np.random.default_rng(0), dwell=2.0,
                         speed=1.0, turn_rate=1.0, placement_sigma=0.0, heading_sigma=0.0)
    first, second = motion.stops
    assert (first.begin_s, first.end_s) == (0.0, 2.0)
    # 3 m at 1 m/s, then a quarter turn at 1 rad/s.
    assert second.begin_s == pytest.approx(5.0 + math.pi / 2)
    assert second.end_s == pytest.approx(7.0 + math.pi / 2)
    assert second.true_pose == pytest.approx((3.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(motion.pose_at(4.0), [2.0, 0.0, 0.0])


def test_stop_and_go_placement_error_is_small_and_seeded() -> None:
    planned = np.array([[1.0, 1.0, 0.0]] * 200)
    motion = stop_and_go((0.0, 0.0, 0.0), planned, np.random.default_rng(4))
    errors = np.array([np.subtract(s.true_pose, s.entered_pose) for s in motion.stops])
    assert all(s.entered_pose == (1.0, 1.0, 0.0) for s in motion.stops)
    assert errors[:, :2].std() == pytest.approx(0.015, rel=0.15)
    assert errors[:, 2].std() == pytest.approx(math.radians(1.0), rel=0.15)
    again = stop_and_go((0.0, 0.0, 0.0), planned, np.random.default_rng(4))
    assert again.stops == motion.stops


def fence() -> World:
    """A 2 m wall along x = 0 from y = -1 to y = 1."""
    from dflog.world.blueprint import Feature

    return World.from_features([Feature("segment", "wall", np.array([[0.0, -1.0], [0.0, 1.0]]),
                                        "fence")])


def route_length(start: np.ndarray, waypoints: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.vstack([start, waypoints]), axis=0).T).sum())


def test_route_goes_round_a_wall_keeping_clear_of_it() -> None:
    start = np.array([-1.0, 0.0])
    route = RoutePlanner(fence(), clearance=0.3).route(start, np.array([1.0, 0.0]))
    np.testing.assert_array_equal(route[-1], [1.0, 0.0])
    polyline = np.vstack([start, route])
    samples = np.vstack([a + np.linspace(0, 1, 50)[:, None] * (b - a)
                         for a, b in itertools.pairwise(polyline)])
    assert fence().clearance(samples).min() > 0.29
    # The shortest such route: tangent to the 0.3 m circle round a wall end, 2 x 1.382 m,
    # plus 114.5 deg of arc over it, 0.6 m: 3.36 m; the grid route is a little longer.
    assert 3.36 < route_length(start, route) < 3.6


def test_route_keeps_its_clearance_from_a_thick_walls_faces() -> None:
    # The same fence 0.12 m thick: the planner keeps 0.3 m from its faces, so 0.36 m from its
    # centre line (the world's clearance is already measured to the faces: nothing takes t/2
    # off it again).
    from dflog.world.blueprint import Feature

    wall = World.from_features([Feature("segment", "wall", np.array([[0.0, -1.0], [0.0, 1.0]]),
                                        "fence")], thickness=0.12)
    start = np.array([-1.0, 0.0])
    route = RoutePlanner(wall, clearance=0.3).route(start, np.array([1.0, 0.0]))
    polyline = np.vstack([start, route])
    samples = np.vstack([a + np.linspace(0, 1, 50)[:, None] * (b - a)
                         for a, b in itertools.pairwise(polyline)])
    assert wall.clearance(samples).min() > 0.29
    assert fence().clearance(samples).min() > 0.35


def test_route_is_straight_when_nothing_is_in_the_way() -> None:
    route = RoutePlanner(fence()).route(np.array([1.0, -2.0]), np.array([1.0, 2.0]))
    np.testing.assert_array_equal(route, [[1.0, 2.0]])


def test_no_route_into_a_closed_box() -> None:
    from dflog.world.blueprint import Feature

    box = Feature("polygon", "wall", np.array([[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]),
                  "box")
    with pytest.raises(ConfigError, match=r"no route from \(0.00, 0.00\) to \(3.00, 3.00\)"):
        RoutePlanner(World.from_features([box])).route(np.zeros(2), np.array([3.0, 3.0]))


def test_stop_and_go_drives_round_obstacles() -> None:
    planned = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    motion = stop_and_go((-1.0, 0.0, 0.0), planned, np.random.default_rng(1), world=fence())
    samples = motion.pose_at(np.linspace(0.0, motion.duration, 2000))[:, :2]
    assert fence().clearance(samples).min() > 0.25
    assert motion.stops[1].true_pose[0] == pytest.approx(1.0, abs=0.06)


# --- sessions -----------------------------------------------------------------------------------

def test_continuous_channels_run_at_their_nominal_rates(continuous: Path) -> None:
    rec = open_recording(continuous)
    t0 = start_time_ns(3)
    # 10 s: scans every 28 ms whose 28 ms fit (357), one sonar every 49 ms (204: s1 fires 30
    # times, the others 29), poses at 50 Hz from 0 to 10 s inclusive (501), each with its /tf.
    counts = {topic: info.message_count for topic, info in rec.channels.items()}
    assert counts == {"/scan": 357, "/pose": 501, "/pose/truth": 501, "/tf": 501,
                      "/tf_static": 1,
                      "/sonar/s1": 30, **{f"/sonar/s{k}": 29 for k in range(2, 8)}}
    scans = rec.scans()
    np.testing.assert_array_equal(scans.stamp_ns, t0 + 28_000_000 * np.arange(357))
    sonar = rec.sonar()
    np.testing.assert_array_equal(sonar["stamp_ns"].to_numpy(), t0 + 49_000_000 * np.arange(204))
    assert sonar["topic"].to_list()[:8] == [f"/sonar/s{k}" for k in (1, 2, 3, 4, 5, 6, 7, 1)]
    poses = rec.poses()
    np.testing.assert_array_equal(poses["stamp_ns"].to_numpy(), t0 + 20_000_000 * np.arange(501))


def test_log_time_is_stamp_plus_a_small_latency(continuous: Path) -> None:
    rec = open_recording(continuous)
    scans = rec.scans()
    delay = scans.log_time_ns - scans.stamp_ns
    assert delay.min() >= 30_000_000 and delay.max() < 30_500_000  # scan + 2 ms transfer
    sonar = rec.sonar()
    delay = (sonar["log_time_ns"] - sonar["stamp_ns"]).to_numpy()
    assert delay.min() >= 5_200_000 and delay.max() < 5_700_000  # R### at 9600 baud


def test_laser_scan_geometry_and_error_codes(continuous: Path) -> None:
    scans = open_recording(continuous).scans()
    assert scans.ranges.shape == (357, 682)
    assert scans.angle_min == pytest.approx((44 - 384) * 2 * math.pi / 1024)
    assert scans.angle_increment == pytest.approx(2 * math.pi / 1024)
    assert scans.time_increment == pytest.approx(0.028 / 1024)
    assert scans.scan_time == pytest.approx(0.028)
    finite = scans.ranges[np.isfinite(scans.ranges)]
    assert finite.min() >= 0.02 and finite.max() <= 5.6
    assert np.isposinf(scans.ranges).any() and np.isnan(scans.ranges).any()


def test_glass_seen_by_sonar_and_missed_by_laser(continuous: Path) -> None:
    rec = open_recording(continuous)
    # The first scan and the first s4 reading are taken at the start pose, facing the window:
    # the front sonar (0.2 m ahead, at y 1.225) hears the glass's face, y 2.95 (the room's walls
    # are the default 0.1 m thick), 1.725 m away (67.9 in); the front laser beams mostly pass
    # through both its faces into the open.
    s4 = rec.sonar().filter(topic="/sonar/s4")["range_m"].to_numpy()
    assert abs(s4[0] / 0.0254 - 68) <= 1
    front = rec.scans().ranges[0, 384 - 44 - 20:384 - 44 + 21]
    assert np.isposinf(front).mean() > 0.75


@pytest.mark.parametrize("mode", ["continuous", "stations"])
def test_every_pose_has_its_tf_at_the_same_times(mode: str, request: pytest.FixtureRequest,
                                                 ) -> None:
    rec = open_recording(request.getfixturevalue(mode))
    poses = rec.poses()
    tfs = [(log_ns, message) for topic, log_ns, message in rec.messages(["/tf"])]
    assert len(tfs) == len(poses) == rec.channels["/pose"].message_count > 0
    assert all(len(tf.transforms) == 1 for _, tf in tfs)
    transforms = [tf.transforms[0] for _, tf in tfs]
    # map -> base_link: the pose's own frame (that of the grids dflog build writes) to the
    # rig's base frame, whose /tf_static carries every sensor
    assert {(t.frame_id, t.child_frame_id) for t in transforms} == {("map", "base_link")}
    assert set(poses["frame_id"].to_list()) == {"map"}
    assert [log_ns for log_ns, _ in tfs] == poses["log_time_ns"].to_list()
    assert [t.stamp_ns for t in transforms] == poses["stamp_ns"].to_list()
    assert [t.x for t in transforms] == poses["x"].to_list()
    assert [t.y for t in transforms] == poses["y"].to_list()
    assert [quaternion_to_yaw(t.qx, t.qy, t.qz, t.qw) for t in transforms] == \
        poses["theta"].to_list()
    assert all(t.z == 0.0 for t in transforms)
    # the operator's station (or the odometry) drives /tf, not the simulator's truth
    truth = rec.poses("/pose/truth")
    if mode == "stations":
        at_poses = np.isin(truth["stamp_ns"].to_numpy(), poses["stamp_ns"].to_numpy())
        assert [t.x for t in transforms] != truth["x"].to_numpy()[at_poses].tolist()
    assert {t.child_frame_id for t in rec.transforms()} >= {"laser", "sonar_s1"}
    assert {t.frame_id for t in rec.transforms()} == {"base_link"}


def test_tf_static_and_file_records(continuous: Path) -> None:
    rec = open_recording(continuous)
    transforms = {t.child_frame_id: t for t in rec.transforms()}
    assert set(transforms) == {f"sonar_s{k}" for k in range(1, 8)} | {"laser"}
    s1 = transforms["sonar_s1"]
    assert (s1.frame_id, s1.x, s1.y) == ("base_link", 0.0, -0.2)
    assert (s1.qz, s1.qw) == pytest.approx((-math.sqrt(0.5), math.sqrt(0.5)))
    session = rec.session
    assert session["environment"] == "test-room"
    assert session["seed"] == "3"
    assert session["mode"] == "continuous"
    assert session["start_time_ns"] == str(start_time_ns(3))
    assert rec.rig.name == "paper-robot"
    assert rec.blueprint.name == "test-room"


def test_stations_read_only_while_stopped(stations: Path) -> None:
    rec = open_recording(stations)
    events = rec.events()
    assert events["msg"].to_list() == ["begin 0", "end 0", "begin 1", "end 1"]
    assert set(events["name"].to_list()) == {"dflog.station"}
    bounds = events["stamp_ns"].to_numpy().reshape(-1, 2)
    within = [(begin, end) for begin, end in bounds]

    def inside(stamps: np.ndarray) -> bool:
        return all(any(b <= s <= e for b, e in within) for s in stamps)

    scans = rec.scans()
    sonar = rec.sonar()
    poses = rec.poses()
    assert inside(scans.stamp_ns) and inside(sonar["stamp_ns"].to_numpy())
    assert inside(poses["stamp_ns"].to_numpy())
    # 3 s stops, readings from 0.25 s after the stop: ~98 scans and ~56 sonar readings each.
    assert 2 * 95 <= len(scans.stamp_ns) <= 2 * 99
    assert 2 * 54 <= len(sonar) <= 2 * 57
    # /pose is the station the operator enters; /pose/truth runs all along, also while driving.
    entered = np.unique(poses.select("x", "y").to_numpy(), axis=0)
    np.testing.assert_allclose(entered, [[1.0, 1.5], [2.025, 1.025]])
    truth = rec.poses("/pose/truth")
    assert len(truth) > len(poses)


def test_same_seed_same_bytes(room: Path, tmp_path: Path) -> None:
    first, again, other = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    simulate(room, first, seed=5, duration=2.0)
    simulate(room, again, seed=5, duration=2.0)
    simulate(room, other, seed=6, duration=2.0)
    assert first.read_bytes() == again.read_bytes()
    assert first.read_bytes() != other.read_bytes()


def test_cli_simulate_prints_a_summary(room: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    assert cli.main(["simulate", str(room), "--out", str(out), "--duration", "1"]) == 0
    printed = capsys.readouterr().out
    assert f"{out}: test-room, continuous, seed 1, 1.0 s simulated" in printed
    assert re.search(r"\n +/scan +35\n", printed)  # floor(0.972 / 0.028) + 1 scans
    assert out.stat().st_size > 0


TWO_SONARS = """
[rig]
name = "pair"
base_frame = "base_link"

[[sonar]]
name = "left"
frame = "sonar_left"
x = 0.0
y = 0.1
yaw_deg = 90.0
beta_deg = 10.0
min_range = 0.1524
max_range = 6.4516

[[sonar]]
name = "right"
frame = "sonar_right"
x = 0.0
y = -0.1
yaw_deg = -90.0
beta_deg = 10.0
min_range = 0.1524
max_range = 6.4516

[sonar_firing]
order = ["right", "left"]
spacing_s = 0.1

[odometry]
source = "simulated"
"""


def test_another_rig_gives_its_own_channels(room: Path, tmp_path: Path) -> None:
    rig = tmp_path / "pair.toml"
    rig.write_text(TWO_SONARS, encoding="utf-8")
    summary = simulate(room, tmp_path / "pair.mcap", seed=2, duration=1.0, rig=rig)
    # Slots every 0.1 s whose 0.1 s fit in 1 s: 10, fired right, left, right, ...
    assert summary.messages == {"/tf_static": 1, "/pose": 51, "/tf": 51, "/pose/truth": 51,
                                "/sonar/right": 5, "/sonar/left": 5}
    sonar = open_recording(summary.path).sonar()
    assert sonar["frame_id"].to_list()[:2] == ["sonar_right", "sonar_left"]
    assert sonar["field_of_view"].to_numpy() == pytest.approx(math.radians(20.0))
    # Facing north from (2.025, 1.025) at t = 0, the right sonar (x + 0.1 m, facing east) hears
    # the east wall's face, x 3.95 (walls 0.1 m thick), 1.825 m away (71.9 in); at t = 0.1 s,
    # turned 0.06 rad towards the first waypoint, the left one's 10 deg cone still holds the ray
    # square to the west wall's face, x 0.05, 1.875 m away (73.8 in): the nearest echo.
    first, second = sonar["range_m"].to_numpy()[:2] / 0.0254
    assert abs(first - 72) <= 1 and abs(second - 74) <= 1


@pytest.mark.parametrize(("arguments", "expected"), [
    (["--seed", "-1"], "seed -1: expected an integer >= 0"),
    (["--duration", "0"], "duration 0.0 s: expected a positive number of seconds"),
    (["--duration", "nan"], "duration nan s: expected a positive number of seconds"),
    (["--duration", "1e12"], "duration 1e+12 s: expected at most 86400 s (a day); the simulator "
                             "holds every reading time of the session in memory"),
])
def test_cli_bad_input_is_one_line(room: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str], arguments: list[str],
                                   expected: str) -> None:
    out = tmp_path / "bad.mcap"
    assert cli.main(["simulate", str(room), "--out", str(out), *arguments]) == 2
    assert capsys.readouterr().err.strip() == f"dflog simulate: error: {expected}"


def test_a_raster_blueprint_cannot_be_simulated(tmp_path: Path) -> None:
    raster = ROOM.split("[[feature]]")[0] + '[raster]\nrows = [' + ", ".join(
        ['"' + "." * 100 + '"'] * 80) + "]\n"
    path = tmp_path / "raster.toml"
    path.write_text(raster, encoding="utf-8")
    with pytest.raises(ConfigError, match="no vector features"):
        simulate(path, tmp_path / "x.mcap", seed=1)


@pytest.mark.parametrize(("edit", "mode", "expected"), [
    # the start cell's centre (0.025, 0.025) lies in the corner of the 0.1 m thick walls
    (("start_cell = [50, 30]", "start_cell = [10, 10]"), {"stations": True},
     r"blueprint\.start_cell: the robot stands at \(0\.03, 0\.03\), 0\.00 m from"),
    # the second station in the box
    (("x = 1.0\ny = 1.5", "x = 3.4\ny = 0.6"), {"stations": True},
     r"station\[1\]: the robot stands at \(3\.40, 0\.60\), 0\.00 m from the nearest feature; "
     r"its sensors reach 0\.20 m"),
    # the path's second waypoint, 0.15 m above the box's top: the sonars would be inside it
    (("[3.0, 1.0]]", "[3.4, 0.95]]"), {"duration": 1.0},
     r"path\[0\]\.waypoints\[1\]: the robot passes at \(3\.40, 0\.95\), 0\.15 m"),
])
def test_the_robot_never_stands_in_or_drives_through_a_feature(
        tmp_path: Path, edit: tuple[str, str], mode: dict, expected: str) -> None:
    old, new = edit
    assert old in ROOM
    path = tmp_path / "tight.toml"
    path.write_text(ROOM.replace(old, new, 1), encoding="utf-8")
    out = tmp_path / "x.mcap"
    with pytest.raises(ConfigError, match=r"^" + re.escape(str(path)) + ": " + expected):
        simulate(path, out, seed=1, **mode)
    assert not out.exists()


def test_an_interrupted_simulation_leaves_no_file(room: Path, tmp_path: Path) -> None:
    out = tmp_path / "cut.mcap"

    def interrupt(done: int, total: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        simulate(room, out, seed=1, duration=10.0, progress=interrupt)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("environment", ["env1", "env2", "env3", "env4", "env5", "env6"])
def test_shipped_recordings_match_their_blueprint_and_rig(environment: str) -> None:
    from dflog.world.blueprint import load_blueprint
    from dflog.world.rig import load_rig
    from recorders.sim.session import DEFAULT_RIG

    blueprint_path = resolve_environment(environment)
    rec = open_recording(blueprint_path.parent / f"{environment}.mcap")
    stale = f"{environment}.mcap is stale: regenerate it as recordings/REGENERATE.md says"
    assert rec.blueprint == load_blueprint(blueprint_path), stale
    assert rec.rig == load_rig(DEFAULT_RIG), stale
    assert rec.session["mode"] == "stations" and rec.session["seed"] == "1"



def _shipped(environment: str) -> Path:
    return resolve_environment(environment).parent / f"{environment}.mcap"


def _rerun(*args: str) -> subprocess.CompletedProcess[str]:
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(rerun), *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "CI": "1"})


@pytest.mark.parametrize("environment", ["env1", "env2", "env3", "env4"])
def test_rerun_mcap_check_finds_no_problem_in_a_shipped_recording(environment: str) -> None:
    path = _shipped(environment)
    result = _rerun("mcap", "check", "--full", str(path))
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()
            if line.startswith(("ok ", "warn", "error", "fail"))]
    assert len(rows) == len(open_recording(path).channels) == 13
    assert all(row[0] == "ok" and row[-1] == "—" for row in rows), result.stdout


def test_rerun_mcap_convert_shows_sonar_as_time_series_and_the_pose(tmp_path: Path) -> None:
    path = _shipped("env1")
    rrd = tmp_path / "env1.rrd"
    assert _rerun("mcap", "convert", str(path), "-o", str(rrd)).returncode == 0
    printed = _rerun("rrd", "print", str(rrd))
    assert printed.returncode == 0, printed.stderr
    rows: dict[tuple[str, str], int] = {}
    for match in re.finditer(r"with (\d+) rows .* - (/\S+) - data columns: \[(.*)\]",
                             printed.stdout):
        key = (match[2], match[3])
        rows[key] = rows.get(key, 0) + int(match[1])
    counts = {topic: info.message_count for topic, info in open_recording(path).channels.items()}
    for k in range(1, 8):  # one scalar per reading of each sonar
        assert rows[(f"/sonar/s{k}", "Scalars:scalars")] == counts[f"/sonar/s{k}"]
    poses = "CoordinateFrame:frame InstancePoses3D:quaternions InstancePoses3D:translations"
    assert rows[("/pose", poses)] == counts["/pose"] == 1650
    assert rows[("/pose/truth", poses)] == counts["/pose/truth"]


@pytest.mark.parametrize("environment", ["env1", "env2", "env3", "env4"])
def test_mcap_ros2_decodes_a_shipped_recording_to_what_the_reader_returns(
        environment: str) -> None:
    path = _shipped(environment)
    by_topic: dict[str, list[tuple[int, object]]] = {}
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        for _, channel, message, ros in reader.iter_decoded_messages(log_time_order=False):
            by_topic.setdefault(channel.topic, []).append((message.log_time, ros))
    rec = open_recording(path)
    assert sorted(by_topic) == sorted(rec.channels)
    assert sum(map(len, by_topic.values())) == sum(1 for _ in rec.messages())

    def stamp(ros: object) -> int:
        return ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec

    scans, ros_scans = rec.scans(), by_topic["/scan"]
    assert scans.log_time_ns.tolist() == [log_time for log_time, _ in ros_scans]
    assert scans.stamp_ns.tolist() == [stamp(ros) for _, ros in ros_scans]
    expected = np.array([ros.ranges for _, ros in ros_scans], np.float32)
    assert scans.ranges.tobytes() == expected.tobytes()  # bit for bit, NaN and +inf included
    first = ros_scans[0][1]
    assert (scans.frame_id, scans.angle_min, scans.angle_increment, scans.range_max) == (
        first.header.frame_id, first.angle_min, first.angle_increment, first.range_max)

    sonar = rec.sonar()
    for k in range(1, 8):
        topic = f"/sonar/s{k}"
        ours = sonar.filter(topic=topic).sort("log_time_ns")
        theirs = by_topic[topic]
        assert ours["log_time_ns"].to_list() == [log_time for log_time, _ in theirs]
        assert ours["stamp_ns"].to_list() == [stamp(ros) for _, ros in theirs]
        assert ours["frame_id"].to_list() == [ros.header.frame_id for _, ros in theirs]
        for column, field in (("range_m", "range"), ("min_range", "min_range"),
                              ("max_range", "max_range"), ("field_of_view", "field_of_view")):
            assert ours[column].to_numpy().tobytes() == np.array(
                [getattr(ros, field) for _, ros in theirs], np.float32).tobytes()

    for topic in ("/pose", "/pose/truth"):
        poses, theirs = rec.poses(topic), by_topic[topic]
        assert poses["stamp_ns"].to_list() == [stamp(ros) for _, ros in theirs]
        assert poses["x"].to_list() == [ros.pose.position.x for _, ros in theirs]
        assert poses["y"].to_list() == [ros.pose.position.y for _, ros in theirs]
        o = [ros.pose.orientation for _, ros in theirs]
        assert poses["theta"].to_list() == [quaternion_to_yaw(q.x, q.y, q.z, q.w) for q in o]

    events = rec.events()
    assert events["msg"].to_list() == [ros.msg for _, ros in by_topic["/events"]]
    assert events["name"].to_list() == [ros.name for _, ros in by_topic["/events"]]
    poses, theirs = rec.poses(), by_topic["/tf"]
    assert poses["log_time_ns"].to_list() == [log_time for log_time, _ in theirs]
    assert [[(t.header.frame_id, t.child_frame_id, stamp(t), t.transform.translation.x,
              t.transform.translation.y) for t in ros.transforms] for _, ros in theirs] == [
        [("map", "base_link", *row)] for row in poses.select("stamp_ns", "x", "y").iter_rows()]
    ((_, tf),) = by_topic["/tf_static"]
    assert [(t.frame_id, t.child_frame_id, t.x, t.y, t.qz, t.qw) for t in rec.transforms()] == [
        (t.header.frame_id, t.child_frame_id, t.transform.translation.x,
         t.transform.translation.y, t.transform.rotation.z, t.transform.rotation.w)
        for t in tf.transforms]
