"""Nothing read silently wrong: a flipped byte in a recording is refused, named by its chunk,
and every command that reads the recording says so and points at `dflog recover`."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import zstandard
from mcap.reader import SeekingReader
from support.format import T0, scan, write_sample

from dflog.app.cli import main
from dflog.errors import RecordingError
from dflog.recording import cdr
from dflog.recording.reader import CorruptChunkError, open_recording
from dflog.recording.recover import recover
from dflog.recording.writer import RecordingWriter, compress_record_blocks

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"


def chunk_indexes(path: Path) -> list:
    with open(path, "rb") as file:
        summary = SeekingReader(file).get_summary()
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def flipped(source: Path, out: Path, at: int, mask: int = 0x10) -> Path:
    data = bytearray(source.read_bytes())
    data[at] ^= mask
    out.write_bytes(bytes(data))
    return out


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("integrity") / "sample.mcap"
    write_sample(path)
    return path


@pytest.mark.parametrize("source", ["shipped", "written"])
def test_a_flipped_byte_in_any_chunk_is_refused_naming_the_chunk(source, sample, tmp_path):
    # the shipped recording predates the data section CRC: its chunks are checked one by one
    path = SHIPPED if source == "shipped" else sample
    chunks = chunk_indexes(path)
    first = chunks[0].message_start_time
    for chunk in chunks:
        spoiled = flipped(path, tmp_path / "spoiled.mcap",
                          chunk.chunk_start_offset + chunk.chunk_length // 2)
        with pytest.raises(CorruptChunkError) as caught:
            open_recording(spoiled)
        error = caught.value
        assert (error.offset, error.start_ns, error.end_ns) == (
            chunk.chunk_start_offset, chunk.message_start_time, chunk.message_end_time)
        start_s = (chunk.message_start_time - first) / 1e9
        assert str(error).startswith(
            f"{spoiled}: corrupt chunk at byte {chunk.chunk_start_offset} (log times "
            f"{chunk.message_start_time}..{chunk.message_end_time} ns, {start_s:.3f}..")
        assert f"run `dflog recover {spoiled} FIXED.mcap`" in str(error)


def test_a_flipped_log_time_in_a_message_index_is_refused(sample, tmp_path):
    chunk = chunk_indexes(sample)[1]
    index_at = min(chunk.message_index_offsets.values())
    spoiled = flipped(sample, tmp_path / "spoiled.mcap", index_at + 15, 0x01)  # first log time
    with pytest.raises(CorruptChunkError, match="does not match the message records"):
        open_recording(spoiled)


def test_the_data_section_crc_covers_metadata(sample, tmp_path):
    data = sample.read_bytes()
    at = data.index(b"ana")  # the operator in the session metadata
    spoiled = flipped(sample, tmp_path / "spoiled.mcap", at, 0x01)
    with pytest.raises(RecordingError, match="the data section fails its CRC check outside the "
                                             "chunks"):
        open_recording(spoiled)


def test_info_lists_a_corrupt_chunk_as_a_problem(sample, tmp_path, capsys):
    chunk = chunk_indexes(sample)[2]
    spoiled = flipped(sample, tmp_path / "spoiled.mcap",
                      chunk.chunk_start_offset + chunk.chunk_length - 30)
    assert main(["info", str(spoiled), "--json"]) == 0
    import json

    problems = json.loads(capsys.readouterr().out)["problems"]
    assert len(problems) == 1
    assert problems[0].startswith(f"{spoiled}: corrupt chunk at byte {chunk.chunk_start_offset}")


@pytest.mark.parametrize("command", [
    ["build", "{rec}", "--out", "{tmp}/maps"],
    ["view", "{rec}", "--out", "{tmp}/view.rrd"],
    ["metrics", "{rec}", "--out", "{tmp}/m.csv", "--workers", "1", "--no-progress"],
    ["import", "ros2", "{rec}", "--out", "{tmp}/copy.mcap"],
])
def test_commands_refuse_a_corrupt_recording_and_point_at_recover(command, tmp_path, capsys):
    chunk = chunk_indexes(SHIPPED)[4]
    spoiled = flipped(SHIPPED, tmp_path / "spoiled.mcap",
                      chunk.chunk_start_offset + chunk.chunk_length // 3)
    argv = [part.format(rec=spoiled, tmp=tmp_path) for part in command]
    assert main(argv) == 4  # a RecordingError, metrics' lone recording included
    err = capsys.readouterr().err
    assert f"corrupt chunk at byte {chunk.chunk_start_offset}" in err
    assert f"dflog recover {spoiled} FIXED.mcap" in err
    assert "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spoiled.mcap"]  # nothing written


def test_recover_keeps_every_intact_chunk_and_names_the_dropped_one(tmp_path, capsys):
    chunks = chunk_indexes(SHIPPED)
    bad = chunks[3]
    spoiled = flipped(SHIPPED, tmp_path / "spoiled.mcap",
                      bad.chunk_start_offset + bad.chunk_length // 2)
    out = tmp_path / "fixed.mcap"
    assert main(["recover", str(spoiled), str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "nothing was lost" not in "\n".join(lines)
    assert lines[3] == ("the source was complete up to its summary, but 1 of its records "
                        "failed their checks and were dropped:")
    assert lines[4].startswith(f"dropped chunk: the chunk at byte {bad.chunk_start_offset} "
                               f"(log times {bad.message_start_time}..{bad.message_end_time} ns")
    original, fixed = open_recording(SHIPPED), open_recording(out)
    lost = sum(1 for _, log_time, _ in original.messages()
               if bad.message_start_time <= log_time <= bad.message_end_time)
    kept = [(t, lt) for t, lt, _ in fixed.messages()]
    expected = [(t, lt) for t, lt, _ in original.messages()
                if not bad.message_start_time <= lt <= bad.message_end_time]
    assert lost > 0 and kept == expected


def test_recover_keeps_every_complete_message_of_a_cut_live_chunk(tmp_path):
    """A live recording's chunk is one zstd block per record: a cut anywhere inside it keeps
    every message whose block ends before the cut."""
    source = tmp_path / "live.mcap"
    scans = [scan(T0 + k * 5_000_000, beams=100, seed=k) for k in range(60)]  # one chunk
    with RecordingWriter(source, record_blocks=True) as writer:
        for s in scans:
            writer.write("/scan", s, s.stamp_ns)
    data = source.read_bytes()
    (chunk,) = chunk_indexes(source)
    # the chunk's records: schema, channel, then the messages; where each record's block ends
    # in the compressed data, from the same compressor the writer uses
    records = open_recording(source)._records(
        data[chunk.chunk_start_offset:chunk.chunk_start_offset + chunk.chunk_length], chunk,
        zstandard.ZstdDecompressor())
    assert compress_record_blocks(records) in data
    data_at = data.index(compress_record_blocks(records))
    block_ends, compressor, end, at = [], zstandard.ZstdCompressor(
        write_content_size=True).compressobj(size=len(records)), 0, 0
    while at < len(records):
        length = 9 + int.from_bytes(records[at + 1:at + 9], "little")
        end += len(compressor.compress(records[at:at + length]))
        end += len(compressor.flush(zstandard.COMPRESSOBJ_FLUSH_BLOCK))
        block_ends.append(end)
        at += length
    message_ends = block_ends[2:]  # after the schema and channel records
    broken, out = tmp_path / "broken.mcap", tmp_path / "out.mcap"
    for cut in range(data_at + block_ends[1], data_at + block_ends[-1], 211):
        broken.write_bytes(data[:cut])
        out.unlink(missing_ok=True)
        report = recover(broken, out)
        complete = sum(data_at + e <= cut for e in message_ends)
        kept = [m for _, _, m in open_recording(out).messages()] if complete else []
        assert [cdr.encode(m) for m in kept] == [cdr.encode(s) for s in scans[:complete]], cut
        assert report.partial_chunk_messages == complete and report.chunks == 0
        assert report.lines()[0] == (f"kept {complete} messages: 0 whole chunks and {complete} "
                                     "complete messages of the chunk at byte "
                                     f"{chunk.chunk_start_offset}, which the cut lands in")


def test_a_live_writer_writes_record_blocks(tmp_path):
    path = tmp_path / "live.mcap"
    with RecordingWriter(path, live=True) as writer:
        for k in range(3):
            writer.write("/scan", scan(T0 + k, beams=50, seed=k), T0 + k)
    (chunk,) = [c for c in chunk_indexes(path) if c.message_index_offsets]
    data = path.read_bytes()
    records = open_recording(path)._records(
        data[chunk.chunk_start_offset:chunk.chunk_start_offset + chunk.chunk_length], chunk,
        zstandard.ZstdDecompressor())
    assert compress_record_blocks(records) in data
    shutil.copy(path, tmp_path / "copy.mcap")
