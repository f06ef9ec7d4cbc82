"""Rebuild a normal indexed recording from one cut short (crash, power cut) or with a bad tail.

A file whose summary passes its CRC check (it was finished, then damaged) is recovered through
its indexes: every chunk, metadata record and attachment is read where the summary says it is,
so a damaged record costs only itself, whatever it does to the file's framing, and nothing that
the summary does not list is copied. Otherwise (a file cut short: no summary) records are read
in file order with ``mcap``'s StreamReader. Either way they are copied through ``mcap``'s
Writer, which writes fresh indexes and a summary. What is kept:

- every complete chunk whose decompressed records match its CRC (one output chunk each);
  a chunk that fails its CRC or does not decompress is dropped (and reported with its offset
  and time range) and reading goes on after it;
- metadata records, and attachments whose CRC matches;
- from a chunk cut by the end of the file, the complete records before the cut that can be
  decompressed: all of them for an uncompressed chunk and for a live recording's chunks (zstd
  frames with a block per record, see ``dflog.recording.writer``), the records in whole zstd
  blocks (up to 128 KiB each) for other zstd chunks, so a small one-block chunk is lost whole.
  These records carry no CRC of their own: the chunk's CRC covers the whole chunk.

Reading stops at the first record that cannot be read (the cut, or garbage).
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from dflog.errors import DflogError, RecordingError
from dflog.recording.mcap_layout import MAGIC, RECORD_HEADER, check_magic
from dflog.recording.reader import check_recording, read_checked_summary
from dflog.recording.writer import CHUNK_BYTES
from dflog.world.output_files import output_file

_CHUNK_FIXED = struct.Struct("<BQQQQII")  # opcode, length, start, end, size, crc, name length
_ZSTD_PIECE = 16 * 1024  # partial chunks are fed to zstd in pieces, so garbage loses one piece


@dataclass
class RecoveryReport:
    """What ``recover`` copied and what it had to leave behind."""

    source_bytes: int
    read_bytes: int = 0  # bytes of the source read as whole records
    finished: bool = False  # the source already had its end-of-data record
    stop_reason: str = ""
    messages: int = 0
    chunks: int = 0
    partial_chunk_messages: int = 0  # messages kept from a chunk cut by the end of the file
    cut_chunk_at: int | None = None  # where that chunk starts, when there is one
    orphan_messages: int = 0  # messages of a channel defined only in a lost chunk
    lost_chunks: list[str] = field(default_factory=list)
    metadata: list[str] = field(default_factory=list)
    attachments: list[str] = field(default_factory=list)
    lost_attachments: list[str] = field(default_factory=list)
    lost_metadata: list[str] = field(default_factory=list)
    data_section_sound: bool | None = None  # its CRC's verdict (None: the file has none)

    def lines(self) -> list[str]:
        """A human summary, one fact a line."""
        lost = self.source_bytes - self.read_bytes
        cut = ("" if self.cut_chunk_at is None else
               f" and {self.partial_chunk_messages} complete messages of the chunk at byte "
               f"{self.cut_chunk_at}, which the cut lands in")
        lines = [f"kept {self.messages} messages: {self.chunks} whole chunks{cut}",
                 f"kept metadata: {', '.join(self.metadata) or 'none'}",
                 f"kept attachments: {', '.join(self.attachments) or 'none'}"]
        dropped = len(self.lost_chunks) + len(self.lost_attachments) + len(self.lost_metadata)
        if self.finished and not dropped:
            lines.append("the source was complete up to its summary; nothing was lost")
        elif self.finished:
            lines.append(f"the source was complete up to its summary, but {dropped} of its "
                         "records failed their checks and were dropped:")
        else:
            lines.append(f"stopped at byte {self.read_bytes} of {self.source_bytes} "
                         f"({lost} bytes not read): {self.stop_reason}")
        lines += [f"dropped chunk: {reason}" for reason in self.lost_chunks]
        if self.orphan_messages:
            lines.append(f"dropped {self.orphan_messages} messages of channels defined only in "
                         "a dropped chunk")
        lines += [f"dropped attachment: {name}" for name in self.lost_attachments]
        lines += [f"dropped metadata: {name}" for name in self.lost_metadata]
        if self.data_section_sound is False and not dropped:
            lines.append("the data section fails its CRC check although every chunk and "
                         "attachment passes its own: a metadata record (which has no CRC of "
                         "its own) may be damaged")
        return lines


class _Copier:
    """Copies records into a new file, mapping schema and channel ids to the new writer's."""

    def __init__(self, out: Path, header: Header, report: RecoveryReport,
                 summary: Summary | None) -> None:
        self.report = report
        try:
            self.writer = McapWriter(str(out), chunk_size=CHUNK_BYTES,
                                     compression=CompressionType.ZSTD)
        except OSError as error:
            raise DflogError(f"cannot create {out}: {error.strerror}") from error
        self.writer.start(profile=header.profile, library=header.library)
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        if summary is not None:  # every channel, even those defined in a chunk that is lost
            for schema in sorted(summary.schemas.values(), key=lambda s: s.id):
                self.copy(schema)
            for channel in sorted(summary.channels.values(), key=lambda c: c.id):
                self.copy(channel)

    def copy(self, record: McapRecord) -> None:
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = self.writer.register_schema(
                record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema_id = self.schemas.get(record.schema_id, 0) if record.schema_id else 0
            self.channels[record.id] = self.writer.register_channel(
                record.topic, record.message_encoding, schema_id, record.metadata)
        elif isinstance(record, Message) and record.channel_id in self.channels:
            self.writer.add_message(self.channels[record.channel_id], record.log_time,
                                    record.data, record.publish_time, record.sequence)
            self.report.messages += 1
        elif isinstance(record, Message):
            self.report.orphan_messages += 1
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, record.metadata)
            self.report.metadata.append(record.name)

    def copy_chunk(self, records: list[McapRecord]) -> None:
        for record in records:
            self.copy(record)
        self.writer.flush()  # keep the source's chunk boundaries

    def finish(self) -> None:
        self.writer.finish()


def recover(broken: str | os.PathLike[str], out: str | os.PathLike[str],
            force: bool = False) -> RecoveryReport:
    """Copy every readable record of ``broken`` into a new indexed recording at ``out`` (an
    existing ``out`` is replaced only with ``force``)."""
    broken, out = Path(broken), Path(out)
    check_recording(broken)
    if out.exists() and out.resolve() == broken.resolve():
        raise DflogError(f"{out}: the output must be a new file, not the recording to recover")
    report = RecoveryReport(source_bytes=broken.stat().st_size)
    with open(broken, "rb") as source:
        check_magic(broken, source.read(len(MAGIC)))
        source.seek(0)
        summary, report.data_section_sound = _sound_summary(broken)
        with output_file(out, force) as partial:
            copier = (_copy_indexed(source, partial, report, summary) if summary is not None
                      else _copy_records(source, partial, report, None))
            if copier is None:
                raise RecordingError(f"{broken}: nothing to recover: no readable MCAP header "
                                     f"({report.stop_reason})")
            if not report.finished:
                _copy_cut_chunk(source, report.read_bytes, copier)
            copier.finish()
    return report


def _sound_summary(path: Path) -> tuple[Summary | None, bool | None]:
    """The file's summary (schemas and channels) when it has one that passes its CRC check,
    and the data section's CRC verdict (None: no summary, or no CRC)."""
    try:
        return read_checked_summary(path)
    except DflogError:
        return None, None


def _record_at(source: BinaryIO, offset: int, size_limit: int) -> McapRecord:
    """The record that starts at byte ``offset`` (mcap's errors, or EOFError at the end)."""
    source.seek(offset)
    record = next(StreamReader(source, skip_magic=True, emit_chunks=True,
                               record_size_limit=size_limit).records, None)
    if record is None:
        raise EOFError(f"no record at byte {offset}")
    return record


_UNREADABLE = (McapError, ValueError, struct.error, EOFError, OverflowError, MemoryError)


def _copy_indexed(source: BinaryIO, out: Path, report: RecoveryReport,
                  summary: Summary) -> _Copier | None:
    """Copy the chunks, metadata and attachments that ``summary`` lists, each from where it
    says (see the module docstring)."""
    try:
        header = _record_at(source, len(MAGIC), report.source_bytes)
    except _UNREADABLE:
        header = None
    if not isinstance(header, Header):  # the summary still says what the file holds
        header = Header(profile="ros2", library="")
    copier = _Copier(out, header, report, summary)
    entries = sorted([*((c.chunk_start_offset, c) for c in summary.chunk_indexes),
                      *((m.offset, m) for m in summary.metadata_indexes),
                      *((a.offset, a) for a in summary.attachment_indexes)],
                     key=lambda entry: entry[0])
    for offset, index in entries:
        try:
            record = _record_at(source, offset, report.source_bytes)
        except _UNREADABLE as error:
            record = error
        if isinstance(index, ChunkIndex):
            if isinstance(record, Chunk):
                _copy_chunk(record, offset, copier)
            else:
                copier.report.lost_chunks.append(
                    f"the chunk at byte {offset} (log times {index.message_start_time}.."
                    f"{index.message_end_time} ns): no readable chunk record there ({record})")
        elif isinstance(record, Metadata) and record.name == index.name:
            copier.copy(record)
        elif isinstance(record, Attachment) and record.name == index.name:
            _copy_attachment(source, record, offset, copier)
        else:
            lost = (copier.report.lost_attachments if isinstance(index, AttachmentIndex)
                    else copier.report.lost_metadata)
            lost.append(f"{index.name} (no readable record at byte {offset})")
    report.read_bytes, report.finished = report.source_bytes, True
    return copier


def _copy_records(source: BinaryIO, out: Path, report: RecoveryReport,
                  summary: Summary | None) -> _Copier | None:
    """Copy whole records until the end of the data section or the first unreadable record."""
    records = StreamReader(source, emit_chunks=True,
                           record_size_limit=report.source_bytes).records
    copier: _Copier | None = None
    report.read_bytes = len(MAGIC)
    while True:
        start = report.read_bytes
        try:
            record = next(records, None)
            if record is None:  # the reader saw the end of the file
                raise EOFError("the file ends there")
        # a corrupt length inside a record can ask for more memory than there is
        except _UNREADABLE as error:
            report.stop_reason = _describe_stop(source, start, error)
            return copier
        report.read_bytes = source.tell()
        if isinstance(record, Header):
            copier = _Copier(out, record, report, summary)
        elif copier is None:
            report.stop_reason = f"the first record is a {type(record).__name__}, not a header"
            return None
        elif isinstance(record, DataEnd):
            report.finished = True
            return copier
        elif isinstance(record, Chunk):
            _copy_chunk(record, start, copier)
        elif isinstance(record, Attachment):
            _copy_attachment(source, record, start, copier)
        else:
            copier.copy(record)


def _copy_chunk(chunk: Chunk, start: int, copier: _Copier) -> None:
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    # a corrupt uncompressed size can ask for more memory than there is
    except (McapError, ValueError, struct.error, zstandard.ZstdError, OverflowError,
            MemoryError) as error:
        copier.report.lost_chunks.append(
            f"the chunk at byte {start} (log times {chunk.message_start_time}.."
            f"{chunk.message_end_time} ns, {chunk.uncompressed_size} bytes of records): {error}")
        return
    copier.copy_chunk(records)
    copier.report.chunks += 1


def _copy_attachment(source: BinaryIO, attachment: Attachment, start: int, copier: _Copier) -> None:
    end = source.tell()
    source.seek(start)
    raw = source.read(end - start)
    (stored_crc,) = struct.unpack_from("<I", raw, len(raw) - 4)
    if stored_crc and zlib.crc32(raw[9:-4]) != stored_crc:
        copier.report.lost_attachments.append(f"{attachment.name} (fails its CRC check)")
        return
    copier.writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                 attachment.media_type, attachment.data)
    copier.report.attachments.append(attachment.name)


def _describe_stop(source: BinaryIO, start: int, error: Exception) -> str:
    source.seek(start)
    head = source.read(9)
    if len(head) < 9:
        return "the file ends there" if not head else "the file ends inside a record header"
    opcode, length = RECORD_HEADER.unpack(head)
    try:
        kind = Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown record opcode {opcode:#04x} (garbage from there on)"
    return f"a {kind} record of {length} bytes is cut or unreadable ({error or 'cut'})"


def _copy_cut_chunk(source: BinaryIO, start: int, copier: _Copier) -> None:
    """Copy the complete records at the start of a chunk cut by the end of the file."""
    source.seek(start)
    head = source.read(_CHUNK_FIXED.size)
    if len(head) < _CHUNK_FIXED.size or head[0] != Opcode.CHUNK:
        return
    _, _, start_ns, end_ns, size, crc, name_length = _CHUNK_FIXED.unpack(head)
    compression = source.read(name_length).decode("ascii", "replace")
    length_field = source.read(8)
    if len(length_field) < 8:
        return
    (data_length,) = struct.unpack("<Q", length_field)
    data = source.read()[:data_length]  # the rest of the file: the cut chunk, maybe garbage
    if len(data) == data_length:  # not cut after all (its record was unreadable): its CRC rules
        _copy_chunk(Chunk(compression=compression, data=data, message_start_time=start_ns,
                          message_end_time=end_ns, uncompressed_crc=crc,
                          uncompressed_size=size), start, copier)
        return
    if compression == "":
        prefix = data
    elif compression == "zstd":
        prefix = _zstd_prefix(data)
    else:
        return
    whole = _whole_records_length(prefix)
    if not whole:
        return
    partial = Chunk(compression="", data=prefix[:whole], message_start_time=0,
                    message_end_time=0, uncompressed_crc=0, uncompressed_size=whole)
    try:
        records = breakup_chunk(partial)
    except (McapError, ValueError, struct.error, EOFError) as error:  # garbage, not a cut
        copier.report.lost_chunks.append(f"the chunk at byte {start}, cut: its records do not "
                                         f"parse ({error})")
        return
    before = copier.report.messages
    copier.copy_chunk(records)
    copier.report.partial_chunk_messages = copier.report.messages - before
    copier.report.cut_chunk_at = start


def _zstd_prefix(data: bytes) -> bytes:
    """What a zstd stream cut (or spoiled) at some byte decodes to before that byte.

    The stream is fed in pieces; the piece where decoding fails is fed again byte by byte to a
    fresh decoder, so the blocks that end inside it are kept too.
    """
    decompressor = zstandard.ZstdDecompressor().decompressobj()
    out = []
    for at in range(0, len(data), _ZSTD_PIECE):
        try:
            out.append(decompressor.decompress(data[at:at + _ZSTD_PIECE]))
        except zstandard.ZstdError:
            return _zstd_prefix_bytewise(data, at, at + _ZSTD_PIECE)
    return b"".join(out)


def _zstd_prefix_bytewise(data: bytes, good: int, bad: int) -> bytes:
    """As ``_zstd_prefix``, knowing ``data[:good]`` decodes and decoding fails before ``bad``."""
    decompressor = zstandard.ZstdDecompressor().decompressobj()
    out = [decompressor.decompress(data[:good])]
    for at in range(good, min(bad, len(data))):
        try:
            out.append(decompressor.decompress(data[at:at + 1]))
        except zstandard.ZstdError:
            break
    return b"".join(out)


def _whole_records_length(records: bytes) -> int:
    """Length of the run of complete records at the start of ``records``."""
    at = 0
    while at + RECORD_HEADER.size <= len(records):
        _, length = RECORD_HEADER.unpack_from(records, at)
        if at + RECORD_HEADER.size + length > len(records):
            break
        at += RECORD_HEADER.size + length
    return at
