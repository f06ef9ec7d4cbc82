"""dflog info: channels, rates, gaps, rig, session, attachments and problems of a recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from support.format import NS, RIG_TEXT, T0, pose, scan, sonar, write_sample

from dflog.app.cli import main
from dflog.app.commands.info import render, summarise
from dflog.errors import RecordingError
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
    # Named as the build names them: NaN invalid, +inf or >= 5.6 m no-echo, < 0.02 m too close.
    assert laser["invalid_fraction"] == pytest.approx(np.mean(np.isnan(ranges)))
    assert laser["no_echo_fraction"] == pytest.approx(np.mean(ranges >= np.float32(5.6)))
    assert laser["too_close_fraction"] == pytest.approx(np.mean(ranges < np.float32(0.02)))
    assert laser["invalid_fraction"] + laser["no_echo_fraction"] > 0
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
        "/scan: 100% of laser steps cannot be mapped (invalid: NaN, or too close: below the "
        "scan's minimum)",
        "/scan: header stamps are a median 5.0 s away from log times (device clock not "
        "mapped onto the host clock?)",
        "/sonar/s1: log time goes backwards 1 times",
        "/sonar/s2: no messages"]
    # The scans stop at 75 ms and /chatter at 1 ms of the 1.1 s.
    assert sorted(problems[4:6]) == [
        "/chatter: ends 1.1 s before the recording does (100% of it): a sensor that stopped?",
        "/scan: ends 1.0 s before the recording does (93% of it): a sensor that stopped?"]
    assert problems[6] == (f"the rig does not parse: {faulty} (dflog.rig): odometry: "
                           "missing key")
    assert len(problems) == 7


def assert_fits(text: str, *paths: Path) -> None:
    """Every line fits 80 columns but those naming one of ``paths``, which hold it whole (the
    temporary folder's name depends on the user and the machine, its length on both)."""
    for line in text.splitlines():
        assert len(line) <= 80 or any(str(path) in line for path in paths), line


def test_text_fits_80_columns_and_says_what_matters(faulty, sample):
    text = render(summarise(open_recording(faulty)))
    assert_fits(text, faulty)
    assert text.startswith(f"recording    {faulty} (")
    assert "gaps         /sonar/s1: 1 over 2 x 0.100 s, longest 0.60 s after 0.40 s" in text
    assert "problems     /scan: 100% of laser steps cannot be mapped" in text
    assert "\n             /sonar/s2: no messages\n" in text
    assert "rig          none" in text
    channel_rows = [line.split() for line in text.splitlines() if line.startswith("/")]
    assert ["/sonar/s2", "Range", "0", "0.00", "-", "-"] in channel_rows
    sample_text = render(summarise(open_recording(sample[0])))
    assert_fits(sample_text, sample[0])
    assert "problems     none" in sample_text
    assert "events       1 x dflog.station" in sample_text


def test_a_rig_without_sonars_says_so(tmp_path):
    path = tmp_path / "laser-only.mcap"
    rig = "[rig]\nname = \"bare\"\nbase_frame = \"base_link\"\n[odometry]\nsource = \"fixed\"\n"
    with RecordingWriter(path, rig_text=rig) as writer:
        writer.write("/scan", scan(T0, beams=10), T0)
    text = render(summarise(open_recording(path)))
    assert "rig          bare: no sonars, laser none, odometry fixed\n" in text


def test_a_recording_without_range_readings_names_the_missing_sensors(tmp_path, capsys):
    path = tmp_path / "poses-only.mcap"
    with RecordingWriter(path, rig_text=RIG_TEXT) as writer:
        for k in range(3):
            writer.write("/pose", pose(T0 + k * NS, k / 10, 0.0, 0.0), T0 + k * NS)
    sensors = ", ".join([f"sonar s{i} (/sonar/s{i})" for i in range(1, 8)]
                        + ["laser hokuyo (/scan)"])
    problem = ("no range channel: no sonar (sensor_msgs/Range) or laser (sensor_msgs/LaserScan) "
               f"reading, nothing a build can map; the rig's sensors without readings: {sensors}")
    assert summarise(open_recording(path))["problems"] == [problem]
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "problems     none" not in text
    assert " ".join(text.split("\nproblems ")[1].split()) == problem


def test_cli_prints_text_or_json(sample, capsys, tmp_path):
    path, _ = sample
    assert main(["info", str(path)]) == 0
    assert capsys.readouterr().out.startswith(f"recording    {path}")
    assert main(["info", "--json", str(path)]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(
        json.dumps(summarise(open_recording(path))))
    assert main(["info", str(tmp_path / "missing.mcap")]) == RecordingError.exit_code
    assert capsys.readouterr().err.strip() == (f"dflog info: error: {tmp_path / 'missing.mcap'}: "
                                               "no such recording")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-100])
    assert main(["info", str(cut)]) == RecordingError.exit_code
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == (
        f"dflog info: error: {cut}: truncated recording: no MCAP footer at the end (the writer "
        f"did not finish, e.g. it crashed); run `dflog recover {cut} FIXED.mcap` to rebuild it\n")


def test_what_the_build_needs_to_know(tmp_path, capsys):
    """A relative clock, a sensor that stopped, no-echo sonar readings, where the poses come
    from and the importer's counts."""
    from recorders.importers.table import import_table

    (tmp_path / "s.txt").write_text("".join(
        f"{k}.0 {'5110' if k % 2 else '1200'} {900 if k < 3 else 'x'}\n" for k in range(30)))
    (tmp_path / "p.txt").write_text("".join(f"{k}.0 {k * 100} 0 0\n" for k in range(30)))
    (tmp_path / "m.toml").write_text(
        '[time]\nunit = "s"\n[sonar]\nfile = "s.txt"\ntime_column = 1\nrange_unit = "mm"\n'
        'no_echo = 5110\nmax_range = 5.0\nbeta_deg = 15.0\n'
        '[[sonar.channel]]\ncolumn = 2\nbearing_deg = 0\n'
        '[[sonar.channel]]\ncolumn = 3\nbearing_deg = 90\n'
        '[pose]\nfile = "p.txt"\ntime_column = 1\nx_column = 2\ny_column = 3\n'
        'theta_column = 4\nlength_unit = "mm"\nangle_unit = "tenth_deg"\n')
    import_table(tmp_path / "m.toml", tmp_path / "r.mcap")
    summary = summarise(open_recording(tmp_path / "r.mcap"))
    # Rows 4 to 30 of s.txt are refused (s2 reads "x"): the ring stops after 2 s of 29.
    assert summary["problems"] == [
        "times before 2000 (the first is 1970-01-01 00:00:00 UTC): a relative clock read as "
        "absolute?",
        "/sonar/s1: ends 27.0 s before the recording does (93% of it): a sensor that stopped?",
        "/sonar/s2: ends 27.0 s before the recording does (93% of it): a sensor that stopped?"]
    assert summary["sonar"] == {"readings": 6, "channels": 2, "echo": pytest.approx(5 / 6),
                                "no_echo": pytest.approx(1 / 6), "too_close": 0.0,
                                "invalid": 0.0}
    assert summary["poses"] == {"topics": {"/pose": {"messages": 30, "frames": ["odom"]}},
                                "from": "p.txt", "rig_odometry": "imported"}
    assert summary["import"]["read.s.txt rounds"] == "3"
    assert summary["import"]["skipped.s.txt lines with a field that is no number"] == "27"
    text = render(summary)
    assert "sonar        6 readings on 2 channels: 83.3% echo, 16.7% no-echo" in text
    assert "poses        /pose: 30 in frame odom\n             from p.txt; rig odometry source " \
        "imported" in text
    assert f"\nimport       from {tmp_path / 'm.toml'}\n" in text
    assert "skipped: 27 s.txt lines with a field" in text
    assert_fits(text, tmp_path)
