"""The session recorder end to end: the emulated rig recorded through the real drivers."""

from __future__ import annotations

import errno
import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import serial

from dflog.app.cli import main as dflog
from dflog.errors import ConfigError, DeviceError
from dflog.recording.reader import open_recording
from dflog.recording.writer import RecordingWriter
from recorders import session as session_module
from recorders.emulators import process as emulator_process
from recorders.emulators.maxsonar import DirectSonarEmulator
from recorders.emulators.pty import PtyPort
from recorders.session import EMULATED_RIG, DiskGuard, record

SONARS = [f"/sonar/s{i}" for i in range(1, 8)]
EVERY_CHANNEL = {"/scan", "/pose", "/tf_static", "/events", *SONARS}


def emulated_rig(tmp_path: Path, **faults) -> Path:
    """The shipped emulated rig, with extra fault settings."""
    text = EMULATED_RIG.read_text()
    lines = "".join(f"{key} = {value}\n" for key, value in faults.items())
    path = tmp_path / "rig.toml"
    path.write_text(text.replace("[emulation.faults]\n", "[emulation.faults]\n" + lines))
    return path


def laser_only_rig(tmp_path: Path, port: str) -> Path:
    text = EMULATED_RIG.read_text()
    laser = text[text.index("[laser]"):text.index("# The odometry board")]
    path = tmp_path / "laser.toml"
    path.write_text('[rig]\nname = "laser-only"\nbase_frame = "base_link"\n'
                    + laser.replace('"emulator:laser"', f'"{port}"')
                    + '[odometry]\nsource = "fixed"\n[odometry.transport]\n'
                      'pose = [0.0, 0.0, 0.0]\n')
    return path


def driver_events(path: Path) -> list[str]:
    events = open_recording(path).events()
    return [msg for name, msg in zip(events["name"], events["msg"], strict=True)
            if name.startswith("dflog.driver.")]


def recorder_events(path: Path) -> list[str]:
    events = open_recording(path).events()
    return [msg for name, msg in zip(events["name"], events["msg"], strict=True)
            if name == "dflog.recorder"]


def emitted_counts(path: Path) -> dict[str, int]:
    """What the emulators say they sent, from the recorder's closing event."""
    text = next(m for m in recorder_events(path) if m.startswith("emulators emitted: "))
    counts = {}
    for device in text.removeprefix("emulators emitted: ").split("; "):
        name, *pairs = device.split(" ")
        for pair in pairs:
            key, value = pair.split("=")
            counts[f"{name}.{key}"] = int(value)
    return counts


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_dflog_record_of_the_emulated_rig_has_every_channel(tmp_path):
    out = tmp_path / "emulated.mcap"
    done = subprocess.run([sys.executable, "-m", "dflog.app.cli", "record", "--rig",
                           str(EMULATED_RIG), "--out", str(out), "--duration", "2.5"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "duration of 2.5 s reached" in done.stdout
    recording = open_recording(out)
    assert set(recording.channels) >= EVERY_CHANNEL
    session = recording.session
    assert session["laser.pp.AFRT"] == "384" and session["laser.vv.PROT"] == "SCIP 2.0"
    assert session["sonar.mux.inputs"] == "7" and session["environment"] == "env1"
    assert recording.rig is not None and recording.rig.name == "emulated-paper-robot"
    assert recording.blueprint is not None
    # the emulators' own count of what they sent is what the recording holds
    counts = emitted_counts(out)
    assert recording.channels["/scan"].message_count == counts["laser.scan"]
    assert recording.channels["/pose"].message_count == counts["odometry.pose"]
    assert sum(recording.channels[t].message_count for t in SONARS) == \
        counts["sonar-mux.reading"]
    scans = recording.scans()
    assert scans.ranges.shape[1] == 682
    assert not (scans.ranges < 0.02).any()  # no error code as a range: inf or NaN instead
    assert "sent SCIP2.0" in " ".join(driver_events(out))  # it powered up in SCIP 1.1


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_faults_and_unplugs_are_events_and_gaps_not_crashes(tmp_path):
    rig = emulated_rig(tmp_path, flip_every=23, garbage_every=31, cut_every=37,
                       unplug_every_s=1.2, unplug_for_s=0.3, clock_jump_every_s=0.8)
    out = tmp_path / "faulty.mcap"
    summary = record(rig, out, duration=3.0, show_status=False, emulators_in_process=True)
    assert summary.stop_reason == "duration of 3 s reached"
    events = driver_events(out)
    kinds = {event.split(":")[0] for event in events}
    assert kinds >= {"checksum", "resync", "disconnect", "reconnect", "clock"}
    recording = open_recording(out)
    assert set(recording.channels) >= EVERY_CHANNEL
    stamps = recording.scans().stamp_ns
    assert (stamps[1:] - stamps[:-1]).max() > 0.25e9  # the unplug left a gap in /scan


@pytest.mark.parametrize(("signal_number", "reason"), [(signal.SIGTERM, "stopped by SIGTERM"),
                                                       (signal.SIGINT, "stopped by Ctrl-C")])
def test_signals_stop_with_a_valid_file(tmp_path, signal_number, reason):
    out = tmp_path / "stopped.mcap"

    def send_when_recording() -> None:
        # the session writes OUT.<id>.partial until it is finished
        while not any(p.stat().st_size for p in tmp_path.glob("stopped.mcap.*.partial")):
            time.sleep(0.01)
        os.kill(os.getpid(), signal_number)

    threading.Thread(target=send_when_recording, daemon=True).start()
    summary = record(EMULATED_RIG, out, duration=60.0, show_status=False,
                     emulators_in_process=True)
    assert summary.stop_reason == reason
    assert summary.signal == signal_number
    assert any(reason in text for text in recorder_events(out))
    assert "/tf_static" in open_recording(out).channels


def test_full_disk_stops_cleanly_and_says_so(tmp_path, monkeypatch):
    calls = []

    def reserve(fd: int, offset: int, length: int) -> None:
        calls.append(offset)
        if len(calls) > 1 and offset > 20_000:  # the disk fills once the file has some data
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(session_module, "reserve_space", reserve)
    out = tmp_path / "full.mcap"
    summary = record(EMULATED_RIG, out, duration=60.0, show_status=False,
                     emulators_in_process=True, reserve_bytes=16_000)
    assert summary.stop_reason.startswith("disk full")
    assert any(text.startswith("session stopped") and "disk full" in text
               for text in recorder_events(out))
    assert open_recording(out).channels["/scan"].message_count > 0


def test_a_failing_write_stops_cleanly(tmp_path, monkeypatch):
    real_write = RecordingWriter.write
    written = []

    def write(self, topic, message, log_time_ns, publish_time_ns=None):
        if topic == "/scan" and len(written) >= 20:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        written.append(topic)
        real_write(self, topic, message, log_time_ns, publish_time_ns)

    monkeypatch.setattr(RecordingWriter, "write", write)
    out = tmp_path / "failing.mcap"
    summary = record(EMULATED_RIG, out, duration=60.0, show_status=False,
                     emulators_in_process=True)
    assert summary.stop_reason == "disk full: no space left to write the recording"
    assert open_recording(out).channels["/scan"].message_count == written.count("/scan")


def test_disk_guard_reserves_space_without_growing_the_file(tmp_path):
    path = tmp_path / "file.bin"
    path.write_bytes(b"x" * 1000)
    guard = DiskGuard(path, reserve=8 << 20)
    assert guard.check() is None
    allocated = os.stat(path).st_blocks * 512
    assert os.stat(path).st_size == 1000 and allocated >= 8 << 20
    guard.close()
    assert os.stat(path).st_blocks * 512 < 1 << 20


def test_stations_prompt_drives_the_pose_and_ends_the_session(tmp_path, monkeypatch):
    stations = tmp_path / "stations.toml"
    stations.write_text("[[station]]\nx = 1.0\ny = 1.5\ntheta_deg = 0\n"
                        "[[station]]\nx = 2.0\ny = 1.5\ntheta_deg = 90\n")
    monkeypatch.setattr(sys, "stdin", io.StringIO("\n\n2.05 1.45 88\n\n"))
    out = tmp_path / "stations.mcap"
    summary = record(EMULATED_RIG, out, duration=60.0, stations=stations, show_status=False,
                     emulators_in_process=True)
    assert summary.stop_reason == "all stations done"
    recording = open_recording(out)
    events = recording.events()
    marks = [m for n, m in zip(events["name"], events["msg"], strict=True)
             if n == "dflog.station"]
    assert marks == ["begin 0", "end 0", "begin 1", "end 1"]
    poses = recording.poses()
    places = set(zip(poses["x"].round(3), poses["y"].round(3), strict=True))
    assert places == {(1.0, 1.5), (2.05, 1.45)}
    assert recording.session["pose_source"] == "stations"


def test_missing_port_is_one_clear_line(tmp_path, capsys):
    rig = laser_only_rig(tmp_path, "/nonexistent/ttyACM7")
    assert dflog(["record", "--rig", str(rig), "--out", str(tmp_path / "x.mcap")]) == (
        DeviceError.exit_code)
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "port /nonexistent/ttyACM7 does not exist" in error
    assert not (tmp_path / "x.mcap").exists()


def test_busy_port_is_one_clear_line(tmp_path, capsys):
    port = PtyPort(tmp_path / "laser")
    holder = serial.Serial(str(port.path), exclusive=True)
    try:
        rig = laser_only_rig(tmp_path, str(port.path))
        assert dflog(["record", "--rig", str(rig), "--out", str(tmp_path / "x.mcap")]) == (
            DeviceError.exit_code)
    finally:
        holder.close()
        port.close()
    assert f"port {port.path} is busy" in capsys.readouterr().err


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_a_port_with_another_device_is_one_clear_line(tmp_path, capsys):
    port = PtyPort(tmp_path / "sonar")
    sonar = DirectSonarEmulator(port, "s1", lambda t: 40)
    sonar.start()
    try:
        rig = laser_only_rig(tmp_path, str(port.path))
        assert dflog(["record", "--rig", str(rig), "--out", str(tmp_path / "x.mcap")]) == (
            DeviceError.exit_code)
    finally:
        sonar.stop()
    error = capsys.readouterr().err
    assert f"on {port.path}: no SCIP 2.0 device answered QT" in error


def test_a_rig_naming_a_sensor_twice_is_one_clear_line(tmp_path, capsys):
    text = EMULATED_RIG.read_text().replace('name = "s2"', 'name = "s1"', 1)
    rig = tmp_path / "twice.toml"
    rig.write_text(text)
    assert dflog(["record", "--rig", str(rig), "--out", str(tmp_path / "x.mcap")]) == (
        ConfigError.exit_code)
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "sonar[1].name: 's1' is already used by sonar[0]" in error
    assert not (tmp_path / "x.mcap").exists()


def test_dflog_emulate_prints_the_device_paths(tmp_path, capsys):
    assert dflog(["emulate", str(EMULATED_RIG), "--dir", str(tmp_path), "--duration", "0.3",
                  "--fault", "flip_every=5"]) == 0
    out = capsys.readouterr().out
    for name in ("laser", "sonar-mux", "odometry"):
        assert f"emulator:{name}" in out and str(tmp_path / name) in out
    assert not (tmp_path / "laser").exists()  # the links go when the emulators stop


def test_dflog_emulate_refuses_an_unknown_fault(tmp_path, capsys):
    assert dflog(["emulate", str(EMULATED_RIG), "--dir", str(tmp_path),
                  "--fault", "melt_every=5"]) == ConfigError.exit_code
    assert "emulation.faults.melt_every: unknown fault" in capsys.readouterr().err


@pytest.mark.parametrize(("option", "value"), [("--rate-scale", "0"), ("--duration", "-1")])
def test_dflog_emulate_refuses_a_non_positive_option(tmp_path, capsys, option, value):
    assert dflog(["emulate", str(EMULATED_RIG), "--dir", str(tmp_path / "devices"),
                  option, value]) == 2
    assert f"{option} {float(value)}: expected a positive number" in capsys.readouterr().err
    assert not (tmp_path / "devices").exists()


@pytest.mark.parametrize(("good", "bad", "key"),
                         [("rate_scale = 1.0", 'rate_scale = "fast"', "emulation.rate_scale"),
                          ("rate_scale = 1.0", "rate_scale = 0", "emulation.rate_scale"),
                          ("seed = 1", 'seed = "x"', "emulation.seed")])
def test_a_bad_emulation_value_is_refused_by_key(tmp_path, capsys, monkeypatch, good, bad, key):
    text = EMULATED_RIG.read_text()
    assert f"\n{good}\n" in text
    rig = tmp_path / "bad.toml"
    rig.write_text(text.replace(f"\n{good}\n", f"\n{bad}\n", 1))

    def no_child(*args, **kwargs):
        raise AssertionError(f"an emulator child was started: {args[0]}")

    # refused in this process, before the emulator child (which loads the simulator) starts
    monkeypatch.setattr(emulator_process.subprocess, "Popen", no_child)
    assert dflog(["record", "--rig", str(rig), "--out", str(tmp_path / "x.mcap")]) == (
        ConfigError.exit_code)
    assert f"{rig}: {key}: expected" in capsys.readouterr().err  # the rig file, by name
    assert not (tmp_path / "x.mcap").exists()
