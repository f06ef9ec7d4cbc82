"""dflog info: channels, rates, gaps, rig, session, attachments and problems of a recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers_format import NS, T0, scan, sonar, write_sample
from mcap.writer import Writer as McapWriter

from dflog.app.cli import main
from dflog.app.commands.info import render, summarise
from dflog.recording import cdr
from dflog.recording.reader import open_recording
from dflog.recording.schemas import SCHEMAS
from dflog.recording.writer import RecordingWriter

MS = 1_000_000


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("rec") / "sample.mcap"
    return path, write_sample(path)


@pytest.fixture(scope="module")
def faulty(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A file no RecordingWriter would write: a gap, time going backwards, an empty channel,
    scans that are all NaN and stamped 5 s before they were logged, a rig that does not parse,
    a channel of a foreign type."""
    path = tmp_path_factory.mktemp("rec") / "faulty.mcap"
    with open(path, "wb") as file:
        writer = McapWriter(file)
        writer.start("ros2", "test")
        schemas = {name: writer.register_schema(name, "ros2msg", SCHEMAS[name].encode())
                   for name in ("sensor_msgs/msg/Range", "sensor_msgs/msg/LaserScan")}
        s1 = writer.register_channel("/sonar/s1", "cdr", schemas["sensor_msgs/msg/Range"])
        writer.register_channel("/sonar/s2", "cdr", schemas["sensor_msgs/msg/Range"])
        laser = writer.register_channel("/scan", "cdr", schemas["sensor_msgs/msg/LaserScan"])
        for ms in (0, 100, 200, 300, 400, 1000, 1100, 1050):  # a 0.6 s gap, one step back
            writer.add_message(s1, T0 + ms * MS, cdr.encode(sonar(T0 + ms * MS)), T0 + ms * MS)
        for k in range(4):
            blind = scan(T0 + k * 25 * MS - 5 * NS, beams=10)
            blind.ranges[:] = np.nan
            writer.add_message(laser, T0 + k * 25 * MS, cdr.encode(blind), T0)
        chatter = writer.register_channel("/chatter", "cdr", writer.register_schema(
            "std_msgs/msg/String", "ros2msg", b"string data"))  # a type dflog does not decode
        for k in range(2):
            writer.add_message(chatter, T0 + k * MS, b"\0\1\0\0\2\0\0\0a\0", T0)
        writer.add_metadata("dflog.rig", {"toml": "[rig]\nname = 3\n"})
        writer.finish()
    return path


def test_sample_summary_counts_rates_and_file_records(sample):
    path, written = sample
    summary = summarise(open_recording(path))
    channels = {c["topic"]: c for c in summary["channels"]}
    laser = channels["/scan"]
    assert (laser["messages"], laser["gaps"]) == (125, 0)
    assert laser["rate_hz"] == pytest.approx(1 / 0.028)
    assert laser["nominal_period_s"] == pytest.approx(0.028)
    ranges = np.stack([m.ranges for t, _, m in written if t == "/scan"])
    assert laser["invalid_fraction"] == pytest.approx(1 - np.mean((ranges >= np.float32(0.02))
                                                                  & (ranges <= np.float32(5.6))))
    assert laser["beams"] == [40]
    assert channels["/sonar/s1"]["rate_hz"] == pytest.approx(1 / 0.140)
    assert summary["duration_s"] == pytest.approx(0.002 + 124 * 0.028)  # /tf_static to last scan
    assert summary["rig"]["name"] == "paper-robot" and len(summary["rig"]["sonars"]) == 7
    assert summary["blueprint"] == "env1"
    assert summary["session"] == {"environment": "env1", "operator": "ana"}
    assert summary["attachments"]["rig.toml"] == len(open_recording(path).attachments["rig.toml"])
    assert summary["events"] == {"dflog.station": 1, "dflog.driver.laser": 1}
    assert summary["problems"] == []


def test_problems_and_gaps_are_found(faulty):
    summary = summarise(open_recording(faulty))
    channels = {c["topic"]: c for c in summary["channels"]}
    s1 = channels["/sonar/s1"]
    assert s1["nominal_period_s"] == pytest.approx(0.1)
    assert s1["gaps"] == 1
    assert s1["longest_gaps"] == [{"after_ns": T0 + 400 * MS, "length_s": pytest.approx(0.6)}]
    assert channels["/scan"]["invalid_fraction"] == 1.0
    assert (channels["/chatter"]["type"], channels["/chatter"]["messages"]) == (
        "std_msgs/msg/String", 2)
    assert summary["rig"] is None
    problems = summary["problems"]
    assert problems[:4] == [
        "/scan: 100% of laser steps are invalid (NaN, inf or outside the scan's limits)",
        "/scan: header stamps are a median 5.0 s away from log times (device clock not "
        "mapped onto the host clock?)",
        "/sonar/s1: log time goes backwards 1 times",
        "/sonar/s2: no messages"]
    assert problems[4] == (f"the rig does not parse: {faulty} (dflog.rig): odometry: "
                           "missing key")
    assert len(problems) == 5


def test_text_fits_80_columns_and_says_what_matters(faulty, sample):
    text = render(summarise(open_recording(faulty)))
    assert max(len(line) for line in text.splitlines()) <= 80
    assert "gaps         /sonar/s1: 1 over 2 x 0.100 s, longest 0.60 s after 0.40 s" in text
    assert "problems     /scan: 100% of laser steps are invalid" in text
    assert "\n             /sonar/s2: no messages\n" in text
    assert "rig          none" in text
    channel_rows = [line.split() for line in text.splitlines() if line.startswith("/")]
    assert ["/sonar/s2", "Range", "0", "0.00", "-", "-"] in channel_rows
    sample_text = render(summarise(open_recording(sample[0])))
    assert max(len(line) for line in sample_text.splitlines()) <= 80
    assert "problems     none" in sample_text
    assert "events       1 x dflog.station" in sample_text


def test_a_rig_without_sonars_says_so(tmp_path):
    path = tmp_path / "laser-only.mcap"
    rig = "[rig]\nname = \"bare\"\nbase_frame = \"base_link\"\n[odometry]\nsource = \"fixed\"\n"
    with RecordingWriter(path, rig_text=rig) as writer:
        writer.write("/scan", scan(T0, beams=10), T0)
    text = render(summarise(open_recording(path)))
    assert "rig          bare: no sonars, laser none, odometry fixed\n" in text


def test_cli_prints_text_or_json(sample, capsys, tmp_path):
    path, _ = sample
    assert main(["info", str(path)]) == 0
    assert capsys.readouterr().out.startswith(f"recording    {path}")
    assert main(["info", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(
        json.dumps(summarise(open_recording(path))))
    assert main(["info", str(tmp_path / "missing.mcap")]) == 2
    assert capsys.readouterr().err.strip() == (f"dflog info: error: {tmp_path / 'missing.mcap'}: "
                                               "no such recording")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    assert main(["info", str(cut)]) == 2
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == (
        f"dflog info: error: {cut}: truncated recording: no MCAP footer at the end (the writer "
        f"did not finish, e.g. it crashed); run `dflog recover {cut} FIXED.mcap` to rebuild it\n")
