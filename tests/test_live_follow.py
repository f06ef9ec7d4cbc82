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

from analysis.build import BuildConfig, iter_build
from analysis.view.live import LiveView, live_recording_id, open_followed, read_header
from analysis.view.log_grids import UNKNOWN_CLASS, grid_classes
from dflog.recording.reader import open_recording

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


def follow_into_rrd(rec: Path, rrd: Path, stop=None) -> LiveView:
    followed = open_followed(rec, timeout_s=60.0)
    pending = read_header(followed, timeout_s=30.0)
    stream = rr.RecordingStream("dflog", recording_id=live_recording_id(followed))
    stream.save(rrd)
    view = LiveView(followed, stream, BuildConfig(), period_s=0.5, pending=pending)
    try:
        view.run(stop)
    finally:
        stream.disconnect()
        followed.close()
    return view


def test_a_followed_session_ends_with_the_maps_of_its_build(tmp_path: Path) -> None:
    rec, rrd = tmp_path / "session.mcap", tmp_path / "live.rrd"
    recorder = start_recorder(rec, 8.0)
    try:
        view = follow_into_rrd(rec, rrd)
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
    recorder = start_recorder(rec, 60.0)
    killed_at: list[float] = []

    def kill_after_some_data() -> bool:
        # once a few chunks are in, the recorder and its emulators die at once
        if not killed_at and view_holder and view_holder[0].report.messages > 200:
            os.killpg(recorder.pid, signal.SIGKILL)
            killed_at.append(time.monotonic())
        return False

    view_holder: list[LiveView] = []
    followed = open_followed(rec, timeout_s=60.0)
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
