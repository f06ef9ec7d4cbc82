"""The live view follows a recording while a real recorder writes it (the emulated rig over
pseudo-terminals): at the end of the session its maps equal the offline build of the finished
file, the .rrd it streamed holds the live panels, and a recorder killed mid-session ends the
view at the last complete chunk, saying so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from support.view import read_rrd

from analysis.live.mapper import LiveMapper, warm_up
from analysis.rebuild import BuildConfig, iter_build
from analysis.view.live import LiveView, live_recording_id, open_followed, read_header
from analysis.view.log_grids import UNKNOWN_CLASS, grid_classes
from analysis.view.serve import listening
from dflog.recording.follow import FollowedRecording
from dflog.recording.reader import open_recording
from dflog.world.blueprint import parse_blueprint
from dflog.world.rig import parse_rig

pytestmark = pytest.mark.slow

EMULATED_RIG = Path(__file__).resolve().parents[1] / "recorders" / "rigs" / "emulated.toml"
DFLOG = Path(sys.executable).parent / "dflog"


def images_over_time(entity) -> tuple[list[int], list[np.ndarray]]:
    """(times, u8 class images) of an entity's segmentation images, in time order."""
    rows = []
    for batch in entity.temporal:
        if "SegmentationImage:buffer" not in batch.schema.names:
            continue
        times = batch.column("time").cast("int64").to_pylist()
        for t, buffer, shape in zip(times, batch.column("SegmentationImage:buffer").to_pylist(),
                                    batch.column("SegmentationImage:format").to_pylist(),
                                    strict=True):
            (pixels,), (layout,) = buffer, shape
            rows.append((t, np.array(pixels, np.uint8).reshape(layout["height"],
                                                               layout["width"])))
    rows.sort(key=lambda row: row[0])
    return [t for t, _ in rows], [image for _, image in rows]


def start_recorder(out: Path, duration_s: float) -> subprocess.Popen[bytes]:
    """``dflog record`` of the emulated rig into ``out``, in a process group of its own (its
    emulators too), so a test can kill the whole session."""
    return subprocess.Popen([str(DFLOG), "record", "--rig", str(EMULATED_RIG), "--out", str(out),
                             "--duration", str(duration_s)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)


def follow_into_rrd(rec: Path, rrd: Path, since_ns: int) -> LiveView:
    followed = open_followed(rec, timeout_s=60.0, since_ns=since_ns)
    pending = read_header(followed, timeout_s=30.0)
    stream = rr.RecordingStream("dflog", recording_id=live_recording_id(followed))
    stream.save(rrd)
    view = LiveView(followed, stream, BuildConfig(), period_s=0.5, pending=pending)
    try:
        view.run()
    finally:
        stream.disconnect()
        followed.close()
    return view


def test_a_followed_session_ends_with_the_maps_of_its_build(tmp_path: Path) -> None:
    rec, rrd = tmp_path / "session.mcap", tmp_path / "live.rrd"
    warm_up()  # as `follow` does: the first update then maps at once, however slow the machine
    since_ns = time.time_ns()
    recorder = start_recorder(rec, 8.0)
    try:
        view = follow_into_rrd(rec, rrd, since_ns)
    finally:
        _, err = recorder.communicate(timeout=120)
    assert recorder.returncode == 0, err.decode()
    report = view.report
    assert report.finished and report.stopped is None
    assert report.updates >= 3  # the maps grew while the session ran, not once at its end

    # every message the recorder wrote was read, once
    recording = open_recording(rec)
    assert report.messages == sum(c.message_count for c in recording.channels.values())
    build = iter_build(rec, BuildConfig(snapshot="end"))
    for _ in build:
        pass
    offline, live = build.grids(), view.mapper.grids(frame=build.frame)
    assert set(live) == set(offline)
    for name, grid in offline.items():
        assert np.array_equal(live[name].known, grid.known), name
        assert np.abs(live[name].prob - grid.prob).max() <= 1e-6, name
    assert view.mapper.counts.sonar == build.report.counts["sonar"]
    assert view.mapper.counts.laser_scans == build.report.counts["laser_scans"]
    assert build.report.counts["laser_scans"]["mapped"] > 0

    # the streamed view: the live panels, at recording times, the last fused map as built
    entities = read_rrd(rrd)
    for path in ("/world/maps/fused/cells", "/world/maps/sonar/cells", "/world/laser",
                 "/world/robot", "/world/trajectory", "/health/scan", "/health/sonar/s1",
                 "/sonar_range/s1"):
        assert path in entities and entities[path].temporal, path
    cells = entities["/world/maps/fused/cells"]
    times, images = images_over_time(cells)
    assert len(times) >= 3
    final = view.mapper.grids()["fused"]
    assert np.array_equal(images[-1], grid_classes(final))
    known = [int((image != UNKNOWN_CLASS).sum()) for image in images]
    assert known[0] < known[-1]  # the map grew with the session
    first, last = times[0], times[-1]
    start = int(recording.poses()["stamp_ns"][0])
    assert start <= first < last


def test_a_killed_recorder_ends_the_view_at_its_last_chunk(tmp_path: Path) -> None:
    rec, rrd = tmp_path / "session.mcap", tmp_path / "live.rrd"
    since_ns = time.time_ns()
    recorder = start_recorder(rec, 60.0)
    killed_at: list[float] = []

    def kill_after_some_data() -> bool:
        # once a few chunks are in, the recorder and its emulators die at once
        if not killed_at and view_holder and view_holder[0].report.messages > 200:
            os.killpg(recorder.pid, signal.SIGKILL)
            killed_at.append(time.monotonic())
        return False

    view_holder: list[LiveView] = []
    followed = open_followed(rec, timeout_s=60.0, since_ns=since_ns)
    pending = read_header(followed, timeout_s=30.0)
    stream = rr.RecordingStream("dflog", recording_id=live_recording_id(followed))
    stream.save(rrd)
    view = LiveView(followed, stream, BuildConfig(), period_s=0.5, pending=pending)
    view_holder.append(view)
    try:
        report = view.run(kill_after_some_data)
    finally:
        stream.disconnect()
        followed.close()
        recorder.wait(timeout=60)
    assert killed_at, "the recorder was never killed"
    assert recorder.returncode == -signal.SIGKILL
    assert not report.finished
    assert report.stopped and "without finishing" in report.stopped
    assert "dflog recover" in report.stopped
    assert report.stopped in report.notes
    # what the view read is what the cut file holds in whole chunks: recover keeps at least it
    partial = followed.file_path
    assert partial.name.startswith("session.mcap.") and partial.suffix == ".partial"
    recovered = tmp_path / "recovered.mcap"
    done = subprocess.run([str(DFLOG), "recover", str(partial), str(recovered)],
                          capture_output=True, text=True)
    assert done.returncode in (0, 1), done.stderr
    total = sum(c.message_count for c in open_recording(recovered).channels.values())
    assert 200 < report.messages <= total
    assert view.mapper.mapped > 0


class Receiver:
    """A Rerun gRPC server that saves what it receives to an .rrd (``rerun --save``), as an
    operator's viewer would receive a live view."""

    def __init__(self, port: int, rrd: Path) -> None:
        rerun = Path(sys.executable).parent / "rerun"
        self.url = f"rerun+http://127.0.0.1:{port}/proxy"
        self.process = subprocess.Popen([str(rerun), "--bind", "127.0.0.1", "--port", str(port),
                                         "--save", str(rrd)], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 60
        while not listening("127.0.0.1", port):
            assert time.monotonic() < deadline and self.process.poll() is None
            time.sleep(0.1)

    def close(self) -> None:
        os.killpg(self.process.pid, signal.SIGTERM)
        self.process.wait(timeout=30)


def record(rec: Path, *options: str, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(DFLOG), "record", "--rig", str(EMULATED_RIG), "--out", str(rec),
                           *options], capture_output=True, text=True, timeout=timeout)


def test_record_streams_its_live_view_to_a_running_viewer(tmp_path: Path, free_ports) -> None:
    rec, rrd = tmp_path / "session.mcap", tmp_path / "received.rrd"
    (port,) = free_ports(1)
    receiver = Receiver(port.release(), rrd)
    try:
        done = record(rec, "--duration", "6", "--connect", receiver.url)
    finally:
        time.sleep(1.0)  # the last messages reach the file
        receiver.close()
    assert done.returncode == 0, done.stderr
    assert "followed, finished" in done.stdout
    # what the viewer received ends with the maps of the finished session
    entities = read_rrd(rrd)
    _, images = images_over_time(entities["/world/maps/laser/cells"])
    replay = live_map_of(rec)
    assert np.array_equal(images[-1], grid_classes(replay.grids()["laser"]))
    assert entities["/health/scan"].temporal


def live_map_of(rec: Path) -> LiveMapper:
    """The finished recording through a live map (which equals its build: the tests above)."""
    followed = FollowedRecording(rec)
    messages = []
    while not followed.finished:
        messages += followed.poll()
    mapper = LiveMapper(BuildConfig(), parse_rig(followed.rig_toml),
                        parse_blueprint(followed.blueprint_toml))
    mapper.add(messages)
    mapper.finish()
    return mapper


def test_an_unreachable_viewer_is_one_warning_and_the_session_is_recorded(
        tmp_path: Path, free_ports) -> None:
    rec = tmp_path / "session.mcap"
    (port,) = free_ports(1)  # held: nothing answers there
    done = record(rec, "--duration", "3", "--connect", f"rerun+http://127.0.0.1:{port.port}/proxy")
    assert done.returncode == 0, done.stderr
    warnings = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
    assert warnings == [f"warning: no live view: no Rerun viewer answers at 127.0.0.1:"
                        f"{port.port}; recording without it"]
    assert open_recording(rec).channels["/scan"].message_count > 0


def test_sigterm_stops_the_recorder_and_its_live_view(tmp_path: Path, free_ports) -> None:
    rec, rrd = tmp_path / "session.mcap", tmp_path / "received.rrd"
    (port,) = free_ports(1)
    receiver = Receiver(port.release(), rrd)
    recorder = subprocess.Popen([str(DFLOG), "record", "--rig", str(EMULATED_RIG), "--out",
                                 str(rec), "--connect", receiver.url], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        # until the session writes scans (a chunk a second) and its view runs
        while not (sum(p.stat().st_size for p in tmp_path.glob("session.mcap.*.partial"))
                   > 50_000 and (view := _live_view_of(recorder))):
            assert time.monotonic() < deadline and recorder.poll() is None
            time.sleep(0.2)
        recorder.send_signal(signal.SIGTERM)
        _, err = recorder.communicate(timeout=120)
    finally:
        receiver.close()
    assert recorder.returncode == 143, err
    with pytest.raises(ProcessLookupError):
        os.kill(view, 0)  # the live view is gone with the recorder
    assert open_recording(rec).channels["/scan"].message_count > 0  # valid, finished


def _live_view_of(recorder: subprocess.Popen[str]) -> int | None:
    """The pid of the recorder's ``dflog view --follow`` child, None before it runs (read
    from /proc, which every Linux has, where pgrep needs procps)."""
    children = Path(f"/proc/{recorder.pid}/task/{recorder.pid}/children")
    for pid in children.read_text().split() if children.exists() else []:
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except FileNotFoundError:  # a child that ended meanwhile
            continue
        if b"view" in command and b"--follow" in command:
            return int(pid)
    return None


def test_a_live_view_without_a_display_is_one_warning(tmp_path: Path) -> None:
    rec = tmp_path / "session.mcap"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([str(DFLOG), "record", "--rig", str(EMULATED_RIG), "--out", str(rec),
                           "--duration", "2", "--view"], capture_output=True, text=True,
                          timeout=180, env=env)
    assert done.returncode == 0, done.stderr
    assert [line for line in done.stderr.splitlines() if line.startswith("warning:")] == [
        "warning: no live view: no display for the native viewer (DISPLAY and WAYLAND_DISPLAY "
        "are unset; --serve shows it in a browser); recording without it"]
    assert open_recording(rec).channels["/pose"].message_count > 0


def test_following_a_name_nobody_writes_is_refused_at_once(tmp_path: Path) -> None:
    # a mistyped name: no file, no partial file, no writer holding the name
    done = subprocess.run([str(DFLOG), "view", str(tmp_path / "typo.mcap"), "--follow", "--out",
                           str(tmp_path / "typo.rrd")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 4
    assert done.stderr.strip().splitlines() == [
        f"dflog view: error: {tmp_path / 'typo.mcap'}: no such recording, and no dflog writer "
        "is writing it (no typo.mcap.<id>.partial beside it)"]
    assert list(tmp_path.iterdir()) == []
