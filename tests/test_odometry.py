"""Pose sources: differential-drive kinematics, the odometry board over a pty, stations, fixed."""

from __future__ import annotations

import contextlib
import math
import queue
import threading

import numpy as np
import pytest
import serial
from support.devices import wait_until
from support.wire import VirtualTime, Wire

from dflog.errors import ConfigError, DeviceError
from dflog.recording.messages import quaternion_to_yaw
from dflog.world.rig import OdometrySpec
from dflog.world.se2 import compose
from recorders.drivers.odometry import (
    DiffDrive,
    FixedPose,
    OdometryBoard,
    StationsPrompt,
    load_stations,
    parse_typed_pose,
)
from recorders.drivers.sink import CollectingSink
from recorders.emulators.odometry import OdometryBoardEmulator
from recorders.emulators.pty import PtyPort

WHEEL_BASE = 0.3
TICKS = 1000.0


def yaw(message) -> float:
    return quaternion_to_yaw(message.qx, message.qy, message.qz, message.qw)


# --- kinematics ------------------------------------------------------------------------------

def test_straight_line_and_turn_on_the_spot():
    wheels = DiffDrive(WHEEL_BASE, TICKS, start=(1.0, 2.0, math.pi / 2))
    wheels.update(0, 0)
    assert wheels.update(500, 500) == pytest.approx((1.0, 2.5, math.pi / 2))
    # each wheel travels a quarter of the circle of radius b/2: a quarter turn left
    quarter = round(TICKS * math.pi / 2 * WHEEL_BASE / 2)
    x, y, theta = wheels.update(500 - quarter, 500 + quarter)
    assert (x, y) == pytest.approx((1.0, 2.5))
    assert abs(theta) == pytest.approx(math.pi, abs=3e-3)  # 236 ticks: 0.4 over the exact


def test_arc_is_integrated_exactly():
    # a half circle of radius 1 m to the left: outer wheel on r = 1.15, inner on r = 0.85
    wheels = DiffDrive(WHEEL_BASE, TICKS)
    wheels.update(0, 0)
    x, y, theta = wheels.update(round(TICKS * math.pi * 0.85), round(TICKS * math.pi * 1.15))
    assert (x, y) == pytest.approx((0.0, 2.0), abs=2e-3)
    assert abs(theta) == pytest.approx(math.pi, abs=2e-3)


def test_tick_counters_wrap_at_32_bits():
    wheels = DiffDrive(WHEEL_BASE, TICKS)
    wheels.update(2**31 - 100, 2**31 - 100)
    x, _, _ = wheels.update(-(2**31) + 100, -(2**31) + 100)  # +200 ticks through the wrap
    assert x == pytest.approx(0.2)


# --- the board over a pty --------------------------------------------------------------------

def circle(t: float) -> tuple[float, float, float]:
    """0.3 m/s on a circle of radius 1 m, starting at the origin heading +x."""
    omega = 0.3
    return math.sin(omega * t), 1.0 - math.cos(omega * t), omega * t


def spec(**transport) -> OdometrySpec:
    return OdometrySpec("odometry", "/pose", WHEEL_BASE, TICKS, transport)


@contextlib.contextmanager
def board(tmp_path, pose_at=circle, rate_scale: float = 1.0, **transport):
    port = PtyPort(tmp_path / "odometry")
    emulator = OdometryBoardEmulator(port, pose_at, wheel_base=WHEEL_BASE,
                                     ticks_per_metre=TICKS, rate_scale=rate_scale, seed=1)
    emulator.start()
    sink = CollectingSink()
    driver = OdometryBoard(spec(port=str(port.path), **transport), sink, str(port.path))
    stop = threading.Event()
    driver.connect()
    thread = threading.Thread(target=driver.run, args=(stop,), daemon=True)
    thread.start()
    try:
        yield emulator, driver, sink
    finally:
        stop.set()
        thread.join(timeout=5)
        emulator.stop()


def test_pose_lines_are_composed_onto_the_start_pose(tmp_path):
    with board(tmp_path, start=[2.0, 1.0, 90.0]) as (_emulator, driver, sink):
        wait_until(lambda: len(sink.messages) >= 20)
    poses = sink.on("/pose")
    assert driver.identity["odometry.mode"] == "pose"
    stamps = np.array([p.stamp_ns for p in poses])
    assert (np.diff(stamps) > 0).all()
    # taken back into the board's frame, every pose lies on the board's circle, heading along it
    for pose in poses:
        local = compose((-1.0, 2.0, -math.pi / 2), (pose.x, pose.y, yaw(pose)))
        assert math.hypot(local[0], local[1] - 1.0) == pytest.approx(1.0, abs=2e-3)
        expected_heading = math.atan2(local[0], 1.0 - local[1])  # = omega t on this circle
        assert math.remainder(local[2] - expected_heading, 2 * math.pi) == pytest.approx(
            0.0, abs=3e-3)
    assert poses[0].frame_id == "map"


def test_tick_lines_follow_the_circle(tmp_path):
    with board(tmp_path, rate_scale=10.0, mode="ticks") as (_emulator, _driver, sink):
        wait_until(lambda: len(sink.messages) >= 150)  # ~30 s of the world at 10x
    poses = sink.on("/pose")
    radius = np.hypot([p.x for p in poses], np.array([p.y for p in poses]) - 1.0)
    start_x, start_y = poses[0].x, poses[0].y
    # joined at some point of the circle and integrated from there: stays on a unit circle
    # through the first pose (the driver starts from (0, 0, 0), the board's frame)
    assert (start_x, start_y) == (0.0, 0.0)
    assert np.abs(radius - 1.0).max() < 0.01
    headings = np.unwrap([yaw(p) for p in poses])
    positions = np.array([(p.x, p.y) for p in poses])
    travelled = np.hypot(*np.diff(positions, axis=0).T).sum()
    assert headings[-1] - headings[0] == pytest.approx(travelled, rel=0.02)  # omega r = v


def test_board_damage_and_unplug_are_events(tmp_path):
    with board(tmp_path) as (emulator, _driver, sink):
        wait_until(lambda: len(sink.messages) >= 5)
        emulator.inject("flip")
        emulator.inject("garbage")
        wait_until(lambda: emulator.stats["garbage"] == 1)
        emulator.unplug_for(0.3)
        wait_until(lambda: "reconnect" in sink.kinds())
        count = len(sink.messages)
        wait_until(lambda: len(sink.messages) >= count + 5)
    kinds = sink.kinds()
    assert "checksum" in kinds and "resync" in kinds
    assert kinds.index("disconnect") < kinds.index("reconnect")
    # the board came back zeroed (where the poses then go is measured on virtual time below)
    assert any("board restarted" in text for _, _, text, _ in sink.events), sink.events


def test_poses_continue_from_the_last_one_after_a_board_restart(monkeypatch):
    import recorders.drivers.board as board_module
    import recorders.drivers.serialport as serialport_module
    import recorders.emulators.device as device_module

    # the driver against the board on virtual time: the poses' spacing is exactly known
    clock = VirtualTime()
    clock.install(monkeypatch, times=(device_module, serialport_module),
                  host_times=(board_module,))
    monkeypatch.setattr(board_module, "Backoff", clock.backoff())
    wire = Wire(clock, threading.Event())
    monkeypatch.setattr(board_module, "open_port", lambda *_: wire.open())
    emulator = OdometryBoardEmulator(wire, circle, wheel_base=WHEEL_BASE,  # type: ignore[arg-type]
                                     ticks_per_metre=TICKS, seed=1)
    emulator.power_up()
    wire.device = emulator
    sink = CollectingSink()
    driver = OdometryBoard(spec(port="wire"), sink, "wire")
    driver.connect()

    def publish(topic, message, at, publish=sink.publish) -> None:
        publish(topic, message, at)
        if len(sink.messages) == 20:
            emulator.inject("flip")
            emulator.inject("garbage")
        elif len(sink.messages) == 40:  # 0.8 s in: 0.24 m from the start
            emulator.unplug_for(0.3)
        elif len(sink.messages) == 60:
            wire.stop.set()

    sink.publish = publish  # type: ignore[method-assign]
    driver.run(wire.stop)
    assert (emulator.stats["flip"], emulator.stats["garbage"], emulator.stats["unplug"]) == \
        (1, 1, 1)
    kinds = sink.kinds()
    assert "checksum" in kinds and "resync" in kinds
    assert kinds.index("disconnect") < kinds.index("reconnect")
    # the board came back zeroed; the poses go on from where they were, not from its new zero:
    # the first after the reconnection (0.3 s and more later) is the last before it; every other
    # one is the 6 mm the robot drives (0.3 m/s) in the board's 20 ms period from the one before,
    # 12 mm after the flipped line, give or take the board's mm rounding
    assert any("board restarted" in text for _, _, text, _ in sink.events), sink.events
    poses = sink.on("/pose")
    steps = np.hypot(*np.diff([(p.x, p.y) for p in poses], axis=0).T)
    arrivals = [at for _, _, at in sink.messages]
    assert steps[39] < 1e-9 and arrivals[40] - arrivals[39] > 0.3e9
    periods = np.ones(len(steps))
    periods[19] = 2  # the flipped 21st line was dropped
    periods[39] = 0
    assert np.abs(steps - 0.006 * periods).max() < 0.0015


def test_silent_port_is_refused_with_the_port_name(tmp_path):
    port = PtyPort(tmp_path / "odometry")
    driver = OdometryBoard(spec(), CollectingSink(), str(port.path))
    driver.reply_timeout = 0.2
    try:
        with pytest.raises(DeviceError, match=r"odometry board on \S+odometry: no \$I answer"):
            driver.connect()
    finally:
        port.close()


def test_bad_transport_values_name_the_key():
    with pytest.raises(ConfigError, match=r"odometry\.transport\.mode"):
        OdometryBoard(spec(mode="wheels"), CollectingSink(), "/dev/null")
    with pytest.raises(ConfigError, match=r"odometry\.transport\.start"):
        OdometryBoard(spec(start=[1, 2]), CollectingSink(), "/dev/null")
    with pytest.raises(ConfigError, match=r"odometry\.transport\.pose: missing"):
        FixedPose(OdometrySpec("fixed", "/pose"), CollectingSink())


# --- stations and a fixed pose ---------------------------------------------------------------

def test_stations_file(tmp_path):
    path = tmp_path / "stations.toml"
    path.write_text("[[station]]\nx = 1.0\ny = 2.0\ntheta_deg = 90\n"
                    "[[station]]\nx = 0\ny = 0.5\ntheta_deg = -45.0\n")
    np.testing.assert_allclose(load_stations(path),
                               [[1.0, 2.0, math.pi / 2], [0.0, 0.5, -math.pi / 4]])
    path.write_text("[[station]]\nx = 1.0\ny = 2.0\n")
    with pytest.raises(ConfigError, match=r"station\[0\].*theta_deg"):
        load_stations(path)
    path.write_text("x = 1\n")
    with pytest.raises(ConfigError, match="no \\[\\[station\\]\\]"):
        load_stations(path)


def test_typed_pose():
    assert parse_typed_pose("1.5, 2 90") == pytest.approx((1.5, 2.0, math.pi / 2))
    assert parse_typed_pose("1.5 two 90") is None
    assert parse_typed_pose("1 2") is None


def test_stations_prompt_confirms_types_and_reprompts():
    lines: queue.Queue[str] = queue.Queue()
    for line in ("", "", "oops", "0.5 0.25 180", ""):
        lines.put(line)

    def answer(timeout: float) -> str | None:
        try:
            return lines.get(timeout=timeout)
        except queue.Empty:
            return None

    said: list[str] = []
    sink = CollectingSink()
    stations = np.array([[1.0, 2.0, 0.0], [3.0, 4.0, math.pi / 2]])
    prompt = StationsPrompt(stations, sink, "/pose", answer=answer, say=said.append)
    stop = threading.Event()
    prompt.run(stop)
    assert prompt.finished.is_set()
    assert [text for _, text, _ in sink.logs] == ["begin 0", "end 0", "begin 1", "end 1"]
    assert any("'oops'" in text for text in said)
    poses = sink.on("/pose")
    first = [p for p in poses if p.x == pytest.approx(1.0)]
    second = [p for p in poses if p.x == pytest.approx(0.5)]
    assert len(first) >= 2 and len(second) >= 2 and len(first) + len(second) == len(poses)
    assert (second[0].y, yaw(second[0])) == (pytest.approx(0.25), pytest.approx(math.pi))


def test_fixed_pose_is_published_until_stopped():
    sink = CollectingSink()
    fixed = FixedPose(OdometrySpec("fixed", "/pose", transport={"pose": [1.0, -1.0, 30.0]}),
                      sink)
    stop = threading.Event()
    thread = threading.Thread(target=fixed.run, args=(stop,))
    thread.start()
    wait_until(lambda: len(sink.messages) >= 3)
    stop.set()
    thread.join()
    pose = sink.on("/pose")[0]
    assert (pose.x, pose.y, yaw(pose)) == (1.0, -1.0, pytest.approx(math.radians(30.0)))


def test_board_answers_identity_stop_bad_checksum_and_unknown_commands(tmp_path):
    port = PtyPort(tmp_path / "odometry")
    emulator = OdometryBoardEmulator(port, circle)
    emulator.start()
    host = serial.Serial(str(port.path), 57600, timeout=2.0)
    try:
        for request, answer in [(b"$I*49\r\n", b"$I,ODOMETRY,1.0*"), (b"$X*58\r\n", b"$X,OK*"),
                                (b"$I*00\r\n", b"$E,checksum*"), (b"$Q*51\r\n", b"$E,unknown,Q*")]:
            host.write(request)
            assert host.read_until(b"\n").startswith(answer)
    finally:
        host.close()
        emulator.stop()
