"""dflog recover: a recording cut at any byte, or with garbage after it, becomes a valid file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from support.format import NS, T0, scan, sonar, write_sample

from dflog.app.cli import main
from dflog.errors import RecordingError
from dflog.recording import cdr
from dflog.recording.reader import open_recording
from dflog.recording.recover import recover
from dflog.recording.writer import RecordingWriter

MessageKey = tuple[str, int, bytes]  # topic, log time, CDR payload


def messages_of(path: Path) -> list[MessageKey]:
    """Every message of a finished file, through mcap's seeking reader."""
    with open(path, "rb") as file:
        return [(channel.topic, message.log_time, message.data)
                for _, channel, message in SeekingReader(file).iter_messages(log_time_order=False)]


def top_level_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of each record of a finished file, outside chunks."""
    records, at = [], 8
    while at < len(data) - 8:
        opcode, length = data[at], int.from_bytes(data[at + 1:at + 9], "little")
        records.append((opcode, at, at + 9 + length))
        at += 9 + length
    return records


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list, dict[int, list]]:
    """The sample recording's bytes, its records, and the messages of each chunk by end byte."""
    path = tmp_path_factory.mktemp("rec") / "sample.mcap"
    write_sample(path)
    chunks = {}
    with open(path, "rb") as file:
        summary = SeekingReader(file).get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        for index in summary.chunk_indexes:
            file.seek(index.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(file))
            chunks[index.chunk_start_offset + index.chunk_length] = [
                (topics[m.channel_id], m.log_time, m.data)
                for m in breakup_chunk(chunk) if isinstance(m, Message)]
    data = path.read_bytes()
    return data, top_level_records(data), chunks


def expected_after_cut(chunks: dict[int, list], cut: int) -> list[MessageKey]:
    return [m for end, messages in sorted(chunks.items()) if end <= cut for m in messages]


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_a_cut_at_any_byte_keeps_exactly_the_complete_chunks(sample, tmp_path):
    data, records, chunks = sample
    boundaries = {edge for _, start, end in records for edge in (start, start + 1, end - 1)}
    cuts = sorted(set(range(60, len(data), 397)) | boundaries)
    header_end = records[0][2]
    metadata_ends = [end for opcode, _, end in records if opcode == 0x0C]
    attachment_ends = [end for opcode, _, end in records if opcode == 0x09]
    assert len(chunks) >= 4 and len(metadata_ends) == 2 and len(attachment_ends) == 2
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    for cut in cuts:
        broken.write_bytes(data[:cut])
        if cut < header_end:
            with pytest.raises(RecordingError, match="nothing to recover"):
                recover(broken, out, force=True)
            continue
        report = recover(broken, out, force=True)
        assert sorted(messages_of(out)) == sorted(expected_after_cut(chunks, cut)), cut
        assert report.messages == len(expected_after_cut(chunks, cut))
        assert report.partial_chunk_messages == 0  # the sample's chunks are single zstd blocks
        rec = open_recording(out)
        assert len(rec.metadata) == sum(end <= cut for end in metadata_ends)
        assert len(rec.attachments) == sum(end <= cut for end in attachment_ends)


def test_garbage_after_the_cut_changes_nothing(sample, tmp_path):
    data, records, chunks = sample
    rng = np.random.default_rng(5)
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    chunk_ends = sorted(chunks)
    for cut in (chunk_ends[1], chunk_ends[2] - 1000, records[-3][1]):
        for _ in range(5):
            broken.write_bytes(data[:cut] + rng.bytes(int(rng.integers(1, 3000))))
            recover(broken, out, force=True)
            assert sorted(messages_of(out)) == sorted(expected_after_cut(chunks, cut))


def test_a_spoiled_chunk_is_dropped_and_the_rest_kept(sample, tmp_path):
    data, records, chunks = sample
    chunk_records = [(start, end) for opcode, start, end in records if opcode == 0x06]
    start, end = chunk_records[1]
    spoiled = bytearray(data)
    spoiled[end - 50] ^= 0xFF  # inside the compressed records
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    broken.write_bytes(bytes(spoiled))
    report = recover(broken, out, force=True)
    assert report.lost_chunks and f"byte {start}" in report.lost_chunks[0]
    kept = [m for chunk_end, messages in chunks.items() if chunk_end != end for m in messages]
    assert sorted(messages_of(out)) == sorted(kept)
    assert report.finished and report.chunks == len(chunks) - 1


def test_an_attachment_failing_its_crc_is_dropped(sample, tmp_path):
    data, records, _ = sample
    end = next(e for opcode, _, e in records if opcode == 0x09)
    spoiled = bytearray(data)
    spoiled[end - 10] ^= 0x01
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    broken.write_bytes(bytes(spoiled))
    report = recover(broken, out, force=True)
    assert report.lost_attachments == ["rig.toml (fails its CRC check)"]
    assert list(open_recording(out).attachments) == ["blueprint.toml"]


def test_a_finished_file_is_copied_whole(sample, tmp_path):
    data, _, chunks = sample
    source, out = tmp_path / "whole.mcap", tmp_path / "out.mcap"
    source.write_bytes(data)
    report = recover(source, out)
    assert report.finished and not report.lost_chunks
    assert messages_of(out) == messages_of(source)
    original, copy = open_recording(source), open_recording(out)
    assert copy.metadata == original.metadata and copy.attachments == original.attachments
    assert copy.channels == original.channels
    with open(out, "rb") as file:
        copied = SeekingReader(file).get_summary()
    assert len(copied.chunk_indexes) == len(chunks)  # the source's chunk boundaries
    assert all(c.metadata["offered_qos_profiles"] for c in copied.channels.values())


def test_complete_records_of_a_cut_uncompressed_chunk_are_kept(tmp_path):
    source = tmp_path / "plain.mcap"
    payloads = [cdr.encode(sonar(T0 + k, distance=k / 10)) for k in range(50)]
    with open(source, "wb") as file:
        writer = McapWriter(file, compression=CompressionType.NONE)
        writer.start("ros2", "test")
        schema = writer.register_schema("sensor_msgs/msg/Range", "ros2msg", b"")
        channel = writer.register_channel("/sonar/s1", "cdr", schema)
        for k, payload in enumerate(payloads):
            writer.add_message(channel, T0 + k, payload, T0 + k)
        writer.finish()
    data = source.read_bytes()
    chunk_start, chunk_end = next((s, e) for op, s, e in top_level_records(data) if op == 0x06)
    records_start = chunk_start + 9 + 8 + 8 + 8 + 4 + 4 + 8  # compression name ""
    # inside the chunk: schema and channel records, then one message record per payload
    first_message = data.index(payloads[0], records_start) - 31
    record_size = 31 + len(payloads[0])
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    for cut in range(first_message, chunk_end, 37):
        broken.write_bytes(data[:cut])
        report = recover(broken, out, force=True)
        complete = (cut - first_message) // record_size
        assert [m[2] for m in messages_of(out)] == payloads[:complete]
        assert report.partial_chunk_messages == complete and report.chunks == 0


def test_whole_zstd_blocks_of_a_cut_chunk_are_kept(tmp_path):
    source = tmp_path / "big.mcap"
    scans = [scan(T0 + k * 5_000_000, seed=k) for k in range(100)]  # ~280 kB in 0.5 s: 3 blocks
    with RecordingWriter(source) as writer:
        for s in scans:
            writer.write("/scan", s, s.stamp_ns)
    data = source.read_bytes()
    chunk_end = next(e for op, _, e in top_level_records(data) if op == 0x06)
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    broken.write_bytes(data[:chunk_end - 20])
    report = recover(broken, out, force=True)
    kept = [m[2] for m in messages_of(out)]
    # zstd blocks hold at most 128 KiB: at least the first block's 46 scans of 2.8 kB decode
    assert 46 <= len(kept) < 100 == len(scans)
    assert kept == [cdr.encode(s) for s in scans[:len(kept)]]
    assert report.partial_chunk_messages == len(kept)


def test_cli_prints_what_was_kept_and_lost(sample, tmp_path, capsys):
    data, _, chunks = sample
    cut = sorted(chunks)[1] + 10
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    broken.write_bytes(data[:cut])
    assert main(["recover", str(broken), str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    kept = len(expected_after_cut(chunks, cut))
    assert lines[0] == f"kept {kept} messages: 2 whole chunks"
    assert lines[1] == "kept metadata: dflog.session, dflog.rig"
    assert lines[2] == "kept attachments: rig.toml, blueprint.toml"
    assert lines[3].startswith(f"stopped at byte {sorted(chunks)[1]} of {cut} ")
    assert lines[-1] == f"wrote {out}"
    (tmp_path / "text.mcap").write_text("hello")
    assert main(["recover", str(tmp_path / "text.mcap"), str(out)]) == RecordingError.exit_code
    assert "not an MCAP file: it starts with bytes 68 65 6c 6c 6f" in capsys.readouterr().err
    (tmp_path / "start.mcap").write_bytes(data[:3])
    assert main(["recover", str(tmp_path / "start.mcap"), str(out)]) == RecordingError.exit_code
    assert "the file ends after 3 bytes, inside the MCAP magic" in capsys.readouterr().err
    assert main(["recover", str(tmp_path), str(out)]) == RecordingError.exit_code
    assert "a folder, expected a recording" in capsys.readouterr().err
    assert main(["recover", str(broken), str(broken)]) == 2
    assert "the output must be a new file" in capsys.readouterr().err
    assert main(["recover", str(broken), str(tmp_path / "no" / "out.mcap")]) == 2
    assert "out.mcap: the output's folder" in capsys.readouterr().err
    assert main(["recover", str(broken), str(tmp_path)]) == 2
    assert "the output is a folder, expected a file name" in capsys.readouterr().err


WRITER_SCRIPT = """
import sys, time
from dflog.recording.messages import Range
from dflog.recording.writer import RecordingWriter
with RecordingWriter(sys.argv[1], session={"test": "kill"}, live=True) as writer, \\
        open(sys.argv[2], "w") as side:
    while True:
        now = time.time_ns()
        writer.write("/sonar/s1", Range(now, "sonar_s1", 0, 0.5, 0.15, 6.45, 1.0), now)
        side.write(f"{now}\\n")
        side.flush()
        time.sleep(0.005)
"""


def noted_log_times(side: Path) -> np.ndarray:
    """The log times (ns) of the messages the writer script noted, in order (whole lines)."""
    lines = side.read_text().split("\n")[:-1] if side.exists() else []
    return np.array(lines, dtype=np.int64)


@pytest.mark.slow  # measured over 3 s (pytest --durations)
def test_everything_logged_a_second_before_a_kill_survives_it(tmp_path):
    rec, side, out = tmp_path / "live.mcap", tmp_path / "written.txt", tmp_path / "out.mcap"
    writer = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(rec), str(side)])
    try:
        deadline = time.monotonic() + 60
        while (len(noted := noted_log_times(side)) < 2 or noted[-1] - noted[0] < 3 * NS) \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(writer.pid, signal.SIGKILL)
    finally:
        writer.kill()
        writer.wait()
    report = recover(rec, out)
    written = noted_log_times(side)
    kept = set(open_recording(out).log_times("/sonar/s1").tolist())
    # A chunk is closed (and synced) before it would span more than a second of log time, so
    # once the writer logged its last message every message over a second older is in a closed
    # chunk, however long the writer waited for the CPU before the kill.
    must_survive = written[written < written[-1] - NS]
    # (how many messages that is depends on the machine's speed; 3 s of log time make at
    # least three one-second chunks whatever it is)
    assert must_survive.size and report.chunks >= 2
    assert not [t for t in must_survive.tolist() if t not in kept]
    assert open_recording(out).session == {"test": "kill"}
