"""RecordingWriter and open_recording: what is written is what is read, by dflog and by mcap."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from support.format import (
    NS,
    RIG_TEXT,
    SCAN_NS,
    T0,
    canonical,
    from_ros,
    pose,
    scan,
    sonar,
    write_sample,
)

import dflog.recording.reader
from dflog.errors import DflogError, RecordingError
from dflog.recording import cdr
from dflog.recording.mcap_layout import MESSAGE_PREFIX
from dflog.recording.messages import INFO, WARN, quaternion_to_yaw
from dflog.recording.reader import open_recording
from dflog.recording.schemas import SCHEMAS
from dflog.recording.writer import IMPORTED_CHUNK_SPAN_NS, RecordingWriter


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("rec") / "sample.mcap"
    return path, write_sample(path)


def test_channels_report_counts_and_log_time_ranges(sample):
    path, _ = sample
    rec = open_recording(path)
    assert sorted(rec.channels) == ["/events", "/grid/sonar", "/pose", "/scan", "/sonar/s1",
                                    "/sonar/s2", "/tf_static"]
    scan_info = rec.channels["/scan"]
    assert scan_info.schema_name == "sensor_msgs/msg/LaserScan"
    assert scan_info.message_count == 125
    assert scan_info.start_ns == T0 + 2_000_000
    assert scan_info.end_ns == T0 + 124 * SCAN_NS + 2_000_000
    assert rec.channels["/sonar/s2"].message_count == 25
    assert rec.channels["/events"].schema_name == "rcl_interfaces/msg/Log"


def test_scans_come_back_bit_for_bit(sample):
    path, written = sample
    scans = open_recording(path).scans()
    expected = [m for topic, _, m in written if topic == "/scan"]
    assert scans.ranges.shape == (125, 40) and scans.ranges.dtype == np.float32
    assert scans.ranges.tobytes() == b"".join(m.ranges.tobytes() for m in expected)
    assert scans.stamp_ns.tolist() == [m.stamp_ns for m in expected]
    assert scans.log_time_ns.tolist() == [m.stamp_ns + 2_000_000 for m in expected]
    first = expected[0]
    as_float32 = [float(np.float32(v)) for v in (first.angle_min, first.angle_increment,
                                                   first.scan_time, first.range_max)]
    assert [scans.angle_min, scans.angle_increment, scans.scan_time, scans.range_max] == as_float32
    assert scans.frame_id == "laser"
    np.testing.assert_allclose(scans.angles(), as_float32[0] + np.arange(40) * as_float32[1])


def test_sonar_frame_merges_channels_sorted_by_stamp(sample):
    path, _ = sample
    frame = open_recording(path).sonar()
    assert frame.columns == ["stamp_ns", "log_time_ns", "topic", "frame_id", "range_m",
                             "min_range", "max_range", "field_of_view"]
    assert frame.height == 50
    assert frame["stamp_ns"].is_sorted()
    first, second = frame.row(0), frame.row(1)  # s2 is stamped 1 ms before s1
    assert first[:4] == (T0, T0 + 4_000_000, "/sonar/s2", "sonar_s2")
    assert second[:4] == (T0 + 1_000_000, T0 + 3_000_000, "/sonar/s1", "sonar_s1")
    assert first[4] == pytest.approx(2.0) and second[4] == pytest.approx(1.0)
    assert str(frame.schema["range_m"]) == "Float32"


def test_poses_events_transforms_and_grid(sample):
    path, _ = sample
    rec = open_recording(path)
    poses = rec.poses()
    assert poses.height == 25
    assert poses.row(3) == pytest.approx((T0 + 15 * SCAN_NS, T0 + 15 * SCAN_NS + 5_000_000,
                                          "map", 1.5, -0.75, 0.3))
    events = rec.events()
    assert events.rows() == [(T0 + 10**9, T0 + 10**9, INFO, "dflog.station", "begin 0"),
                             (T0 + 2 * 10**9, T0 + 2 * 10**9, WARN, "dflog.driver.laser",
                              "checksum error")]
    laser, sonar_s1 = rec.transforms()
    assert (laser.child_frame_id, laser.x, sonar_s1.qz) == ("laser", 0.1, -0.7071)
    ((topic, log_time, grid),) = rec.messages(["/grid/sonar"])
    assert (topic, log_time, grid.width, grid.data.tolist()) == (
        "/grid/sonar", T0 + 3 * 10**9, 3, [-1, 0, 100, 50, 0, -1])


def test_frame_ids_read_from_the_headers_alone(sample):
    path, _ = sample
    rec = open_recording(path)
    assert rec.frame_ids("/pose") == {"map"}
    assert rec.frame_ids("/scan") == {msg.frame_id for _, _, msg in rec.messages(["/scan"])}
    assert rec.frame_ids("/grid/sonar") == {grid.frame_id for _, _, grid in
                                            rec.messages(["/grid/sonar"])}


def test_messages_yield_everything_in_log_time_order(sample):
    path, written = sample
    read = list(open_recording(path).messages())
    assert [(t, lt) for t, lt, _ in read] == sorted(((t, lt) for t, lt, _ in written),
                                                    key=lambda item: item[1])
    by_key = {(t, lt): m for t, lt, m in written if m is not None}
    for topic, log_time, message in read:
        if (topic, log_time) in by_key:
            assert canonical(message) == canonical(by_key[(topic, log_time)])


def test_file_level_records(sample):
    path, _ = sample
    rec = open_recording(path)
    assert rec.session == {"environment": "env1", "operator": "ana"}
    assert rec.metadata["dflog.rig"] == {"toml": RIG_TEXT}
    assert sorted(rec.attachments) == ["blueprint.toml", "rig.toml"]
    assert rec.attachments["rig.toml"] == RIG_TEXT.encode()
    assert rec.rig.name == "paper-robot" and len(rec.rig.sonars) == 7
    assert rec.blueprint.name == "env1"


def test_mcap_ros2_decodes_every_message_as_written(sample):
    path, written = sample
    expected = {(t, lt): m for t, lt, m in written if m is not None}
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        count = 0
        for schema, channel, message, ros in reader.iter_decoded_messages():
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            original = expected.get((channel.topic, message.log_time))
            if original is not None:
                assert canonical(from_ros(schema.name, ros)) == canonical(original)
            count += 1
        assert count == len(written)


def test_channels_offer_rosbag2_qos_and_tf_static_is_latched(sample):
    path, _ = sample
    with open(path, "rb") as file:
        channels = {c.topic: c for c in make_reader(file).get_summary().channels.values()}
    qos = {topic: c.metadata["offered_qos_profiles"] for topic, c in channels.items()}
    assert "durability: 1\n" in qos["/tf_static"]  # transient_local, as ROS 2 latches it
    assert all("durability: 2\n" in q for t, q in qos.items() if t != "/tf_static")
    assert qos["/scan"].startswith("- history: 3\n  depth: 0\n  reliability: 1\n")


def test_no_chunk_spans_more_than_a_second_of_log_time(sample):
    path, _ = sample
    with open(path, "rb") as file:
        chunks = make_reader(file).get_summary().chunk_indexes
    assert len(chunks) >= 4  # 3.5 s of data
    assert all(c.message_end_time - c.message_start_time <= NS for c in chunks)
    assert all(c.compression == "zstd" for c in chunks)


@pytest.mark.parametrize(("every_s", "spans_s"), [
    (3, [27, 27, 12]),         # 10 records fill a chunk before it spans a minute: 10, 10, 5
    (25, [50] * 8 + [0]),      # a minute is reached first: 3 scans a chunk, the last alone
])
def test_an_importers_chunks_close_at_a_minute_or_by_size(tmp_path, every_s, spans_s):
    path = tmp_path / "imported.mcap"
    record = len(cdr.encode(scan(T0, beams=40, seed=0))) + MESSAGE_PREFIX
    with RecordingWriter(path, chunk_span_ns=IMPORTED_CHUNK_SPAN_NS,
                         chunk_bytes=10 * record - 1) as writer:
        for k in range(25):
            stamp = T0 + k * every_s * NS
            writer.write("/scan", scan(stamp, beams=40, seed=k), stamp)
    with open(path, "rb") as file:
        chunks = sorted(make_reader(file).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert [c.message_end_time - c.message_start_time for c in chunks] == [
        span * NS for span in spans_s]
    assert len(open_recording(path).scans().stamp_ns) == 25


def test_offline_writer_is_deterministic(tmp_path):
    write_sample(tmp_path / "a.mcap")
    write_sample(tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_time_range_reads_only_overlapping_chunks(sample, monkeypatch):
    path, _ = sample
    rec = open_recording(path)
    start, end = T0 + 1_500_000_000, T0 + 2_100_000_000
    with open(path, "rb") as file:
        summary = make_reader(file).get_summary()
    (scan_id,) = [c.id for c in summary.channels.values() if c.topic == "/scan"]
    chunks = summary.chunk_indexes
    overlapping = [c for c in chunks if c.message_end_time >= start
                   and c.message_start_time < end and scan_id in c.message_index_offsets]
    decompressed = []
    real = dflog.recording.reader._decompress_chunk
    monkeypatch.setattr(dflog.recording.reader, "_decompress_chunk",
                        lambda blob, chunk, *rest: decompressed.append(chunk) or
                        real(blob, chunk, *rest))
    scans = rec.scans(start_ns=start, end_ns=end)
    assert len(decompressed) == len(overlapping) < len(chunks)
    assert scans.log_time_ns.min() >= start and scans.log_time_ns.max() < end
    log_times = T0 + np.arange(125) * SCAN_NS + 2_000_000
    assert scans.log_time_ns.tolist() == log_times[(log_times >= start)
                                                   & (log_times < end)].tolist()


def test_iter_scans_streams_fixed_batches(sample):
    path, _ = sample
    rec = open_recording(path)
    batches = list(rec.iter_scans(batch=16))
    assert [len(b) for b in batches] == [16] * 7 + [13]
    whole = rec.scans()
    assert np.concatenate([b.ranges for b in batches]).tobytes() == whole.ranges.tobytes()
    assert np.concatenate([b.stamp_ns for b in batches]).tolist() == whole.stamp_ns.tolist()


def test_a_layout_change_starts_a_new_batch(tmp_path):
    path = tmp_path / "mixed.mcap"
    with RecordingWriter(path) as writer:
        for k in range(10):
            beams = 30 if 4 <= k < 6 else 40  # two odd scans inside one chunk
            writer.write("/scan", scan(T0 + k * SCAN_NS, beams=beams, seed=k), T0 + k * SCAN_NS)
    rec = open_recording(path)
    batches = list(rec.iter_scans(batch=100))
    assert [(len(b), b.ranges.shape[1]) for b in batches] == [(4, 40), (2, 30), (4, 40)]
    assert batches[1].ranges.tobytes() == b"".join(
        scan(T0 + k * SCAN_NS, beams=30, seed=k).ranges.tobytes() for k in (4, 5))
    with pytest.raises(RecordingError, match="changes layout 2 times"):
        rec.scans()


def test_poses_and_sonar_of_mixed_layouts_are_decoded_as_one_by_one(tmp_path):
    """Columns decoded a chunk at a time equal the one-message decoder's values, also where the
    frame id (and so the layout) changes inside a chunk."""
    path = tmp_path / "mixed.mcap"
    written = []
    with RecordingWriter(path) as writer:
        for k in range(12):
            stamp = T0 + k * SCAN_NS
            p = pose(stamp, k / 7, -k / 3, 3.0 - k / 2)
            if 5 <= k < 8:
                p = dataclasses.replace(p, frame_id="odom_long_name")
            r = sonar(stamp, "s1" if k % 3 else "s22", 0.2 + k / 10)  # on one channel
            writer.write("/pose", p, stamp)
            writer.write("/sonar/s1", r, stamp)
            written.append((p, r))
    rec = open_recording(path)
    poses, readings = rec.poses(), rec.sonar()
    assert poses.rows() == [(p.stamp_ns, p.stamp_ns, p.frame_id, p.x, p.y,
                             quaternion_to_yaw(p.qx, p.qy, p.qz, p.qw)) for p, _ in written]
    f32 = lambda v: float(np.float32(v))  # noqa: E731
    assert readings.rows() == [(r.stamp_ns, r.stamp_ns, "/sonar/s1", r.frame_id,
                                f32(r.range), f32(r.min_range), f32(r.max_range),
                                f32(r.field_of_view)) for _, r in written]


def test_sonar_channels_read_across_chunks_keep_file_order_where_a_layout_changes(tmp_path):
    """A channel's messages of every chunk are decoded together; where its frame id changes in
    a later chunk only, they fall back to a chunk at a time. Either way the rows come in file
    order (equal stamps of two channels keep it) with the one-message decoder's values."""
    path = tmp_path / "chunks.mcap"
    written = []
    with RecordingWriter(path) as writer:
        for k in range(80):  # 4 s at 20 Hz: several chunks of one second
            stamp = T0 + k * 50_000_000
            frame = "s1_renamed" if 30 <= k < 40 else "s1"
            for topic, r in (("/sonar/s2", sonar(stamp, "s2", 0.3 + k / 100)),
                             ("/sonar/s1", sonar(stamp, frame, 0.5 + k / 100))):
                writer.write(topic, r, stamp)
                written.append((topic, r))
    rec = open_recording(path)
    assert len(rec._chunks) >= 4
    f32 = lambda v: float(np.float32(v))  # noqa: E731
    assert rec.sonar().rows() == [(r.stamp_ns, r.stamp_ns, topic, r.frame_id, f32(r.range),
                                   f32(r.min_range), f32(r.max_range), f32(r.field_of_view))
                                  for topic, r in written]

def test_messages_merge_channels_whose_chunks_overlap_in_time(tmp_path):
    path = tmp_path / "late.mcap"
    with RecordingWriter(path) as writer:
        for k in range(30):  # 3 s on /a, then 3 s on /b logged over the same times
            writer.write("/a", sonar(T0 + k * 10**8, "a"), T0 + k * 10**8)
        for k in range(30):
            writer.write("/b", sonar(T0 + k * 10**8 + 5, "b"), T0 + k * 10**8 + 5)
    log_times = [log_time for _, log_time, _ in open_recording(path).messages()]
    assert log_times == sorted(T0 + k * 10**8 + d for k in range(30) for d in (0, 5))


def test_writer_refuses_log_time_going_backwards(tmp_path):
    with RecordingWriter(tmp_path / "r.mcap") as writer:
        writer.write("/sonar/s1", sonar(T0), T0 + 10)
        writer.write("/sonar/s1", sonar(T0), T0 + 10)  # equal is fine
        writer.write("/sonar/s2", sonar(T0), T0)  # other channels keep their own order
        with pytest.raises(DflogError, match=r"/sonar/s1: log time 1700000000000000009 ns goes "
                                             r"backwards .*at 1700000000000000010 ns"):
            writer.write("/sonar/s1", sonar(T0), T0 + 9)
        with pytest.raises(DflogError, match="/sonar/s1 carries sensor_msgs/msg/Range, got a "
                                             "sensor_msgs/msg/LaserScan"):
            writer.write("/sonar/s1", scan(T0), T0 + 20)


def test_writer_refuses_bad_session_and_closed_use(tmp_path):
    with pytest.raises(DflogError, match=r"session metadata must map strings to strings; "
                                         r"keys \['seed'\]"):
        RecordingWriter(tmp_path / "r.mcap", session={"seed": 3})
    writer = RecordingWriter(tmp_path / "s.mcap")
    writer.close()
    with pytest.raises(DflogError, match="already closed"):
        writer.write("/scan", scan(T0), T0)
    with pytest.raises(DflogError, match="cannot create recording"):
        RecordingWriter(tmp_path / "no" / "such" / "dir.mcap")


def test_reader_errors_name_the_file_and_the_fix(tmp_path, sample):
    path, _ = sample
    with pytest.raises(RecordingError, match=r"nothing\.mcap: no such recording"):
        open_recording(tmp_path / "nothing.mcap")
    (tmp_path / "zip.mcap").write_bytes(b"PK\x03\x04" + bytes(40))
    with pytest.raises(RecordingError, match="starts with bytes 50 4b 03 04 00 00 00 00, expected "
                                         "the MCAP magic 89 4d 43 41 50 30 0d 0a"):
        open_recording(tmp_path / "zip.mcap")
    with pytest.raises(RecordingError, match="a folder, expected a recording"):
        open_recording(tmp_path)
    (tmp_path / "start.mcap").write_bytes(path.read_bytes()[:5])
    with pytest.raises(RecordingError, match=r"start\.mcap: the file ends after 5 bytes"):
        open_recording(tmp_path / "start.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(RecordingError, match=r"truncated recording.*run `dflog recover"):
        open_recording(cut)
    data = bytearray(path.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20:-8 - 12], "little")  # from the footer
    data[summary_start + 20] ^= 0x01
    spoiled = tmp_path / "spoiled.mcap"
    spoiled.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"the summary \(index\) fails its CRC check; run "
                                         r"`dflog recover"):
        open_recording(spoiled)
    rec = open_recording(path)
    with pytest.raises(RecordingError, match=r"no channel '/laser'; it has /events, /grid/sonar"):
        rec.scans("/laser")
    with pytest.raises(RecordingError, match="/pose carries geometry_msgs/msg/PoseStamped"):
        rec.scans("/pose")


def _spoil_scan_index(path: Path, out: Path, chunk_number: int, at: int, value: bytes) -> None:
    """Copy ``path`` to ``out`` with ``value`` written ``at`` bytes into the /scan message index
    of chunk ``chunk_number`` (0: opcode, 11: byte count, 15: first entry's log time, 23: its
    offset)."""
    with open(path, "rb") as file:
        summary = make_reader(file).get_summary()
    (scan_id,) = [c.id for c in summary.channels.values() if c.topic == "/scan"]
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    index_at = chunks[chunk_number].message_index_offsets[scan_id] + at
    data = bytearray(path.read_bytes())
    data[index_at:index_at + len(value)] = value
    out.write_bytes(bytes(data))


def test_a_spoiled_message_index_is_refused_in_one_line(tmp_path, sample):
    path, _ = sample
    spoiled = tmp_path / "spoiled.mcap"
    _spoil_scan_index(path, spoiled, 1, 23, (2**40).to_bytes(8, "little"))  # first of several
    with pytest.raises(RecordingError, match=r"corrupt chunk at byte \d+ \(log times "
                                             r"\d+\.\.\d+ ns, 1\.010\.\.1\.990 s into the "
                                             r"recording\): a message index of channel \d+ "
                                             r"points at bytes that are not message records"):
        open_recording(spoiled).scans()
    _spoil_scan_index(path, spoiled, 1, 11, (2**31).to_bytes(4, "little"))
    with pytest.raises(RecordingError, match=r"MessageIndex record; run `dflog recover"):
        open_recording(spoiled).scans()
    _spoil_scan_index(path, spoiled, 1, 0, b"\x05")
    with pytest.raises(RecordingError, match="not a valid MessageIndex record"):
        open_recording(spoiled).scans()


def test_chunks_without_message_indexes_are_walked(tmp_path):
    path = tmp_path / "unindexed.mcap"
    with open(path, "wb") as file:  # small chunks: /a fills the first ones, /b the last ones
        writer = McapWriter(file, index_types=IndexType.CHUNK, chunk_size=200)
        writer.start("ros2", "test")
        schema = writer.register_schema("sensor_msgs/msg/Range", "ros2msg",
                                        SCHEMAS["sensor_msgs/msg/Range"].encode())
        for topic, first in (("/a", 0), ("/b", 10)):
            channel = writer.register_channel(topic, "cdr", schema)
            for k in range(first, first + 5):
                writer.add_message(channel, T0 + k, cdr.encode(sonar(T0 + k, topic[1:])), T0 + k)
        writer.finish()
    rec = open_recording(path)
    assert [(c.message_count, c.start_ns, c.end_ns) for c in rec.channels.values()] == [
        (5, T0, T0 + 4), (5, T0 + 10, T0 + 14)]
    assert rec.log_times("/b").tolist() == [T0 + k for k in range(10, 15)]
    assert rec.sonar()["topic"].to_list() == ["/a"] * 5 + ["/b"] * 5


def test_a_chunk_without_indexes_whose_records_overrun_it_is_refused(tmp_path):
    path = tmp_path / "unindexed.mcap"
    payload = cdr.encode(sonar(T0))
    with open(path, "wb") as file:
        writer = McapWriter(file, compression=CompressionType.NONE, index_types=IndexType.CHUNK)
        writer.start("ros2", "test")
        channel = writer.register_channel("/sonar/s1", "cdr", writer.register_schema(
            "sensor_msgs/msg/Range", "ros2msg", SCHEMAS["sensor_msgs/msg/Range"].encode()))
        for k in range(3):
            writer.add_message(channel, T0 + k, payload, T0 + k)
        writer.finish()
    assert open_recording(path).sonar()["stamp_ns"].to_list() == [T0] * 3
    data = bytearray(path.read_bytes())
    last_message = data.rindex(payload) - 31  # opcode, length, channel, sequence, two times
    assert data[last_message] == 0x05
    data[last_message + 1:last_message + 9] = (len(payload) + 23).to_bytes(8, "little")
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"corrupt chunk at byte 33 .* fails its CRC check"):
        open_recording(path)
    data[33 + 33:33 + 37] = bytes(4)  # no chunk CRC (it is optional): the walk finds the overrun
    path.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=r"unindexed\.mcap: corrupt chunk at byte 33 .*: a "
                                             r"chunk's record at byte \d+ runs past the chunk's "
                                             "end"):
        open_recording(path).sonar()


def test_rerun_finds_no_problem_in_a_recording(sample):
    path, _ = sample
    rerun = Path(sys.executable).parent / "rerun"
    result = subprocess.run([str(rerun), "mcap", "check", "--full", str(path)], capture_output=True,
                            text=True, timeout=120, env={**os.environ, "CI": "1"})
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()
            if line.startswith(("ok ", "warn", "error", "fail"))]
    assert len(rows) == 7 and all(row[0] == "ok" and row[-1] == "—" for row in rows)


def test_channels_of_foreign_types_are_listed_but_not_decoded(tmp_path):
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as file:
        writer = McapWriter(file)
        writer.start("ros2", "test")
        chatter = writer.register_channel("/chatter", "cdr", writer.register_schema(
            "std_msgs/msg/String", "ros2msg", b"string data"))
        ranges = writer.register_channel("/sonar/s1", "cdr", writer.register_schema(
            "sensor_msgs/msg/Range", "ros2msg", SCHEMAS["sensor_msgs/msg/Range"].encode()))
        writer.add_message(chatter, T0, b"\0\1\0\0\2\0\0\0a\0", T0)
        writer.add_message(ranges, T0 + 1, cdr.encode(sonar(T0)), T0)
        writer.finish()
    rec = open_recording(path)
    assert rec.channels["/chatter"].message_count == 1
    assert rec.log_times("/chatter").tolist() == [T0]
    assert [(topic, log_time) for topic, log_time, _ in rec.messages()] == [("/sonar/s1", T0 + 1)]
    with pytest.raises(RecordingError, match="/chatter carries std_msgs/msg/String, which dflog "
                                         "cannot decode"):
        list(rec.messages(["/chatter"]))


def test_the_writer_writes_the_rigs_mounts_before_the_first_message(tmp_path):
    from dflog.recording.messages import PoseStamped
    from dflog.recording.transforms import static_transforms
    from dflog.world.rig import load_rig

    rig = load_rig(Path(__file__).resolve().parents[1] / "recorders" / "rigs"
                   / "paper-robot.toml")
    with RecordingWriter(tmp_path / "a.mcap", rig=rig) as writer:
        writer.write("/pose", PoseStamped(5, "map", 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0), 7)
    rec = open_recording(tmp_path / "a.mcap")
    assert rec.rig == rig
    assert rec.log_times("/tf_static").tolist() == [7]
    assert rec.transforms() == static_transforms(rig, 7).transforms
    # A /tf_static of the caller's own (a second laser's mount) comes instead.
    with RecordingWriter(tmp_path / "b.mcap", rig=rig) as writer:
        writer.write("/tf_static", static_transforms(rig, 3), 3)
        writer.write("/pose", PoseStamped(5, "map", 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0), 7)
    assert open_recording(tmp_path / "b.mcap").log_times("/tf_static").tolist() == [3]
